"""Land detector and hover-thrust estimator: is the vehicle on the ground, and what thrust holds it up?

Pure code (time is an argument; no clock, no I/O). It decides, from what a real vehicle has,
never from the simulator's truth:

- touchdown and the disarm that follows it (``landed``),
- take-off confirmation (``airborne``, with the sonar's rise),
- the safe path's choice between disarming (on the ground) and never disarming (in the air).

Model: PX4's ``MulticopterLandDetector`` (src/modules/land_detector, PX4 v1.15), which walks
``ground contact -> maybe landed -> landed`` with a hysteresis on each stage (LNDMC_TRIG_TIME split
in thirds) and leaves ``landed`` at once when the vehicle climbs. Our signals, per tick:

``ground contact``
    the commanded collective thrust is low (below ``low_thrust_frac`` of the hover-thrust
    estimate; PX4: below MPC_THR_HOVER-scaled "low thrust") and the vehicle is not moving
    vertically: the vertical speed estimate within ``max_vz_m_s`` (only while the estimate is
    trusted) and the sonar not reading clearly above its minimum range.
``maybe landed``
    ground contact, and the ground pushes back: the upward specific force measured by the
    accelerometer exceeds what the commanded thrust can produce by ``min_reaction_m_s2``
    (airborne, ``f_up = T c_roll c_pitch g / T_hover``; resting, ``f_up = g`` whatever the thrust),
    the body rates below ``max_rate_rad_s`` (PX4 LNDMC_ROT_MAX) and the accelerometer's variance
    small (no free fall, no tumbling).
``landed``
    maybe landed for ``landed_s``. Where the vehicle has its own land detector (PX4
    EXTENDED_SYS_STATE) and the stack commands no thrust (the pilot flies), it must not say
    ``in_air``; with the stack's thrust known the measured push of the floor decides (PX4's own
    detector needs near-idle thrust, which comes after this touchdown; the disarm waits for it).
``airborne``
    thrust above ``airborne_thrust_frac`` of hover and either the sonar has risen
    ``sonar_rise_m`` above its minimum for ``airborne_s``, or the vehicle's own detector says
    ``in_air``, or (no sonar at all) the trusted height estimate climbed ``climb_m``. Airborne
    clears ``landed`` at once.

When the commanded thrust is unknown (the pilot flies, ``thrust_n`` NaN) the thrust terms drop
out: ground contact then needs the vehicle's own detector or the sonar at its minimum with the
accelerometer at 1 g and quiet.

The hover-thrust estimator (PX4 ``mc_hover_thrust_estimator``'s idea, as a first-order filter):
while airborne, ``T_hover = T_cmd c_roll c_pitch g / f_up`` (what the commanded thrust would have
to be for ``f_up = g``), low-passed with ``tau_s`` and held inside ``[0.5, 2]`` x nominal. It is the
blind descent's trim and the land detector's thrust scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from flightstack.core.frames import upward_specific_force_m_s2 as _f_up
from flightstack.core.types import ImuSample, RangeSample

G_M_S2 = 9.80665
#: a lift-off thrust below this fraction of nominal is not taken as the hover thrust
SEED_MIN_FRAC = 0.8


class LandState(StrEnum):
    """The land detector's state (the value is what events and the log use)."""

    LANDED = "landed"
    MAYBE_LANDED = "maybe_landed"
    GROUND_CONTACT = "ground_contact"
    AIRBORNE = "airborne"


@dataclass(frozen=True, slots=True, kw_only=True)
class LandDetectorParams:
    """Thresholds and hysteresis times. SI units. Defaults follow PX4 v1.15 where it has one."""

    #: ground contact: thrust below this fraction of the hover thrust (PX4 uses a low-thrust
    #: threshold between MPC_THR_MIN and hover; our landing drives the thrust down to ~0.6-0.7 hover)
    low_thrust_frac: float = 0.85
    #: ground contact: |vz| below this [m/s] (PX4 LNDMC_Z_VEL_MAX 0.25 m/s x 2 for "not moving")
    max_vz_m_s: float = 0.3
    #: maybe landed: upward specific force beyond what the thrust explains [m/s^2]
    min_reaction_m_s2: float = 1.2
    #: maybe landed: body rates below this [rad/s] (PX4 LNDMC_ROT_MAX 20 deg/s)
    max_rate_rad_s: float = 0.35
    #: maybe landed: accelerometer magnitude standard deviation below this [m/s^2]
    max_acc_std_m_s2: float = 2.0
    #: the sonar "reads its minimum" within this of min_distance_m [m]
    sonar_margin_m: float = 0.08
    #: stage hysteresis [s] (PX4 LNDMC_TRIG_TIME 1 s split in three)
    ground_contact_s: float = 0.2
    maybe_landed_s: float = 0.2
    landed_s: float = 0.3
    #: airborne: thrust above this fraction of hover and the sonar risen this much, this long
    airborne_thrust_frac: float = 0.5
    sonar_rise_m: float = 0.1
    airborne_s: float = 0.15
    #: airborne without any sonar: the trusted height estimate climbed this much [m]
    climb_m: float = 0.3
    #: low-pass time constant of the reaction and variance signals [s]
    filter_tau_s: float = 0.08
    #: hover-thrust estimator time constant [s] and its bounds (x nominal)
    hover_tau_s: float = 0.7
    hover_min_frac: float = 0.5
    hover_max_frac: float = 2.0


class HoverThrustEstimator:
    """The collective thrust [N] that holds the vehicle up, learnt in flight from the accelerometer.

    Starts at the nominal ``m g``. :meth:`update` takes the commanded thrust and the IMU while
    the vehicle is airborne; samples with a small upward specific force (free fall, tumbling) or
    a large tilt are skipped.
    """

    def __init__(self, nominal_n: float, params: LandDetectorParams | None = None) -> None:
        if not (math.isfinite(nominal_n) and nominal_n > 0.0):
            raise ValueError(f"nominal hover thrust must be > 0, got {nominal_n!r}")
        self.p = params or LandDetectorParams()
        self.nominal_n = nominal_n
        self.value_n = nominal_n
        self.samples = 0
        self._t: float | None = None

    def seed(self, thrust_n: float) -> float:
        """Start from the thrust at lift-off (the vehicle left the ground at it, so it is close
        to the hover thrust, whatever the vehicle's real mass and rotors): better than the
        nominal ``m g`` for the first seconds of flight. Bounded like every observation, and
        ignored below 0.8 x nominal (a vehicle-side detector that says in-air before the vehicle
        has lifted would seed a thrust too low to fly)."""
        if math.isfinite(thrust_n) and thrust_n >= SEED_MIN_FRAC * self.nominal_n:
            lo, hi = self.p.hover_min_frac * self.nominal_n, self.p.hover_max_frac * self.nominal_n
            self.value_n = min(max(thrust_n, lo), hi)
        return self.value_n

    def update(self, t_s: float, thrust_n: float, imu: ImuSample) -> float:
        dt = 0.0 if self._t is None else min(max(t_s - self._t, 0.0), 0.1)
        self._t = t_s
        c = math.cos(imu.roll_rad) * math.cos(imu.pitch_rad)
        f_up = _f_up(imu)
        # near-hover samples only: hard manoeuvres and ground contact (the ground carries part of
        # the weight, so f_up says nothing about the thrust) would bias it
        if not (
            math.isfinite(thrust_n) and thrust_n > 0.0 and c > 0.8 and 0.7 * G_M_S2 < f_up < 1.3 * G_M_S2
        ):
            return self.value_n
        obs = thrust_n * c * G_M_S2 / f_up
        lo, hi = self.p.hover_min_frac * self.nominal_n, self.p.hover_max_frac * self.nominal_n
        obs = min(max(obs, lo), hi)
        a = dt / (self.p.hover_tau_s + dt) if dt > 0.0 else 0.0
        self.value_n += a * (obs - self.value_n)
        self.samples += 1
        return self.value_n


@dataclass(frozen=True, slots=True)
class LandStatus:
    """One land-detector output."""

    state: LandState
    #: why, for events: the signal values behind the state
    detail: str
    #: upward specific force beyond what the thrust explains (filtered) [m/s^2]
    reaction_m_s2: float
    #: the sonar reads above its minimum range + margin
    sonar_up: bool

    @property
    def landed(self) -> bool:
        return self.state is LandState.LANDED

    @property
    def airborne(self) -> bool:
        return self.state is LandState.AIRBORNE


class LandDetector:
    """``ground contact -> maybe landed -> landed`` with hysteresis, and ``airborne`` (see module doc).

    The detector starts ``landed`` (a vehicle is armed on the ground). Call :meth:`update` every
    position-loop tick with the latest samples.
    """

    def __init__(self, params: LandDetectorParams | None = None) -> None:
        self.p = params or LandDetectorParams()
        self.state = LandState.LANDED
        self._t: float | None = None
        self._gc_since: float | None = None
        self._ml_since: float | None = None
        self._up_since: float | None = None
        self._reaction = 0.0
        self._acc_mean = G_M_S2
        self._acc_var = 0.0
        self._z0_m: float | None = None
        self.ever_airborne = False
        #: since when the maybe-landed conditions have held, whatever the state (a vehicle that
        #: never took off is "landed" from the start; this is the fresh evidence that it is)
        self.ground_evidence_since_s: float | None = None
        self.airborne_since_s: float | None = None
        self.landed_since_s: float | None = 0.0
        self._status = LandStatus(LandState.LANDED, "initial", 0.0, False)

    @property
    def status(self) -> LandStatus:
        return self._status

    def on_ground_confirmed(self, t_s: float) -> bool:
        """Landed with fresh evidence: the maybe-landed conditions held for the whole landed
        hysteresis just now (for a vehicle that never took off, where ``landed`` is only the
        initial state)."""
        since = self.ground_evidence_since_s
        need = self.p.ground_contact_s + self.p.maybe_landed_s + self.p.landed_s
        return self.state is LandState.LANDED and since is not None and t_s - since >= need

    def reset_landed(self, t_s: float) -> None:
        """The vehicle is known to be on the ground (disarmed, or a new flight)."""
        self.state = LandState.LANDED
        self._gc_since = self._ml_since = self._up_since = None
        self.landed_since_s = t_s
        self._z0_m = None

    def update(
        self,
        t_s: float,
        *,
        imu: ImuSample | None,
        thrust_n: float,
        hover_thrust_n: float,
        vz_m_s: float | None,
        z_m: float | None,
        rng: RangeSample | None,
        range_fresh: bool,
        vehicle_landed: str = "",
    ) -> LandStatus:
        """One tick.

        Parameters
        ----------
        imu : latest IMU sample (None: none yet; the detector keeps its state)
        thrust_n : collective thrust the stack commands [N]; NaN when it commands none
        hover_thrust_n : the hover-thrust estimate [N]
        vz_m_s, z_m : vertical speed and position (NED) from a *trusted* estimate, or None
        rng : latest sonar sample; ``range_fresh`` False when it is stale (then ignored)
        vehicle_landed : the vehicle's own land detector (LinkStatus.landed_state) or ""
        """
        p = self.p
        dt = 0.0 if self._t is None else min(max(t_s - self._t, 0.0), 0.2)
        self._t = t_s
        if imu is None:
            return self._status
        # filtered reaction force and accelerometer variance
        f_up = _f_up(imu)
        c = math.cos(imu.roll_rad) * math.cos(imu.pitch_rad)
        thrust_known = math.isfinite(thrust_n)
        explained = thrust_n * c * G_M_S2 / hover_thrust_n if thrust_known else math.nan
        a = dt / (p.filter_tau_s + dt) if dt > 0.0 else 1.0
        if thrust_known:
            r = f_up - explained
            self._reaction = (
                r if not math.isfinite(self._reaction) else self._reaction + a * (r - self._reaction)
            )
        else:
            self._reaction = math.nan
        acc = math.sqrt(imu.acc_x_m_s2**2 + imu.acc_y_m_s2**2 + imu.acc_z_m_s2**2)
        if not math.isfinite(acc):
            return self._status
        self._acc_mean += a * (acc - self._acc_mean)
        self._acc_var += a * ((acc - self._acc_mean) ** 2 - self._acc_var)
        rate = max(abs(imu.rate_x_rad_s), abs(imu.rate_y_rad_s), abs(imu.rate_z_rad_s))
        # sonar
        have_sonar = rng is not None and range_fresh and math.isfinite(rng.distance_m)
        sonar_up = False
        sonar_at_min = False
        if have_sonar:
            assert rng is not None
            h = rng.distance_m
            sonar_up = h > rng.min_distance_m + p.sonar_rise_m
            sonar_at_min = h <= rng.min_distance_m + p.sonar_margin_m
        # ---- airborne
        thrust_high = thrust_known and thrust_n > p.airborne_thrust_frac * hover_thrust_n
        if self._z0_m is None and z_m is not None and self.state is LandState.LANDED:
            self._z0_m = z_m
        # a climb of the trusted estimate counts on its own without a sonar, and at twice the
        # height with one (a stuck sonar must not hide a vehicle that is flying)
        climb = (self._z0_m - z_m) if (z_m is not None and self._z0_m is not None) else 0.0
        climbed = climb > (p.climb_m if not have_sonar else 2.0 * p.climb_m)
        # the vehicle's own in_air is evidence for the take-off (landed, never airborne yet); on
        # the way down it lags (PX4 waits for idle thrust), so it never undoes our touchdown
        vehicle_up = vehicle_landed == "in_air" and self.state is LandState.LANDED and not self.ever_airborne
        up_evidence = (thrust_high or not thrust_known) and (sonar_up or vehicle_up or climbed)
        if up_evidence:
            if self._up_since is None:
                self._up_since = t_s
        else:
            self._up_since = None
        if (
            self.state is not LandState.AIRBORNE
            and self._up_since is not None
            and (t_s - self._up_since >= p.airborne_s or vehicle_up)
        ):
            why = "sonar risen" if sonar_up else "vehicle in air" if vehicle_up else "climbed"
            return self._set(LandState.AIRBORNE, t_s, why, sonar_up)
        # ---- ground contact / maybe landed / landed
        if thrust_known:
            low_thrust = thrust_n < p.low_thrust_frac * hover_thrust_n
        else:
            low_thrust = vehicle_landed in ("on_ground", "landing") or sonar_at_min
        still = vz_m_s is None or abs(vz_m_s) <= p.max_vz_m_s
        # the vehicle's own detector saying in_air blocks us only when we command no thrust (the
        # pilot flies): with our thrust known, the floor's measured push is the better evidence,
        # and PX4's detector needs near-idle thrust, which the runtime commands only after our
        # touchdown (the disarm then waits for PX4's on_ground)
        own_in_air = vehicle_landed == "in_air" and not thrust_known
        gc = low_thrust and still and not sonar_up and not own_in_air
        if thrust_known:
            reaction_ok = self._reaction >= p.min_reaction_m_s2
        else:  # no thrust to compare with: at 1 g, and the sonar or the vehicle says ground
            at_1g = abs(self._acc_mean - G_M_S2) < p.min_reaction_m_s2
            reaction_ok = at_1g and (sonar_at_min or vehicle_landed == "on_ground")
        ml = (
            gc
            and reaction_ok
            and rate <= p.max_rate_rad_s
            and math.sqrt(max(self._acc_var, 0.0)) <= p.max_acc_std_m_s2
        )
        if gc:
            if self._gc_since is None:
                self._gc_since = t_s
        else:
            self._gc_since = None
        if ml:
            if self.ground_evidence_since_s is None:
                self.ground_evidence_since_s = t_s
        else:
            self.ground_evidence_since_s = None
        if ml and self._gc_since is not None and t_s - self._gc_since >= p.ground_contact_s:
            if self._ml_since is None:
                self._ml_since = t_s
        elif not ml:
            self._ml_since = None
        detail = (
            f"thrust {thrust_n:.2f} N (hover {hover_thrust_n:.2f}), reaction {self._reaction:.2f} m/s^2, "
            f"rate {rate:.2f} rad/s, vz {vz_m_s if vz_m_s is not None else float('nan'):.2f} m/s"
        )
        if self.state is LandState.LANDED:
            return self._keep(detail, sonar_up)
        if self._ml_since is not None and t_s - self._ml_since >= p.maybe_landed_s + p.landed_s:
            if not own_in_air:
                return self._set(LandState.LANDED, t_s, detail, sonar_up)
        if self._ml_since is not None and t_s - self._ml_since >= p.maybe_landed_s:
            return self._set(LandState.MAYBE_LANDED, t_s, detail, sonar_up)
        if self._gc_since is not None and t_s - self._gc_since >= p.ground_contact_s:
            return self._set(LandState.GROUND_CONTACT, t_s, detail, sonar_up)
        if self.state in (LandState.GROUND_CONTACT, LandState.MAYBE_LANDED):
            # contact lost again (bounced, climbed): back to airborne if it ever was
            if self.ever_airborne:
                return self._set(LandState.AIRBORNE, t_s, "contact lost", sonar_up)
        return self._keep(detail, sonar_up)

    def _keep(self, detail: str, sonar_up: bool) -> LandStatus:
        if self._status.state is not self.state or self._status.sonar_up is not sonar_up:
            self._status = LandStatus(self.state, detail, self._reaction, sonar_up)
        return self._status

    def _set(self, state: LandState, t_s: float, detail: str, sonar_up: bool) -> LandStatus:
        if state is not self.state:
            self.state = state
            if state is LandState.AIRBORNE:
                self.ever_airborne = True
                self.airborne_since_s = t_s
                self.landed_since_s = None
                self._gc_since = self._ml_since = None
            elif state is LandState.LANDED:
                self.landed_since_s = t_s
                self._up_since = None
        self._status = LandStatus(state, detail, self._reaction, sonar_up)
        return self._status
