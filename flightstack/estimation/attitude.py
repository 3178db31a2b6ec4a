"""Attitude and IMU handling shared by both pipelines (pure: time is passed in).

- :func:`ned_acceleration`: the IMU's specific force (FRD) rotated into NED, plus gravity.
- :class:`ImuHistory`: an IMU-rate ring of attitude, body rates and the vertical/horizontal
  filter state, so a flow or sonar sample is compared with the state *at the time it was taken*.
  Corrections applied since an entry was written are carried by running sums (``cvx``, ``cvy``,
  ``cvz``, ``cz``): entries are stored minus the sums at that time, readers add the sums now, and
  the ring never has to be rewritten.
- :class:`FlowGyroBias`: the flow camera's gyro offset, tracked against the attitude increments
  (or the IMU rates, or its long-term mean).
"""

from __future__ import annotations

import math

from flightstack.core.rotation import wrap_pi
from flightstack.estimation.params import EstimatorParams

_sin = math.sin
_cos = math.cos
# Two flow samples whose intervals meet within this are contiguous (timestamp rounding).
CONTIGUOUS_TOL_S = 0.5e-3

#: history entry: (t, roll, pitch, yaw, wx, wy, vx - cvx, vy - cvy, vz - cvz, z - cz)
HistEntry = tuple[float, ...]


def ned_acceleration(
    roll: float, pitch: float, yaw: float, fx: float, fy: float, fz: float, g_m_s2: float
) -> tuple[float, float, float, float, float, float]:
    """NED acceleration from the body specific force: ``(a_n, a_e, a_d, r13, r23, r33)``.

    ``r13, r23, r33`` are the body-z column of the body-to-NED rotation (ZYX Euler angles), which
    the thrust-based integrity monitors reuse. At rest and level ``fz = -g`` gives ``a_d = 0``.
    """
    sr, cr = _sin(roll), _cos(roll)
    sp, cp = _sin(pitch), _cos(pitch)
    sy, cy = _sin(yaw), _cos(yaw)
    r13 = cr * sp * cy + sr * sy
    r23 = cr * sp * sy - sr * cy
    r33 = cr * cp
    an = cp * cy * fx + (sr * sp * cy - cr * sy) * fy + r13 * fz
    ae = cp * sy * fx + (sr * sp * sy + cr * cy) * fy + r23 * fz
    ad = -sp * fx + sr * cp * fy + r33 * fz + g_m_s2
    return an, ae, ad, r13, r23, r33


class ImuHistory:
    """IMU-rate ring of :data:`HistEntry` plus the running correction sums (module docstring).

    Parameters
    ----------
    length : int
        Entries kept (``EstimatorParams.history_len``).
    counters : dict
        The estimator's counters; a look-up older than the whole ring counts
        ``history_underrun``.
    """

    def __init__(self, length: int, counters: dict[str, int]) -> None:
        self.ring: list[HistEntry] = [(-math.inf,) + (0.0,) * 9] * length
        self.i = 0
        self.n = 0
        # running sums of the corrections applied since start
        self.cvx = self.cvy = self.cvz = self.cz = 0.0
        self._counters = counters

    def push(self, t: float, roll: float, pitch: float, yaw: float, wx: float, wy: float,
             vx: float, vy: float, vz: float, z: float) -> None:
        """Append the state after one IMU sample (velocities and height as estimated now)."""
        ring = self.ring
        i = self.i + 1
        if i == len(ring):
            i = 0
        self.i = i
        ring[i] = (t, roll, pitch, yaw, wx, wy, vx - self.cvx, vy - self.cvy, vz - self.cvz, z - self.cz)
        if self.n < len(ring):
            self.n += 1

    def at(self, t: float) -> HistEntry:
        """Newest entry taken at or before ``t`` (the oldest one if ``t`` precedes all)."""
        ring = self.ring
        i = self.i
        for _ in range(self.n):
            e = ring[i]
            if e[0] <= t:
                return e
            i -= 1  # negative indices wrap to the end of the ring
        self._counters["history_underrun"] += 1
        return ring[(self.i - self.n + 1) % len(ring)]


class FlowGyroBias:
    """The flow camera's gyro bias (x, y), rad/s, and the corrected gyro integrals.

    The reference (``EstimatorParams.flow_gyro_bias_ref``): ``"attitude"`` compares the camera
    gyro with the increments of the roll/pitch/yaw estimate (drift-free, right in any manoeuvre
    and with a biased IMU gyro); ``"imu_rate"`` with the IMU's body rates; ``"highpass"`` takes
    its long-term mean (PX4-Flow ``gyro.c`` offset elimination, the paper's camera). On the
    ground every reference is the long-term mean (the vehicle is at rest).
    """

    def __init__(self, params: EstimatorParams, history: ImuHistory) -> None:
        self._ref = params.flow_gyro_bias_ref
        self._tau_s = params.flow_gyro_bias_tau_s
        self._hist = history
        self.x_rad_s = 0.0
        self.y_rad_s = 0.0
        self._n = 0
        self._prev_end: tuple[float, HistEntry] | None = None

    def track(self, t: float, dt: float, gx: float, gy: float, on_ground: bool) -> tuple[float, float]:
        """Update the bias with one sample's gyro integrals (rad over ``dt`` ending at ``t``) and
        return them bias-corrected."""
        at = self._hist.at
        if on_ground or self._ref == "highpass":
            rx = ry = 0.0  # at rest (or assumed so on average): the gyro mean is its bias
        elif self._ref == "attitude":
            e_end = at(t)
            t_start = t - dt
            prev = self._prev_end
            if prev is not None and abs(t_start - prev[0]) <= CONTIGUOUS_TOL_S:
                # contiguous with the previous sample: reuse its end entry so the attitude noise
                # telescopes exactly (a float-rounded t - dt could pick the IMU sample before)
                e_start = prev[1]
            else:
                e_start = at(t_start)
            self._prev_end = (t, e_end)
            e_mid = at(t - 0.5 * dt)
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
            e_mid = at(t - 0.5 * dt)
            rx, ry = e_mid[4] * dt, e_mid[5] * dt
        # A running mean until the filter's memory is full, then exponential forgetting: the
        # bias is known after the first second on the ground instead of after several tau. Not
        # for "highpass" in flight, whose zero-mean-rate assumption only holds over long spans.
        alpha = dt / self._tau_s
        if on_ground or self._ref != "highpass":
            self._n += 1
            if alpha < 1.0 / self._n:
                alpha = 1.0 / self._n
        elif alpha > 1.0:
            alpha = 1.0
        inv_dt = 1.0 / dt
        self.x_rad_s += alpha * ((gx - rx) * inv_dt - self.x_rad_s)
        self.y_rad_s += alpha * ((gy - ry) * inv_dt - self.y_rad_s)
        return gx - self.x_rad_s * dt, gy - self.y_rad_s * dt
