"""Backend factories for the contract suite: each starts a fresh simulated vehicle."""

from __future__ import annotations

import asyncio
import contextlib
import select
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightstack.core.types import CommandLevel
from flightstack.runtime.clock import LockstepEventLoop

ROOT = Path(__file__).resolve().parents[2]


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


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)


@contextlib.contextmanager
def px4_mavlink() -> Iterator[Case]:
    """The PX4 backend (real mavsdk) against `flightstack sim-vehicle --mavlink` over loopback UDP."""
    from drivers.px4_backend import Px4Backend

    port = _free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "flightstack.cli", "sim-vehicle", "--mavlink", f"udpout:127.0.0.1:{port}"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        yield Case(Px4Backend(f"udpin://127.0.0.1:{port}", mass_kg=0.675), asyncio.new_event_loop)
    finally:
        _stop(proc)


@contextlib.contextmanager
def asctec_serial() -> Iterator[Case]:
    """The AscTec backend against `flightstack sim-vehicle --asctec` on a real, paced pty."""
    from drivers.asctec_backend import AsctecBackend

    proc = subprocess.Popen(
        [sys.executable, "-m", "flightstack.cli", "sim-vehicle", "--asctec", "--mode", "hl", "--baud", "921600"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        if not ready:
            raise RuntimeError("AscTec emulator did not print its pty path")
        path = proc.stdout.readline().strip()
        yield Case(AsctecBackend(path, mode="hl", baud=921600, mass_kg=0.675), asyncio.new_event_loop)
    finally:
        _stop(proc)


BACKEND_FACTORIES: dict[str, Callable[[], contextlib.AbstractContextManager[Case]]] = {
    "sim_motor": sim_motor,
    "sim_attitude": sim_attitude,
    "sim_realtime": sim_realtime,
    "px4_mavlink": px4_mavlink,
    "asctec_serial": asctec_serial,
}
