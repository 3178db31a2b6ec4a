"""The paper's position pipeline (``estimator.mode: paper``, paper Sec. 5.1.1).

"Since the PX4FLOW only provides the velocity measurements x_dot, y_dot, the position
information x, y are estimated by integrating the velocity data. The vertical velocity z_dot is
estimated through differentiating the ultrasonic sensor measurement z." The body velocity is
rotated by the heading only (the paper's small-angle pipeline) and integrated per sample; the
reported velocity is low-passed (the camera's own BFLOW_LP_FIL); z is the tilt-compensated sonar
height after outlier rejection (the shared vertical filter is a shadow that only gates the
sonar), z_dot its filtered derivative. The camera gyro's offset is removed as the camera firmware
does (PX4-Flow ``gyro.c`` "offset elimination": its long-term mean, learnt first on the ground).
Through the sonar's dead zone (below 0.3 m at take-off and landing) z is carried by the vertical
model ``z_ddot = g - k T cos(roll) cos(pitch) / m`` on the commanded thrust, with ``k`` the
effective/commanded thrust ratio learnt in sonar-covered hover (1 before the first hover). The
model is open loop: a sonar still reading below its minimum holds it there, and the first valid
reading above the minimum re-initialises z. It has no covariance; its confidences are a
heuristic equivalent (:meth:`PaperEstimator._std`).
"""

from __future__ import annotations

import math

from flightstack.estimation.attitude import HistEntry
from flightstack.estimation.base import Estimator
from flightstack.estimation.params import EstimatorParams
from flightstack.estimation.pipeline import PipelineState

_sin = math.sin
_cos = math.cos
_sqrt = math.sqrt
_exp = math.exp
_TWO_PI = 2.0 * math.pi

# Confidence model: how fast the position is assumed to become unknown while flow is missing,
# and the grace before that starts (one nominal 10 Hz flow period).
_LOST_VEL_STD_M_S = 0.5
_FLOW_GRACE_S = 0.1
# PX4FLOW triggers its sonar every 100 ms (docs/protocols.md#px4flow-sonar); only for the
# confidence of z_dot.
_SONAR_NOMINAL_PERIOD_S = 0.1
# A sonar-derivative step longer than this is not differentiated (a gap, not a rate).
_VZ_MAX_GAP_S = 0.5


class PaperEstimator(Estimator):
    """Integrated flow for x, y; the sonar for z, differentiated for z_dot (module docstring)."""

    MODE = "paper"

    def __init__(self, params: EstimatorParams) -> None:
        super().__init__(params)
        p = params
        self._w_vel = _TWO_PI * p.paper_vel_lpf_hz
        self._w_vz = _TWO_PI * p.paper_vz_lpf_hz
        self._x = self._y = self._z = 0.0
        self._vx = self._vy = self._vz = 0.0
        # sonar differentiation
        self._h_last = 0.0
        self._t_h_last: float | None = None
        # confidence
        self._var_xy = 0.0
        self._vel_std = 0.0
        # differentiated sonar noise through the z_dot low-pass, at the sonar's nominal 10 Hz
        a_vz = 1.0 - _exp(-self._w_vz * _SONAR_NOMINAL_PERIOD_S)
        self._vz_std = (
            _sqrt(2.0) * p.range_noise_m / _SONAR_NOMINAL_PERIOD_S * _sqrt(a_vz / (2.0 - a_vz))
        )

    # ------------------------------------------------------------------ IMU

    def _predict_air(self, dt: float, an: float, ae: float, ad: float, roll: float, pitch: float) -> None:
        kz = self._kz
        # the vertical filter is a shadow used only to gate the sonar
        if kz[0] > 0.0:
            kz[0] = 0.0
            if kz[1] > 0.0:
                kz[1] = 0.0
        if self._dz_active:
            self._dead_zone_step(dt, roll, pitch)

    def _dead_zone_step(self, dt: float, roll: float, pitch: float) -> None:
        """Vertical model on the commanded thrust: z_ddot = g - k T cos(roll) cos(pitch) / m (NED).

        ``k`` is the learnt effective/commanded thrust ratio (1 until the first sonar-covered hover).
        """
        th = self._thrust
        if th.mass_kg > 0.0:
            thrust = th.thrust_n * th.scale
            az = self.params.g_m_s2 - thrust * _cos(roll) * _cos(pitch) / th.mass_kg
        else:
            az = 0.0  # no thrust known yet: hold
        self._vz += az * dt
        self._z += self._vz * dt
        if self._floor.active or self._z > 0.0:
            self._z, self._vz = self._floor.floor(self._z, self._vz, az, dt)

    def _height(self) -> float:
        return -self._z

    def _velocity(self) -> tuple[float, float, float]:
        return self._vx, self._vy, self._vz

    # ------------------------------------------------------------------ flow

    def _flow_height(self, e_mid: HistEntry) -> float:
        return -self._z

    def _flow_update(self, t: float, dt: float, e_mid: HistEntry, cr: float, sr: float, cp: float,
                     sp: float, vbx: float, vby: float, sig_v: float, h: float) -> tuple[bool, float, float]:
        """Rotate by the heading, integrate into x, y, low-pass into vx, vy."""
        yaw = e_mid[3]
        cy, sy = _cos(yaw), _sin(yaw)
        vn = cy * vbx - sy * vby
        ve = sy * vbx + cy * vby
        self._x += vn * dt
        self._y += ve * dt
        a = 1.0 - _exp(-self._w_vel * dt)
        self._vx += a * (vn - self._vx)
        self._vy += a * (ve - self._vy)
        self._var_xy += (sig_v * dt) ** 2
        self._vel_std = sig_v * _sqrt(a / (2.0 - a))
        return True, vn, ve

    def _flow_low_quality(self, dt: float) -> None:
        # as the camera does with no valid frame: "taking flow as zero" in the low-pass
        a = 1.0 - _exp(-self._w_vel * (dt if dt > 0.0 else self.params.flow_noise_ref_interval_s))
        self._vx -= a * self._vx
        self._vy -= a * self._vy

    # ------------------------------------------------------------------ sonar

    def _range_taken(self, t: float, h: float, reset: bool) -> None:
        """Take a sonar height the shadow filter accepted; z_dot by filtered differentiation."""
        t_last = self._t_h_last
        if reset:
            # re-initialised to the readings: no derivative across the step; the shadow filter's
            # velocity (IMU and sonar) is the best start
            self._vz = self._kz[1]
        elif t_last is not None and not self._dz_active:
            span = t - t_last
            if 0.0 < span <= _VZ_MAX_GAP_S:
                vz_raw = -(h - self._h_last) / span
                a = 1.0 - _exp(-self._w_vz * span)
                self._vz += a * (vz_raw - self._vz)
        self._h_last = h
        self._t_h_last = t
        self._z = -h

    def _dead_zone_entered(self) -> None:
        t_imu = self._t_imu
        if self._t_h_last is not None and t_imu is not None:
            # z holds the last sonar height: start the thrust model from where that height has
            # moved to since, not from the stale value
            z0 = -self._h_last + self._vz * (t_imu - self._t_h_last)
            self._z = z0 if z0 < 0.0 else 0.0

    def _below_min_reading(self, lo_m: float) -> None:
        if self._height() > lo_m:
            # The sonar says "below my minimum": the open-loop thrust model (with a mass or thrust
            # mismatch) that climbs past it is wrong. Hold it there, so a vehicle slow to lift off
            # is not reported far above the floor. (The fused height is the accelerometer's,
            # better than one reading that may be a spike.)
            self._z = -lo_m
            if self._vz < 0.0:
                self._vz = 0.0

    # ------------------------------------------------------------------ ground, take-off

    def _ground_state(self) -> None:
        self._z = 0.0
        self._vx = self._vy = self._vz = 0.0

    def _take_off(self, t_s: float) -> None:
        self._h_last = 0.0
        self._t_h_last = t_s

    def _reset_xy(self) -> None:
        self._x = self._y = 0.0
        self._var_xy = 0.0

    # ------------------------------------------------------------------ outputs

    def _state(self, t_s: float) -> PipelineState:
        pos_std, vel_std = self._std(t_s)
        return self._x, self._y, self._z, self._vx, self._vy, self._vz, pos_std, vel_std

    def _std(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The equivalent confidence (heuristic: there is no covariance)."""
        p = self.params
        var_xy = self._var_xy
        vel_std = self._vel_std
        if self._t_flow_ok is not None and not self._on_ground:
            lost = t - self._t_flow_ok - _FLOW_GRACE_S
            if lost > 0.0:
                var_xy += (_LOST_VEL_STD_M_S * lost) ** 2
                vel_std = max(vel_std, _LOST_VEL_STD_M_S)
        sxy = _sqrt(var_xy)
        sz = 0.0 if self._on_ground else p.range_noise_m
        svz = 0.0 if self._on_ground else self._vz_std
        if not self._on_ground and self._t_range_ok is not None:
            age = t - self._t_range_ok
            if age > p.range_timeout_s:
                sz += _LOST_VEL_STD_M_S * (age - p.range_timeout_s)
        return (sxy, sxy, sz), (vel_std, vel_std, svz)

    def _sigmas(self, t: float) -> tuple[float, float, float]:
        (sx, sy, sz), (svx, svy, _) = self._std(t)
        return max(sx, sy), max(svx, svy), sz
