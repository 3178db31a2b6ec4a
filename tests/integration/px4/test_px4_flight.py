"""A whole PX4 flight through the real mavsdk 4.1 package over loopback UDP: connect, parameter
checks, setpoint stream, OFFBOARD, arm, take-off, hover, land, disarm."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

import pytest
from px4_harness import (
    HoverController,
    SonarHeight,
    VehicleProc,
    fly,
    land_and_disarm,
    takeoff_profile,
    vehicle_position,
)

from drivers.px4_backend import Px4Backend
from drivers.px4_params import Px4Mode

pytestmark = pytest.mark.timeout(90)


async def test_connect_arm_hover_land_disarm_on_the_vehicles_position(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given a PX4 vehicle whose EKF2 has a position (LOCAL_POSITION_NED), flown on it
    v = vehicles(position_estimate=True, params={"COM_OBL_RC_ACT": 5})
    b = backends(v, position_source="vehicle")
    await b.connect()
    run = asyncio.create_task(b.run())
    try:
        # when we arm: parameters read, stream, OFFBOARD, arm, each seen on the heartbeat
        t_arm = time.monotonic()
        await b.arm()
        link = b.link.get()
        assert link is not None and link.connected and link.armed and link.autonomy_accepted
        assert link.vehicle_mode == "OFFBOARD"
        assert {f.name: f.verdict for f in b.param_findings}["COM_OBL_RC_ACT"] == "ok"
        # the vehicle saw the stream before the mode switch, and the switch before the arming
        first_sp = min(e["mono_s"] for e in v.events("setpoint"))
        cmds = v.events("command")
        t_mode = next(e["mono_s"] for e in cmds if e["command"] == 176 and e["result"] == 0)
        t_armcmd = next(e["mono_s"] for e in cmds if e["command"] == 400 and e["result"] == 0)
        assert t_arm < first_sp < t_mode - 0.25 < t_armcmd
        # and fly: take off to 1 m and hover
        ctrl = HoverController(vehicle_position(b))
        await fly(b, ctrl, 7.5, takeoff_profile(-1.0))
        x, y, z = ctrl.log[-1][1:]
        assert z == pytest.approx(-1.0, abs=0.15)
        assert math.hypot(x, y) < 0.3
        hover_log = [p for p in ctrl.log if p[0] > ctrl.log[-1][0] - 2.0]
        assert max(abs(p[3] + 1.0) for p in hover_log) < 0.2
        # telemetry streams at the vehicle's rates, stamped on our clock
        stats = b.link_stats()
        assert stats["rx_ATTITUDE_hz"] > 150 and stats["rx_HIGHRES_IMU_hz"] > 150
        assert stats["setpoint_hz"] > 40
        imu = b.imu.get()
        assert imu is not None and 0.0 <= time.monotonic() - imu.timestamp_s < 0.05
        assert imu.acc_z_m_s2 == pytest.approx(-9.8, abs=2.0)
        bat = b.battery.get()
        assert bat is not None and 10.0 < bat.voltage_v < 13.0
        rc = b.rc.get()
        assert rc is not None and rc.present and not rc.override
        # the plant is 10 % heavier with 10 % weaker rotors than MPC_THR_HOVER says: the online
        # estimate has moved from the prior towards the truth (0.276 x 1.1 / 0.9 = 0.337)
        assert stats["hover_thrust_norm"] > stats["hover_thrust_prior_norm"] + 0.02
        # then land and disarm on the heartbeat
        await land_and_disarm(b, ctrl)
        link = b.link.get()
        assert link is not None and not link.armed and not link.autonomy_accepted
    finally:
        run.cancel()
    kinds = [e["event"] for e in v.events() if e["event"] in ("armed", "takeoff", "disarmed")]
    assert kinds == ["armed", "takeoff", "disarmed"]
    assert not [e for e in v.events("truth") if e["on_ground"] is False and e["pos"][2] > 0.01]


async def test_hover_thrust_learned_in_flight_is_applied_at_the_next_arming(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given the default map: fixed during a flight, refined between flights
    v = vehicles(position_estimate=True, params={"COM_OBL_RC_ACT": 5})
    b = backends(v, position_source="vehicle", hover_thrust_online=False)
    await b.connect()
    await b.arm()
    prior = b.link_stats()["hover_thrust_prior_norm"]
    ctrl = HoverController(vehicle_position(b), kiz=2.0)
    await fly(b, ctrl, 5.0, takeoff_profile(-0.8))
    stats = b.link_stats()
    # in flight the estimate learns (the plant needs ~0.337) while the map keeps the prior
    assert stats["hover_thrust_applied_norm"] == prior
    assert stats["hover_thrust_norm"] > prior + 0.02
    await land_and_disarm(b, ctrl)
    learned = b.link_stats()["hover_thrust_norm"]
    # when it arms again, the learned value maps the thrust
    await b.arm()
    assert b.link_stats()["hover_thrust_applied_norm"] == learned
    assert any("applying" in d for _, k, d in b.events if k == "px4_hover_thrust")


async def test_companion_setup_hovers_on_the_px4flow_sonar(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # given the paper's setup: PX4 has no position; the companion reads the PX4FLOW link
    v = vehicles(flow=True)
    assert v.flow_port is not None
    sonar = SonarHeight(v.flow_port)
    b = backends(v, position_source="companion")
    try:
        await b.connect()
        await b.arm()
        assert b.local_position.get() is None  # PX4 sends no LOCAL_POSITION_NED without a position
        ctrl = HoverController(sonar.state, horizontal=False)
        await fly(b, ctrl, 7.0, takeoff_profile(-0.8, ramp_s=2.5))
        assert ctrl.log[-1][3] == pytest.approx(-0.8, abs=0.15)
        st = v.events("truth")[-1]
        assert st["mode"] == Px4Mode.OFFBOARD.name and st["pos"][2] == pytest.approx(-0.8, abs=0.2)
    finally:
        sonar.close()
