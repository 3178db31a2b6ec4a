"""The in-process simulator's own link-loss failsafe (issue 14 item 8): a vehicle that stops
hearing from the stack lands itself and disarms on the ground, like PX4 with COM_OF_LOSS_T and
NAV_DLL_ACT = land. End to end in lockstep time: a stand-in for the stack flies the vehicle to
1 m (on truth: this is test scaffolding, not the stack), then the link is cut."""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass, field
from typing import Any

import pytest

from flightstack.core.errors import LinkLost
from flightstack.core.types import (
    LANDED_STATES,
    AttitudeThrustCommand,
    CommandLevel,
    LinkStatus,
    MotorCommand,
)
from flightstack.runtime.clock import LockstepEventLoop
from sim_backend.backend import FAILSAFE_DESCENT_M_S, FaultWindow, SimBackend
from sim_backend.config import default_sim_config

G = 9.80665


@dataclass
class Trace:
    t_s: list[float] = field(default_factory=list)
    z_m: list[float] = field(default_factory=list)
    vz_m_s: list[float] = field(default_factory=list)
    links: list[LinkStatus] = field(default_factory=list)
    link_lost_raised: int = 0
    sent_after_loss: int = 0


async def _fly(
    b: SimBackend, cut_s: float | None, end_s: float, stop_sending_s: float | None = None
) -> Trace:
    """Hold 1 m on truth at 100 Hz (stand-in stack) until ``end_s``; records truth and link."""
    tr = Trace()
    runner = asyncio.ensure_future(b.run())
    try:
        await b.connect()
        await b.arm()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        b.start_mission_clock(t0)
        mass = b.config.vehicle.mass_kg
        iz = 0.0
        while loop.time() - t0 < end_s:
            now = loop.time()
            mt = now - t0
            truth = b.truth()
            assert truth is not None
            tr.t_s.append(mt)
            tr.z_m.append(truth.pos_ned_m[2])
            tr.vz_m_s.append(truth.vel_ned_m_s[2])
            link = b.link.get()
            if link is not None:
                tr.links.append(link)
            ez = truth.pos_ned_m[2] - (-1.0)
            iz += ez * 0.01
            thrust = mass * (G + 4.0 * ez + 3.0 * truth.vel_ned_m_s[2] + 2.0 * iz)
            if stop_sending_s is None or mt < stop_sending_s:
                try:
                    if b.command_level is CommandLevel.MOTOR:
                        w = b.sim.hover_rotor_speed_rad_s() * math.sqrt(max(thrust, 0.0) / (mass * 1.1 * G))
                        await b.send_motors(MotorCommand(now, (w, w, w, w)))
                    else:
                        await b.send_attitude(AttitudeThrustCommand(now, 0.0, 0.0, 0.0, thrust))
                    if cut_s is not None and mt >= cut_s:
                        tr.sent_after_loss += 1
                except LinkLost:
                    tr.link_lost_raised += 1
            await asyncio.sleep(0.01)
    finally:
        await b.close()
        runner.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runner
    return tr


def _run(coro: Any) -> Any:
    loop = LockstepEventLoop()
    try:
        return loop.run_until_complete(coro)
    finally:
        loop.close()


@pytest.mark.parametrize("level", [CommandLevel.MOTOR, CommandLevel.ATTITUDE])
def test_link_loss_lands_the_vehicle_and_it_ends_disarmed_on_the_ground(level: CommandLevel) -> None:
    b = SimBackend(default_sim_config(), seed=4, command_level=level)
    b.load_script(faults=(FaultWindow("link_loss", 6.0, math.inf),))
    tr = _run(_fly(b, cut_s=6.0, end_s=14.0))

    k_cut = next(i for i, t in enumerate(tr.t_s) if t >= 6.0)
    assert tr.z_m[k_cut] == pytest.approx(-1.0, abs=0.1)  # hovering at 1 m when the link goes
    assert tr.link_lost_raised > 100 and tr.sent_after_loss == 0  # every send raised LinkLost
    # it holds for the timeout (the last command), then descends at about 0.5 m/s
    k_desc = next(i for i, t in enumerate(tr.t_s) if t >= 7.6)
    k_low = next(i for i, z in enumerate(tr.z_m) if i > k_cut and z > -0.5)
    v_mid = (tr.z_m[k_low] - tr.z_m[k_desc]) / (tr.t_s[k_low] - tr.t_s[k_desc])
    assert v_mid == pytest.approx(FAILSAFE_DESCENT_M_S, abs=0.15)
    # the vehicle reports what it does: AUTO_LAND, landing, then disarmed on the ground
    modes = [lk.vehicle_mode for lk in tr.links if lk.timestamp_s - b._t_start_s >= 6.0]
    assert "AUTO_LAND" in modes and modes[-1] == "DISARMED"
    states = [lk.landed_state for lk in tr.links]
    assert set(states) <= set(LANDED_STATES)
    assert "landing" in states and states[-1] == "on_ground"
    assert all(not lk.autonomy_accepted for lk in tr.links if lk.vehicle_mode == "AUTO_LAND")
    final = tr.links[-1]
    assert not final.armed and not final.connected and "disarmed" in final.detail
    truth = b.truth()
    assert truth is not None and truth.on_ground and not b.sim.armed
    assert 0.0 < b.sim.touchdown_speed_m_s < 1.0 and not b.sim.hard_landing
    assert [e[1].split(":")[0] for e in b.failsafe_events] == ["link-loss failsafe"] * 2
    # heading held and level on the way down
    assert abs(truth.yaw_rad) < 0.1


def test_stalled_commands_without_a_link_fault_trigger_the_same_failsafe() -> None:
    """A stack that stops sending (a frozen loop) is a lost offboard signal to the vehicle too;
    commands that come back are ignored until it has landed and disarmed."""
    b = SimBackend(default_sim_config(), seed=5, command_level=CommandLevel.ATTITUDE)
    tr = _run(_fly(b, cut_s=None, end_s=12.0, stop_sending_s=5.0))
    t_fs = b.failsafe_events[0][0] - (b._mission_t0_s or 0.0) + b._t_start_s
    assert 5.9 < t_fs < 6.2  # 1 s after the last command
    assert tr.link_lost_raised == 0
    assert not b.sim.armed and b.sim.on_ground
    assert tr.links[-1].landed_state == "on_ground"


def test_commands_resuming_during_the_failsafe_are_ignored() -> None:
    b = SimBackend(default_sim_config(), seed=6, command_level=CommandLevel.ATTITUDE)
    b.load_script(faults=(FaultWindow("link_loss", 4.0, 4.5),))  # a short outage
    # link_loss ends at 4.5 s: before the 1 s timeout expires, so no failsafe
    tr = _run(_fly(b, cut_s=None, end_s=8.0))
    assert b.failsafe_events == () and b.sim.armed and tr.z_m[-1] == pytest.approx(-1.0, abs=0.15)

    b = SimBackend(default_sim_config(), seed=6, command_level=CommandLevel.ATTITUDE)
    b.load_script(faults=(FaultWindow("link_loss", 4.0, 6.0),))  # longer than the timeout
    tr = _run(_fly(b, cut_s=None, end_s=9.0))
    # commands flow again from 6 s (the stand-in climbs back to 1 m), the vehicle keeps landing
    k6 = next(i for i, t in enumerate(tr.t_s) if t >= 6.05)
    k_td = next(i for i, z in enumerate(tr.z_m) if i > k6 and z > -0.01)
    assert all(v > 0.2 for v in tr.vz_m_s[k6:k_td])
    assert [lk.vehicle_mode for lk in tr.links if lk.timestamp_s - b._t_start_s >= 6.05][0] == "AUTO_LAND"
    assert not b.sim.armed and b.sim.on_ground


def test_on_the_ground_a_silent_link_disarms() -> None:
    b = SimBackend(default_sim_config(), seed=7, command_level=CommandLevel.ATTITUDE)

    async def body() -> list[LinkStatus]:
        runner = asyncio.ensure_future(b.run())
        await b.connect()
        await b.arm()
        loop = asyncio.get_running_loop()
        await b.send_attitude(AttitudeThrustCommand(loop.time(), 0.0, 0.0, 0.0, 1.0))  # idle on the ground
        seen = []
        for _ in range(300):
            await asyncio.sleep(0.01)
            if (lk := b.link.get()) is not None:
                seen.append(lk)
        await b.close()
        runner.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runner
        return seen

    seen = _run(body())
    assert all(lk.landed_state == "on_ground" for lk in seen)
    assert seen[0].armed and not seen[-1].armed
    assert "landed, disarmed" in b.failsafe_events[-1][1]


def test_timeout_is_validated() -> None:
    with pytest.raises(ValueError, match="link_loss_timeout_s"):
        SimBackend(default_sim_config(), link_loss_timeout_s=0.0)


def test_motor_level_gap_is_held_level_by_the_firmware() -> None:
    """Rotor commands stop (shorter than the link-loss timeout) right after a sinking command:
    after 0.1 s the firmware holds the vehicle level at zero vertical speed instead of flying the
    stale rotor speeds down; no failsafe, and the next command takes over again."""
    b = SimBackend(default_sim_config(), seed=8, command_level=CommandLevel.MOTOR)

    async def body() -> tuple[float, float, float]:
        runner = asyncio.ensure_future(b.run())
        await b.connect()
        await b.arm()
        loop = asyncio.get_running_loop()
        w = b.sim.hover_rotor_speed_rad_s()
        b.sim.set_state((0.0, 0.0, -1.0), rotor_speed_rad_s=(w, w, w, w))
        await b.send_motors(MotorCommand(loop.time(), (0.93 * w,) * 4))  # sinking, then silence
        await asyncio.sleep(0.9)
        truth = b.truth()
        assert truth is not None
        held = (truth.vel_ned_m_s[2], truth.pos_ned_m[2])
        await b.send_motors(MotorCommand(loop.time(), (1.2 * w,) * 4))
        await asyncio.sleep(0.2)
        truth = b.truth()
        assert truth is not None
        await b.close()
        runner.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runner
        return held[0], held[1], truth.vel_ned_m_s[2]

    vz_held, z_held, vz_after = _run(body())
    assert abs(vz_held) < 0.1 and z_held == pytest.approx(-1.0, abs=0.1)
    assert b.failsafe_events == () and b.sim.armed
    assert vz_after < -0.3  # the stack's (climbing) command flies again
