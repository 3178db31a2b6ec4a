"""Plausibility limits for what a vehicle link delivers (pure: no I/O, time passed in).

A well-formed frame (valid CRC, the autopilot's own system id) can still carry values no
multirotor produces: a broken or hostile sender, a bit flip the checksum did not catch, a
firmware bug. NaN is the easy case; a finite but absurd attitude, rate or acceleration is worse,
because the estimator and the controller take it at face value. Every vehicle backend (PX4 over
MAVLink, PX4 over uXRCE-DDS, AscTec LL/HL) passes each sample through these checks before it
publishes it; a rejected sample is dropped, never handed on, and counted (``link_stats()``
``implausible`` and ``implausible_<what>``). A sustained stream of rejected IMU samples starves the
IMU mailbox, which the supervisor's ``imu_stale`` rule turns into a clean failsafe.

The limits, each with its physical reason:

- **Attitude** (Euler, ZYX): ``|roll| <= pi`` and ``|pitch| <= pi`` (the angles' own range; PX4
  and the AscTec LL report them wrapped), ``|yaw| <= 2 pi`` (some autopilots report 0..2 pi).
- **Quaternion** norm within ``1 +- 0.05``: autopilots send unit quaternions in float32, whose
  rounding is ~1e-7; a norm far from one is not an attitude.
- **Body rates** ``<= 35 rad/s`` per axis: the usual MEMS gyro full scale is 2000 deg/s
  (34.9 rad/s, e.g. the ICM-20602/MPU-6000 in Pixhawks, the AscTec IMU's +-1700 deg/s); a gyro
  cannot report more than its range.
- **Specific force** ``<= 160 m/s^2`` per axis: the 16 g full scale of those IMUs (156.9 m/s^2).
- **Position** ``<= 100 km`` per axis from the local origin: beyond any multirotor's range on
  one battery (30 min at 20 m/s is 36 km). **Velocity** ``<= 60 m/s`` per axis: above the fastest
  multirotors (racing quads reach ~50 m/s).
- **Range finder**: ``0 <= d <= max range`` (the sensor's own stated maximum, with 10 % margin;
  130 m where none is stated, above the longest-range common units).
- **Battery**: ``2 V <= voltage <= 63 V`` (below one LiPo cell's 2.5 V discharge floor no motor
  turns; 63 V is above a full 14S pack's 58.8 V); remaining fraction in ``[0, 1]`` or unknown.
- **Time stamps** (the vehicle's own clock, per stream): a sample older than the stream's last
  accepted one is out of order (dropped); one whose vehicle time leaps ahead of the local time
  elapsed since then by more than 10 % + 0.25 s (clock-rate error and transport jitter) is from
  no clock we follow. Stray frames cannot capture the stream: the reference moves to a new
  time line (a vehicle reboot) only after the stream's accepted samples have stopped for
  ``resync_s`` and ``resync_samples`` samples on the new line advanced with the local clock
  for ``resync_s`` (a repeated forged time stamp never does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_ROLL_RAD = math.pi
MAX_PITCH_RAD = math.pi
MAX_YAW_RAD = 2.0 * math.pi
QUAT_NORM_TOL = 0.05
MAX_RATE_RAD_S = 35.0
MAX_ACC_M_S2 = 160.0
MAX_POSITION_M = 100_000.0
MAX_VELOCITY_M_S = 60.0
RANGE_MARGIN = 1.1
#: a range finder that states no maximum: above the longest-range common units (LightWare SF11/C 120 m)
DEFAULT_MAX_RANGE_M = 130.0
MIN_BATTERY_V = 2.0
MAX_BATTERY_V = 63.0
LOG_PERIOD_S = 1.0  # a backend reports its rejections at most this often


def _bad(vals: tuple[float, ...], limit: float) -> bool:
    for v in vals:
        if not (-limit <= v <= limit):  # NaN fails too
            return True
    return False


def attitude_problem(roll_rad: float, pitch_rad: float, yaw_rad: float) -> str | None:
    """Why an Euler attitude is implausible, or None."""
    if _bad((roll_rad,), MAX_ROLL_RAD) or _bad((pitch_rad,), MAX_PITCH_RAD) or _bad((yaw_rad,), MAX_YAW_RAD):
        return f"attitude ({roll_rad:.3g}, {pitch_rad:.3g}, {yaw_rad:.3g}) rad"
    return None


def quaternion_problem(w: float, x: float, y: float, z: float) -> str | None:
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (abs(n - 1.0) <= QUAT_NORM_TOL):
        return f"quaternion norm {n:.3g}"
    return None


def rates_problem(p_rad_s: float, q_rad_s: float, r_rad_s: float) -> str | None:
    if _bad((p_rad_s, q_rad_s, r_rad_s), MAX_RATE_RAD_S):
        return f"body rates ({p_rad_s:.3g}, {q_rad_s:.3g}, {r_rad_s:.3g}) rad/s"
    return None


def accel_problem(ax_m_s2: float, ay_m_s2: float, az_m_s2: float) -> str | None:
    if _bad((ax_m_s2, ay_m_s2, az_m_s2), MAX_ACC_M_S2):
        return f"specific force ({ax_m_s2:.3g}, {ay_m_s2:.3g}, {az_m_s2:.3g}) m/s^2"
    return None


def imu_problem(
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    p_rad_s: float,
    q_rad_s: float,
    r_rad_s: float,
    ax_m_s2: float,
    ay_m_s2: float,
    az_m_s2: float,
) -> tuple[str, str] | None:
    """(what, detail) for the first implausible part of an IMU sample, or None."""
    w, a = MAX_RATE_RAD_S, MAX_ACC_M_S2
    if (  # the common case in one expression: this runs for every IMU sample (250 Hz and more)
        -MAX_ROLL_RAD <= roll_rad <= MAX_ROLL_RAD
        and -MAX_PITCH_RAD <= pitch_rad <= MAX_PITCH_RAD
        and -MAX_YAW_RAD <= yaw_rad <= MAX_YAW_RAD
        and -w <= p_rad_s <= w
        and -w <= q_rad_s <= w
        and -w <= r_rad_s <= w
        and -a <= ax_m_s2 <= a
        and -a <= ay_m_s2 <= a
        and -a <= az_m_s2 <= a
    ):
        return None
    d = attitude_problem(roll_rad, pitch_rad, yaw_rad)
    if d is not None:
        return "attitude", d
    d = rates_problem(p_rad_s, q_rad_s, r_rad_s)
    if d is not None:
        return "rates", d
    d = accel_problem(ax_m_s2, ay_m_s2, az_m_s2)
    if d is not None:
        return "accel", d
    return None


def position_velocity_problem(
    x_m: float, y_m: float, z_m: float, vx_m_s: float, vy_m_s: float, vz_m_s: float
) -> tuple[str, str] | None:
    if _bad((x_m, y_m, z_m), MAX_POSITION_M):
        return "position", f"position ({x_m:.3g}, {y_m:.3g}, {z_m:.3g}) m"
    if _bad((vx_m_s, vy_m_s, vz_m_s), MAX_VELOCITY_M_S):
        return "velocity", f"velocity ({vx_m_s:.3g}, {vy_m_s:.3g}, {vz_m_s:.3g}) m/s"
    return None


def range_problem(distance_m: float, max_range_m: float) -> str | None:
    if not (0.0 <= distance_m <= max_range_m * RANGE_MARGIN):
        return f"range {distance_m:.3g} m outside 0..{max_range_m:g} m"
    return None


def battery_problem(voltage_v: float, remaining_frac: float | None = None) -> str | None:
    if not (MIN_BATTERY_V <= voltage_v <= MAX_BATTERY_V):
        return f"battery {voltage_v:.3g} V"
    if remaining_frac is not None and not (0.0 <= remaining_frac <= 1.0):
        return f"battery remaining {remaining_frac:.3g}"
    return None


class TimeGuard:
    """Per-stream check of a vehicle's own sample times (see the module docstring).

    ``check(vehicle_s, local_s)`` returns None when the sample's time is plausible (and takes it
    as the new reference) or why not.
    """

    LEAP_RATE = 1.1
    LEAP_SLACK_S = 0.25

    __slots__ = (
        "resync_s",
        "resync_samples",
        "_ref_v",
        "_ref_l",
        "_c0_v",
        "_c0_l",
        "_cand_v",
        "_cand_l",
        "_cand_n",
    )

    def __init__(self, resync_s: float = 0.3, resync_samples: int = 5) -> None:
        self.resync_s = resync_s
        self.resync_samples = resync_samples
        self._ref_v: float | None = None
        self._ref_l = 0.0
        self._c0_v = self._c0_l = 0.0  # where the candidate time line started
        self._cand_v = self._cand_l = 0.0  # its newest sample
        self._cand_n = 0

    def _fits(self, ref_v: float, ref_l: float, vehicle_s: float, local_s: float) -> bool:
        dv = vehicle_s - ref_v
        return 0.0 <= dv <= max(0.0, local_s - ref_l) * self.LEAP_RATE + self.LEAP_SLACK_S

    def check(self, vehicle_s: float, local_s: float) -> str | None:
        if not math.isfinite(vehicle_s):
            return f"time {vehicle_s}"
        ref_v = self._ref_v
        if ref_v is None or (
            0.0 <= vehicle_s - ref_v <= max(0.0, local_s - self._ref_l) * self.LEAP_RATE + self.LEAP_SLACK_S
        ):
            self._ref_v, self._ref_l = vehicle_s, local_s
            self._cand_n = 0
            return None
        # Not on the reference's time line: a candidate for a new one (a reboot). A sample that
        # does not follow the candidate's newest one neither extends nor restarts it (so frames
        # of a third time line interleaved cannot hold a real reboot off), unless the candidate
        # has gone quiet for resync_s. The switch needs a candidate that *runs*: its vehicle time
        # advanced at least half its local time over resync_s, so a stream of frames repeating one
        # forged time stamp never takes the reference.
        if self._cand_n and self._fits(self._cand_v, self._cand_l, vehicle_s, local_s):
            self._cand_n += 1
            self._cand_v, self._cand_l = vehicle_s, local_s
        elif not self._cand_n or local_s - self._cand_l >= self.resync_s:
            self._cand_n = 1
            self._c0_v = self._cand_v = vehicle_s
            self._c0_l = self._cand_l = local_s
        span_l = self._cand_l - self._c0_l
        if (
            self._cand_n >= self.resync_samples
            and span_l >= self.resync_s
            and self._cand_v - self._c0_v >= 0.5 * span_l
            and local_s - self._ref_l >= self.resync_s
            and self._cand_v == vehicle_s
        ):
            self._ref_v, self._ref_l = vehicle_s, local_s
            self._cand_n = 0
            return None
        dv = vehicle_s - ref_v
        return f"time {'went back' if dv < 0 else 'leapt'} {abs(dv):.3g} s"


@dataclass(slots=True)
class Rejections:
    """Counts of rejected samples by kind, and when to report them (at most every LOG_PERIOD_S)."""

    total: int = 0
    by_kind: dict[str, int] | None = None
    last_detail: str = ""
    _next_log_s: float = -math.inf
    _logged_total: int = 0

    def note(self, what: str, detail: str, now_s: float) -> str | None:
        """Count one rejection; returns a report line when one is due, else None."""
        self.total += 1
        kinds = self.by_kind if self.by_kind is not None else {}
        kinds[what] = kinds.get(what, 0) + 1
        self.by_kind = kinds
        self.last_detail = f"{what}: {detail}"
        if now_s < self._next_log_s:
            return None
        self._next_log_s = now_s + LOG_PERIOD_S
        new = self.total - self._logged_total
        self._logged_total = self.total
        return f"{new} implausible sample(s) dropped ({self.total} in all), newest {self.last_detail}"

    def stats(self) -> dict[str, float]:
        out = {"implausible": float(self.total)}
        for k, v in (self.by_kind or {}).items():
            out[f"implausible_{k}"] = float(v)
        return out
