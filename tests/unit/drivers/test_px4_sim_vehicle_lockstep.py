"""The simulated PX4 vehicle's whole tick (link in, commander, flight modes, plant, messages out) in
lockstep: time is passed in, the vehicle's link is a real UDP socket to the discard port."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4_params import Px4Mode
from drivers.px4_watchdog import open_mavlink
from sim_backend.mavlink_vehicle import MavlinkVehicle


def _vehicle() -> tuple[MavlinkVehicle, list[Any]]:
    v = MavlinkVehicle("udpout:127.0.0.1:9")
    v._conn = open_mavlink(v.url, source_system=1, source_component=1)
    sent: list[Any] = []
    real_send = v._send

    def send(msg: Any) -> None:
        sent.append(msg)
        real_send(msg)

    v._send = send  # type: ignore[method-assign]
    return v, sent


def _command(command: int, *params: float) -> Any:
    p = list(params) + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(1, 1, command, 0, *p)


def test_offboard_setpoints_arm_climb_and_land_on_command() -> None:
    v, sent = _vehicle()
    sp = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.45)
    t = 0.0
    for i in range(1, 3001):
        t = i * 0.001
        if i % 20 == 0:
            v._on_setpoint(t, sp)  # a 50 Hz stream
        if i == 200:
            offboard = Px4Mode.OFFBOARD
            v._on_command(t, _command(mavlink2.MAV_CMD_DO_SET_MODE, 1, offboard.main, offboard.sub))
            v._on_command(t, _command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        v._tick(t)
    acks = [m for m in sent if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink2.MAV_RESULT_ACCEPTED] * 2
    assert v.cmd.armed and v.cmd.mode is Px4Mode.OFFBOARD
    tr = v.sim.truth()
    assert tr.pos_ned_m[2] < -0.3 and not tr.on_ground  # 0.45 of the maximum thrust climbs
    hb = [m for m in sent if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == Px4Mode.OFFBOARD.custom_mode and hb.base_mode & 128  # armed
    kinds = {m.get_type() for m in sent}
    assert {"ATTITUDE", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "RC_CHANNELS", "SYS_STATUS"} <= kinds
    # then LAND: the vehicle's own descent brings it down and the land detector disarms it
    v._on_command(t, _command(mavlink2.MAV_CMD_NAV_LAND))
    assert v.cmd.mode is Px4Mode.LAND
    for i in range(1, 12001):
        if not v.cmd.armed:
            break
        v._tick(t + i * 0.001)
    assert not v.cmd.armed and v.sim.truth().on_ground
