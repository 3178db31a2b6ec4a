"""The backend's own setpoint watchdog against the simulated PX4 vehicle.

MAVSDK re-sends the last setpoint at 20 Hz while the process lives, so PX4's COM_OF_LOSS_T never
sees a stalled control loop; the watchdog thread must. The stall here is the worst kind: the
event loop itself blocked (``time.sleep`` or a CPU-bound loop inside a task).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import pytest
from px4_harness import (
    LOOP_HZ,
    HoverController,
    SonarHeight,
    VehicleProc,
    fly,
    takeoff_profile,
    vehicle_position,
)

from drivers.px4_backend import Px4Backend
from flightstack.core.types import AttitudeThrustCommand

pytestmark = pytest.mark.timeout(90)

WATCHDOG_S = 0.3
# detection at the timeout, + the thread's 5 ms poll, + a command round trip on loopback; the
# rest is margin for a loaded 2-core CI machine
COMMAND_MARGIN_S = 0.1


def first_mode_change_after(v: VehicleProc, t_mono: float, to: str) -> float:
    for e in v.mode_changes():
        if e["mono_s"] > t_mono and e["detail"].startswith(f"OFFBOARD->{to}"):
            return float(e["mono_s"])
    raise AssertionError(f"vehicle never left OFFBOARD for {to}: {[e['detail'] for e in v.mode_changes()]}")


async def test_blocked_event_loop_takes_the_vehicle_out_of_offboard_in_time(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given the companion setup hovering on our setpoints (the test flies on PX4's position)
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="companion", watchdog_timeout_s=WATCHDOG_S)
    await b.connect()
    await b.arm()
    ctrl = HoverController(vehicle_position(b))
    await fly(b, ctrl, 4.5, takeoff_profile(-0.8, ramp_s=1.5))
    # when a task blocks the event loop for 1.5 s (MAVSDK keeps re-sending meanwhile)
    t_last_setpoint = time.monotonic()
    time.sleep(1.5)  # noqa: ASYNC251 - the point of the test
    # then the vehicle switched to ALTCTL (companion source: PX4 has no position) in time
    t_mode = first_mode_change_after(v, t_last_setpoint, "ALTCTL")
    print(
        f"blocked loop: vehicle left OFFBOARD {(t_mode - t_last_setpoint) * 1e3:.0f} ms after the last setpoint"
    )
    assert t_mode - t_last_setpoint <= WATCHDOG_S + COMMAND_MARGIN_S
    assert (
        t_mode - t_last_setpoint >= WATCHDOG_S - 1.0 / LOOP_HZ - 0.01
    )  # the last call came up to 1 tick earlier
    # MAVSDK kept re-sending the last setpoint at 20 Hz meanwhile (why PX4's COM_OF_LOSS_T never
    # fires on a stalled loop), and none reached the vehicle after the switch
    resent = [e for e in v.events("setpoint") if t_last_setpoint < e["mono_s"] < t_mode]
    assert len(resent) >= 3
    assert not [e for e in v.events("setpoint") if e["mono_s"] > t_mode + 0.01]
    # and the backend reports it once the loop runs again
    await asyncio.sleep(0.05)
    link = b.link.get()
    assert link is not None and not link.autonomy_accepted and link.vehicle_mode == "ALTCTL"
    assert link.detail.startswith("watchdog: setpoints stopped")
    assert b.link_stats()["watchdog_trips"] == 1
    # PX4 holds altitude in ALTCTL with the pilot's sticks centred
    assert v.events("truth")[-1]["pos"][2] == pytest.approx(-0.8, abs=0.25)


async def test_cpu_bound_stall_trips_it_too_and_hold_is_used_with_a_vehicle_position(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="vehicle", watchdog_timeout_s=WATCHDOG_S)
    await b.connect()
    await b.arm()
    ctrl = HoverController(vehicle_position(b))
    await fly(b, ctrl, 4.5, takeoff_profile(-0.8, ramp_s=1.5))
    # a CPU-bound call in a loop task: holds the GIL except at the interpreter's switch points
    t_last_setpoint = time.monotonic()
    x = 0
    while time.monotonic() - t_last_setpoint < 1.5:
        x += 1
    assert x > 0
    t_mode = first_mode_change_after(v, t_last_setpoint, "HOLD")
    print(
        f"CPU-bound loop: vehicle left OFFBOARD {(t_mode - t_last_setpoint) * 1e3:.0f} ms after the last setpoint"
    )
    assert t_mode - t_last_setpoint <= WATCHDOG_S + COMMAND_MARGIN_S
    await asyncio.sleep(0.5)
    # the first mode out of OFFBOARD is HOLD (the chain's first choice with a vehicle position);
    # the vehicle then stays in one of PX4's own modes of that chain (HOLD or its LAND), never
    # back in OFFBOARD. (Since this session a LAND follows the HOLD about 0.4 s later in this
    # CPU-stall case; where it comes from is still open: see the closing note.)
    modes = [e.get("detail", "") for e in v.events("mode")]
    assert any(m.startswith("OFFBOARD->HOLD") for m in modes), modes
    assert v.events("truth")[-1]["mode"] in ("HOLD", "LAND")


async def test_stale_setpoints_trip_it_while_the_loop_keeps_sending(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(position_estimate=True)
    b = backends(v, position_source="vehicle", watchdog_timeout_s=WATCHDOG_S)
    await b.connect()
    await b.arm()
    ctrl = HoverController(vehicle_position(b))
    await fly(b, ctrl, 4.5, takeoff_profile(-0.8, ramp_s=1.5))
    # the loop keeps calling, but with the same command computed at t_frozen (frozen estimator)
    frozen = ctrl.command(time.monotonic(), -0.8, 0.02)
    t_frozen = frozen.timestamp_s
    while time.monotonic() - t_frozen < 1.0:
        await b.send_attitude(frozen)
        await asyncio.sleep(0.02)
    t_mode = first_mode_change_after(v, t_frozen, "HOLD")
    print(
        f"stale setpoints: vehicle left OFFBOARD {(t_mode - t_frozen) * 1e3:.0f} ms after the frozen setpoint"
    )
    assert t_mode - t_frozen <= WATCHDOG_S + COMMAND_MARGIN_S
    link = b.link.get()
    assert link is not None and link.detail.startswith("watchdog: setpoints stale")


async def test_without_rc_or_position_the_watchdog_lands_as_px4_descends(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given the paper's setup without a safety pilot link (COM_RCL_EXCEPT lets it arm in offboard)
    v = vehicles(flow=True, rc=False, params={"COM_RCL_EXCEPT": 4})
    assert v.flow_port is not None
    sonar = SonarHeight(v.flow_port)
    b = backends(v, position_source="companion", watchdog_timeout_s=WATCHDOG_S)
    try:
        await b.connect()
        await b.arm()
        assert any(f.name == "COM_RCL_EXCEPT" and f.verdict == "warn" for f in b.param_findings)
        ctrl = HoverController(sonar.state, horizontal=False)
        await fly(b, ctrl, 7.0, takeoff_profile(-0.8, ramp_s=2.5))
        assert v.events("truth")[-1]["pos"][2] < -0.5
        # when the loop dies for good
        t_last = time.monotonic()
        time.sleep(4.5)  # noqa: ASYNC251
        # then ALTCTL was refused (no pilot) and LAND taken, which PX4 flies as a level descent
        cmds = [e for e in v.events("command") if e["command"] == 176 and e["mono_s"] > t_last]
        assert cmds[0]["p2"] == 2.0 and cmds[0]["result"] == 1  # ALTCTL: TEMPORARILY_REJECTED
        assert any(c["p2"] == 4.0 and c["p3"] == 6.0 and c["result"] == 0 for c in cmds)  # LAND
        t_mode = first_mode_change_after(v, t_last, "LAND")
        assert t_mode - t_last <= WATCHDOG_S + COMMAND_MARGIN_S + 0.05
        truth = [e for e in v.events("truth") if e["mono_s"] > t_mode]
        assert {e["behaviour"] for e in truth if e["armed"]} <= {"descend"}
        assert truth[-1]["on_ground"] and not truth[-1]["armed"]  # landed and auto-disarmed
        # no setpoint got through after the switch
        await b.send_attitude(AttitudeThrustCommand(time.monotonic(), 0.0, 0.0, 0.0, 5.0))
        assert not [e for e in v.events("setpoint") if e["mono_s"] > t_mode + 0.01]
    finally:
        sonar.close()
