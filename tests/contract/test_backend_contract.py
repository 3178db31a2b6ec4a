"""One contract suite, run on every backend against its simulated vehicle.

Each backend factory yields (backend, run_coro_in_loop) for a fresh vehicle. The tests drive
the backend the way the runtime does: connect, stream telemetry, arm, command, release,
disarm, close; and check the streams carry well-formed, timestamped samples.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

import pytest

from flightstack.core.backend import VehicleBackend
from flightstack.core.types import AttitudeThrustCommand, CommandLevel, MotorCommand
from flightstack.runtime.clock import LockstepEventLoop
from tests.contract.backends import BACKEND_FACTORIES


def _run(loop_factory: Callable[[], asyncio.AbstractEventLoop], coro: Any) -> Any:
    loop = loop_factory()
    try:
        return loop.run_until_complete(coro)
    finally:
        loop.close()


@pytest.fixture(params=sorted(BACKEND_FACTORIES))
def backend_case(request: pytest.FixtureRequest) -> Any:
    factory = BACKEND_FACTORIES[request.param]
    with factory() as case:
        yield case


async def _with_running(backend: VehicleBackend, body: Callable[[], Any], timeout_s: float = 20.0) -> Any:
    async with asyncio.timeout(timeout_s):
        await backend.connect()
        try:
            async with asyncio.TaskGroup() as tg:
                runner = tg.create_task(backend.run())
                try:
                    return await body()
                finally:
                    runner.cancel()
        finally:
            await backend.close()


async def _wait_sample(box: Any, timeout_s: float = 5.0) -> Any:
    async with asyncio.timeout(timeout_s):
        return await box.wait_newer(box.seq)


def test_satisfies_protocol(backend_case: Any) -> None:
    assert isinstance(backend_case.backend, VehicleBackend)
    assert backend_case.backend.command_level in (CommandLevel.MOTOR, CommandLevel.ATTITUDE)


def test_telemetry_streams_are_timestamped_and_finite(backend_case: Any) -> None:
    b = backend_case.backend

    async def body() -> None:
        imu1 = await _wait_sample(b.imu)
        imu2 = await _wait_sample(b.imu)
        assert imu2.timestamp_s > imu1.timestamp_s
        for v in (imu2.roll_rad, imu2.pitch_rad, imu2.yaw_rad, imu2.rate_x_rad_s, imu2.acc_z_m_s2):
            assert math.isfinite(v)
        # resting level on the ground: gravity on -z of the specific force
        assert -11.0 < imu2.acc_z_m_s2 < -8.5
        bat = await _wait_sample(b.battery)
        assert 5.0 < bat.voltage_v < 30.0
        link = await _wait_sample(b.link)
        assert link.connected and not link.armed

    _run(backend_case.loop_factory, _with_running(b, body))


def test_arm_command_release_disarm(backend_case: Any) -> None:
    b = backend_case.backend

    async def body() -> None:
        await _wait_sample(b.imu)
        await b.arm()
        loop = asyncio.get_running_loop()
        for _ in range(50):
            now = loop.time()
            if b.command_level is CommandLevel.MOTOR:
                await b.send_motors(MotorCommand(now, (300.0, 300.0, 300.0, 300.0)))
            else:
                await b.send_attitude(AttitudeThrustCommand(now, 0.0, 0.0, 0.0, 2.0))
            await asyncio.sleep(0.02)
        link = await _wait_sample(b.link)
        assert link.armed
        await b.release_control()
        link = await _wait_sample(b.link)
        assert not link.autonomy_accepted
        await b.disarm()
        link = await _wait_sample(b.link)
        assert not link.armed

    _run(backend_case.loop_factory, _with_running(b, body))


def test_link_stats_report_rates(backend_case: Any) -> None:
    b = backend_case.backend

    async def body() -> dict[str, float]:
        # rates are measured over a window (about a second on the hardware backends)
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while loop.time() - t0 < 2.0:
            await _wait_sample(b.imu)
        return b.link_stats()

    stats = _run(backend_case.loop_factory, _with_running(b, body))
    rates = {k: v for k, v in stats.items() if k.endswith("_hz")}
    assert rates and all(v >= 0 for v in rates.values())
    assert max(rates.values()) > 10.0


def test_lockstep_sim_is_deterministic() -> None:
    from sim_backend.backend import SimBackend
    from sim_backend.config import default_sim_config

    def trace(seed: int) -> list[float]:
        b = SimBackend(default_sim_config(), seed=seed)

        async def body() -> list[float]:
            out = []
            for _ in range(50):
                s = await _wait_sample(b.imu)
                out.append(s.rate_x_rad_s)
            return out

        return _run(LockstepEventLoop, _with_running(b, body))  # type: ignore[no-any-return]

    assert trace(1) == trace(1)
    assert trace(1) != trace(2)
