"""Blind descent: the last-resort landing when no trusted position estimate exists.

Level attitude (the trim the position loop was flying, see below), yaw held, and a collective
thrust shaped for a steady 0.3-0.5 m/s descent from what is left: the hover-thrust estimate
(learnt in flight from the accelerometer,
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

Attitude: "level" is the trim attitude: the mean roll and pitch the position loop commanded over
the few seconds before the descent (first-order mean, ``trim_tau_s``, taken 1-2 s before the
start so the fault itself is not in it), limited to ``max_trim_rad``. With no wind or side force
that is level; in a steady wind or push it is the tilt that was holding the vehicle against it,
so the vehicle does not drift off with it during the descent (a strictly level descent in a 2 N
side force drifts about 3 m per second of descent). ``start(level=True)`` forces a true level
(used when the attitude itself is the problem: a tilt beyond the limit). Once the ground push
starts (the vehicle must be down), the trim fades to level with it (``level_push_m_s2``).

Pure: ``step`` takes the time and the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.frames import upward_specific_force_m_s2 as _f_up
from flightstack.core.types import ImuSample, RangeSample

G_M_S2 = 9.80665
#: the PX4FLOW sonar's failure value is 0 m: at or below this a reading is no reading
FAILURE_DISTANCE_M = 0.05
#: a reading held longer than this gives no sonar rate (about 1.5 periods of a 10 Hz sonar) [s]
REPEAT_HOLD_S = 0.15
#: one reading held exactly this long (above the minimum range): the sonar is stuck [s] (a PX4FLOW
#: repeats its last sonar reading in every flow message between sonar updates: a time, not a count)
STUCK_S = 0.4
#: accelerometer vertical offset: averaged over this [s]; larger than this is not an offset [m/s^2]
OFFSET_TAU_S = 3.0
#: a stalled descent is taken for the ground only when no sonar reads the floor below this [m]
STALL_IGNORE_HEIGHT_M = 0.45
#: with the sonar's rate as the only feedback (no IMU) the thrust stays within this of hover
SONAR_ONLY_BAND_FRAC = 0.05
#: thrust ceiling in the sonar's dead zone, as a fraction of the hover thrust
DEAD_ZONE_MAX_THRUST_FRAC = 0.97
MAX_OFFSET_M_S2 = 0.6


@dataclass(frozen=True, slots=True, kw_only=True)
class BlindDescentParams:
    """Gains and limits. SI units."""

    #: trim attitude: time constant of the commanded-tilt mean [s] and its limit [rad]
    trim_tau_s: float = 2.0
    max_trim_rad: float = 0.25
    #: target descent speed, high and near the ground [m/s] (NED: down positive)
    descent_speed_m_s: float = 0.45
    #: the target speed is reached from the starting speed at this rate [m/s^2] (no drop)
    target_accel_m_s2: float = 0.5
    final_speed_m_s: float = 0.3
    #: below this sonar height the final speed applies [m]
    final_height_m: float = 0.8
    #: speed loop gains [1/s] and [1/s^2]
    kp_per_s: float = 2.5
    ki_per_s2: float = 2.0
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
    #: the trim attitude is level once the push reaches this [m/s^2] (faded in with it; 0: the
    #: trim is held to the ground)
    level_push_m_s2: float = 1.0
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
        self._dt = 0.0
        self._acc_bias = 0.0
        self._fup_mean: float | None = None  # the offset estimate in use (1-2 s old)
        self._fup_ema: float | None = None
        self._snap: float | None = None
        self._snap_t = 0.0
        self._obs_t: float | None = None
        self.trim_roll_rad = 0.0
        self.trim_pitch_rad = 0.0
        self._cmd_ema: tuple[float, float] | None = None
        self._cmd_snap: tuple[float, float] | None = None
        self._cmd_used: tuple[float, float] | None = None
        self._cmd_t: float | None = None
        self._cmd_snap_t = 0.0
        self._h_prev: tuple[float, float] | None = None
        self._vz_sonar: float | None = None
        self._t0 = 0.0
        self._vz_start = 0.0
        self._expected_s = math.inf
        self._below_min_since: float | None = None
        self._last_valid_sonar_s = -math.inf
        self._last_rng_t = -math.inf
        self._last_rng_d = math.nan
        self._same_since = -math.inf

    def observe(self, imu: ImuSample) -> None:
        """Before a descent: learn the accelerometer's vertical offset (mean f_up - g over a few
        seconds of flight). The value used is 1-2 s old, so the fault that starts the descent
        (a vehicle already sinking) is not learnt as an offset."""
        f = _f_up(imu)
        t = imu.timestamp_s
        if not (math.isfinite(f) and math.isfinite(t)):
            return
        dt = 0.0 if self._obs_t is None else min(max(t - self._obs_t, 0.0), 0.1)
        self._obs_t = t
        if self._fup_ema is None:
            self._fup_ema = f
            self._snap_t = t
        else:
            self._fup_ema += dt / (OFFSET_TAU_S + dt) * (f - self._fup_ema)
        if t - self._snap_t >= 1.0:
            self._fup_mean, self._snap = self._snap, self._fup_ema
            self._snap_t = t

    def observe_command(self, t_s: float, roll_ref_rad: float, pitch_ref_rad: float) -> None:
        """Before a descent: the tilt the position loop commands (for the trim attitude)."""
        if not (math.isfinite(roll_ref_rad) and math.isfinite(pitch_ref_rad) and math.isfinite(t_s)):
            return
        dt = 0.0 if self._cmd_t is None else min(max(t_s - self._cmd_t, 0.0), 0.1)
        self._cmd_t = t_s
        if self._cmd_ema is None:
            self._cmd_ema = (roll_ref_rad, pitch_ref_rad)
            self._cmd_snap_t = t_s
        else:
            a = dt / (self.p.trim_tau_s + dt)
            r, q = self._cmd_ema
            self._cmd_ema = (r + a * (roll_ref_rad - r), q + a * (pitch_ref_rad - q))
        if t_s - self._cmd_snap_t >= 1.0:
            self._cmd_used, self._cmd_snap = self._cmd_snap, self._cmd_ema
            self._cmd_snap_t = t_s

    def start(
        self,
        t_s: float,
        imu: ImuSample | None,
        vz_m_s: float | None = None,
        height_m: float | None = None,
        *,
        level: bool = False,
    ) -> None:
        """Begin the descent: hold the current yaw; start from ``vz_m_s`` if a recent trusted
        value is known (else 0); ``height_m`` is the best guess of the height above the floor
        (else ``default_height_m``), used only to bound the descent when the sonar is gone."""
        self.active = True
        lim = self.p.max_trim_rad
        trim = (0.0, 0.0) if level or self._cmd_used is None else self._cmd_used
        self.trim_roll_rad = min(max(trim[0], -lim), lim)
        self.trim_pitch_rad = min(max(trim[1], -lim), lim)
        h0 = height_m if height_m is not None and math.isfinite(height_m) and height_m > 0 else None
        h0 = h0 if h0 is not None else self.p.default_height_m
        self._t0 = t_s
        self._expected_s = h0 / self.p.final_speed_m_s + self.p.descent_margin_s
        self.yaw_hold_rad = imu.yaw_rad if imu is not None and math.isfinite(imu.yaw_rad) else 0.0
        if vz_m_s is not None and math.isfinite(vz_m_s):
            self.vz_m_s = vz_m_s
        elif self._t is None or t_s - self._t > 0.5:
            self.vz_m_s = 0.0  # not tracked recently: unknown, taken as 0
        self.vz_m_s = min(max(self.vz_m_s, -2.0), 2.0)
        self._vz_start = max(self.vz_m_s, 0.0)
        self._acc_bias = (self._fup_mean - G_M_S2) if self._fup_mean is not None else 0.0
        if abs(self._acc_bias) > MAX_OFFSET_M_S2:  # not an offset: the vehicle was accelerating
            self._acc_bias = 0.0
        self._i = 0.0
        self._push = 0.0
        self._stalled_since = None

    def track(
        self,
        t_s: float,
        imu: ImuSample | None,
        rng: RangeSample | None,
        range_fresh: bool,
        imu_fresh: bool = True,
    ) -> tuple[float, float, RangeSample | None]:
        """The vertical-speed filter (accelerometer + sonar rate). Called every tick, before a
        descent too, so a descent starts from the speed the vehicle already has (a vehicle that
        is sinking when the estimate is lost). Returns (sonar height or NaN, cos roll cos pitch,
        the sonar sample if usable)."""
        p = self.p
        dt = 0.0 if self._t is None else min(max(t_s - self._t, 0.0), 0.05)
        self._dt = dt
        self._t = t_s
        c = 1.0
        if imu is not None:
            f = _f_up(imu)
            c = math.cos(imu.roll_rad) * math.cos(imu.pitch_rad)
            if math.isfinite(f) and imu_fresh:
                self.vz_m_s += (G_M_S2 - (f - self._acc_bias)) * dt
                # bounded: nothing this controller flies is faster; a runaway integral is drift
                self.vz_m_s = min(max(self.vz_m_s, -1.5), 2.0)
        height = math.nan
        if rng is not None and range_fresh and math.isfinite(rng.distance_m):
            # a sonar repeating one value exactly is stuck (real readings jitter): not used
            if rng.timestamp_s > self._last_rng_t:
                self._last_rng_t = rng.timestamp_s
                if rng.distance_m != self._last_rng_d:
                    self._last_rng_d = rng.distance_m
                    self._same_since = rng.timestamp_s
            held = rng.timestamp_s - self._same_since
            stuck = held >= STUCK_S and rng.distance_m > rng.min_distance_m
            if stuck or rng.distance_m <= FAILURE_DISTANCE_M:
                rng = None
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
                held_s = rng.timestamp_s - self._same_since
                if held_s > REPEAT_HOLD_S:
                    # the same reading again (a PX4FLOW repeats it between sonar updates): a rate
                    # of 0 from it would pull the speed towards a stop that is not measured
                    self._vz_sonar = None
                elif self._h_prev is not None and rng.timestamp_s > self._h_prev[0] and h != self._h_prev[1]:
                    vz_s = -(h - self._h_prev[1]) / (rng.timestamp_s - self._h_prev[0])
                    if abs(vz_s) < 3.0:
                        self._vz_sonar = vz_s
                if self._h_prev is None or (rng.timestamp_s > self._h_prev[0] and h != self._h_prev[1]):
                    self._h_prev = (rng.timestamp_s, h)
            else:
                self._h_prev = None
                self._vz_sonar = None
        else:
            self._vz_sonar = None
        if self._vz_sonar is not None:
            self.vz_m_s += p.sonar_gain_per_s * dt * (self._vz_sonar - self.vz_m_s)
        return height, c, rng

    def step(
        self,
        t_s: float,
        imu: ImuSample | None,
        rng: RangeSample | None,
        range_fresh: bool,
        hover_thrust_n: float,
        imu_fresh: bool = True,
    ) -> BlindCommand:
        """One command. ``imu_fresh`` False (no new IMU sample): the speed estimate is not
        integrated; it follows the sonar's rate while the sonar reads in range, and with neither
        the thrust holds the hover estimate (no descent commanded blind of everything) until
        samples return."""
        p = self.p
        if not self.active:
            self.start(t_s, imu)
        height, c, rng = self.track(t_s, imu, rng, range_fresh, imu_fresh)
        dt = self._dt
        near = math.isfinite(height) and height < p.final_height_m
        target = p.final_speed_m_s if near else p.descent_speed_m_s
        target = min(target, self._vz_start + p.target_accel_m_s2 * (t_s - self._t0))
        e = target - self.vz_m_s
        # ground push: asked to go down, not moving down, or it must be down by now
        stalled = False
        # something measures the vertical motion: the accelerometer, or the sonar's rate
        feedback = imu_fresh or self._vz_sonar is not None
        if not feedback:
            self._stalled_since = None  # nothing measures the motion: no push either
        elif math.isfinite(height) and height > STALL_IGNORE_HEIGHT_M:
            self._stalled_since = None  # the sonar sees the floor well below: not on the ground
        elif self.vz_m_s < p.stalled_frac * target:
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
        if feedback and (stalled or in_dead_zone or overdue):
            self._push = min(self._push + p.push_rate_m_s3 * dt, p.push_max_m_s2)
        elif self._push > 0.0:
            self._push = max(self._push - 4.0 * p.push_rate_m_s3 * dt, 0.0)
        self._i = min(max(self._i + e * dt, -1.0), 1.0)
        a_cmd = p.kp_per_s * e + p.ki_per_s2 * self._i
        thrust = hover_thrust_n * (1.0 - a_cmd / G_M_S2) / max(c, 0.7)
        if self._push > 0.0:
            # the push is a ceiling that comes down at a bounded rate: a drifting speed estimate
            # cannot hold the thrust up (or lift the vehicle off again) once it must be down
            thrust = min(thrust, hover_thrust_n * (1.0 - self._push / G_M_S2))
        if self._below_min_since is not None:
            # in the sonar's dead zone (the last ~0.3 m) the speed estimate cannot see the floor
            # stop the vehicle: never more than the hover thrust, so it cannot lift off again
            thrust = min(thrust, DEAD_ZONE_MAX_THRUST_FRAC * hover_thrust_n / max(c, 0.7))
        lo, hi = p.min_thrust_frac * hover_thrust_n, p.max_thrust_frac * hover_thrust_n
        thrust = min(max(thrust, lo), hi) if math.isfinite(thrust) else hover_thrust_n
        if not feedback and self._push == 0.0:
            thrust = hover_thrust_n / max(c, 0.7)
        elif not imu_fresh and self._push == 0.0:
            # the sonar's rate alone lags: stay close to the hover thrust
            band = SONAR_ONLY_BAND_FRAC * hover_thrust_n
            h = hover_thrust_n / max(c, 0.7)
            thrust = min(max(thrust, h - band), h + band)
        # once the push says the vehicle must be down, the trim fades to level: on its legs a
        # held tilt is an attitude error the attitude loop integrates into its torque limit, the
        # vehicle rocks and the land detector (body rates) never confirms the touchdown
        level = min(self._push / p.level_push_m_s2, 1.0) if p.level_push_m_s2 > 0.0 else 0.0
        return BlindCommand(
            (1.0 - level) * self.trim_roll_rad,
            (1.0 - level) * self.trim_pitch_rad,
            self.yaw_hold_rad,
            thrust,
            self.vz_m_s,
        )
