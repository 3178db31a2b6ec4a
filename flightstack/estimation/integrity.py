"""Integrity monitors shared by both pipelines (docs/estimation.md; pure: time is passed in).

Each monitor compares the estimate with something it does not use, and the first to fail is
latched (:attr:`IntegrityMonitors.failed`, one of :data:`INTEGRITY_REASONS`) until the vehicle
is on the ground: ``innovation`` (windowed normalised innovations of the sonar and, fused, of
flow), ``flow_vs_imu`` (flow velocity against the IMU-propagated one), ``sonar_vs_thrust`` (sonar
height against a tracker driven by the commanded-thrust model), ``variance_growth`` (1-sigma
confidences beyond limits), ``kinematics`` (velocity against the IMU, acceleration against what
thrust and tilt produce, speed against what the vehicle can fly) and ``lockout`` (resets that do
not hold). Trips and resets are recorded as events.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from flightstack.estimation.interface import EVENT_INTEGRITY, EVENT_RESET, INTEGRITY_REASONS
from flightstack.estimation.params import EstimatorParams
from flightstack.estimation.vertical import ThrustModel

_sqrt = math.sqrt

# Low-pass of the flow-minus-IMU velocity residual (20 flow samples) and of the kinematics
# monitor's acceleration comparison (long enough to average 100 Hz flow noise).
_FLOW_RES_TAU_S = 0.2
_KIN_ACC_TAU_S = 0.5
# Variance monitor decimation (IMU samples per check).
_VAR_CHECK_EVERY = 10

#: ``sigmas(t) -> (horizontal position, horizontal velocity, height)`` 1-sigma, for variance_growth
Sigmas = Callable[[float], tuple[float, float, float]]


class IntegrityMonitors:
    """The monitors' state, their latch, their events and their peaks.

    Parameters
    ----------
    params : EstimatorParams
        The ``integrity_*`` limits.
    counters : dict
        The estimator's counters (``integrity_trips``).
    thrust : ThrustModel
        The commanded thrust the thrust-based monitors compare with.
    sigmas : callable
        The pipeline's 1-sigma confidences (:data:`Sigmas`), checked every tenth IMU step.
    """

    def __init__(self, params: EstimatorParams, counters: dict[str, int], thrust: ThrustModel,
                 sigmas: Sigmas) -> None:
        p = params
        self.params = p
        self._n = counters
        self._thrust = thrust
        self._sigmas = sigmas
        self.failed = ""  # the latched monitor's name, "" while all pass
        self.events: list[tuple[float, str, str]] = []
        self._reset_times: deque[float] = deque()
        self._nis_range: deque[float] = deque(maxlen=p.integrity_nis_window)
        # 4x: nine gated samples before a flow reset must not trip it on their own
        self._nis_flow: deque[float] = deque(maxlen=4 * p.integrity_nis_window)
        self._kin_v = [0.0, 0.0, 0.0]  # IMU-propagated velocity pulled to the estimate
        self._kin_vlp = [0.0, 0.0]  # low-passed estimated horizontal velocity
        self._kin_alp = [0.0, 0.0]  # low-passed thrust-and-tilt horizontal acceleration
        self._kin_acc_ok = False
        self._flow_v = [0.0, 0.0]  # IMU-propagated horizontal velocity pulled to flow
        self._flow_r = [0.0, 0.0]  # low-passed flow-minus-IMU residual
        self._t_flow_mon: float | None = None
        self._st_ok = False  # sonar_vs_thrust tracker initialised
        self._st_z = self._st_v = self._st_b = 0.0
        self._st_dab = 0.0  # low-passed IMU minus thrust-model vertical acceleration (tracker start)
        self._t_st: float | None = None
        self._st_res: deque[float] = deque(maxlen=3)
        self._var_k = 0
        # largest value / limit each monitor reached this flight (1 = its trip), for the margins
        self.peak: dict[str, float] = dict.fromkeys(INTEGRITY_REASONS, 0.0)

    # ------------------------------------------------------------------ flight phases

    def take_off(self) -> None:
        """The monitors start from rest at take-off."""
        self._nis_range.clear()
        self._nis_flow.clear()
        self._kin_v = [0.0, 0.0, 0.0]
        self._kin_acc_ok = False
        self._flow_v = [0.0, 0.0]
        self._flow_r = [0.0, 0.0]
        self._t_flow_mon = None
        self._st_ok = False
        self._st_res.clear()
        self.peak = dict.fromkeys(INTEGRITY_REASONS, 0.0)

    def on_ground(self) -> None:
        """A new flight starts with a clean slate (the events stay)."""
        self.failed = ""
        self._reset_times.clear()

    def sonar_gap(self) -> None:
        """A dead-zone reading: the sonar_vs_thrust tracker restarts on the next valid one."""
        self._st_ok = False

    # ------------------------------------------------------------------ latch, events

    def trip(self, t: float, name: str, detail: str) -> None:
        """Latch the first failed monitor (until the vehicle is on the ground) and record it."""
        if self.failed:
            return
        self.failed = name
        self._n["integrity_trips"] += 1
        self.events.append((t, EVENT_INTEGRITY, f"{name}: {detail}"))

    def note_reset(self, t: float, what: str, detail: str) -> None:
        """Record a reset; too many within the window is the lockout monitor."""
        p = self.params
        self.events.append((t, EVENT_RESET, f"{what}: {detail}"))
        rs = self._reset_times
        rs.append(t)
        while rs and t - rs[0] > p.integrity_reset_window_s:
            rs.popleft()
        self._peak_at("lockout", len(rs) / p.integrity_max_resets)
        if len(rs) >= p.integrity_max_resets:
            self.trip(t, "lockout", f"{len(rs)} resets in {p.integrity_reset_window_s:.0f} s (last: {what})")

    def on_height_reset(self, dvz: float) -> None:
        """The height was reset: the velocity reference follows, the sonar window restarts."""
        self._kin_v[2] += dvz
        self._nis_range.clear()

    def on_velocity_reset(self, dvx: float, dvy: float) -> None:
        """The horizontal velocity was reset to flow's: the reference follows, the window restarts."""
        self._nis_flow.clear()
        kv = self._kin_v
        kv[0] += dvx
        kv[1] += dvy

    def _peak_at(self, name: str, ratio: float) -> None:
        if ratio > self.peak[name]:
            self.peak[name] = ratio

    # ------------------------------------------------------------------ innovation

    def nis_sonar(self, t: float, q: float) -> None:
        self._nis_add(t, self._nis_range, q, "sonar")

    def nis_flow(self, t: float, q: float) -> None:
        self._nis_add(t, self._nis_flow, q, "flow")

    def _nis_add(self, t: float, win: deque[float], q: float, sensor: str) -> None:
        """innovation: the window's mean without its largest entry must stay below the limit."""
        p = self.params
        cap = p.integrity_nis_cap
        win.append(q if q < cap else cap)
        if len(win) == win.maxlen:
            mean = (sum(win) - max(win)) / (len(win) - 1)
            ratio = mean / p.integrity_nis_max
            peak = self.peak
            if ratio > peak["innovation"]:  # self._peak_at("innovation", ratio)
                peak["innovation"] = ratio
            if mean > p.integrity_nis_max:
                self.trip(t, "innovation", f"{sensor} mean normalised innovation {mean:.1f} over "
                          f"{len(win)} samples (limit {p.integrity_nis_max:g})")

    # ------------------------------------------------------------------ per IMU step

    def imu_step(self, t: float, dt: float, a_n: float, a_e: float, a_d: float,
                 r13: float, r23: float, r33: float, vx: float, vy: float, vz: float, in_dz: bool) -> None:
        """Per IMU step in the air: kinematics, the IMU side of flow_vs_imu and sonar_vs_thrust,
        and (decimated) variance_growth. ``a_*`` is the bias-corrected NED acceleration, ``v*``
        the estimated velocity; ``in_dz``: in the sonar dead zone or just out of it, where the
        vertical velocity is not compared (paper's open-loop thrust model and the lag of its
        sonar derivative catching up)."""
        p = self.params
        peak = self.peak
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
            self.trip(t, "kinematics", f"estimated velocity ({vx:+.2f}, {vy:+.2f}, {vz:+.2f}) m/s left the "
                      f"IMU's by ({dvx:+.2f}, {dvy:+.2f}, {dvz:+.2f}) m/s (limit {lim:g})")
            return
        vmax = p.integrity_kin_max_speed_m_s
        if vx * vx + vy * vy > vmax * vmax or abs(vz) > p.integrity_kin_max_vz_m_s:
            self.trip(t, "kinematics", f"estimated velocity ({vx:+.2f}, {vy:+.2f}, {vz:+.2f}) m/s beyond "
                      f"{vmax:g} m/s horizontal / {p.integrity_kin_max_vz_m_s:g} m/s vertical")
            return
        # flow_vs_imu, IMU side
        fv = self._flow_v
        fv[0] += a_n * dt
        fv[1] += a_e * dt
        th = self._thrust
        tt = th.t_s
        if tt is not None and th.mass_kg > 0.0 and t - tt <= p.integrity_thrust_stale_s:  # th.fresh
            f = th.thrust_n * th.scale / th.mass_kg
            if self._thrust_step(t, dt, f, r13, r23, r33, vx, vy, a_d):
                return
        else:
            self._kin_acc_ok = False
            self._st_ok = False
        # variance_growth
        self._var_k += 1
        if self._var_k >= _VAR_CHECK_EVERY:
            self._var_k = 0
            self._variance_check(t, in_dz)

    def _thrust_step(self, t: float, dt: float, f: float, r13: float, r23: float, r33: float,
                     vx: float, vy: float, a_d: float) -> bool:
        """kinematics (2) and the thrust side of sonar_vs_thrust, with the commanded specific
        thrust ``f`` (m/s^2); True when kinematics tripped."""
        p = self.params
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
            peak = self.peak
            if ratio > peak["kinematics"]:
                peak["kinematics"] = ratio
            if ex * ex + ey * ey > alim * alim:
                self.trip(t, "kinematics", f"estimated acceleration differs by ({ex:+.1f}, {ey:+.1f}) "
                          f"m/s^2 from what thrust and tilt produce (limit {alim:g})")
                return True
        # sonar_vs_thrust, thrust side
        a_thr_d = p.g_m_s2 - f * r33
        self._st_dab += (dt / _KIN_ACC_TAU_S) * (a_d - a_thr_d - self._st_dab)
        if self._st_ok:
            self._st_v += (a_thr_d + self._st_b) * dt
            self._st_z += self._st_v * dt
        return False

    def _variance_check(self, t: float, in_dz: bool) -> None:
        """variance_growth: the pipeline's 1-sigma confidences against their limits."""
        p = self.params
        sxy, svxy, sz = self._sigmas(t)
        self._peak_at("variance_growth", max(
            sxy / p.integrity_max_pos_std_m, svxy / p.integrity_max_vel_std_m_s,
            0.0 if in_dz else sz / p.integrity_max_z_std_m,
        ))
        if sxy > p.integrity_max_pos_std_m:
            self.trip(t, "variance_growth", f"horizontal position 1-sigma {sxy:.2f} m "
                      f"(limit {p.integrity_max_pos_std_m:g})")
        elif svxy > p.integrity_max_vel_std_m_s:
            self.trip(t, "variance_growth", f"horizontal velocity 1-sigma {svxy:.2f} m/s "
                      f"(limit {p.integrity_max_vel_std_m_s:g})")
        elif not in_dz and sz > p.integrity_max_z_std_m:
            self.trip(t, "variance_growth",
                      f"height 1-sigma {sz:.2f} m (limit {p.integrity_max_z_std_m:g})")

    # ------------------------------------------------------------------ per flow / sonar sample

    def flow_step(self, t: float, dt: float, vm_n: float, vm_e: float) -> None:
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
        peak = self.peak
        if ratio > peak["flow_vs_imu"]:  # self._peak_at("flow_vs_imu", ratio)
            peak["flow_vs_imu"] = ratio
        if fr[0] * fr[0] + fr[1] * fr[1] > lim * lim:
            self.trip(t, "flow_vs_imu", f"flow velocity ({vm_n:+.2f}, {vm_e:+.2f}) m/s differs by "
                      f"({fr[0]:+.2f}, {fr[1]:+.2f}) m/s from the IMU's (limit {lim:g})")

    def sonar_step(self, t: float, h: float, usable: bool, vz0: float) -> None:
        """sonar_vs_thrust: a valid sonar height against the thrust-model tracker.

        ``usable``: a fresh thrust is known and the vehicle is in the air; ``vz0``: the vertical
        velocity the tracker starts from (the IMU-and-sonar filter's; paper: its shadow filter).
        """
        p = self.params
        t_prev = self._t_st
        self._t_st = t
        if not usable:
            self._st_ok = False
            return
        if not self._st_ok or t_prev is None or t - t_prev > p.range_timeout_s:
            self._st_z = -h
            self._st_v = vz0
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
            self.trip(t, "sonar_vs_thrust", f"sonar height {h:.2f} m is {-med:+.2f} m from what the "
                      f"commanded thrust predicts (limit {p.integrity_sonar_m:g})")
