"""Blind descent: the last-resort landing when no trusted position estimate exists.

Level attitude, yaw held, and a collective thrust shaped for a steady 0.3-0.5 m/s descent from
what is left: the hover-thrust estimate (learnt in flight from the accelerometer,
:class:`flightstack.safety.land_detector.HoverThrustEstimator`), the accelerometer and, while it
reads inside its range, the sonar. No position, no flow, no estimator state: the point is to
come down when those cannot be trusted. The vehicle drifts with the wind; it does not fly back
anywhere. The descent ends when the land detector reports ``landed``; the runtime then disarms.

Vertical speed (NED, down positive) is the accelerometer's vertical specific force integrated,
``dvz = (g - f_up) dt``, pulled towards the sonar's rate of change while the sonar is valid
(complementary filter, ``sonar_gain_per_s``). The accelerometer's vertical offset is taken out as
its mean over the last samples before the descent (the vehicle was flying, roughly at constant
vertical speed, or hovering), so a biased accelerometer does not make the speed estimate run away.

Thrust, with ``T_h`` the hover-thrust estimate and ``e = vz_target - vz`` (positive: too slow):

    T = T_h (1 - (kp e + ki integral(e) + push) / g) / (cos(roll) cos(pitch))

clamped to ``[min_thrust_frac, max_thrust_frac] T_h``; never zero. ``push`` lowers the thrust
further, at a bounded rate, once the vehicle must be on the ground or is not moving down
although asked to: the estimated speed stalled; or the sonar has read below its minimum range
(the last ~0.3 m) for longer than that height takes at the final speed; or, with no valid sonar
reading at all, the time the descent from the starting height should take has passed. On the
ground at hover thrust the accelerometer reads 1 g either way, so only a thrust below hover
lets the land detector see the floor carry the weight and call ``landed``. The push drops back
as soon as the vehicle moves down again. (The touchdown deceleration itself is too short to be
seen in 100 Hz samples, so the integrated speed cannot be relied on to notice the stop.)

Pure: ``step`` takes the time and the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.frames import upward_specific_force_m_s2 as _f_up
from flightstack.core.types import ImuSample, RangeSample

G_M_S2 = 9.80665


@dataclass(frozen=True, slots=True, kw_only=True)
class BlindDescentParams:
    """Gains and limits. SI units."""

    #: target descent speed, high and near the ground [m/s] (NED: down positive)
    descent_speed_m_s: float = 0.45
    final_speed_m_s: float = 0.3
    #: below this sonar height the final speed applies [m]
    final_height_m: float = 0.8
    #: speed loop gains [1/s] and [1/s^2]
    kp_per_s: float = 2.5
    ki_per_s2: float = 0.8
    #: complementary-filter gain towards the sonar's vertical speed [1/s]
    sonar_gain_per_s: float = 3.0
    #: thrust limits as fractions of the hover thrust (never zero)
    min_thrust_frac: float = 0.45
    max_thrust_frac: float = 1.35
    #: "not moving down": the estimated descent speed below this fraction of the target ...
    stalled_frac: float = 0.3
    #: ... for this long starts the ground push, which grows at this rate [m/s^3] up to max
    stalled_s: float = 0.5
    push_rate_m_s3: float = 3.0
    push_max_m_s2: float = 5.0
    #: margin on the dead-zone and whole-descent times before the push starts [s]
    dead_zone_margin_s: float = 0.6
    descent_margin_s: float = 2.0
    #: starting height assumed when none is known [m] (the default fence ceiling)
    default_height_m: float = 5.0


@dataclass(frozen=True, slots=True)
class BlindCommand:
    """Attitude and thrust to fly (FRD/NED, radians, newtons)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    vz_est_m_s: float


class BlindDescent:
    """See the module docstring. Call :meth:`start` once, then :meth:`step` every tick."""

    def __init__(self, params: BlindDescentParams | None = None) -> None:
        self.p = params or BlindDescentParams()
        self.active = False
        self.yaw_hold_rad = 0.0
        self.vz_m_s = 0.0
        self._i = 0.0
        self._push = 0.0
        self._stalled_since: float | None = None
        self._t: float | None = None
        self._acc_bias = 0.0
        self._fup_mean: float | None = None
        self._h_prev: tuple[float, float] | None = None
        self._vz_sonar: float | None = None
        self._t0 = 0.0
        self._expected_s = math.inf
        self._below_min_since: float | None = None
        self._last_valid_sonar_s = -math.inf

    def observe(self, imu: ImuSample) -> None:
        """Before a descent: learn the accelerometer's vertical offset (mean f_up - g)."""
        f = _f_up(imu)
        if not math.isfinite(f):
            return
        self._fup_mean = f if self._fup_mean is None else self._fup_mean + 0.02 * (f - self._fup_mean)

    def start(
        self, t_s: float, imu: ImuSample | None, vz_m_s: float | None = None, height_m: float | None = None
    ) -> None:
        """Begin the descent: hold the current yaw; start from ``vz_m_s`` if a recent trusted
        value is known (else 0); ``height_m`` is the best guess of the height above the floor
        (else ``default_height_m``), used only to bound the descent when the sonar is gone."""
        self.active = True
        h0 = height_m if height_m is not None and math.isfinite(height_m) and height_m > 0 else None
        h0 = h0 if h0 is not None else self.p.default_height_m
        self._t0 = t_s
        self._expected_s = h0 / self.p.final_speed_m_s + self.p.descent_margin_s
        self._below_min_since = None
        self._last_valid_sonar_s = -math.inf
        self.yaw_hold_rad = imu.yaw_rad if imu is not None and math.isfinite(imu.yaw_rad) else 0.0
        self.vz_m_s = vz_m_s if vz_m_s is not None and math.isfinite(vz_m_s) else 0.0
        self.vz_m_s = min(max(self.vz_m_s, -2.0), 2.0)
        self._acc_bias = (self._fup_mean - G_M_S2) if self._fup_mean is not None else 0.0
        if abs(self._acc_bias) > 1.5:  # not a bias: the vehicle was accelerating; do not learn it
            self._acc_bias = 0.0
        self._i = 0.0
        self._push = 0.0
        self._stalled_since = None
        self._t = t_s
        self._h_prev = None
        self._vz_sonar = None

    def step(
        self,
        t_s: float,
        imu: ImuSample | None,
        rng: RangeSample | None,
        range_fresh: bool,
        hover_thrust_n: float,
    ) -> BlindCommand:
        p = self.p
        if self._t is None:
            self.start(t_s, imu)
        dt = min(max(t_s - (self._t or t_s), 0.0), 0.05)
        self._t = t_s
        c = 1.0
        if imu is not None:
            f = _f_up(imu)
            c = math.cos(imu.roll_rad) * math.cos(imu.pitch_rad)
            if math.isfinite(f):
                self.vz_m_s += (G_M_S2 - (f - self._acc_bias)) * dt
        height = math.nan
        if rng is not None and range_fresh and math.isfinite(rng.distance_m):
            h = rng.distance_m * max(c, 0.5)
            valid = rng.min_distance_m < rng.distance_m < rng.max_distance_m
            if rng.distance_m <= rng.min_distance_m:
                if self._below_min_since is None:
                    self._below_min_since = t_s
            elif rng.distance_m > rng.min_distance_m + 0.1:
                self._below_min_since = None
            if valid:
                height = h
                self._last_valid_sonar_s = t_s
                if self._h_prev is not None and rng.timestamp_s > self._h_prev[0]:
                    vz_s = -(h - self._h_prev[1]) / (rng.timestamp_s - self._h_prev[0])
                    if abs(vz_s) < 3.0:
                        self._vz_sonar = vz_s
                if self._h_prev is None or rng.timestamp_s > self._h_prev[0]:
                    self._h_prev = (rng.timestamp_s, h)
            else:
                self._h_prev = None
                self._vz_sonar = None
        if self._vz_sonar is not None:
            self.vz_m_s += p.sonar_gain_per_s * dt * (self._vz_sonar - self.vz_m_s)
        near = math.isfinite(height) and height < p.final_height_m
        target = p.final_speed_m_s if near else p.descent_speed_m_s
        e = target - self.vz_m_s
        # ground push: asked to go down, not moving down, or it must be down by now
        stalled = False
        if self.vz_m_s < p.stalled_frac * target:
            if self._stalled_since is None:
                self._stalled_since = t_s
            stalled = t_s - self._stalled_since >= p.stalled_s
        else:
            self._stalled_since = None
        dead_zone_s = (
            rng.min_distance_m if rng is not None else 0.3
        ) / p.final_speed_m_s + p.dead_zone_margin_s
        in_dead_zone = self._below_min_since is not None and t_s - self._below_min_since >= dead_zone_s
        no_sonar = t_s - self._last_valid_sonar_s > 1.0 and self._below_min_since is None
        overdue = no_sonar and t_s - self._t0 >= self._expected_s
        if stalled or in_dead_zone or overdue:
            self._push = min(self._push + p.push_rate_m_s3 * dt, p.push_max_m_s2)
        elif self._push > 0.0:
            self._push = max(self._push - 4.0 * p.push_rate_m_s3 * dt, 0.0)
        self._i = min(max(self._i + e * dt, -1.0), 1.0)
        a_cmd = p.kp_per_s * e + p.ki_per_s2 * self._i + self._push
        thrust = hover_thrust_n * (1.0 - a_cmd / G_M_S2) / max(c, 0.7)
        lo, hi = p.min_thrust_frac * hover_thrust_n, p.max_thrust_frac * hover_thrust_n
        thrust = min(max(thrust, lo), hi) if math.isfinite(thrust) else hover_thrust_n
        return BlindCommand(0.0, 0.0, self.yaw_hold_rad, thrust, self.vz_m_s)
