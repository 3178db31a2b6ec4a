"""Refusal and loss paths against the simulated PX4 vehicle, through the real mavsdk package.

Each raises or reports as docs/px4.md says, and the backend stops commanding within 100 ms of
noticing (measured at the vehicle: the last SET_ATTITUDE_TARGET it received).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import pytest
from px4_harness import HoverController, VehicleProc, fly, takeoff_profile, vehicle_position, wait_for

from drivers.px4_backend import Px4Backend
from drivers.px4_watchdog import Gate
from flightstack.core.errors import BackendUnreachable, CommandRejected, LinkLost, PreArmCheckFailed
from flightstack.core.types import AttitudeThrustCommand

pytestmark = pytest.mark.timeout(90)

STOP_COMMANDING_S = 0.1  # issue 7: stop commanding within 100 ms of noticing


async def hover(b: Px4Backend, seconds: float = 4.5) -> HoverController:
    await b.arm()
    ctrl = HoverController(vehicle_position(b))
    await fly(b, ctrl, seconds, takeoff_profile(-0.8, ramp_s=1.5))
    return ctrl


def setpoints_after(v: VehicleProc, t_mono: float) -> list[float]:
    return [e["mono_s"] for e in v.events("setpoint") if e["mono_s"] > t_mono]


async def test_arming_refused_without_the_pilots_rc(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given a vehicle whose safety pilot's transmitter is off
    v = vehicles(rc=False)
    b = backends(v)
    await b.connect()
    # when we arm, then PX4's own answer and text come back in the error
    with pytest.raises(CommandRejected) as ei:
        await b.arm()
    err = ei.value
    assert err.command == "arm" and err.result == "TEMPORARILY_REJECTED"
    assert "No manual control input" in err.detail and "mavsdk COMMAND_DENIED" in err.detail
    t_refused = time.monotonic()
    # and no setpoint reaches the vehicle after the refusal (MAVSDK keeps re-sending: gated)
    assert b._link is not None and b._link.gate is Gate.CLOSED
    await asyncio.sleep(0.5)
    assert setpoints_after(v, t_refused + STOP_COMMANDING_S) == []
    assert b.link_stats()["sp_dropped"] > 0


async def test_offboard_refused_without_a_live_setpoint_stream(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given a backend that does not stream before offboard.start() (only MAVSDK's one setpoint)
    v = vehicles()
    b = backends(v, offboard_prestream_s=0.0)
    await b.connect()
    with pytest.raises(CommandRejected) as ei:
        await b.arm()
    assert ei.value.command == "offboard" and ei.value.result == "TEMPORARILY_REJECTED"
    assert "no offboard signal" in ei.value.detail
    t_refused = time.monotonic()
    assert not [e for e in v.events("command") if e["command"] == 400]  # it never tried to arm
    # and it stopped streaming: nothing reaches the vehicle after the refusal
    await asyncio.sleep(0.3)
    assert setpoints_after(v, t_refused + STOP_COMMANDING_S) == []


async def test_parameters_that_would_drop_the_vehicle_refuse_arming(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(params={"COM_OBL_RC_ACT": 7})  # Disarm on offboard loss
    b = backends(v)
    await b.connect()
    with pytest.raises(PreArmCheckFailed) as ei:
        await b.arm()
    assert ei.value.check == "px4_params" and "COM_OBL_RC_ACT" in ei.value.detail
    assert not v.events("setpoint") and not [e for e in v.events("command") if e["command"] in (176, 400)]


async def test_no_vehicle_is_unreachable_within_the_connect_timeout(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    from drivers.px4_watchdog import free_udp_port

    b = Px4Backend(f"udpin://127.0.0.1:{free_udp_port()}", mass_kg=0.675, connect_timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(BackendUnreachable, match="no autopilot heartbeat"):
        await b.connect()
    assert time.monotonic() - t0 < 2.5
    await b.close()


async def test_link_lost_when_the_vehicle_process_dies_mid_flight(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="vehicle", link_timeout_s=0.5)
    await b.connect()
    run = asyncio.create_task(b.run())
    ctrl = await hover(b)
    # when the vehicle process is killed
    t_kill = time.monotonic()
    v.kill()
    # then run() raises LinkLost within the link timeout, while the loop keeps streaming
    stream = asyncio.create_task(fly(b, ctrl, 3.0, lambda t: -0.8))
    with pytest.raises(LinkLost, match="link lost"):
        await asyncio.wait_for(run, 3.0)
    t_lost = time.monotonic()
    stream.cancel()
    assert 0.5 - 0.05 <= t_lost - t_kill < 0.5 + 0.3  # measured from the last frame, just before the kill
    link = b.link.get()
    assert link is not None and not link.connected and not link.autonomy_accepted
    assert link.detail.startswith("link lost")
    # and nothing is commanded any more: the gate closed the moment the loss was noticed
    forwarded = b.link_stats()["sp_forwarded"]
    gated = b.link_stats()["setpoints_gated"]
    for _ in range(10):
        await b.send_attitude(AttitudeThrustCommand(time.monotonic(), 0.0, 0.0, 0.0, 6.0))
        await asyncio.sleep(0.01)
    assert b.link_stats()["sp_forwarded"] == forwarded
    assert b.link_stats()["setpoints_gated"] == gated + 10
    # release and disarm stay bounded without a vehicle
    t0 = time.monotonic()
    await b.release_control()
    with pytest.raises(LinkLost):
        await b.disarm()
    assert time.monotonic() - t0 < 0.5


async def test_pilot_mode_switch_hands_over_and_the_stack_stops_commanding(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="vehicle")
    await b.connect()
    run = asyncio.create_task(b.run())
    try:
        ctrl = await hover(b)
        # when the pilot flips the mode switch while the loop keeps streaming
        v.take_over()

        def handed_over() -> bool:
            link = b.link.get()
            return link is not None and not link.autonomy_accepted

        stream = asyncio.create_task(fly(b, ctrl, 2.0, lambda t: -0.8))
        t_noticed = await wait_for(handed_over, 2.0)
        await stream
        link = b.link.get()
        assert link is not None and link.vehicle_mode == "POSCTL" and link.armed
        assert link.detail == "pilot took over: POSCTL"
        rc = b.rc.get()
        assert rc is not None and rc.override
        # then the vehicle received no setpoint more than 100 ms after it changed mode
        t_mode = next(e["mono_s"] for e in v.mode_changes() if "->POSCTL" in e["detail"])
        assert t_mode <= t_noticed
        last_sp = max(e["mono_s"] for e in v.events("setpoint"))
        assert last_sp - t_mode < STOP_COMMANDING_S
        assert b.link_stats()["setpoints_gated"] > 50
        # and the backend does not grab control back; release is a no-op (the pilot flies)
        with pytest.raises(CommandRejected, match="PILOT_HAS_CONTROL"):
            await b.resume_control()
        await b.release_control()
        assert v.events("truth")[-1]["mode"] == "POSCTL"
        # when the pilot flips the offboard switch back, override clears and the stack may resume
        v.hand_back()

        def switch_back() -> bool:
            rc = b.rc.get()
            return rc is not None and not rc.override

        await wait_for(switch_back, 2.0)
        await b.resume_control()
        link = b.link.get()
        assert link is not None and link.autonomy_accepted and link.vehicle_mode == "OFFBOARD"
        await fly(b, ctrl, 0.5, lambda t: -0.8)
    finally:
        run.cancel()


async def test_disarm_refused_in_the_air_then_release_control_goes_to_hold(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="vehicle")
    await b.connect()
    await hover(b)
    # PX4 refuses to disarm in the air, with its own answer and text
    with pytest.raises(CommandRejected) as ei:
        await b.disarm()
    assert ei.value.command == "disarm" and ei.value.result == "TEMPORARILY_REJECTED"
    assert "not landed" in ei.value.detail
    link = b.link.get()
    assert link is not None and link.armed and link.autonomy_accepted  # still flying our setpoints
    # release: HOLD, as the vehicle has a position estimate
    t0 = time.monotonic()
    await b.release_control()
    assert time.monotonic() - t0 < 0.3
    link = b.link.get()
    assert link is not None and link.vehicle_mode == "HOLD" and not link.autonomy_accepted
    assert setpoints_after(v, t0 + STOP_COMMANDING_S) == []
    # PX4 holds the position on its own
    await asyncio.sleep(1.5)
    last = v.events("truth")[-1]
    assert last["mode"] == "HOLD" and last["pos"][2] == pytest.approx(-0.8, abs=0.2)
    # and the stack can take it back
    await b.resume_control()
    link = b.link.get()
    assert link is not None and link.autonomy_accepted and link.vehicle_mode == "OFFBOARD"
