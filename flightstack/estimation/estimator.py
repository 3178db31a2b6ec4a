"""PX4FLOW position estimator: the paper's pipeline (``paper``) and an IMU-fused Kalman filter (``fused``).

Pure code: every method takes the time (or a sample carrying the time it was taken); nothing
here reads a clock or does I/O. Called at sensor rate (IMU 100-1000 Hz, flow ~100 Hz, sonar
~10 Hz) so the per-call work is plain floats and small fixed-size arithmetic.

Conventions (protocols.md B.3, core/types.py FlowSample)
--------------------------------------------------------
For body velocity (v_x, v_y) FRD, body rates (w_x, w_y), distance along the optical axis d and
integration time dt, the camera reports ``integrated_x = (w_x - v_y/d) dt``,
``integrated_y = (w_y + v_x/d) dt`` and ``integrated_*gyro = w dt`` (+ its gyro bias). So the
gyro-compensated flow rates give the body velocity

    v_x = +(integrated_y - integrated_ygyro)/dt * d,   v_y = -(integrated_x - integrated_xgyro)/dt * d,

with ``d = h / (cos(roll) cos(pitch))`` for height h over a flat floor (EKF2's
``range = hagl / R(2,2)`` tilt compensation). The sonar measures along the same axis, so the
height is ``h = range * cos(roll) cos(pitch)``. NED world: ``z = -h``, the floor at z = 0.

``paper`` mode (paper Sec. 5.1.1)
---------------------------------
"Since the PX4FLOW only provides the velocity measurements x_dot, y_dot, the position
information x, y are estimated by integrating the velocity data. The vertical velocity z_dot is
estimated through differentiating the ultrasonic sensor measurement z." The body velocity is
rotated by the heading only (the paper's small-angle pipeline) and integrated per sample; the
reported velocity is low-passed (the camera's own BFLOW_LP_FIL); z is the tilt-compensated sonar
height after outlier rejection, z_dot its filtered derivative. The camera gyro's offset is
removed as the camera firmware does (PX4-Flow ``gyro.c`` "offset elimination": its long-term mean,
learnt first on the ground). Through the sonar's dead zone (below 0.3 m at take-off and landing)
z is carried by the vertical model ``z_ddot = g - k T cos(roll) cos(pitch) / m`` on the commanded
thrust, with ``k`` the effective/commanded thrust ratio learnt in sonar-covered hover (1 before
the first hover). The model is open loop: a sonar still reading below its minimum holds it there,
and the first valid reading above the minimum re-initialises z.

``fused`` mode
--------------
Three decoupled 3-state Kalman filters, one per NED axis, state (position, velocity,
accelerometer bias). Prediction: the IMU specific force rotated into NED plus gravity
(trapezoidal over each IMU step). Updates: NED velocity from flow (body velocity above, rotated
with the full attitude, its body-z component taken from the estimate), sonar height. The flow
noise is EKF2's quality-interpolated R (``calcOptFlowMeasVar``), innovations are gated (EKF2_OF_GATE
3 SD), and each measurement is compared with the state *at the time it was taken* (a short
IMU-rate history; corrections applied since are carried by a running offset, so the history never
has to be rewritten). Decoupling is exact for the flow update when the flow noise is the same on
both sensor axes (the rotation of an isotropic covariance stays isotropic); it drops the small yaw
coupling of the bias states, which their random walk absorbs. The flow camera's gyro bias is
tracked against the increments of the vehicle's roll/pitch estimate, which is drift-free, so it
stays right in any manoeuvre and even when the IMU gyro itself is biased. On the ground the
accelerometer bias is learnt (the vehicle is at rest); through the dead zone z rides on the
accelerometer. When flow returns after a gap the position is decorrelated from the velocity, so
the first updates correct the velocity without making the position jump.

Both modes
----------
Low-quality, stale (older than the newest IMU sample by more than ``*_stale_s``, or not newer
than the last one of its kind), non-finite, over-rate and over-tilt samples are rejected and
counted (:meth:`Estimator.stats`). The estimate carries ``healthy`` with a reason (``REASON_*``)
and 1-sigma confidences (fused: the covariance; paper: a heuristic equivalent). The runtime says
when the vehicle is on the ground (z = 0 known, flow and sonar not needed) and re-zeros x, y
explicitly with ``reset_xy``. The floor at z = 0 bounds the vertical estimate; reaching it while
descending latches a touchdown until a real climb, a valid sonar reading or the runtime's call.
"""

from __future__ import annotations

import math
from collections import deque

from flightstack.core.rotation import wrap_pi
from flightstack.core.types import FlowSample, ImuSample, RangeSample, StateEstimate
from flightstack.estimation.params import EstimatorParams

# Health reasons (StateEstimate.reason); "" when healthy.
REASON_NO_IMU = "no_imu"
REASON_IMU_STALE = "imu_stale"
REASON_FLOW_LOST = "flow_lost"
REASON_FLOW_LOW_QUALITY = "flow_low_quality"
REASON_RANGE_LOST = "range_lost"
REASON_NO_HEIGHT = "no_height"
REASON_DEAD_ZONE_TIMEOUT = "dead_zone_timeout"
# ... and "integrity_<name>" once an integrity monitor has failed (StateEstimate.integrity = name)
REASON_INTEGRITY_PREFIX = "integrity_"

# Integrity monitors (StateEstimate.integrity), in the order they are checked (docs/estimation.md):
# innovation: windowed normalised innovation of the sonar (both modes) and flow (fused);
# flow_vs_imu: flow velocity vs the IMU-propagated velocity; sonar_vs_thrust: sonar height vs a
# tracker driven by the commanded-thrust model; variance_growth: 1-sigma confidences beyond limits;
# kinematics: the estimate's velocity vs the IMU, its acceleration vs what thrust and tilt
# produce, its speed vs what the vehicle can fly; lockout: resets that do not hold.
INTEGRITY_REASONS = (
    "innovation", "flow_vs_imu", "sonar_vs_thrust", "variance_growth", "kinematics", "lockout",
)
# Event names (take_events)
EVENT_RESET = "estimator_reset"
EVENT_INTEGRITY = "estimator_integrity"

# Paper-mode confidence model: how fast the position is assumed to become unknown while flow is
# missing, and the grace before that starts (one nominal 10 Hz flow period).
_PAPER_LOST_VEL_STD_M_S = 0.5
_PAPER_FLOW_GRACE_S = 0.1
# PX4FLOW triggers its sonar every 100 ms (protocols.md B.2); used only for paper's confidence.
_SONAR_NOMINAL_PERIOD_S = 0.1
# Climb speed, integrated from the vertical acceleration since the estimate touched the floor,
# that counts as a lift-off (a landing's final deceleration stays well below it).
_LIFTOFF_SPEED_M_S = 0.15
# Paper mode's hover-thrust learning: time constant and the plausible band of the ratio.
_THRUST_SCALE_TAU_S = 10.0
_THRUST_SCALE_MIN = 0.5
_THRUST_SCALE_MAX = 2.0
# ... learnt only near vertical rest (a climb or descent is where the thrust is not m g).
_THRUST_SCALE_MAX_VZ_M_S = 0.1
# Descent speed at which reaching the floor counts as a touchdown and latches the contact.
_TOUCHDOWN_SPEED_M_S = 0.05
# Two flow samples whose intervals meet within this are contiguous (timestamp rounding).
_CONTIGUOUS_TOL_S = 0.5e-3
# A sonar-derivative step longer than this is not differentiated (a gap, not a rate).
_PAPER_VZ_MAX_GAP_S = 0.5
# Covariance held while the vehicle sits on the ground (z and velocity known to be zero).
_GROUND_VAR = 1e-6
_GROUND_BIAS_VAR_M2_S4 = 0.05**2
# Integrity: low-pass of the flow-minus-IMU velocity residual (20 flow samples) and of the
# kinematics monitor's acceleration comparison (long enough to average 100 Hz flow noise).
_FLOW_RES_TAU_S = 0.2
_KIN_ACC_TAU_S = 0.5
# Vertical kinematics check suspended this long after leaving the sonar dead zone.
_DZ_EXIT_GRACE_S = 1.0
# Variance monitor decimation (IMU samples per check).
_VAR_CHECK_EVERY = 10
# Height reset (fusion timeout): velocity variance added, (0.1 m/s)^2 (more lets the next
# readings of a jumping sonar through the gate), and at least this many
# consecutive rejected readings, whose median innovation becomes the offset.
_RESET_VEL_VAR = 0.1**2
_RESET_MIN_READINGS = 3

_isfinite = math.isfinite
_sin = math.sin
_cos = math.cos
_sqrt = math.sqrt
_exp = math.exp
_TWO_PI = 2.0 * math.pi

# KF state list layout: [p, v, b, Ppp, Ppv, Ppb, Pvv, Pvb, Pbb]


def _kf_predict(k: list[float], a: float, h: float, qa: float, qb: float) -> None:
    """Constant-acceleration step of one axis: p += v h + (a - b) h^2/2, v += (a - b) h.

    ``qa`` is the white-acceleration variance rate ((m/s^2)^2 s), ``qb`` the bias random-walk
    variance rate; the discrete Q is the exact one for white acceleration noise.
    """
    p, v, b, pp, pv, pb, vv, vb, bb = k
    ae = a - b
    hh = h * h
    c = -0.5 * hh
    k[0] = p + v * h + 0.5 * ae * hh
    k[1] = v + ae * h
    r00 = pp + h * pv + c * pb
    r01 = pv + h * vv + c * vb
    r02 = pb + h * vb + c * bb
    r11 = vv - h * vb
    r12 = vb - h * bb
    k[3] = r00 + h * r01 + c * r02 + qa * hh * h / 3.0
    k[4] = r01 - h * r02 + qa * hh * 0.5
    k[5] = r02
    k[6] = r11 - h * r12 + qa * h
    k[7] = r12
    k[8] = bb + qb * h


def _kf_update_v(k: list[float], nu: float, s: float) -> tuple[float, float]:
    """Velocity measurement (H = [0 1 0]) with innovation ``nu`` and innovation variance ``s``.

    Returns the (position, velocity) corrections applied.
    """
    pp, pv, pb, vv, vb, bb = k[3], k[4], k[5], k[6], k[7], k[8]
    k0 = pv / s
    k1 = vv / s
    k2 = vb / s
    dp = k0 * nu
    dv = k1 * nu
    k[0] += dp
    k[1] += dv
    k[2] += k2 * nu
    k[3] = pp - k0 * pv
    k[4] = pv - k0 * vv
    k[5] = pb - k0 * vb
    k[6] = vv - k1 * vv
    k[7] = vb - k1 * vb
    k[8] = bb - k2 * vb
    return dp, dv


def _kf_update_p(k: list[float], nu: float, s: float) -> tuple[float, float]:
    """Position measurement (H = [1 0 0]); returns the (position, velocity) corrections."""
    pp, pv, pb, vv, vb, bb = k[3], k[4], k[5], k[6], k[7], k[8]
    k0 = pp / s
    k1 = pv / s
    k2 = pb / s
    dp = k0 * nu
    dv = k1 * nu
    k[0] += dp
    k[1] += dv
    k[2] += k2 * nu
    k[3] = pp - k0 * pp
    k[4] = pv - k0 * pv
    k[5] = pb - k0 * pb
    k[6] = vv - k1 * pv
    k[7] = vb - k1 * pb
    k[8] = bb - k2 * pb
    return dp, dv


class Estimator:
    """PX4FLOW position estimator; see the module docstring for the two modes.

    Parameters
    ----------
    params : EstimatorParams
        Mode and tuning.

    Notes
    -----
    Feed every IMU sample to :meth:`on_imu` and every new flow and range sample to
    :meth:`on_flow` / :meth:`on_range` (in any interleaving: samples carry the time they were
    taken and are fused against the state at that time, provided they are at most
    ``*_stale_s`` older than the newest IMU sample). Tell it :meth:`set_on_ground` (disarmed or
    landed) and :meth:`reset_xy` at take-off, and in ``paper`` mode the commanded thrust with
    :meth:`on_thrust`. :meth:`estimate` is cheap and side-effect free.
    """

    def __init__(self, params: EstimatorParams) -> None:
        p = params
        self.params = p
        self._fused = p.mode == "fused"
        self._cos_max_tilt = _cos(p.max_tilt_rad)
        self._flow_gate2 = p.flow_gate_sd * p.flow_gate_sd
        self._range_gate2 = p.range_gate_sd * p.range_gate_sd
        self._qa = p.acc_noise_m_s2 * p.acc_noise_m_s2
        self._qb = p.acc_bias_noise_m_s3 * p.acc_bias_noise_m_s3
        self._q_span = float(255 - p.min_flow_quality)
        self._gyro_from_imu = p.flow_gyro_source == "imu"
        self._bias_ref = p.flow_gyro_bias_ref
        self._dz_top_m = p.range_min_m + p.dead_zone_margin_m
        self._w_vel = _TWO_PI * p.paper_vel_lpf_hz
        self._w_vz = _TWO_PI * p.paper_vz_lpf_hz
        # per-IMU-sample constants (params is frozen)
        self._imu_dt_max_s = p.imu_dt_max_s
        self._g_m_s2 = p.g_m_s2

        # ---- IMU-rate history: (t, roll, pitch, yaw, wx, wy, vx-cvx, vy-cvy, vz-cvz, z-cz)
        self._hist: list[tuple[float, ...]] = [(-math.inf,) + (0.0,) * 9] * p.history_len
        self._hi = 0
        self._hn = 0
        # running sums of the corrections applied since start (see module docstring)
        self._cvx = self._cvy = self._cvz = self._cz = 0.0

        # ---- latest IMU
        self._t_imu: float | None = None
        self._roll = self._pitch = self._yaw = 0.0
        self._wx = self._wy = self._wz = 0.0
        self._an_prev: tuple[float, float, float] | None = None

        # ---- ground, dead zone
        self._on_ground = p.initially_on_ground
        self._dz_active = False
        self._t_dz_start = 0.0
        self._floor_contact = False
        self._floor_vz = 0.0

        # ---- flow bookkeeping
        self._t_flow_last: float | None = None  # last flow sample processed (ordering)
        self._t_flow_ok: float | None = None  # last time flow was good or not needed
        self._flow_reject_quality = False  # why the latest sample was rejected
        self._flow_quality = 0
        self._gbx = self._gby = 0.0  # flow-gyro bias estimate, rad/s
        self._gb_n = 0
        self._flow_consec_gated = 0
        self._flow_prev_end: tuple[float, tuple[float, ...]] | None = None

        # ---- range bookkeeping
        self._t_range_last: float | None = None
        self._t_range_ok: float | None = None
        self._range_m = math.nan
        self._range_consec_out = 0

        # ---- state
        self._x = self._y = self._z = 0.0  # paper mode position; fused mode uses the KF lists
        self._vx = self._vy = self._vz = 0.0
        self._height_known = p.initially_on_ground
        b0 = p.acc_bias_init_m_s2 * p.acc_bias_init_m_s2
        self._kx = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _GROUND_VAR, 0.0, b0]
        self._ky = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _GROUND_VAR, 0.0, b0]
        self._kz = [0.0, 0.0, 0.0, _GROUND_VAR, 0.0, 0.0, _GROUND_VAR, 0.0, b0]
        if not p.initially_on_ground:
            # unknown height and velocity until the sensors speak
            self._kz[3] = 25.0
            self._kx[6] = self._ky[6] = self._kz[6] = 1.0
        # paper mode: sonar differentiation and confidence
        self._h_last = 0.0
        self._t_h_last: float | None = None
        self._var_xy = 0.0
        self._paper_vel_std = 0.0
        # differentiated sonar noise through the z_dot low-pass, at the sonar's nominal 10 Hz
        a_vz = 1.0 - _exp(-self._w_vz * _SONAR_NOMINAL_PERIOD_S)
        self._paper_vz_std = (
            _sqrt(2.0) * p.range_noise_m / _SONAR_NOMINAL_PERIOD_S * _sqrt(a_vz / (2.0 - a_vz))
        )
        # paper mode: thrust for the dead-zone vertical model
        self._thrust_n = 0.0
        self._mass_kg = 0.0
        # effective/commanded thrust ratio, learnt in sonar-covered hover (a hover-thrust estimate)
        self._thrust_scale = 1.0
        self._t_thrust: float | None = None

        # ---- integrity (docs/estimation.md)
        self._integrity = ""
        self._events: list[tuple[float, str, str]] = []
        self._reset_times: deque[float] = deque()
        self._nis_range: deque[float] = deque(maxlen=p.integrity_nis_window)
        # 4x: nine gated samples before a flow reset must not trip it on their own
        self._nis_flow: deque[float] = deque(maxlen=4 * p.integrity_nis_window)
        self._t_range_fused: float | None = None  # last sonar reading fused (or take-off)
        self._range_rej: list[tuple[float, float]] = []  # consecutive rejected (t, innovation)
        self._range_out_nu = 0.0
        self._kin_v = [0.0, 0.0, 0.0]  # IMU-propagated velocity pulled to the estimate
        self._kin_vlp = [0.0, 0.0]  # low-passed estimated horizontal velocity
        self._kin_alp = [0.0, 0.0]  # low-passed thrust-and-tilt horizontal acceleration
        self._kin_acc_ok = False
        self._flow_v = [0.0, 0.0]  # IMU-propagated horizontal velocity pulled to flow
        self._flow_r = [0.0, 0.0]  # low-passed flow-minus-IMU residual
        self._t_flow_mon: float | None = None
        self._flow_meas: tuple[float, float] | None = None
        self._st_ok = False  # sonar_vs_thrust tracker initialised
        self._st_z = self._st_v = self._st_b = 0.0
        self._st_dab = 0.0  # low-passed IMU minus thrust-model vertical acceleration (tracker start)
        self._t_st: float | None = None
        self._st_res: deque[float] = deque(maxlen=3)
        self._var_k = 0
        self._t_dz_exit = -math.inf
        # largest value / limit each monitor reached this flight (1 = its trip), for the margins
        self._peak: dict[str, float] = dict.fromkeys(INTEGRITY_REASONS, 0.0)

        # ---- counters
        self._n: dict[str, int] = dict.fromkeys(
            (
                "imu_accepted", "flow_accepted", "range_accepted",
                "rejected_low_quality", "rejected_stale", "rejected_nonfinite",
                "stale_imu", "stale_flow", "stale_range",
                "rejected_flow_interval", "rejected_flow_rate", "rejected_tilt", "rejected_no_attitude",
                "flow_below_min_height", "flow_innovation_rejected", "flow_resets",
                "range_out_of_range", "range_outliers", "range_resets", "range_dead_zone",
                "imu_dt_clamped", "history_underrun", "dead_zone_entries", "xy_resets", "thrust_rejected",
                "range_timeout_resets", "integrity_trips",
            ),
            0,
        )

    # ------------------------------------------------------------------ inputs

    def on_imu(self, s: ImuSample) -> None:
        """Take one IMU sample (attitude, body rates FRD, specific force FRD, m/s^2).

        Parameters
        ----------
        s : ImuSample
            ``timestamp_s`` on the flight clock; at rest and level ``acc_z_m_s2 = -g``.
        """
        n = self._n
        t = s.timestamp_s
        roll, pitch, yaw = s.roll_rad, s.pitch_rad, s.yaw_rad
        wx, wy, wz = s.rate_x_rad_s, s.rate_y_rad_s, s.rate_z_rad_s
        fx, fy, fz = s.acc_x_m_s2, s.acc_y_m_s2, s.acc_z_m_s2
        # a finite sum means every term is finite (fast path); otherwise check one by one (a
        # large but finite sample may overflow the sum)
        if not _isfinite(t + roll + pitch + yaw + wx + wy + wz + fx + fy + fz) and not (
            _isfinite(t) and _isfinite(roll) and _isfinite(pitch) and _isfinite(yaw)
            and _isfinite(wx) and _isfinite(wy) and _isfinite(wz)
            and _isfinite(fx) and _isfinite(fy) and _isfinite(fz)
        ):
            n["rejected_nonfinite"] += 1
            return
        t_prev = self._t_imu
        if t_prev is not None and t <= t_prev:
            n["rejected_stale"] += 1
            n["stale_imu"] += 1
            return
        n["imu_accepted"] += 1
        self._t_imu = t
        self._roll = roll
        self._pitch = pitch
        self._yaw = yaw
        self._wx = wx
        self._wy = wy
        self._wz = wz
        dt = 0.0
        if t_prev is not None:
            dt = t - t_prev
            if dt > self._imu_dt_max_s:
                dt = self._imu_dt_max_s
                n["imu_dt_clamped"] += 1

        # NED acceleration from the specific force (both modes: fused predicts with it; paper's
        # shadow height filter gates the sonar with it and the integrity monitors compare with it)
        sr, cr = _sin(roll), _cos(roll)
        sp, cp = _sin(pitch), _cos(pitch)
        sy, cy = _sin(yaw), _cos(yaw)
        r13 = cr * sp * cy + sr * sy
        r23 = cr * sp * sy - sr * cy
        r33 = cr * cp
        an = cp * cy * fx + (sr * sp * cy - cr * sy) * fy + r13 * fz
        ae = cp * sy * fx + (sr * sp * sy + cr * cy) * fy + r23 * fz
        ad = -sp * fx + sr * cp * fy + r33 * fz + self._g_m_s2
        prev = self._an_prev
        self._an_prev = (an, ae, ad)
        kx, ky, kz = self._kx, self._ky, self._kz
        if dt > 0.0:
            if prev is not None:
                # trapezoid: the step's mean acceleration, not the end point's
                an_u, ae_u, ad_u = 0.5 * (an + prev[0]), 0.5 * (ae + prev[1]), 0.5 * (ad + prev[2])
            else:
                an_u, ae_u, ad_u = an, ae, ad
            if self._on_ground:
                self._ground_step(an_u, ae_u, ad_u, dt)
            else:
                qa, qb = self._qa, self._qb
                _kf_predict(kz, ad_u, dt, qa, qb)
                if self._fused:
                    _kf_predict(kx, an_u, dt, qa, qb)
                    _kf_predict(ky, ae_u, dt, qa, qb)
                    if self._floor_contact or kz[0] > 0.0:
                        kz[0], kz[1] = self._floor(kz[0], kz[1], ad_u - kz[2], dt)
                else:
                    # paper: the vertical filter is a shadow used only to gate the sonar
                    if kz[0] > 0.0:
                        kz[0] = 0.0
                        if kz[1] > 0.0:
                            kz[1] = 0.0
                    if self._dz_active:
                        self._paper_dead_zone_step(dt, roll, pitch)
                if not self._integrity and self._height_known:
                    self._monitor_imu(t, dt, an_u - kx[2], ae_u - ky[2], ad_u - kz[2], r13, r23, r33)
        # self._push(...), inline (every IMU sample)
        hist = self._hist
        i = self._hi + 1
        if i == len(hist):
            i = 0
        self._hi = i
        hist[i] = (t, roll, pitch, yaw, wx, wy, kx[1] - self._cvx, ky[1] - self._cvy, kz[1] - self._cvz,
                   kz[0] - self._cz)
        if self._hn < len(hist):
            self._hn += 1

    def on_flow(self, s: FlowSample) -> None:
        """Take one PX4FLOW sample (OPTICAL_FLOW_RAD conventions, see module docstring).

        Parameters
        ----------
        s : FlowSample
            ``timestamp_s`` is the end of the integration interval on the flight clock;
            integrated angles in rad over ``integration_time_s``; quality 0..255.
        """
        n = self._n
        p = self.params
        t = s.timestamp_s
        dt = s.integration_time_s
        ix, iy = s.integrated_x_rad, s.integrated_y_rad
        gx, gy = s.integrated_xgyro_rad, s.integrated_ygyro_rad
        q = s.quality
        if not (
            _isfinite(t) and _isfinite(dt) and _isfinite(ix) and _isfinite(iy) and _isfinite(gx)
            and _isfinite(gy) and _isfinite(s.integrated_zgyro_rad) and isinstance(q, int)
        ):
            n["rejected_nonfinite"] += 1
            return
        t_imu = self._t_imu
        t_last = self._t_flow_last
        if (t_last is not None and t <= t_last) or (t_imu is not None and t_imu - t > p.flow_stale_s):
            n["rejected_stale"] += 1
            n["stale_flow"] += 1
            return
        if t_imu is None:
            n["rejected_no_attitude"] += 1
            return
        self._t_flow_last = t
        self._flow_quality = q
        if p.range_from_flow:
            d_m = s.distance_m
            if _isfinite(d_m):
                self.on_range(RangeSample(t, d_m, p.range_min_m, p.range_max_m))
        # Flow is usable in the air above the height where it can be scaled; it is required (for
        # health) only above the sonar dead zone: near the floor the lens is out of focus and low
        # quality is expected, as the below-minimum sonar is (both bounded by dead_zone_max_s).
        # Near the floor flow is scaled by the bridged height: the fused one (accelerometer) is
        # good to a few cm; paper's thrust model can be off by the sonar's whole 0.3 m minimum at
        # the first lift-off of a vehicle heavier than nominal, but skipping flow there loses the
        # lift-off's sideways motion altogether, which measured worse on the simulator.
        h_now = -(self._kz[0] if self._fused else self._z)  # self._height()
        in_dz = self._dz_active and h_now < self._dz_top_m
        needed = not self._on_ground and self._height_known and h_now >= p.flow_min_height_m
        if not needed or (in_dz and t - self._t_dz_start <= p.dead_zone_max_s):
            self._t_flow_ok = t
        interval_ok = p.flow_min_interval_s <= dt <= p.flow_max_interval_s
        if interval_ok and not self._gyro_from_imu and self._bias_ref != "none":
            # the camera's gyro is fine whatever the image quality: track its bias on every sample
            gx, gy = self._track_gyro_bias(t, dt, gx, gy)
        if q < p.min_flow_quality:
            # checked before the interval: PX4FLOW sends dt = 0 with quality 0 (EKF2 special case)
            n["rejected_low_quality"] += 1
            self._flow_reject_quality = True
            if not self._fused:
                # as the camera does with no valid frame: "taking flow as zero" in the low-pass
                a = 1.0 - _exp(-self._w_vel * (dt if dt > 0.0 else p.flow_noise_ref_interval_s))
                self._vx -= a * self._vx
                self._vy -= a * self._vy
            return
        if not interval_ok:
            n["rejected_flow_interval"] += 1
            self._flow_reject_quality = False
            return
        if not needed:
            if not self._on_ground:
                # too close to the floor to scale flow (dead zone at take-off/landing): not a fault
                n["flow_below_min_height"] += 1
            return
        e_mid = self._at(t - 0.5 * dt)
        if self._gyro_from_imu:
            gx, gy = e_mid[4] * dt, e_mid[5] * dt
        if (ix * ix + iy * iy) > (p.flow_max_rate_rad_s * dt) ** 2:
            n["rejected_flow_rate"] += 1
            self._flow_reject_quality = False
            return
        r_m, p_m, y_m = e_mid[1], e_mid[2], e_mid[3]
        cr, sr = _cos(r_m), _sin(r_m)
        cp, sp = _cos(p_m), _sin(p_m)
        r33 = cr * cp
        if r33 < self._cos_max_tilt:
            n["rejected_tilt"] += 1
            self._flow_reject_quality = False
            return
        # height at the middle of the integration interval (fused: from the state history)
        h = -(e_mid[9] + self._cz) if self._fused else -self._z
        if h < p.flow_min_height_m:
            h = p.flow_min_height_m
        d = h / r33
        inv_dt = 1.0 / dt
        fxr = (ix - gx) * inv_dt
        fyr = (iy - gy) * inv_dt
        vbx = fyr * d
        vby = -fxr * d
        # EKF2 calcOptFlowMeasVar: linear in quality between best and worst, white-noise scaled
        w = (q - p.min_flow_quality) / self._q_span if self._q_span >= 1.0 else 0.0
        if w > 1.0:
            w = 1.0
        elif w < 0.0:
            w = 0.0
        sig_rate = (p.flow_noise_best_rad_s * w + p.flow_noise_worst_rad_s * (1.0 - w)) * _sqrt(
            p.flow_noise_ref_interval_s * inv_dt
        )
        sig_v = sig_rate * d
        self._flow_meas = None
        if self._fused:
            t_ok = self._t_flow_ok
            recovering = t_ok is None or t - t_ok > p.flow_timeout_s
            ok = self._fused_flow(t, e_mid, cr, sr, cp, sp, y_m, vbx, vby, sig_v, h, recovering)
        else:
            ok = self._paper_flow(y_m, vbx, vby, dt, sig_v)
        fm = self._flow_meas
        if fm is not None and not self._integrity:
            self._monitor_flow(t, dt, fm[0], fm[1])
        if ok:
            n["flow_accepted"] += 1
            self._t_flow_ok = t
            self._flow_reject_quality = False

    def on_range(self, s: RangeSample) -> None:
        """Take one downward range (sonar) reading.

        Parameters
        ----------
        s : RangeSample
            ``distance_m`` along the sensor axis (body z); valid inside
            [max(min_distance_m, range_min_m), min(max_distance_m, range_max_m)).
        """
        n = self._n
        p = self.params
        t = s.timestamp_s
        r = s.distance_m
        if not (_isfinite(t) and _isfinite(r)):
            n["rejected_nonfinite"] += 1
            return
        t_imu = self._t_imu
        t_last = self._t_range_last
        if (t_last is not None and t <= t_last) or (t_imu is not None and t_imu - t > p.range_stale_s):
            n["rejected_stale"] += 1
            n["stale_range"] += 1
            return
        if t_imu is None:
            n["rejected_no_attitude"] += 1
            return
        self._t_range_last = t
        self._range_m = r
        if self._on_ground:
            return  # z = 0 is known; the sonar reads below its minimum here by design
        lo, hi = p.range_min_m, p.range_max_m
        if _isfinite(s.min_distance_m) and s.min_distance_m > lo:
            lo = s.min_distance_m
        if _isfinite(s.max_distance_m) and s.max_distance_m < hi:
            hi = s.max_distance_m
        e = self._at(t)
        if r < lo:
            if self._height_known and self._height() < self._dz_top_m:
                # the expected reading in the dead zone (take-off, landing): bridged, not a fault
                n["range_dead_zone"] += 1
                self._st_ok = False
                self._range_rej.clear()
                if not self._dz_active:
                    self._dz_active = True
                    self._t_dz_start = t
                    n["dead_zone_entries"] += 1
                    if not self._fused and self._t_h_last is not None:
                        # paper z holds the last sonar height: start the thrust model from where
                        # that height has moved to since, not from the stale value
                        z0 = -self._h_last + self._vz * (t_imu - self._t_h_last)
                        self._z = z0 if z0 < 0.0 else 0.0
                if t - self._t_dz_start <= p.dead_zone_max_s:
                    self._t_range_ok = t
                if not self._fused and self._height() > lo:
                    # The sonar says "below my minimum": paper's open-loop thrust model (with a
                    # mass or thrust mismatch) that climbs past it is wrong. Hold it there, so a
                    # vehicle slow to lift off is not reported far above the floor. (The fused
                    # height is the accelerometer's, better than one reading that may be a spike.)
                    self._clamp_height(lo)
            else:
                n["range_out_of_range"] += 1
            return
        if r >= hi:
            n["range_out_of_range"] += 1
            return
        r33 = _cos(e[1]) * _cos(e[2])
        if r33 < self._cos_max_tilt:
            n["rejected_tilt"] += 1
            return
        h = r * r33
        if not self._integrity:
            self._monitor_sonar(t, h)
        res = self._range_fuse(t, e, h, r33)
        if res and not self._fused:
            self._paper_range(t, h, res == 2)
        ok = res > 0
        if ok:
            if self._dz_active:
                self._t_dz_exit = t
            n["range_accepted"] += 1
            self._t_range_ok = t
            self._dz_active = False
            self._floor_contact = False
            self._height_known = True

    def on_thrust(self, t_s: float, thrust_n: float, mass_kg: float) -> None:
        """Commanded collective thrust: paper's dead-zone vertical model and the integrity monitors.

        Parameters
        ----------
        t_s : float
            Flight-clock time of the command, s.
        thrust_n : float
            Collective thrust along body -z, N (>= 0).
        mass_kg : float
            The controller's nominal mass, kg (> 0).
        """
        if not (_isfinite(thrust_n) and _isfinite(mass_kg) and thrust_n >= 0.0 and mass_kg > 0.0):
            self._n["thrust_rejected"] += 1
            return
        self._thrust_n = thrust_n
        self._mass_kg = mass_kg
        t_prev = self._t_thrust
        self._t_thrust = t_s
        p = self.params
        if (
            t_prev is None or self._on_ground or self._dz_active or thrust_n <= 0.0
            or self._t_range_ok is None or t_s - self._t_range_ok > p.range_timeout_s
            or abs(self._kz[1] if self._fused else self._vz) > _THRUST_SCALE_MAX_VZ_M_S
        ):
            return
        dt = t_s - t_prev
        if not 0.0 < dt <= p.imu_dt_max_s:
            return
        # On average the vehicle does not accelerate vertically while the sonar sees it, so the
        # thrust that holds it is m g / cos(tilt): learn the commanded-to-effective ratio, which
        # carries the model mismatch (mass, thrust constant, battery sag) into the next landing.
        ratio = p.g_m_s2 * mass_kg / (thrust_n * _cos(self._roll) * _cos(self._pitch))
        if _THRUST_SCALE_MIN <= ratio <= _THRUST_SCALE_MAX:
            self._thrust_scale += (dt / _THRUST_SCALE_TAU_S) * (ratio - self._thrust_scale)

    def set_on_ground(self, t_s: float, on_ground: bool) -> None:
        """The runtime's word that the vehicle is on the ground (disarmed or landed): z = 0.

        Parameters
        ----------
        t_s : float
            Flight-clock time, s.
        on_ground : bool
            True while on the ground; the change to False is the take-off, which starts the
            dead-zone bridging from z = 0.
        """
        if on_ground:
            if not self._on_ground:
                self._set_ground_state()
            self._on_ground = True
            self._dz_active = False
            self._integrity = ""  # a new flight starts with a clean slate (events stay)
            self._reset_times.clear()
        else:
            if self._on_ground:
                self._dz_active = True
                self._t_dz_start = t_s
                self._n["dead_zone_entries"] += 1
                self._set_ground_state()
                self._height_known = True
                self._h_last = 0.0
                self._t_h_last = t_s
                self._monitors_reset(t_s)
            self._on_ground = False
        self._floor_contact = False
        self._t_flow_ok = t_s
        self._t_range_ok = t_s

    def reset_xy(self, t_s: float) -> None:
        """Re-zero the horizontal position (x, y = 0 now, known exactly); velocity is kept.

        Parameters
        ----------
        t_s : float
            Flight-clock time, s.
        """
        self._n["xy_resets"] += 1
        self._x = self._y = 0.0
        self._var_xy = 0.0
        for k in (self._kx, self._ky):
            k[0] = 0.0
            k[3] = k[4] = k[5] = 0.0

    # ------------------------------------------------------------------ outputs

    def estimate(self, t_s: float) -> StateEstimate:
        """The state estimate at ``t_s`` (NED, z negative up, ground at z = 0).

        Parameters
        ----------
        t_s : float
            Flight-clock time, s; position is extrapolated with the velocity from the last IMU
            sample (fused) when ``t_s`` is at most ``imu_timeout_s`` later.

        Returns
        -------
        StateEstimate
            With ``healthy``/``reason``, 1-sigma ``pos_std_m``/``vel_std_m_s``, the latest flow
            quality and raw range reading.
        """
        p = self.params
        t_imu = self._t_imu
        healthy, reason = self._health(t_s)
        integrity = self._integrity
        if integrity:
            healthy, reason = False, REASON_INTEGRITY_PREFIX + integrity
        if self._fused:
            kx, ky, kz = self._kx, self._ky, self._kz
            x, y, z = kx[0], ky[0], kz[0]
            vx, vy, vz = kx[1], ky[1], kz[1]
            if t_imu is not None and not self._on_ground:
                ahead = t_s - t_imu
                if 0.0 < ahead <= p.imu_timeout_s:
                    x += vx * ahead
                    y += vy * ahead
                    z += vz * ahead
                    if z > 0.0:
                        z = 0.0
            pos_std = (_sqrt(max(kx[3], 0.0)), _sqrt(max(ky[3], 0.0)), _sqrt(max(kz[3], 0.0)))
            vel_std = (_sqrt(max(kx[6], 0.0)), _sqrt(max(ky[6], 0.0)), _sqrt(max(kz[6], 0.0)))
        else:
            x, y, z = self._x, self._y, self._z
            vx, vy, vz = self._vx, self._vy, self._vz
            pos_std, vel_std = self._paper_std(t_s)
        return StateEstimate(
            timestamp_s=t_s,
            x_m=x,
            y_m=y,
            z_m=z,
            vx_m_s=vx,
            vy_m_s=vy,
            vz_m_s=vz,
            roll_rad=self._roll,
            pitch_rad=self._pitch,
            yaw_rad=self._yaw,
            rate_x_rad_s=self._wx,
            rate_y_rad_s=self._wy,
            rate_z_rad_s=self._wz,
            healthy=healthy,
            reason=reason,
            pos_std_m=pos_std,
            vel_std_m_s=vel_std,
            flow_quality=self._flow_quality,
            range_m=self._range_m,
            integrity=integrity,
        )

    def take_events(self) -> list[tuple[float, str, str]]:
        """Events since the last call, oldest first, and clear them: ``(t_s, name, detail)``.

        ``name`` is ``"estimator_reset"`` (detail: which state, why, by how much) or
        ``"estimator_integrity"`` (detail: ``"<monitor>: <numbers>"``, monitor in
        :data:`INTEGRITY_REASONS`). ``t_s`` is the flight-clock time of the sample that caused it.
        """
        ev = self._events
        self._events = []
        return ev

    def integrity_peaks(self) -> dict[str, float]:
        """Per monitor, the largest value / limit reached since the last take-off (1.0 trips)."""
        return dict(self._peak)

    @property
    def integrity(self) -> str:
        """The failed integrity monitor's name, or "" (see :data:`INTEGRITY_REASONS`)."""
        return self._integrity

    def stats(self) -> dict[str, int]:
        """Counters since construction (a fresh dict).

        ``imu/flow/range_accepted``; ``rejected_low_quality`` (flow below min_flow_quality),
        ``rejected_stale`` (any kind; split in ``stale_imu/flow/range``), ``rejected_nonfinite``
        (any kind), ``rejected_flow_interval``, ``rejected_flow_rate`` (beyond
        flow_max_rate_rad_s), ``rejected_tilt`` (flow or sonar beyond max_tilt_rad),
        ``rejected_no_attitude`` (before the first IMU sample); ``flow_below_min_height`` (not
        used near the floor, not a fault), ``flow_innovation_rejected`` and ``flow_resets``
        (fused gate); ``range_out_of_range`` (0, beyond max, or below min away from the floor),
        ``range_dead_zone`` (below-minimum readings while bridging), ``range_outliers`` and
        ``range_resets`` (gate, consistent-outlier re-initialisations); ``dead_zone_entries``,
        ``imu_dt_clamped``, ``history_underrun`` (a measurement older than the kept history),
        ``xy_resets``, ``thrust_rejected``; ``range_timeout_resets`` (height reset by the sonar
        fusion timeout), ``integrity_trips``.
        """
        return dict(self._n)

    @property
    def flow_gyro_bias_rad_s(self) -> tuple[float, float]:
        """Current flow-gyro bias estimate (x, y), rad/s (zero when not tracked)."""
        return (self._gbx, self._gby)

    @property
    def acc_bias_ned_m_s2(self) -> tuple[float, float, float]:
        """Fused mode's accelerometer-bias estimate in NED, m/s^2 (zeros in paper mode)."""
        return (self._kx[2], self._ky[2], self._kz[2])

    # ------------------------------------------------------------------ internals: shared

    def _push(self, t: float, roll: float, pitch: float, yaw: float, vx: float, vy: float, vz: float,
              z: float) -> None:
        i = self._hi + 1
        if i == len(self._hist):
            i = 0
        self._hi = i
        self._hist[i] = (t, roll, pitch, yaw, self._wx, self._wy, vx, vy, vz, z)
        if self._hn < len(self._hist):
            self._hn += 1

    def _at(self, t: float) -> tuple[float, ...]:
        """Newest history entry taken at or before ``t`` (the oldest one if ``t`` precedes all)."""
        hist = self._hist
        i = self._hi
        for _ in range(self._hn):
            e = hist[i]
            if e[0] <= t:
                return e
            i -= 1  # negative indices wrap to the end of the ring
        self._n["history_underrun"] += 1
        return hist[(self._hi - self._hn + 1) % len(hist)]

    def _track_gyro_bias(self, t: float, dt: float, gx: float, gy: float) -> tuple[float, float]:
        """Update the flow-gyro bias and return the bias-corrected gyro integrals (rad)."""
        p = self.params
        if self._on_ground or self._bias_ref == "highpass":
            rx = ry = 0.0  # at rest (or assumed so on average): the gyro mean is its bias
        elif self._bias_ref == "attitude":
            e_end = self._at(t)
            t_start = t - dt
            prev = self._flow_prev_end
            if prev is not None and abs(t_start - prev[0]) <= _CONTIGUOUS_TOL_S:
                # contiguous with the previous sample: reuse its end entry so the attitude noise
                # telescopes exactly (a float-rounded t - dt could pick the IMU sample before)
                e_start = prev[1]
            else:
                e_start = self._at(t_start)
            self._flow_prev_end = (t, e_end)
            e_mid = self._at(t - 0.5 * dt)
            d_roll = e_end[1] - e_start[1]
            d_pitch = e_end[2] - e_start[2]
            d_yaw = wrap_pi(e_end[3] - e_start[3])
            r_m, p_m = e_mid[1], e_mid[2]
            # Euler increments -> body-rate integrals (p = roll' - yaw' sin(pitch),
            # q = pitch' cos(roll) + yaw' sin(roll) cos(pitch)); consecutive samples share their
            # end points, so the attitude noise telescopes out of the filtered mean
            rx = d_roll - d_yaw * _sin(p_m)
            ry = d_pitch * _cos(r_m) + d_yaw * _sin(r_m) * _cos(p_m)
        else:
            e_mid = self._at(t - 0.5 * dt)
            rx, ry = e_mid[4] * dt, e_mid[5] * dt
        # A running mean until the filter's memory is full, then exponential forgetting: the
        # bias is known after the first second on the ground instead of after several tau. Not
        # for "highpass" in flight, whose zero-mean-rate assumption only holds over long spans.
        alpha = dt / p.flow_gyro_bias_tau_s
        if self._on_ground or self._bias_ref != "highpass":
            self._gb_n += 1
            if alpha < 1.0 / self._gb_n:
                alpha = 1.0 / self._gb_n
        elif alpha > 1.0:
            alpha = 1.0
        inv_dt = 1.0 / dt
        self._gbx += alpha * ((gx - rx) * inv_dt - self._gbx)
        self._gby += alpha * ((gy - ry) * inv_dt - self._gby)
        return gx - self._gbx * dt, gy - self._gby * dt

    def _height(self) -> float:
        return -(self._kz[0] if self._fused else self._z)

    def _clamp_height(self, h_max: float) -> None:
        """Paper: bring the thrust model's height down to ``h_max`` and stop its climb."""
        self._z = -h_max
        if self._vz < 0.0:
            self._vz = 0.0

    def _set_ground_state(self) -> None:
        """On the ground: z = 0, at rest; x, y where they are."""
        self._z = 0.0
        self._vx = self._vy = self._vz = 0.0
        kz = self._kz
        kz[0] = 0.0
        kz[3] = _GROUND_VAR
        kz[4] = kz[5] = 0.0
        for k in (self._kx, self._ky, kz):
            k[1] = 0.0
            k[4] = k[7] = 0.0
            k[6] = _GROUND_VAR
            k[8] = _GROUND_BIAS_VAR_M2_S4

    def _ground_step(self, an: float, ae: float, ad: float, dt: float) -> None:
        """Fused, on the ground: the measured NED acceleration is the bias; z and v are zero."""
        alpha = dt / self.params.ground_bias_tau_s
        if alpha > 1.0:
            alpha = 1.0
        kx, ky, kz = self._kx, self._ky, self._kz
        kx[2] += alpha * (an - kx[2])
        ky[2] += alpha * (ae - ky[2])
        kz[2] += alpha * (ad - kz[2])
        kx[1] = ky[1] = kz[1] = 0.0
        kz[0] = 0.0

    def _floor(self, z: float, vz: float, az: float, dt: float) -> tuple[float, float]:
        """The floor at z = 0 (NED): the vertical state may not sink through it.

        Touching it while descending latches a contact: a landing estimate that arrives a little early would
        otherwise be lifted off again by the deceleration the real vehicle is still doing. The
        contact releases once the vertical acceleration since touching adds up to a climb of
        ``_LIFTOFF_SPEED_M_S`` (a real lift-off), on a valid sonar reading or on the runtime's
        ground/take-off calls.
        """
        if not self._floor_contact:
            if vz > _TOUCHDOWN_SPEED_M_S:
                self._floor_contact = True
                self._floor_vz = 0.0
                return 0.0, 0.0
            # grazing (noise at take-off): just hold it on the floor
            return 0.0, vz if vz < 0.0 else 0.0
        self._floor_vz += az * dt
        if self._floor_vz > 0.0:
            self._floor_vz = 0.0
        if self._floor_vz < -_LIFTOFF_SPEED_M_S:
            self._floor_contact = False
            return z if z < 0.0 else 0.0, self._floor_vz
        return 0.0, 0.0

    def _health(self, t: float) -> tuple[bool, str]:
        p = self.params
        if self._t_imu is None:
            return False, REASON_NO_IMU
        if t - self._t_imu > p.imu_timeout_s:
            return False, REASON_IMU_STALE
        if self._on_ground:
            return True, ""
        if self._dz_active and self._height() < self._dz_top_m:
            if t - self._t_dz_start > p.dead_zone_max_s:
                return False, REASON_DEAD_ZONE_TIMEOUT
        elif self._t_range_ok is None or not self._height_known:
            return False, REASON_NO_HEIGHT
        elif t - self._t_range_ok > p.range_timeout_s:
            return False, REASON_RANGE_LOST
        if self._t_flow_ok is None or t - self._t_flow_ok > p.flow_timeout_s:
            return False, REASON_FLOW_LOW_QUALITY if self._flow_reject_quality else REASON_FLOW_LOST
        return True, ""

    # ------------------------------------------------------------------ internals: integrity

    def _trip(self, t: float, name: str, detail: str) -> None:
        """Latch the first failed monitor (until the vehicle is on the ground) and record it."""
        if self._integrity:
            return
        self._integrity = name
        self._n["integrity_trips"] += 1
        self._events.append((t, EVENT_INTEGRITY, f"{name}: {detail}"))

    def _note_reset(self, t: float, what: str, detail: str) -> None:
        """Record a reset; too many within the window is the lockout monitor."""
        p = self.params
        self._events.append((t, EVENT_RESET, f"{what}: {detail}"))
        rs = self._reset_times
        rs.append(t)
        while rs and t - rs[0] > p.integrity_reset_window_s:
            rs.popleft()
        self._peak_at("lockout", len(rs) / p.integrity_max_resets)
        if len(rs) >= p.integrity_max_resets:
            self._trip(t, "lockout", f"{len(rs)} resets in {p.integrity_reset_window_s:.0f} s (last: {what})")

    def _peak_at(self, name: str, ratio: float) -> None:
        if ratio > self._peak[name]:
            self._peak[name] = ratio

    def _monitors_reset(self, t: float) -> None:
        """Take-off: the monitors start from rest, at the take-off time."""
        self._nis_range.clear()
        self._nis_flow.clear()
        self._t_range_fused = t
        self._range_rej.clear()
        self._kin_v = [0.0, 0.0, 0.0]
        self._kin_acc_ok = False
        self._flow_v = [0.0, 0.0]
        self._flow_r = [0.0, 0.0]
        self._t_flow_mon = None
        self._st_ok = False
        self._st_res.clear()
        self._peak = dict.fromkeys(INTEGRITY_REASONS, 0.0)

    def _nis_add(self, t: float, win: deque[float], q: float, sensor: str) -> None:
        """innovation: the window's mean without its largest entry must stay below the limit."""
        p = self.params
        cap = p.integrity_nis_cap
        win.append(q if q < cap else cap)
        if len(win) == win.maxlen:
            mean = (sum(win) - max(win)) / (len(win) - 1)
            ratio = mean / p.integrity_nis_max
            peak = self._peak
            if ratio > peak["innovation"]:  # self._peak_at("innovation", ratio)
                peak["innovation"] = ratio
            if mean > p.integrity_nis_max:
                self._trip(t, "innovation", f"{sensor} mean normalised innovation {mean:.1f} over "
                           f"{len(win)} samples (limit {p.integrity_nis_max:g})")

    def _est_vel(self) -> tuple[float, float, float]:
        if self._fused:
            return self._kx[1], self._ky[1], self._kz[1]
        return self._vx, self._vy, self._vz

    def _thrust_fresh(self, t: float) -> bool:
        tt = self._t_thrust
        return tt is not None and self._mass_kg > 0.0 and t - tt <= self.params.integrity_thrust_stale_s

    def _monitor_imu(self, t: float, dt: float, a_n: float, a_e: float, a_d: float,
                     r13: float, r23: float, r33: float) -> None:
        """Per IMU step in the air: kinematics, the IMU side of flow_vs_imu and sonar_vs_thrust,
        and (decimated) variance_growth. ``a_*`` is the bias-corrected NED acceleration."""
        p = self.params
        peak = self._peak
        fused = self._fused
        # (self._est_vel() and self._height(), inline: this runs on every IMU sample)
        if fused:
            kz = self._kz
            vx, vy, vz = self._kx[1], self._ky[1], kz[1]
        else:
            vx, vy, vz = self._vx, self._vy, self._vz
        # in the dead zone and for a while after it (paper's open-loop thrust model and the lag of
        # its sonar derivative catching up) the vertical velocity is not compared
        in_dz = (self._dz_active and -(self._kz[0] if fused else self._z) < self._dz_top_m) or (
            t - self._t_dz_exit < _DZ_EXIT_GRACE_S
        )
        # kinematics (1): the estimate's velocity against the IMU-propagated one
        kv = self._kin_v
        c = dt / p.integrity_kin_tau_s
        kv[0] += a_n * dt + c * (vx - kv[0])
        kv[1] += a_e * dt + c * (vy - kv[1])
        if in_dz:
            kv[2] = vz  # paper's dead-zone thrust model is open loop by design
        else:
            kv[2] += a_d * dt + c * (vz - kv[2])
        dvx, dvy, dvz = vx - kv[0], vy - kv[1], vz - kv[2]
        lim = p.integrity_kin_vel_m_s
        ratio = _sqrt(max(dvx * dvx + dvy * dvy, dvz * dvz)) / lim
        if ratio > peak["kinematics"]:
            peak["kinematics"] = ratio
        if dvx * dvx + dvy * dvy > lim * lim or dvz * dvz > lim * lim:
            self._trip(t, "kinematics", f"estimated velocity ({vx:+.2f}, {vy:+.2f}, {vz:+.2f}) m/s left the "
                       f"IMU's by ({dvx:+.2f}, {dvy:+.2f}, {dvz:+.2f}) m/s (limit {lim:g})")
            return
        vmax = p.integrity_kin_max_speed_m_s
        if vx * vx + vy * vy > vmax * vmax or abs(vz) > p.integrity_kin_max_vz_m_s:
            self._trip(t, "kinematics", f"estimated velocity ({vx:+.2f}, {vy:+.2f}, {vz:+.2f}) m/s beyond "
                       f"{vmax:g} m/s horizontal / {p.integrity_kin_max_vz_m_s:g} m/s vertical")
            return
        # flow_vs_imu, IMU side
        fv = self._flow_v
        fv[0] += a_n * dt
        fv[1] += a_e * dt
        tt = self._t_thrust
        if tt is not None and self._mass_kg > 0.0 and t - tt <= p.integrity_thrust_stale_s:  # _thrust_fresh
            f = self._thrust_n * self._thrust_scale / self._mass_kg
            # kinematics (2): horizontal acceleration against thrust at the measured tilt
            vl, al = self._kin_vlp, self._kin_alp
            if not self._kin_acc_ok:
                vl[0], vl[1] = vx, vy
                al[0] = al[1] = 0.0
                self._kin_acc_ok = True
            else:
                c2 = dt / _KIN_ACC_TAU_S
                vl[0] += c2 * (vx - vl[0])
                vl[1] += c2 * (vy - vl[1])
                al[0] += c2 * (-f * r13 - al[0])
                al[1] += c2 * (-f * r23 - al[1])
                ex = (vx - vl[0]) / _KIN_ACC_TAU_S - al[0]
                ey = (vy - vl[1]) / _KIN_ACC_TAU_S - al[1]
                alim = p.integrity_kin_acc_m_s2
                ratio = _sqrt(ex * ex + ey * ey) / alim
                if ratio > peak["kinematics"]:
                    peak["kinematics"] = ratio
                if ex * ex + ey * ey > alim * alim:
                    self._trip(t, "kinematics", f"estimated acceleration differs by ({ex:+.1f}, {ey:+.1f}) "
                               f"m/s^2 from what thrust and tilt produce (limit {alim:g})")
                    return
            # sonar_vs_thrust, thrust side
            a_thr_d = p.g_m_s2 - f * r33
            self._st_dab += (dt / _KIN_ACC_TAU_S) * (a_d - a_thr_d - self._st_dab)
            if self._st_ok:
                self._st_v += (a_thr_d + self._st_b) * dt
                self._st_z += self._st_v * dt
        else:
            self._kin_acc_ok = False
            self._st_ok = False
        # variance_growth
        self._var_k += 1
        if self._var_k >= _VAR_CHECK_EVERY:
            self._var_k = 0
            if fused:
                kx, ky, kz = self._kx, self._ky, self._kz
                sxy = _sqrt(max(kx[3], ky[3], 0.0))
                svxy = _sqrt(max(kx[6], ky[6], 0.0))
                sz = _sqrt(max(kz[3], 0.0))
            else:
                (sx, sy, sz), (svx, svy, _) = self._paper_std(t)
                sxy, svxy = max(sx, sy), max(svx, svy)
            self._peak_at("variance_growth", max(
                sxy / p.integrity_max_pos_std_m, svxy / p.integrity_max_vel_std_m_s,
                0.0 if in_dz else sz / p.integrity_max_z_std_m,
            ))
            if sxy > p.integrity_max_pos_std_m:
                self._trip(t, "variance_growth", f"horizontal position 1-sigma {sxy:.2f} m "
                           f"(limit {p.integrity_max_pos_std_m:g})")
            elif svxy > p.integrity_max_vel_std_m_s:
                self._trip(t, "variance_growth", f"horizontal velocity 1-sigma {svxy:.2f} m/s "
                           f"(limit {p.integrity_max_vel_std_m_s:g})")
            elif not in_dz and sz > p.integrity_max_z_std_m:
                self._trip(t, "variance_growth",
                           f"height 1-sigma {sz:.2f} m (limit {p.integrity_max_z_std_m:g})")

    def _monitor_flow(self, t: float, dt: float, vm_n: float, vm_e: float) -> None:
        """flow_vs_imu: a flow velocity (NED) against the IMU-propagated one."""
        p = self.params
        fv, fr = self._flow_v, self._flow_r
        t_prev = self._t_flow_mon
        self._t_flow_mon = t
        if t_prev is None or t - t_prev > p.flow_timeout_s:
            # (re)start after a gap: nothing to compare yet
            fv[0], fv[1] = vm_n, vm_e
            fr[0] = fr[1] = 0.0
            return
        rx, ry = vm_n - fv[0], vm_e - fv[1]
        c = dt / p.integrity_flow_tau_s
        if c > 1.0:
            c = 1.0
        fv[0] += c * rx
        fv[1] += c * ry
        cl = dt / _FLOW_RES_TAU_S
        if cl > 1.0:
            cl = 1.0
        fr[0] += cl * (rx - fr[0])
        fr[1] += cl * (ry - fr[1])
        lim = p.integrity_flow_vel_m_s
        ratio = _sqrt(fr[0] * fr[0] + fr[1] * fr[1]) / lim
        peak = self._peak
        if ratio > peak["flow_vs_imu"]:  # self._peak_at("flow_vs_imu", ratio)
            peak["flow_vs_imu"] = ratio
        if fr[0] * fr[0] + fr[1] * fr[1] > lim * lim:
            self._trip(t, "flow_vs_imu", f"flow velocity ({vm_n:+.2f}, {vm_e:+.2f}) m/s differs by "
                       f"({fr[0]:+.2f}, {fr[1]:+.2f}) m/s from the IMU's (limit {lim:g})")

    def _monitor_sonar(self, t: float, h: float) -> None:
        """sonar_vs_thrust: a valid sonar height against the thrust-model tracker."""
        p = self.params
        t_prev = self._t_st
        self._t_st = t
        if not self._thrust_fresh(t) or self._on_ground:
            self._st_ok = False
            return
        if not self._st_ok or t_prev is None or t - t_prev > p.range_timeout_s:
            self._st_z = -h
            self._st_v = self._kz[1]  # the IMU-and-sonar vertical velocity (paper: its shadow filter)
            self._st_b = self._st_dab  # the offset the IMU sees now, so the start is no step
            self._st_res.clear()
            self._st_ok = True
            return
        res = self._st_res
        res.append(-h - self._st_z)
        med = sorted(res)[len(res) // 2]  # robust to one spike
        span = t - t_prev
        # third-order tracker, triple pole at w: the acceleration-offset state absorbs a steady
        # thrust-model error (mass, battery, the learnt scale not yet settled), so the residual
        # shows only what changes faster than about 2 / w
        w = p.integrity_sonar_bw_rad_s
        self._st_z += 3.0 * w * span * med
        self._st_v += 3.0 * w * w * span * med
        self._st_b += w * w * w * span * med
        if len(res) == res.maxlen:
            self._peak_at("sonar_vs_thrust", abs(med) / p.integrity_sonar_m)
        if len(res) == res.maxlen and abs(med) > p.integrity_sonar_m:
            self._trip(t, "sonar_vs_thrust", f"sonar height {h:.2f} m is {-med:+.2f} m from what the "
                       f"commanded thrust predicts (limit {p.integrity_sonar_m:g})")

    # ------------------------------------------------------------------ internals: fused

    def _fused_flow(self, t: float, e: tuple[float, ...], cr: float, sr: float, cp: float, sp: float,
                    yaw: float, vbx: float, vby: float, sig_v: float, h: float, recovering: bool) -> bool:
        kx, ky = self._kx, self._ky
        if recovering:
            # Flow is back after a gap: the dead-reckoned position has become strongly correlated
            # with the (now badly known) velocity, and the first update would move it by the
            # velocity innovation times that correlation, a jump the position loop would fly.
            # Position is not observable from flow anyway: let it continue from where it is.
            for k in (kx, ky):
                k[4] = k[5] = 0.0
        vxh = e[6] + self._cvx
        vyh = e[7] + self._cvy
        vzh = e[8] + self._cvz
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
        self._flow_meas = (vxm, vym)
        sx = kx[6] + r_meas
        sy_ = ky[6] + r_meas
        if not recovering and not self._integrity:
            self._nis_add(t, self._nis_flow, 0.5 * (nux * nux / sx + nuy * nuy / sy_), "flow")
        g2 = self._flow_gate2
        if nux * nux > g2 * sx or nuy * nuy > g2 * sy_:
            self._n["flow_innovation_rejected"] += 1
            self._flow_consec_gated += 1
            if self._flow_consec_gated < self.params.flow_reset_count:
                return False
            # the filter has lost the velocity (e.g. a long dead-reckoning gap): take flow's
            self._n["flow_resets"] += 1
            self._flow_consec_gated = 0
            for k, nu in ((kx, nux), (ky, nuy)):
                k[1] += nu
                k[6] = r_meas
                k[4] = k[7] = 0.0
            self._cvx += nux
            self._cvy += nuy
            self._nis_flow.clear()
            kv = self._kin_v
            kv[0] += nux
            kv[1] += nuy
            self._note_reset(
                t, "velocity",
                f"to flow after {self.params.flow_reset_count} gated samples: "
                f"dv ({nux:+.2f}, {nuy:+.2f}) m/s",
            )
            return True
        self._flow_consec_gated = 0
        _, dvx = _kf_update_v(kx, nux, sx)
        _, dvy = _kf_update_v(ky, nuy, sy_)
        self._cvx += dvx
        self._cvy += dvy
        return True

    def _range_fuse(self, t: float, e: tuple[float, ...], h: float, r33: float) -> int:
        """Gate and fuse one valid sonar height into the vertical filter (both modes).

        In ``fused`` mode that filter is the estimate; in ``paper`` mode it is a shadow that
        only decides which readings the paper pipeline takes. Returns 0 (rejected), 1 (fused)
        or 2 (the height was reset to the readings: consistent outliers or a fusion timeout).
        """
        p = self.params
        kz = self._kz
        zh = e[9] + self._cz
        zm = -h
        nu = zm - zh
        sig = p.range_noise_m * r33
        r_meas = sig * sig
        s = kz[3] + r_meas
        gate2 = self._range_gate2 * s
        if self._dz_active:
            # leaving the dead zone: the accelerometer-only height may be a few cm off, and a
            # valid reading just above the minimum is what leaving it looks like
            gate2 = max(gate2, p.dead_zone_exit_gate_m * p.dead_zone_exit_gate_m)
            if h <= p.range_min_m + p.dead_zone_exit_gate_m and nu * nu > gate2:
                gate2 = nu * nu
        nis = nu * nu / s
        if nu * nu > gate2:
            rej = self._range_rej
            rej.append((t, nu))
            if len(rej) > _RESET_MIN_READINGS:
                del rej[0]
            why = ""
            if self._range_outlier(nu, _sqrt(gate2)):
                why = f"{p.range_reset_count} consistent outliers"
            elif (
                len(rej) >= _RESET_MIN_READINGS and self._t_range_fused is not None
                and t - self._t_range_fused > p.range_fusion_timeout_s
            ):
                # EKF2-style fusion timeout: the gate has locked the sensor out; take it back
                self._n["range_timeout_resets"] += 1
                self._range_consec_out = 0
                why = f"no reading fused for {t - self._t_range_fused:.2f} s"
            if not why:
                if not self._dz_active and not self._integrity:
                    self._nis_add(t, self._nis_range, nis, "sonar")
                return 0
            self._reset_height(t, r_meas, why)  # (clears the window: the step is not an innovation)
            return 2
        if not self._dz_active and not self._integrity:
            self._nis_add(t, self._nis_range, nis, "sonar")
        self._range_consec_out = 0
        self._range_rej.clear()
        self._t_range_fused = t
        dp, dv = _kf_update_p(kz, nu, s)
        self._cz += dp
        self._cvz += dv
        if kz[0] > 0.0:
            kz[0] = 0.0
        return 1

    def _reset_height(self, t: float, r_meas: float, why: str) -> None:
        """Reset the height to the recent rejected readings: their median innovation, and their
        trend as a velocity correction, with inflated variance (EKF2 resetHeightToLastKnown)."""
        kz = self._kz
        rej = self._range_rej
        nus = sorted(nu for _, nu in rej)
        off = nus[len(nus) // 2]
        dv = 0.0
        if len(rej) >= 2 and rej[-1][0] - rej[0][0] >= 0.15:
            dv = (rej[-1][1] - rej[0][1]) / (rej[-1][0] - rej[0][0])
        kz[0] += off
        self._cz += off
        kz[1] += dv
        self._cvz += dv
        kz[3] = r_meas + (0.1 * off) ** 2
        kz[6] += _RESET_VEL_VAR + dv * dv
        kz[4] = kz[5] = kz[7] = 0.0
        if kz[0] > 0.0:
            kz[0] = 0.0
        self._kin_v[2] += dv
        self._nis_range.clear()
        self._range_rej.clear()
        self._t_range_fused = t
        self._note_reset(t, "height", f"{why}: dz {-off:+.3f} m up, dvz {dv:+.2f} m/s")

    def _range_outlier(self, nu: float, gate_m: float) -> bool:
        """Count an outlier; True when enough consecutive ones agree to re-initialise.

        Agreement is between their innovations (reading minus the filter at its time), so a
        real step is recognised while the vehicle climbs or descends through it.
        """
        n = self._n
        n["range_outliers"] += 1
        agree_m = max(gate_m, self.params.range_gate_m)
        if self._range_consec_out > 0 and abs(nu - self._range_out_nu) <= agree_m:
            self._range_consec_out += 1
        else:
            self._range_consec_out = 1
        self._range_out_nu = nu
        if self._range_consec_out >= self.params.range_reset_count:
            n["range_resets"] += 1
            self._range_consec_out = 0
            return True
        return False

    # ------------------------------------------------------------------ internals: paper

    def _paper_flow(self, yaw: float, vbx: float, vby: float, dt: float, sig_v: float) -> bool:
        cy, sy = _cos(yaw), _sin(yaw)
        vn = cy * vbx - sy * vby
        ve = sy * vbx + cy * vby
        self._flow_meas = (vn, ve)
        self._x += vn * dt
        self._y += ve * dt
        a = 1.0 - _exp(-self._w_vel * dt)
        self._vx += a * (vn - self._vx)
        self._vy += a * (ve - self._vy)
        self._var_xy += (sig_v * dt) ** 2
        self._paper_vel_std = sig_v * _sqrt(a / (2.0 - a))
        return True

    def _paper_range(self, t: float, h: float, reset: bool) -> None:
        """Paper: take a sonar height the shadow filter accepted; z_dot by filtered differentiation."""
        t_last = self._t_h_last
        if reset:
            # re-initialised to the readings: no derivative across the step; the shadow filter's
            # velocity (IMU and sonar) is the best start
            self._vz = self._kz[1]
        elif t_last is not None and not self._dz_active:
            span = t - t_last
            if 0.0 < span <= _PAPER_VZ_MAX_GAP_S:
                vz_raw = -(h - self._h_last) / span
                a = 1.0 - _exp(-self._w_vz * span)
                self._vz += a * (vz_raw - self._vz)
        self._h_last = h
        self._t_h_last = t
        self._z = -h

    def _paper_dead_zone_step(self, dt: float, roll: float, pitch: float) -> None:
        """Vertical model on the commanded thrust: z_ddot = g - k T cos(roll) cos(pitch) / m (NED).

        ``k`` is the learnt effective/commanded thrust ratio (1 until the first sonar-covered hover).
        """
        if self._mass_kg > 0.0:
            thrust = self._thrust_n * self._thrust_scale
            az = self.params.g_m_s2 - thrust * _cos(roll) * _cos(pitch) / self._mass_kg
        else:
            az = 0.0  # no thrust known yet: hold
        self._vz += az * dt
        self._z += self._vz * dt
        if self._floor_contact or self._z > 0.0:
            self._z, self._vz = self._floor(self._z, self._vz, az, dt)

    def _paper_std(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Paper mode's equivalent confidence (heuristic: it has no covariance)."""
        p = self.params
        var_xy = self._var_xy
        vel_std = self._paper_vel_std
        if self._t_flow_ok is not None and not self._on_ground:
            lost = t - self._t_flow_ok - _PAPER_FLOW_GRACE_S
            if lost > 0.0:
                var_xy += (_PAPER_LOST_VEL_STD_M_S * lost) ** 2
                vel_std = max(vel_std, _PAPER_LOST_VEL_STD_M_S)
        sxy = _sqrt(var_xy)
        sz = 0.0 if self._on_ground else p.range_noise_m
        svz = 0.0 if self._on_ground else self._paper_vz_std
        if not self._on_ground and self._t_range_ok is not None:
            age = t - self._t_range_ok
            if age > p.range_timeout_s:
                sz += _PAPER_LOST_VEL_STD_M_S * (age - p.range_timeout_s)
        return (sxy, sxy, sz), (vel_std, vel_std, svz)


def make_estimator(mode: str, **overrides: object) -> Estimator:
    """Build an :class:`Estimator` for ``mode`` ("paper" or "fused") with parameter overrides.

    Parameters
    ----------
    mode : str
        Estimator mode.
    **overrides
        Any :class:`EstimatorParams` field (units in the names); unknown names raise ConfigError.

    Returns
    -------
    Estimator
    """
    from dataclasses import fields

    from flightstack.core.errors import ConfigError

    known = {f.name for f in fields(EstimatorParams)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(f"unknown estimator parameter(s): {', '.join(unknown)}", "estimator")
    return Estimator(EstimatorParams(mode=mode, **overrides))  # type: ignore[arg-type]
