"""Fixtures for the PX4 integration tests: a fresh vehicle process and backend per test, on a
port of their own, torn down whatever the test did."""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

# The suite runs with --import-mode=importlib: make the harness next to this file importable.
sys.path.insert(0, str(Path(__file__).resolve().parent))

from px4_harness import MASS_KG, VehicleProc, spawn_vehicle  # noqa: E402

from drivers.px4_backend import Px4Backend  # noqa: E402


@pytest.fixture
def vehicles(tmp_path: Path) -> Iterator[Callable[..., VehicleProc]]:
    started: list[VehicleProc] = []

    def start(**kw: Any) -> VehicleProc:
        v = spawn_vehicle(tmp_path, **kw)
        started.append(v)
        return v

    yield start
    for v in started:
        v.stop()


@pytest.fixture
async def backends() -> AsyncIterator[Callable[..., Px4Backend]]:
    made: list[Px4Backend] = []

    def make(vehicle: VehicleProc, **kw: Any) -> Px4Backend:
        kw.setdefault("mass_kg", MASS_KG)
        kw.setdefault("connect_timeout_s", 10.0)
        # the harness's controller has almost no integral action: let the thrust map follow the
        # online hover estimate in flight (the default, apply-at-next-arm, is tested on its own)
        kw.setdefault("hover_thrust_online", True)
        b = Px4Backend(vehicle.url, **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        await b.close()
