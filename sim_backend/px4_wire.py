"""The simulated PX4 vehicle's MAVLink wire: ids, streams, and the messages it builds and reads (sans-I/O).

The facts are in docs/px4.md (MAVLink ``common.xml``, what MAVSDK 4.1 needs and what a real PX4
v1.15 SITL sent). Nothing here opens a socket: the shell
(:class:`sim_backend.mavlink_vehicle.MavlinkVehicle`) sends what these functions build.

- :class:`StreamSchedule`: the telemetry streams' rates (PX4 onboard-link defaults, or the
  SITL's), SET_MESSAGE_INTERVAL and REQUEST_MESSAGE on them;
- message builders for HEARTBEAT, COMMAND_ACK, STATUSTEXT, PARAM_VALUE, AUTOPILOT_VERSION,
  HOME_POSITION and every stream;
- command decoding helpers (COMMAND_LONG integer parameters, DO_SET_MODE's PX4 mode, PARAM ids)
  and MAVLink 2 signing's unsigned allow-list as PX4 has it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

from drivers.px4_params import PX4_PARAMS, Px4Mode, base_mode_for, encode_param_value
from drivers.px4_watchdog import mavlink2

HEARTBEAT_PERIOD_S = 1.0  # PX4 and MAVSDK: 1 Hz; MAVSDK times a system out after ~3 s
SYSID = 1  # PX4 MAV_SYS_ID default
COMPID = 1  # MAV_COMP_ID_AUTOPILOT1: MAVSDK's first_autopilot() needs exactly this
FLIGHT_SW_VERSION = 0x010F00FF  # "v1.15.0 release", PX4's major<<24 | minor<<16 | patch<<8 | type

# Streams: name -> (message id, default rate Hz). Rates of a PX4 "onboard" link, raised to what
# the companion's estimator wants (issue 7: ATTITUDE 100-250 Hz, HIGHRES_IMU 200+ Hz).
STREAMS: dict[str, tuple[int, float]] = {
    "ATTITUDE": (mavlink2.MAVLINK_MSG_ID_ATTITUDE, 250.0),
    "HIGHRES_IMU": (mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, 250.0),
    "ATTITUDE_QUATERNION": (mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
    "LOCAL_POSITION_NED": (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
    "RC_CHANNELS": (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, 20.0),
    "EXTENDED_SYS_STATE": (mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    "SYS_STATUS": (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
    "BATTERY_STATUS": (mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS, 2.0),
}
STREAM_BY_ID = {mid: name for name, (mid, _) in STREAMS.items()}
#: the rates a stock PX4 v1.15 SITL's onboard link sent (observed on the SITL; docs/px4.md)
SITL_STREAM_HZ: dict[str, float] = {
    "ATTITUDE": 100.0,
    "HIGHRES_IMU": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "RC_CHANNELS": 20.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "BATTERY_STATUS": 0.5,
}
#: MAVLink 2 signing: what PX4 accepts unsigned (HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE, COLLISION)
UNSIGNED_ALLOWED_IDS = frozenset({0, 109, 246, 247})


def px4_unsigned_allowed(_mav: Any, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ALLOWED_IDS


def iparam(v: float, default: int = 0) -> int:
    """A COMMAND_LONG parameter as an integer; MAVSDK sends NaN for the ones it does not use."""
    return int(round(v)) if math.isfinite(v) else default


def param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def mode_from_command(base: int, main: int, sub: int) -> Px4Mode | None:
    """DO_SET_MODE's PX4 mode (custom main/sub mode), None when not custom or unknown."""
    if not base & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: PX4 then maps base-mode flags; we do not
        return None
    for m in Px4Mode:
        if m.main == main and (m.main != 4 or m.sub == sub):
            return m
    return None


class StreamSchedule:
    """When each stream of :data:`STREAMS` is next due, at its rate (``rates_hz``: name -> Hz)."""

    def __init__(self, rates_hz: Mapping[str, float]) -> None:
        self.intervals: dict[str, float] = {name: 1.0 / rates_hz[name] for name in STREAMS}
        self.next_emit: dict[str, float] = dict.fromkeys(STREAMS, 0.0)

    def due(self, t_s: float) -> Iterator[str]:
        """The streams due at ``t_s``, each scheduled one period on (from now if it fell behind)."""
        for name, next_t in self.next_emit.items():
            if t_s < next_t:
                continue
            period = self.intervals[name]
            self.next_emit[name] = next_t + period if t_s - next_t < period else t_s + period
            yield name

    def send_now(self, msg_id: int) -> bool:
        """REQUEST_MESSAGE for a stream: it goes out on the next tick. False: not a stream."""
        name = STREAM_BY_ID.get(msg_id)
        if name is None:
            return False
        self.next_emit[name] = 0.0
        return True

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: < 0 stops the stream, 0 restores its default rate, else the
        interval (at most 500 Hz). False: not a stream, or the interval is not finite."""
        name = STREAM_BY_ID.get(msg_id)
        if name is None or not math.isfinite(interval_us):
            return False
        us = float(interval_us)
        default_hz = STREAMS[name][1]
        self.intervals[name] = math.inf if us < 0 else 1.0 / default_hz if us == 0 else max(us * 1e-6, 0.002)
        return True


# ----------------------------------------------------------------------------- message builders


def heartbeat_msg(mode: Px4Mode, *, armed: bool, failsafe: bool) -> Any:
    if mode is Px4Mode.TERMINATION:
        status = mavlink2.MAV_STATE_EMERGENCY
    elif failsafe:
        status = mavlink2.MAV_STATE_CRITICAL
    else:
        status = mavlink2.MAV_STATE_ACTIVE if armed else mavlink2.MAV_STATE_STANDBY
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR,
        mavlink2.MAV_AUTOPILOT_PX4,
        base_mode_for(mode, armed),
        mode.custom_mode,
        status,
        3,
    )


def ack_msg(command_msg: Any, result: int) -> Any:
    return mavlink2.MAVLink_command_ack_message(
        int(command_msg.command), result, 0, 0, command_msg.get_srcSystem(), command_msg.get_srcComponent()
    )


def statustext_msg(text: str, *, sitl_profile: bool) -> Any:
    if sitl_profile:
        text = text[:49] + "\t"  # PX4 v1.15's texts end with a tab
    return mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_CRITICAL, text[:50].encode(), 0, 0)


def param_value_msg(name: str, index: int, value: float) -> Any:
    spec = PX4_PARAMS[name]
    return mavlink2.MAVLink_param_value_message(
        name.encode(), encode_param_value(spec, value), spec.mav_type, len(PX4_PARAMS), index
    )


def autopilot_version_msg() -> Any:
    caps = (
        mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    )
    return mavlink2.MAVLink_autopilot_version_message(
        caps, FLIGHT_SW_VERSION, 0, 0, 0, b"\x00" * 8, b"\x00" * 8, b"\x00" * 8, 0, 0, 1, b"\x00" * 18
    )


def home_position_msg(home_ned_m: tuple[float, float, float], t_s: float) -> Any:
    x, y, z = home_ned_m
    return mavlink2.MAVLink_home_position_message(
        0, 0, 0, float(x), float(y), float(z), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t_s * 1e6)
    )


def attitude_msg(boot_ms: int, imu: Any, yaw_rad: float) -> Any:
    return mavlink2.MAVLink_attitude_message(
        boot_ms, imu.roll_rad, imu.pitch_rad, yaw_rad, imu.rate_x_rad_s, imu.rate_y_rad_s, imu.rate_z_rad_s
    )


def attitude_quaternion_msg(boot_ms: int, q: tuple[float, float, float, float], imu: Any) -> Any:
    return mavlink2.MAVLink_attitude_quaternion_message(
        boot_ms, q[0], q[1], q[2], q[3], imu.rate_x_rad_s, imu.rate_y_rad_s, imu.rate_z_rad_s, [0.0] * 4
    )


def highres_imu_msg(imu: Any, clock_skew: float) -> Any:
    return mavlink2.MAVLink_highres_imu_message(
        int(imu.timestamp_s * clock_skew * 1e6),
        imu.acc_x_m_s2,
        imu.acc_y_m_s2,
        imu.acc_z_m_s2,
        imu.rate_x_rad_s,
        imu.rate_y_rad_s,
        imu.rate_z_rad_s,
        0.0,
        0.0,
        0.0,
        1013.25,
        0.0,
        0.0,
        25.0,
        0x003F,
        0,
    )


def local_position_msg(boot_ms: int, pos_ned_m: Any, vel_ned_m_s: Any, frame_yaw_rad: float) -> Any:
    """LOCAL_POSITION_NED; ``frame_yaw_rad`` rotates the local frame (an EKF2 without GNSS keeps
    its local frame on its own heading)."""
    p, v = pos_ned_m, vel_ned_m_s
    if frame_yaw_rad:
        c, sn = math.cos(frame_yaw_rad), math.sin(frame_yaw_rad)
        p = (c * p[0] - sn * p[1], sn * p[0] + c * p[1], p[2])
        v = (c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2])
    return mavlink2.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])


def rc_channels_msg(
    boot_ms: int,
    sticks: tuple[float, float, float, float] | None,
    *,
    offboard_switch: bool,
    start_switch_channel: int,
    start_switch_on: bool,
) -> Any:
    """RC_CHANNELS: sticks (roll, pitch, yaw, throttle) on channels 1-4, the offboard switch on 5,
    the start switch on its channel; ``sticks`` None = RC lost (no channels, RSSI 0)."""
    if sticks is None:
        return mavlink2.MAVLink_rc_channels_message(boot_ms, 0, *([0] * 18), 0)
    r, p, y, thr = sticks
    ch = (
        [
            int(1500 + 500 * r),
            int(1500 + 500 * p),
            int(1000 + 1000 * thr),
            int(1500 + 500 * y),
            2000 if offboard_switch else 1000,
        ]
        + [1500] * 3
        + [0] * 10
    )
    sw = start_switch_channel
    ch[sw - 1] = 2000 if start_switch_on else 1000
    return mavlink2.MAVLink_rc_channels_message(boot_ms, max(8, sw), *ch, 200)


def extended_sys_state_msg(landed_state: int) -> Any:
    return mavlink2.MAVLink_extended_sys_state_message(mavlink2.MAV_VTOL_STATE_MC, landed_state)


def _remaining_pct(battery_frac: float | None) -> int:
    return -1 if battery_frac is None else int(round(battery_frac * 100))


def sys_status_msg(battery_v: float, battery_frac: float | None, *, attitude_valid: bool) -> Any:
    sensors = 0x3F
    return mavlink2.MAVLink_sys_status_message(
        sensors,
        sensors,
        sensors if attitude_valid else 0,
        200,
        int(battery_v * 1000),
        -1,
        _remaining_pct(battery_frac),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery_status_msg(battery_v: float, battery_frac: float | None) -> Any:
    volts = [min(int(battery_v * 1000), 65534)] + [65535] * 9
    return mavlink2.MAVLink_battery_status_message(
        0,
        mavlink2.MAV_BATTERY_FUNCTION_ALL,
        mavlink2.MAV_BATTERY_TYPE_LIPO,
        2500,
        volts,
        -1,
        -1,
        -1,
        _remaining_pct(battery_frac),
    )
