"""Backend factories for the contract suite: each starts a fresh simulated vehicle."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from flightstack.core.types import CommandLevel
from flightstack.runtime.clock import LockstepEventLoop


@dataclass
class Case:
    backend: Any
    loop_factory: Callable[[], asyncio.AbstractEventLoop]


@contextlib.contextmanager
def sim_motor() -> Iterator[Case]:
    from sim_backend.backend import SimBackend
    from sim_backend.config import default_sim_config

    yield Case(SimBackend(default_sim_config(), seed=3), LockstepEventLoop)


@contextlib.contextmanager
def sim_attitude() -> Iterator[Case]:
    from sim_backend.backend import SimBackend
    from sim_backend.config import default_sim_config

    yield Case(
        SimBackend(default_sim_config(), seed=3, command_level=CommandLevel.ATTITUDE), LockstepEventLoop
    )


@contextlib.contextmanager
def sim_realtime() -> Iterator[Case]:
    from sim_backend.backend import SimBackend
    from sim_backend.config import default_sim_config

    yield Case(SimBackend(default_sim_config(), seed=3, realtime=True), asyncio.new_event_loop)


BACKEND_FACTORIES: dict[str, Callable[[], contextlib.AbstractContextManager[Case]]] = {
    "sim_motor": sim_motor,
    "sim_attitude": sim_attitude,
    "sim_realtime": sim_realtime,
}
