"""The vertical channel both pipelines share (pure: time is passed in).

- :class:`HeightFilter`: gates and fuses sonar heights into the vertical Kalman filter (height,
  vertical speed, accelerometer bias; :mod:`flightstack.estimation.kalman`). In ``fused`` mode
  that filter is the estimate's z; in ``paper`` mode it is a shadow that only decides which
  readings the paper pipeline takes. Consistent outliers and a fusion timeout reset the height to
  the readings (docs/estimation.md "Gates that cannot lock out").
- :class:`FloorContact`: the floor at z = 0 (NED) and the touchdown latch.
- :class:`ThrustModel`: the commanded collective thrust and the learnt effective/commanded ratio
  (paper's dead-zone vertical model and the thrust-based integrity monitors).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from flightstack.estimation.attitude import HistEntry, ImuHistory
from flightstack.estimation.kalman import kf_update_p
from flightstack.estimation.params import EstimatorParams

if TYPE_CHECKING:
    from flightstack.estimation.integrity import IntegrityMonitors

_sqrt = math.sqrt
_cos = math.cos

# Climb speed, integrated from the vertical acceleration since the estimate touched the floor,
# that counts as a lift-off (a landing's final deceleration stays well below it).
_LIFTOFF_SPEED_M_S = 0.15
# Descent speed at which reaching the floor counts as a touchdown and latches the contact.
_TOUCHDOWN_SPEED_M_S = 0.05
# Hover-thrust learning: time constant and the plausible band of the ratio.
_THRUST_SCALE_TAU_S = 10.0
_THRUST_SCALE_MIN = 0.5
_THRUST_SCALE_MAX = 2.0
# Height reset (fusion timeout): velocity variance added, (0.1 m/s)^2 (more lets the next
# readings of a jumping sonar through the gate), and at least this many
# consecutive rejected readings, whose median innovation becomes the offset.
_RESET_VEL_VAR = 0.1**2
_RESET_MIN_READINGS = 3

# HeightFilter.fuse results
REJECTED = 0
FUSED = 1
RESET = 2


class HeightFilter:
    """Sonar gate and update of the vertical filter ``kz`` (shared with the estimator).

    Parameters
    ----------
    params : EstimatorParams
        Gates, noise, reset counts and timeouts.
    kz : list of float
        The vertical filter state (:mod:`flightstack.estimation.kalman` layout), updated in place.
    history : ImuHistory
        Its correction sums ``cz``/``cvz`` carry every correction made here.
    counters : dict
        The estimator's counters (``range_outliers``, ``range_resets``, ``range_timeout_resets``).
    monitors : IntegrityMonitors
        Takes the normalised innovations and the resets.
    """

    def __init__(self, params: EstimatorParams, kz: list[float], history: ImuHistory,
                 counters: dict[str, int], monitors: IntegrityMonitors) -> None:
        self.params = params
        self._kz = kz
        self._hist = history
        self._n = counters
        self._mon = monitors
        self._gate2 = params.range_gate_sd * params.range_gate_sd
        self._consec_out = 0
        self._out_nu = 0.0
        self._rej: list[tuple[float, float]] = []  # consecutive rejected (t, innovation)
        self._t_fused: float | None = None  # last sonar reading fused (or take-off)

    def take_off(self, t: float) -> None:
        """The fusion timeout counts from the take-off; no rejected readings carried over."""
        self._t_fused = t
        self._rej.clear()

    def clear_rejected(self) -> None:
        """A reading in the dead zone (below the sonar's minimum): not an outlier run."""
        self._rej.clear()

    def fuse(self, t: float, e: HistEntry, h: float, r33: float, dz_active: bool) -> int:
        """Gate and fuse one valid sonar height ``h`` (tilt-compensated) against the history entry
        ``e`` at its time. Returns :data:`REJECTED`, :data:`FUSED` or :data:`RESET` (the height was
        reset to the readings: consistent outliers or a fusion timeout).
        """
        p = self.params
        kz = self._kz
        hist = self._hist
        mon = self._mon
        zh = e[9] + hist.cz
        zm = -h
        nu = zm - zh
        sig = p.range_noise_m * r33
        r_meas = sig * sig
        s = kz[3] + r_meas
        gate2 = self._gate2 * s
        if dz_active:
            # leaving the dead zone: the accelerometer-only height may be a few cm off, and a
            # valid reading just above the minimum is what leaving it looks like
            gate2 = max(gate2, p.dead_zone_exit_gate_m * p.dead_zone_exit_gate_m)
            if h <= p.range_min_m + p.dead_zone_exit_gate_m and nu * nu > gate2:
                gate2 = nu * nu
        nis = nu * nu / s
        if nu * nu > gate2:
            rej = self._rej
            rej.append((t, nu))
            if len(rej) > _RESET_MIN_READINGS:
                del rej[0]
            why = ""
            if self._outlier(nu, _sqrt(gate2)):
                why = f"{p.range_reset_count} consistent outliers"
            elif (
                len(rej) >= _RESET_MIN_READINGS and self._t_fused is not None
                and t - self._t_fused > p.range_fusion_timeout_s
            ):
                # EKF2-style fusion timeout: the gate has locked the sensor out; take it back
                self._n["range_timeout_resets"] += 1
                self._consec_out = 0
                why = f"no reading fused for {t - self._t_fused:.2f} s"
            if not why:
                if not dz_active and not mon.failed:
                    mon.nis_sonar(t, nis)
                return REJECTED
            self._reset(t, r_meas, why)  # (clears the window: the step is not an innovation)
            return RESET
        if not dz_active and not mon.failed:
            mon.nis_sonar(t, nis)
        self._consec_out = 0
        self._rej.clear()
        self._t_fused = t
        dp, dv = kf_update_p(kz, nu, s)
        hist.cz += dp
        hist.cvz += dv
        if kz[0] > 0.0:
            kz[0] = 0.0
        return FUSED

    def _reset(self, t: float, r_meas: float, why: str) -> None:
        """Reset the height to the recent rejected readings: their median innovation, and their
        trend as a velocity correction, with inflated variance (EKF2 resetHeightToLastKnown)."""
        kz = self._kz
        hist = self._hist
        rej = self._rej
        nus = sorted(nu for _, nu in rej)
        off = nus[len(nus) // 2]
        dv = 0.0
        if len(rej) >= 2 and rej[-1][0] - rej[0][0] >= 0.15:
            dv = (rej[-1][1] - rej[0][1]) / (rej[-1][0] - rej[0][0])
        kz[0] += off
        hist.cz += off
        kz[1] += dv
        hist.cvz += dv
        kz[3] = r_meas + (0.1 * off) ** 2
        kz[6] += _RESET_VEL_VAR + dv * dv
        kz[4] = kz[5] = kz[7] = 0.0
        if kz[0] > 0.0:
            kz[0] = 0.0
        self._mon.on_height_reset(dv)
        self._rej.clear()
        self._t_fused = t
        self._mon.note_reset(t, "height", f"{why}: dz {-off:+.3f} m up, dvz {dv:+.2f} m/s")

    def _outlier(self, nu: float, gate_m: float) -> bool:
        """Count an outlier; True when enough consecutive ones agree to re-initialise.

        Agreement is between their innovations (reading minus the filter at its time), so a
        real step is recognised while the vehicle climbs or descends through it.
        """
        n = self._n
        n["range_outliers"] += 1
        agree_m = max(gate_m, self.params.range_gate_m)
        if self._consec_out > 0 and abs(nu - self._out_nu) <= agree_m:
            self._consec_out += 1
        else:
            self._consec_out = 1
        self._out_nu = nu
        if self._consec_out >= self.params.range_reset_count:
            n["range_resets"] += 1
            self._consec_out = 0
            return True
        return False


class FloorContact:
    """The floor at z = 0 (NED): the vertical state may not sink through it.

    Touching it while descending latches a contact (:attr:`active`): a landing estimate that
    arrives a little early would otherwise be lifted off again by the deceleration the real
    vehicle is still doing. The contact releases once the vertical acceleration since touching
    adds up to a climb of ``_LIFTOFF_SPEED_M_S`` (a real lift-off), or when the estimator calls
    :meth:`release` (a valid sonar reading, the runtime's ground/take-off calls).
    """

    def __init__(self) -> None:
        self.active = False
        self._vz = 0.0

    def release(self) -> None:
        self.active = False

    def floor(self, z: float, vz: float, az: float, dt: float) -> tuple[float, float]:
        """The vertical ``(z, vz)`` after one step with acceleration ``az`` over ``dt``, floored."""
        if not self.active:
            if vz > _TOUCHDOWN_SPEED_M_S:
                self.active = True
                self._vz = 0.0
                return 0.0, 0.0
            # grazing (noise at take-off): just hold it on the floor
            return 0.0, vz if vz < 0.0 else 0.0
        self._vz += az * dt
        if self._vz > 0.0:
            self._vz = 0.0
        if self._vz < -_LIFTOFF_SPEED_M_S:
            self.active = False
            return z if z < 0.0 else 0.0, self._vz
        return 0.0, 0.0


class ThrustModel:
    """The latest commanded collective thrust and the learnt effective/commanded ratio.

    ``scale`` (1 before the first hover) is learnt in sonar-covered hover: on average the vehicle
    does not accelerate vertically while the sonar sees it, so the thrust that holds it is
    m g / cos(tilt); the ratio carries the model mismatch (mass, thrust constant, battery sag)
    into the next landing.
    """

    def __init__(self, g_m_s2: float) -> None:
        self._g_m_s2 = g_m_s2
        self.thrust_n = 0.0
        self.mass_kg = 0.0
        self.scale = 1.0
        self.t_s: float | None = None

    def fresh(self, t: float, stale_s: float) -> bool:
        """A thrust (with a mass) is known and at most ``stale_s`` old at ``t``."""
        tt = self.t_s
        return tt is not None and self.mass_kg > 0.0 and t - tt <= stale_s

    def command(self, t_s: float, thrust_n: float, mass_kg: float, sonar_hover: bool,
                max_dt_s: float, roll: float, pitch: float) -> None:
        """A (validated) thrust command at ``t_s``; ``sonar_hover``: the ratio may be learnt now
        (over the step since the previous command, at most ``max_dt_s``)."""
        t_prev = self.t_s
        self.thrust_n = thrust_n
        self.mass_kg = mass_kg
        self.t_s = t_s
        if t_prev is None or not sonar_hover or thrust_n <= 0.0:
            return
        dt = t_s - t_prev
        if not 0.0 < dt <= max_dt_s:
            return
        self.learn(dt, roll, pitch)

    def learn(self, dt: float, roll: float, pitch: float) -> None:
        """One step of the hover-ratio filter at the current thrust and attitude."""
        ratio = self._g_m_s2 * self.mass_kg / (self.thrust_n * _cos(roll) * _cos(pitch))
        if _THRUST_SCALE_MIN <= ratio <= _THRUST_SCALE_MAX:
            self.scale += (dt / _THRUST_SCALE_TAU_S) * (ratio - self.scale)
