"""The PX4FLOW estimator's shared half: inputs, outputs and the contract each pipeline fills in.

Pure code: every method takes the time (or a sample carrying the time it was taken); nothing
here reads a clock or does I/O. Called at sensor rate (IMU 100-1000 Hz, flow ~100 Hz, sonar
~10 Hz) so the per-call work is plain floats and small fixed-size arithmetic.

Flow and sonar conventions: :mod:`~flightstack.estimation.flow`.

Both pipelines
--------------
:class:`Estimator` takes every sample, rejects and counts low-quality, stale (older than the
newest IMU sample by more than ``*_stale_s``, or not newer than the last one of its kind),
non-finite, over-rate and over-tilt ones (:meth:`Estimator.stats`), keeps the attitude, the
IMU-rate history, the flow-gyro bias (:mod:`~flightstack.estimation.attitude`), the sonar-gated
vertical filter, the floor and the thrust model (:mod:`~flightstack.estimation.vertical`), the
integrity monitors (:mod:`~flightstack.estimation.integrity`) and the health
(:mod:`~flightstack.estimation.health`). The estimate carries ``healthy`` with a reason
(``REASON_*``) and 1-sigma confidences. The runtime says when the vehicle is on the ground
(z = 0 known, flow and sonar not needed) and re-zeros x, y explicitly with ``reset_xy``. The
floor at z = 0 bounds the vertical estimate; reaching it while descending latches a touchdown
until a real climb, a valid sonar reading or the runtime's call.

A pipeline (:class:`~flightstack.estimation.paper.PaperEstimator`,
:class:`~flightstack.estimation.fused.FusedEstimator`) is a subclass that says how the IMU
propagates its state in the air, what it does with a flow velocity and an accepted sonar
height, and what its estimate and confidences are (the abstract methods below).
"""

from __future__ import annotations

import math

from flightstack.core.errors import ConfigError
from flightstack.core.types import FlowSample, ImuSample, RangeSample, StateEstimate
from flightstack.estimation.attitude import FlowGyroBias, ImuHistory, ned_acceleration
from flightstack.estimation.flow import body_velocity, velocity_std
from flightstack.estimation.health import sensor_health
from flightstack.estimation.integrity import IntegrityMonitors
from flightstack.estimation.interface import REASON_INTEGRITY_PREFIX
from flightstack.estimation.kalman import initial_axes, kf_predict, set_ground
from flightstack.estimation.params import EstimatorParams
from flightstack.estimation.pipeline import PipelineContract
from flightstack.estimation.vertical import FloorContact, HeightFilter, ThrustModel

_isfinite = math.isfinite
_sin = math.sin
_cos = math.cos

# The thrust ratio is learnt only below this vertical speed.
_THRUST_SCALE_MAX_VZ_M_S = 0.1
# Vertical kinematics check suspended this long after leaving the sonar dead zone.
_DZ_EXIT_GRACE_S = 1.0

#: The counters of :meth:`Estimator.stats`: ``imu/flow/range_accepted``; ``rejected_low_quality``
#: (flow below min_flow_quality), ``rejected_stale`` (any kind; split in ``stale_imu/flow/range``),
#: ``rejected_nonfinite`` (any kind), ``rejected_flow_interval``, ``rejected_flow_rate`` (beyond
#: flow_max_rate_rad_s), ``rejected_tilt`` (flow or sonar beyond max_tilt_rad),
#: ``rejected_no_attitude`` (before the first IMU sample); ``flow_below_min_height`` (not used
#: near the floor, not a fault), ``flow_innovation_rejected`` and ``flow_resets`` (fused gate);
#: ``range_out_of_range`` (0, beyond max, or below min away from the floor), ``range_dead_zone``
#: (below-minimum readings while bridging), ``range_outliers`` and ``range_resets`` (gate,
#: consistent-outlier re-initialisations); ``dead_zone_entries``, ``imu_dt_clamped``,
#: ``history_underrun`` (a measurement older than the kept history), ``xy_resets``,
#: ``thrust_rejected``; ``range_timeout_resets`` (height reset by the sonar fusion timeout),
#: ``integrity_trips``.
COUNTERS = (
    "imu_accepted", "flow_accepted", "range_accepted",
    "rejected_low_quality", "rejected_stale", "rejected_nonfinite",
    "stale_imu", "stale_flow", "stale_range",
    "rejected_flow_interval", "rejected_flow_rate", "rejected_tilt", "rejected_no_attitude",
    "flow_below_min_height", "flow_innovation_rejected", "flow_resets",
    "range_out_of_range", "range_outliers", "range_resets", "range_dead_zone",
    "imu_dt_clamped", "history_underrun", "dead_zone_entries", "xy_resets", "thrust_rejected",
    "range_timeout_resets", "integrity_trips",
)


def _in_order(n: dict[str, int], t: float, t_last: float | None, t_imu: float | None, stale_s: float,
              stale_key: str) -> bool:
    """A flow or sonar sample taken at ``t`` is newer than the last one of its kind, at most
    ``stale_s`` older than the newest IMU sample, and there is an attitude to use it with;
    otherwise it is counted (``rejected_stale`` and ``stale_key``, or ``rejected_no_attitude``)."""
    if (t_last is not None and t <= t_last) or (t_imu is not None and t_imu - t > stale_s):
        n["rejected_stale"] += 1
        n[stale_key] += 1
        return False
    if t_imu is None:
        n["rejected_no_attitude"] += 1
        return False
    return True


class Estimator(PipelineContract):
    """PX4FLOW position estimator; ``Estimator(params)`` builds the pipeline ``params.mode`` names.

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
    landed) and :meth:`reset_xy` at take-off, and the commanded thrust with :meth:`on_thrust`.
    :meth:`estimate` is cheap and side-effect free.
    """

    #: the ``EstimatorParams.mode`` this pipeline implements
    MODE: str = ""

    def __new__(cls, params: EstimatorParams) -> Estimator:  # noqa: D102 - see the class docstring
        if cls is Estimator:
            from flightstack.estimation.estimator import PIPELINES

            cls = PIPELINES[params.mode]
        return super().__new__(cls)

    def __init__(self, params: EstimatorParams) -> None:
        p = params
        if p.mode != self.MODE:
            raise ConfigError(f"{type(self).__name__} implements {self.MODE!r}, got {p.mode!r}",
                              "estimator.mode")
        self.params = p
        self._cos_max_tilt = _cos(p.max_tilt_rad)
        self._qa = p.acc_noise_m_s2 * p.acc_noise_m_s2
        self._qb = p.acc_bias_noise_m_s3 * p.acc_bias_noise_m_s3
        self._gyro_from_imu = p.flow_gyro_source == "imu"
        self._track_bias = not self._gyro_from_imu and p.flow_gyro_bias_ref != "none"
        self._dz_top_m = p.range_min_m + p.dead_zone_margin_m
        self._imu_dt_max_s = p.imu_dt_max_s
        self._g_m_s2 = p.g_m_s2
        self._n: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        # attitude and IMU (attitude.py)
        self._hist = ImuHistory(p.history_len, self._n)
        self._gyro_bias = FlowGyroBias(p, self._hist)
        self._t_imu: float | None = None
        self._roll = self._pitch = self._yaw = 0.0
        self._wx = self._wy = self._wz = 0.0
        self._an_prev: tuple[float, float, float] | None = None
        # ground and dead zone
        self._on_ground = p.initially_on_ground
        self._dz_active = False
        self._t_dz_start = 0.0
        self._t_dz_exit = -math.inf
        self._height_known = p.initially_on_ground
        # flow and range bookkeeping
        self._t_flow_last: float | None = None  # last flow sample processed (ordering)
        self._t_flow_ok: float | None = None  # last time flow was good or not needed
        self._flow_reject_quality = False  # why the latest sample was rejected
        self._flow_quality = 0
        self._t_range_last: float | None = None
        self._t_range_ok: float | None = None
        self._range_m = math.nan
        # one Kalman axis per NED direction (kalman.py); paper keeps kz as its sonar gate and
        # kx, ky for the accelerometer bias learnt on the ground
        self._kx, self._ky, self._kz = initial_axes(p.acc_bias_init_m_s2, p.initially_on_ground)
        # vertical channel (vertical.py) and integrity (integrity.py)
        self._floor = FloorContact()
        self._thrust = ThrustModel(p.g_m_s2)
        self._mon = IntegrityMonitors(p, self._n, self._thrust, self._sigmas)
        self._vert = HeightFilter(p, self._kz, self._hist, self._n, self._mon)

    def _filters_to_ground(self) -> None:
        """On the ground: the Kalman axes at rest, z = 0; x, y where they are."""
        set_ground(self._kz, True)
        set_ground(self._kx, False)
        set_ground(self._ky, False)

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
        # NED acceleration from the specific force (both pipelines: fused predicts with it;
        # paper's shadow height filter gates the sonar with it; the integrity monitors use it)
        an, ae, ad, r13, r23, r33 = ned_acceleration(roll, pitch, yaw, fx, fy, fz, self._g_m_s2)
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
                kf_predict(kz, ad_u, dt, self._qa, self._qb)
                self._predict_air(dt, an_u, ae_u, ad_u, roll, pitch)
                if not self._mon.failed and self._height_known:
                    vx, vy, vz = self._velocity()
                    in_dz = (self._dz_active and self._height() < self._dz_top_m) or (
                        t - self._t_dz_exit < _DZ_EXIT_GRACE_S
                    )
                    self._mon.imu_step(t, dt, an_u - kx[2], ae_u - ky[2], ad_u - kz[2], r13, r23, r33,
                                       vx, vy, vz, in_dz)
        self._hist.push(t, roll, pitch, yaw, wx, wy, kx[1], ky[1], kz[1], kz[0])

    def on_flow(self, s: FlowSample) -> None:
        """Take one PX4FLOW sample (OPTICAL_FLOW_RAD conventions: :mod:`~flightstack.estimation.flow`).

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
        if not _in_order(n, t, self._t_flow_last, self._t_imu, p.flow_stale_s, "stale_flow"):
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
        h_now = self._height()
        in_dz = self._dz_active and h_now < self._dz_top_m
        needed = not self._on_ground and self._height_known and h_now >= p.flow_min_height_m
        if not needed or (in_dz and t - self._t_dz_start <= p.dead_zone_max_s):
            self._t_flow_ok = t
        interval_ok = p.flow_min_interval_s <= dt <= p.flow_max_interval_s
        if interval_ok and self._track_bias:
            # the camera's gyro is fine whatever the image quality: track its bias on every sample
            gx, gy = self._gyro_bias.track(t, dt, gx, gy, self._on_ground)
        if q < p.min_flow_quality:
            # checked before the interval: PX4FLOW sends dt = 0 with quality 0 (EKF2 special case)
            n["rejected_low_quality"] += 1
            self._flow_reject_quality = True
            self._flow_low_quality(dt)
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
        self._flow_in_air(t, dt, ix, iy, gx, gy, q)

    def _flow_in_air(self, t: float, dt: float, ix: float, iy: float, gx: float, gy: float, q: int) -> None:
        """A flow sample in the air with a usable interval: rate and tilt checks, the body
        velocity and its noise, the pipeline's update and the flow_vs_imu monitor."""
        n = self._n
        p = self.params
        e_mid = self._hist.at(t - 0.5 * dt)
        if self._gyro_from_imu:
            gx, gy = e_mid[4] * dt, e_mid[5] * dt
        if (ix * ix + iy * iy) > (p.flow_max_rate_rad_s * dt) ** 2:
            n["rejected_flow_rate"] += 1
            self._flow_reject_quality = False
            return
        r_m, p_m = e_mid[1], e_mid[2]
        cr, sr = _cos(r_m), _sin(r_m)
        cp, sp = _cos(p_m), _sin(p_m)
        r33 = cr * cp
        if r33 < self._cos_max_tilt:
            n["rejected_tilt"] += 1
            self._flow_reject_quality = False
            return
        # height at the middle of the integration interval
        h = self._flow_height(e_mid)
        if h < p.flow_min_height_m:
            h = p.flow_min_height_m
        d = h / r33
        inv_dt = 1.0 / dt
        vbx, vby = body_velocity(ix, iy, gx, gy, inv_dt, d)
        sig_v = velocity_std(p, q, inv_dt, d)
        ok, vm_n, vm_e = self._flow_update(t, dt, e_mid, cr, sr, cp, sp, vbx, vby, sig_v, h)
        if not self._mon.failed:
            self._mon.flow_step(t, dt, vm_n, vm_e)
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
        if not _in_order(n, t, self._t_range_last, self._t_imu, p.range_stale_s, "stale_range"):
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
        e = self._hist.at(t)
        if r < lo:
            if self._height_known and self._height() < self._dz_top_m:
                self._dead_zone_reading(t, lo)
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
        if not self._mon.failed:
            usable = self._thrust.fresh(t, p.integrity_thrust_stale_s) and not self._on_ground
            self._mon.sonar_step(t, h, usable, self._kz[1])
        res = self._vert.fuse(t, e, h, r33, self._dz_active)
        if res:
            self._range_taken(t, h, res == 2)
            if self._dz_active:
                self._t_dz_exit = t
            n["range_accepted"] += 1
            self._t_range_ok = t
            self._dz_active = False
            self._floor.release()
            self._height_known = True

    def _dead_zone_reading(self, t: float, lo: float) -> None:
        """The expected below-minimum reading near the floor (take-off, landing): bridged, not a fault."""
        n = self._n
        n["range_dead_zone"] += 1
        self._mon.sonar_gap()
        self._vert.clear_rejected()
        if not self._dz_active:
            self._dz_active = True
            self._t_dz_start = t
            n["dead_zone_entries"] += 1
            self._dead_zone_entered()
        if t - self._t_dz_start <= self.params.dead_zone_max_s:
            self._t_range_ok = t
        self._below_min_reading(lo)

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
        p = self.params
        t_ok = self._t_range_ok
        # the ratio is learnt only in the air, above the dead zone, with the sonar seeing the
        # vehicle near vertical rest (a climb or descent is where the thrust is not m g)
        sonar_hover = not (
            self._on_ground or self._dz_active or t_ok is None or t_s - t_ok > p.range_timeout_s
            or abs(self._velocity()[2]) > _THRUST_SCALE_MAX_VZ_M_S
        )
        self._thrust.command(t_s, thrust_n, mass_kg, sonar_hover, p.imu_dt_max_s, self._roll, self._pitch)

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
                self._filters_to_ground()
                self._ground_state()
            self._on_ground = True
            self._dz_active = False
            self._mon.on_ground()
        else:
            if self._on_ground:
                self._dz_active = True
                self._t_dz_start = t_s
                self._n["dead_zone_entries"] += 1
                self._filters_to_ground()
                self._ground_state()
                self._height_known = True
                self._take_off(t_s)
                self._vert.take_off(t_s)
                self._mon.take_off()
            self._on_ground = False
        self._floor.release()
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
        self._reset_xy()
        for k in (self._kx, self._ky):
            k[0] = 0.0
            k[3] = k[4] = k[5] = 0.0

    def _ground_step(self, an: float, ae: float, ad: float, dt: float) -> None:
        """On the ground: the measured NED acceleration is the accelerometer bias; z and v are zero."""
        alpha = dt / self.params.ground_bias_tau_s
        if alpha > 1.0:
            alpha = 1.0
        kx, ky, kz = self._kx, self._ky, self._kz
        kx[2] += alpha * (an - kx[2])
        ky[2] += alpha * (ae - ky[2])
        kz[2] += alpha * (ad - kz[2])
        kx[1] = ky[1] = kz[1] = 0.0
        kz[0] = 0.0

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
        healthy, reason = sensor_health(
            self.params, t_s, t_imu=self._t_imu, on_ground=self._on_ground,
            in_dead_zone=self._dz_active and self._height() < self._dz_top_m,
            t_dz_start=self._t_dz_start, t_range_ok=self._t_range_ok,
            height_known=self._height_known, t_flow_ok=self._t_flow_ok,
            flow_rejected_for_quality=self._flow_reject_quality,
        )
        integrity = self._mon.failed
        if integrity:
            healthy, reason = False, REASON_INTEGRITY_PREFIX + integrity
        x, y, z, vx, vy, vz, pos_std, vel_std = self._state(t_s)
        return StateEstimate(
            timestamp_s=t_s, x_m=x, y_m=y, z_m=z, vx_m_s=vx, vy_m_s=vy, vz_m_s=vz,
            roll_rad=self._roll, pitch_rad=self._pitch, yaw_rad=self._yaw,
            rate_x_rad_s=self._wx, rate_y_rad_s=self._wy, rate_z_rad_s=self._wz,
            healthy=healthy, reason=reason, pos_std_m=pos_std, vel_std_m_s=vel_std,
            flow_quality=self._flow_quality, range_m=self._range_m, integrity=integrity,
        )

    def take_events(self) -> list[tuple[float, str, str]]:
        """Events since the last call, oldest first, and clear them: ``(t_s, name, detail)``.

        ``name`` is ``"estimator_reset"`` (detail: which state, why, by how much) or
        ``"estimator_integrity"`` (detail: ``"<monitor>: <numbers>"``, monitor in
        :data:`INTEGRITY_REASONS`). ``t_s`` is the flight-clock time of the sample that caused it.
        """
        ev = self._mon.events
        self._mon.events = []
        return ev

    def integrity_peaks(self) -> dict[str, float]:
        """Per monitor, the largest value / limit reached since the last take-off (1.0 trips)."""
        return dict(self._mon.peak)

    @property
    def integrity(self) -> str:
        """The failed integrity monitor's name, or "" (see :data:`INTEGRITY_REASONS`)."""
        return self._mon.failed

    def stats(self) -> dict[str, int]:
        """Counters since construction (a fresh dict; the names and meanings: :data:`COUNTERS`)."""
        return dict(self._n)

    @property
    def flow_gyro_bias_rad_s(self) -> tuple[float, float]:
        """Current flow-gyro bias estimate (x, y), rad/s (zero when not tracked)."""
        return (self._gyro_bias.x_rad_s, self._gyro_bias.y_rad_s)

    @property
    def acc_bias_ned_m_s2(self) -> tuple[float, float, float]:
        """The accelerometer-bias estimate in NED, m/s^2 (paper: what was learnt on the ground)."""
        return (self._kx[2], self._ky[2], self._kz[2])
