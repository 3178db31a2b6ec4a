"""Test-suite layout: which tests may share the machine.

`make test` runs in two phases (Makefile): the lockstep tests on every core with pytest-xdist
(`-m "not realtime"`), then the tests marked ``realtime`` on two workers, file by file
(`--dist loadfile`). A test is ``realtime`` when it paces itself by the wall clock (real-time
flights against the simulated PX4 vehicle or the AscTec emulator, MAVSDK, ptys, loopback UDP with
timing, the standby daemon) or starts its own pool of worker processes: it measures timing or
needs spare CPU, so it never runs beside the CPU-bound lockstep flights. Measured on two cores:
the real-time phase took 11.9 min one at a time and 6.8 min on two workers, where its only failure
was a race in a test's own polling, since fixed. The set below is by file; a new real-time test file belongs in it (or marks itself
with ``pytestmark = pytest.mark.realtime``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

_ROOT = Path(__file__).resolve().parent

# directories whose every test is real time (or spawns processes)
_REALTIME_DIRS = (
    "integration/px4",
    "integration/px4dds",
    "integration/asctec",
    "integration/standby",
    "integration/sweep",
    "contract",
)
# single files elsewhere that fly in real time or time loopback links
_REALTIME_FILES = (
    "integration/runtime/test_flight.py",
    "integration/runtime/test_operator.py",
    "integration/safety/test_never_lose_the_vehicle.py",
    "unit/drivers/test_px4_watchdog.py",
    "unit/drivers/test_px4dds.py",
    "unit/drivers/test_px4flow_mavlink.py",
    "unit/drivers/test_px4_backend_config.py",
    "unit/drivers/test_decoders_hostile.py",
    "unit/sim/test_sim_link_failsafe.py",
    "unit/runtime/test_realtime_priority.py",
    "unit/standby/test_rc_channels.py",
    "unit/sweep",
)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "realtime: wall-clock-paced or process-spawning test; runs in the second phase of make test"
    )


def _is_realtime(path: Path) -> bool:
    try:
        rel = path.resolve().relative_to(_ROOT).as_posix()
    except ValueError:
        return False
    return any(rel == p or rel.startswith(p.rstrip("/") + "/") for p in (*_REALTIME_DIRS, *_REALTIME_FILES))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _is_realtime(Path(str(item.path))):
            item.add_marker(pytest.mark.realtime)
