"""The IMU-fused position pipeline (``estimator.mode: fused``).

Three decoupled 3-state Kalman filters, one per NED axis, state (position, velocity,
accelerometer bias) (:mod:`~flightstack.estimation.kalman`). Prediction: the IMU specific force
rotated into NED plus gravity (trapezoidal over each IMU step). Updates: NED velocity from flow
(body velocity, rotated with the full attitude, its body-z component taken from the estimate),
sonar height (the shared :class:`~flightstack.estimation.vertical.HeightFilter`). The flow noise
is EKF2's quality-interpolated R (``calcOptFlowMeasVar``), innovations are gated (EKF2_OF_GATE
3 SD), and each measurement is compared with the state *at the time it was taken* (the IMU-rate
history of :mod:`~flightstack.estimation.attitude`). Decoupling is exact for the flow update when
the flow noise is the same on both sensor axes (the rotation of an isotropic covariance stays
isotropic); it drops the small yaw coupling of the bias states, which their random walk absorbs.
The flow camera's gyro bias is tracked against the increments of the vehicle's roll/pitch
estimate, which is drift-free, so it stays right in any manoeuvre and even when the IMU gyro
itself is biased. On the ground the accelerometer bias is learnt (the vehicle is at rest);
through the dead zone z rides on the accelerometer. When flow returns after a gap the position
is decorrelated from the velocity, so the first updates correct the velocity without making the
position jump.
"""

from __future__ import annotations

import math

from flightstack.estimation.attitude import HistEntry
from flightstack.estimation.base import Estimator
from flightstack.estimation.kalman import kf_predict, kf_update_v
from flightstack.estimation.params import EstimatorParams
from flightstack.estimation.pipeline import PipelineState

_sin = math.sin
_cos = math.cos
_sqrt = math.sqrt


class FusedEstimator(Estimator):
    """Per-axis Kalman filters on the IMU, updated by flow velocity and sonar height."""

    MODE = "fused"

    def __init__(self, params: EstimatorParams) -> None:
        super().__init__(params)
        self._flow_gate2 = params.flow_gate_sd * params.flow_gate_sd
        self._flow_consec_gated = 0

    # ------------------------------------------------------------------ IMU

    def _predict_air(self, dt: float, an: float, ae: float, ad: float, roll: float, pitch: float) -> None:
        qa, qb = self._qa, self._qb
        kz = self._kz
        kf_predict(self._kx, an, dt, qa, qb)
        kf_predict(self._ky, ae, dt, qa, qb)
        if self._floor.active or kz[0] > 0.0:
            kz[0], kz[1] = self._floor.floor(kz[0], kz[1], ad - kz[2], dt)

    def _height(self) -> float:
        return -self._kz[0]

    def _velocity(self) -> tuple[float, float, float]:
        return self._kx[1], self._ky[1], self._kz[1]

    # ------------------------------------------------------------------ flow

    def _flow_height(self, e_mid: HistEntry) -> float:
        return -(e_mid[9] + self._hist.cz)

    def _flow_update(self, t: float, dt: float, e_mid: HistEntry, cr: float, sr: float, cp: float,
                     sp: float, vbx: float, vby: float, sig_v: float, h: float) -> tuple[bool, float, float]:
        """The flow velocity in NED, against the filter's velocity at the sample's time."""
        p = self.params
        kx, ky = self._kx, self._ky
        t_ok = self._t_flow_ok
        recovering = t_ok is None or t - t_ok > p.flow_timeout_s
        if recovering:
            # Flow is back after a gap: the dead-reckoned position has become strongly correlated
            # with the (now badly known) velocity, and the first update would move it by the
            # velocity innovation times that correlation, a jump the position loop would fly.
            # Position is not observable from flow anyway: let it continue from where it is.
            for k in (kx, ky):
                k[4] = k[5] = 0.0
        hist = self._hist
        vxh = e_mid[6] + hist.cvx
        vyh = e_mid[7] + hist.cvy
        vzh = e_mid[8] + hist.cvz
        yaw = e_mid[3]
        cy, sy = _cos(yaw), _sin(yaw)
        r11 = cp * cy
        r12 = sr * sp * cy - cr * sy
        r13 = cr * sp * cy + sr * sy
        r21 = cp * sy
        r22 = sr * sp * sy + cr * cy
        r23 = cr * sp * sy - sr * cy
        r33 = cr * cp
        # body-z velocity is not seen by flow: take it from the estimate
        vbz = r13 * vxh + r23 * vyh + r33 * vzh
        vxm = r11 * vbx + r12 * vby + r13 * vbz
        vym = r21 * vbx + r22 * vby + r23 * vbz
        # height uncertainty scales the whole flow velocity
        var_h = self._kz[3]
        r_meas = sig_v * sig_v + (vbx * vbx + vby * vby) * var_h / (h * h)
        nux = vxm - vxh
        nuy = vym - vyh
        sx = kx[6] + r_meas
        sy_ = ky[6] + r_meas
        if not recovering and not self._mon.failed:
            self._mon.nis_flow(t, 0.5 * (nux * nux / sx + nuy * nuy / sy_))
        g2 = self._flow_gate2
        if nux * nux > g2 * sx or nuy * nuy > g2 * sy_:
            return self._flow_gated(t, nux, nuy, r_meas), vxm, vym
        self._flow_consec_gated = 0
        _, dvx = kf_update_v(kx, nux, sx)
        _, dvy = kf_update_v(ky, nuy, sy_)
        hist.cvx += dvx
        hist.cvy += dvy
        return True, vxm, vym

    def _flow_gated(self, t: float, nux: float, nuy: float, r_meas: float) -> bool:
        """A flow sample outside the gate; enough in a row reset the velocity to flow's (True)."""
        self._n["flow_innovation_rejected"] += 1
        self._flow_consec_gated += 1
        if self._flow_consec_gated < self.params.flow_reset_count:
            return False
        # the filter has lost the velocity (e.g. a long dead-reckoning gap): take flow's
        self._n["flow_resets"] += 1
        self._flow_consec_gated = 0
        for k, nu in ((self._kx, nux), (self._ky, nuy)):
            k[1] += nu
            k[6] = r_meas
            k[4] = k[7] = 0.0
        self._hist.cvx += nux
        self._hist.cvy += nuy
        self._mon.on_velocity_reset(nux, nuy)
        self._mon.note_reset(
            t, "velocity",
            f"to flow after {self.params.flow_reset_count} gated samples: "
            f"dv ({nux:+.2f}, {nuy:+.2f}) m/s",
        )
        return True

    # ------------------------------------------------------------------ what fused leaves alone

    def _flow_low_quality(self, dt: float) -> None:
        pass  # the filter's velocity rides on the IMU until flow is good again

    def _dead_zone_entered(self) -> None:
        pass  # the height rides on the accelerometer through the dead zone

    def _below_min_reading(self, lo_m: float) -> None:
        pass  # the accelerometer's height is better than one reading that may be a spike

    def _range_taken(self, t: float, h: float, reset: bool) -> None:
        pass  # the shared vertical filter is this pipeline's z

    def _ground_state(self) -> None:
        pass  # the Kalman axes are the whole state (set by the shared estimator)

    def _take_off(self, t_s: float) -> None:
        pass  # the ground state is the take-off state

    def _reset_xy(self) -> None:
        pass  # x, y are the Kalman axes' positions

    # ------------------------------------------------------------------ outputs

    def _state(self, t_s: float) -> PipelineState:
        """The filter state, extrapolated with the velocity when ``t_s`` is at most
        ``imu_timeout_s`` after the last IMU sample."""
        kx, ky, kz = self._kx, self._ky, self._kz
        x, y, z = kx[0], ky[0], kz[0]
        vx, vy, vz = kx[1], ky[1], kz[1]
        t_imu = self._t_imu
        if t_imu is not None and not self._on_ground:
            ahead = t_s - t_imu
            if 0.0 < ahead <= self.params.imu_timeout_s:
                x += vx * ahead
                y += vy * ahead
                z += vz * ahead
                if z > 0.0:
                    z = 0.0
        pos_std = (_sqrt(max(kx[3], 0.0)), _sqrt(max(ky[3], 0.0)), _sqrt(max(kz[3], 0.0)))
        vel_std = (_sqrt(max(kx[6], 0.0)), _sqrt(max(ky[6], 0.0)), _sqrt(max(kz[6], 0.0)))
        return x, y, z, vx, vy, vz, pos_std, vel_std

    def _sigmas(self, t: float) -> tuple[float, float, float]:
        kx, ky, kz = self._kx, self._ky, self._kz
        return _sqrt(max(kx[3], ky[3], 0.0)), _sqrt(max(kx[6], ky[6], 0.0)), _sqrt(max(kz[3], 0.0))
