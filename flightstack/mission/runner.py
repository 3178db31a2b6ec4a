"""The mission runner: mission time in, reference and phase out (pure, clock-free).

``MissionRunner.step(now_s, est, thrust_n, hover_thrust_n)`` is called by the position loop
every tick with the mission time (0 when the take-off starts) and returns the reference
(position, velocity, acceleration, heading; NED) from the nominal trajectory
(``trajectory.py``), the phase (``takeoff`` -> ``mission`` -> ``land`` -> ``done``) and the
segment being flown.

Interruptions, each planned as a quintic blend so that the reference stays continuous in
position, velocity and acceleration when the blend starts from the reference:

- ``hold``: the reference comes smoothly to rest at the vehicle's current estimate (ahead of
  it by half the stopping distance when it moves) and the mission clock pauses. Call
  ``hold(now, est, manual=True)`` when the pilot takes over, so the mission waits for the
  hand-back (and the next re-plan starts from wherever the pilot leaves the vehicle).
- ``resume``: re-plans with a blend that ends on the mission trajectory at the point where it
  paused (or the nearest point the hold coasted to), matching its velocity and acceleration;
  the mission clock restarts when the blend ends, so no part of the mission is skipped. The
  blend starts from the current reference after an autonomous hold (the reference stays
  continuous) and from the estimate's position and velocity after a manual hold or when no
  hold was in force (bumpless: the controllers re-engage from the vehicle's state).
- ``land_now``: stop smoothly where the vehicle is, then descend as the mission's land
  segment would.

Landing: the reference descends through the sonar dead zone and below the take-off ground
(to ``LAND_REF_FLOOR_M``), so on contact the position loop's thrust falls. Touchdown is
declared when the reference is at the ground, the commanded thrust is below
``touchdown_thrust_frac`` of the hover thrust and ``|vz|`` is below ``TOUCHDOWN_MAX_VZ_M_S``,
all for ``touchdown_dwell_s`` (thrust and vertical speed, as PX4's land detector); the phase
then becomes ``done`` and the runtime disarms. If touchdown is never detected the phase stays
``land`` with the reference at its floor; the runtime's time limit ends such a flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.types import Reference, StateEstimate
from flightstack.mission import limits as L
from flightstack.mission.spec import LandSegment, MissionSpec
from flightstack.mission.trajectory import (
    MIN_JERK_PEAK_ACCEL,
    SMOOTH_PEAK_RATE,
    MovePiece,
    Piece,
    QuinticPiece,
    SCurve,
    State,
    YawMove,
    build_trajectory,
    ground_contact_time,
    rest_state,
    wrap_pi,
)

_NOMINAL = "nominal"
_HOLD = "hold"
_RESUME = "resume"
_LAND_NOW = "land_now"
_DONE = "done"

PHASES = ("takeoff", "mission", "land", "done")


@dataclass(frozen=True, slots=True)
class MissionStep:
    """One tick of the mission.

    ``ref``: the reference (NED); ``phase``: takeoff | mission | land | done; ``segment``:
    the segment label (``name`` or ``"<index>:<kind>"``, ``land_now`` after an abort);
    ``touchdown``: the landing was detected (from this tick on); ``holding``: a hold is in
    force (the mission clock is paused); ``mission_time_s``: the clock the segments run on
    (mission time less the pauses) [s].
    """

    ref: Reference
    phase: str
    segment: str
    touchdown: bool
    holding: bool = False
    mission_time_s: float = 0.0


def _to_ref(s: State) -> Reference:
    return Reference(
        x_m=s[0], y_m=s[1], z_m=s[2], vx_m_s=s[3], vy_m_s=s[4], vz_m_s=s[5],
        ax_m_s2=s[6], ay_m_s2=s[7], az_m_s2=s[8], yaw_rad=s[9], yaw_rate_rad_s=s[10],
    )  # fmt: skip


def _est_state(est: StateEstimate) -> State | None:
    s = (est.x_m, est.y_m, est.z_m, est.vx_m_s, est.vy_m_s, est.vz_m_s, 0.0, 0.0, 0.0,
         est.yaw_rad, est.rate_z_rad_s)  # fmt: skip
    return s if all(math.isfinite(v) for v in s) else None


def _speed(s: State) -> float:
    return math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5])


class MissionRunner:
    """Pure mission runner (see the module docstring).

    Parameters
    ----------
    spec : MissionSpec
        the validated mission (take-off relative positions)
    start_x_m, start_y_m : float
        the take-off point in the estimator's NED frame [m] (0, 0 after its take-off reset)
    start_yaw_rad : float
        heading at take-off [rad]
    """

    def __init__(self, spec: MissionSpec, start_x_m: float, start_y_m: float, start_yaw_rad: float) -> None:
        for n, v in (("start_x_m", start_x_m), ("start_y_m", start_y_m), ("start_yaw_rad", start_yaw_rad)):
            if not math.isfinite(v):
                raise ValueError(f"{n} must be finite, got {v!r}")
        self.spec = spec
        self.trajectory = build_trajectory(spec.segments, start_x_m, start_y_m, start_yaw_rad)
        land = spec.segments[-1]
        self._land: LandSegment = land if isinstance(land, LandSegment) else LandSegment()
        self._mode = _NOMINAL
        self._offset_s = 0.0  # trajectory time = now_s - offset while nominal
        self._tau_pause = 0.0
        self._coast_s = 0.0  # how far (trajectory time) a hold may have coasted past the pause
        self._blend: Piece | None = None
        self._blend_t0 = 0.0
        self._plan: list[tuple[float, Piece]] = []  # land-now: (start, piece), relative to _blend_t0
        self._plan_t0 = 0.0
        self._aborted = False  # land_now was requested (resume then means: land again)
        self._manual = False  # the hold in force is a pilot override (the reference is not flown)
        self._td_since: float | None = None
        self._final: State | None = None
        self._last_state: State = self.trajectory.sample(0.0)
        self._last_phase = "takeoff"
        self._last_label = self.trajectory.pieces[0].label

    # ------------------------------------------------------------------ queries
    def duration_s(self) -> float:
        """Nominal mission duration [s]: until touchdown is expected with no interruption
        (the landing reference reaching the ground plus the touchdown dwell)."""
        return ground_contact_time(self.trajectory) + self._land.touchdown_dwell_s

    @property
    def holding(self) -> bool:
        """A hold is in force."""
        return self._mode == _HOLD

    @property
    def done(self) -> bool:
        """Touchdown was detected."""
        return self._mode == _DONE

    # ------------------------------------------------------------------ evaluation
    def _paused_tp_phase(self) -> tuple[str, str]:
        tp = self.trajectory.piece_at(self._tau_pause)
        return tp.phase, tp.label

    def _evaluate(self, now_s: float) -> tuple[State, str, str]:
        """Reference state, phase and segment label at ``now_s`` in the current mode."""
        if (
            self._mode == _RESUME
            and self._blend is not None
            and now_s - self._blend_t0 >= self._blend.duration_s
        ):
            # blend complete: the mission clock restarts where it paused
            self._offset_s = self._blend_t0 + self._blend.duration_s - self._tau_pause
            self._mode = _NOMINAL
            self._blend = None
        if self._mode == _NOMINAL:
            tau = max(now_s - self._offset_s, 0.0)
            tp = self.trajectory.piece_at(tau)
            return tp.piece.at(tau - tp.t0_s), tp.phase, tp.label
        if self._mode in (_HOLD, _RESUME) and self._blend is not None:
            phase, label = ("land", "land_now") if self._aborted else self._paused_tp_phase()
            return self._blend.at(now_s - self._blend_t0), phase, label
        if self._mode == _LAND_NOW:
            t = now_s - self._plan_t0
            start, piece = self._plan[0]
            for st, pc in self._plan:
                if t >= st:
                    start, piece = st, pc
            return piece.at(t - start), "land", "land_now"
        final = self._final if self._final is not None else self._last_state
        return final, "done", self._last_label

    def _mission_time(self, now_s: float) -> float:
        if self._mode == _NOMINAL:
            return max(now_s - self._offset_s, 0.0)
        return self._tau_pause

    # ------------------------------------------------------------------ step
    def step(self, now_s: float, est: StateEstimate, thrust_n: float, hover_thrust_n: float) -> MissionStep:
        """Advance to mission time ``now_s``.

        Parameters
        ----------
        now_s : float
            mission time [s] (0 = take-off start)
        est : StateEstimate
            the estimate the controllers fly on (NED); its ``vz_m_s`` feeds touchdown detection
        thrust_n : float
            the collective thrust the position loop last commanded [N] (NaN: none)
        hover_thrust_n : float
            the nominal hover thrust, m g [N]

        Returns
        -------
        MissionStep
        """
        if self._mode == _DONE:
            return MissionStep(_to_ref(self._final or self._last_state), "done", self._last_label, True,
                               False, self._mission_time(now_s))  # fmt: skip
        state, phase, label = self._evaluate(now_s)
        if (
            phase == "land"
            and self._mode in (_NOMINAL, _LAND_NOW)
            and self._touchdown(now_s, state, est, thrust_n, hover_thrust_n)
        ):
            self._mode = _DONE
            self._final = (state[0], state[1], state[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, state[9], 0.0)
            self._last_state = self._final
            self._last_label = label
            return MissionStep(_to_ref(self._final), "done", label, True, False, self._mission_time(now_s))
        self._last_state, self._last_phase, self._last_label = state, phase, label
        return MissionStep(
            _to_ref(state), phase, label, False, self._mode == _HOLD, self._mission_time(now_s)
        )

    def _touchdown(self, now_s: float, s: State, est: StateEstimate, thrust_n: float, hover_n: float) -> bool:
        at_ground = s[2] >= -L.TOUCHDOWN_REF_HEIGHT_M
        low_thrust = math.isfinite(thrust_n) and thrust_n < self._land.touchdown_thrust_frac * hover_n
        still = math.isfinite(est.vz_m_s) and abs(est.vz_m_s) < L.TOUCHDOWN_MAX_VZ_M_S
        if at_ground and low_thrust and still:
            if self._td_since is None:
                self._td_since = now_s
            return now_s - self._td_since >= self._land.touchdown_dwell_s
        self._td_since = None
        return False

    # ------------------------------------------------------------------ interruptions
    def _start_state(self, now_s: float, est: StateEstimate, from_estimate: bool) -> State:
        ref_state, _, _ = self._evaluate(now_s)
        if from_estimate:
            s = _est_state(est)
            if s is not None:
                return s
        return ref_state

    def _stop_blend(self, s0: State, est: StateEstimate) -> QuinticPiece:
        """Quintic from ``s0`` to rest near the estimate (half the stopping distance ahead)."""
        T = max(L.HOLD_BLEND_MIN_S, 2.0 * _speed(s0) / L.HOLD_STOP_ACCEL_M_S2)
        e = _est_state(est) or s0
        half = 0.5 * T
        target = (e[0] + e[3] * half, e[1] + e[4] * half, min(e[2] + e[5] * half, 0.0))
        yaw1 = s0[9] + s0[10] * half
        return QuinticPiece(s0, rest_state(target, yaw1), T)

    def hold(self, now_s: float, est: StateEstimate, *, manual: bool = False,
             from_estimate: bool | None = None) -> bool:  # fmt: skip
        """Freeze the reference smoothly at the current estimate; pause the mission clock.

        Parameters
        ----------
        now_s : float
            mission time [s]
        est : StateEstimate
            current estimate (NED)
        manual : bool
            the pilot is flying (hold because of an override): the reference is not being
            flown, so the next ``resume`` or ``land_now`` re-plans from the estimate
        from_estimate : bool, optional
            start the stop from the estimate (default: only when ``manual``) instead of the
            current reference, which keeps the reference continuous

        Returns
        -------
        bool
            False when already holding or done (nothing changed; a ``manual`` flag is kept)
        """
        if self._mode == _HOLD:
            self._manual = self._manual or manual
            return False
        if self._mode == _DONE:
            return False
        s0 = self._start_state(now_s, est, manual if from_estimate is None else from_estimate)
        if self._mode == _NOMINAL:
            self._tau_pause = max(now_s - self._offset_s, 0.0)
        blend = self._stop_blend(s0, est)
        self._coast_s = blend.duration_s if self._mode == _NOMINAL else 0.0
        self._aborted = self._aborted or self._mode == _LAND_NOW
        self._blend, self._blend_t0 = blend, now_s
        self._mode = _HOLD
        self._manual = manual
        self._td_since = None
        return True

    def _auto_from_estimate(self) -> bool:
        """Where a re-plan starts when the caller does not say: the reference when it was being
        flown (an autonomous hold, a resume blend), the estimate when it was not (a manual
        hold, or a resume with no hold before it: autonomy was dropped without telling us)."""
        return self._manual or self._mode == _NOMINAL

    def resume(self, now_s: float, est: StateEstimate, *, from_estimate: bool | None = None) -> bool:
        """Re-plan with a blend back onto the mission; restart the mission clock after it.

        After a ``land_now`` this resumes the landing instead.

        Parameters
        ----------
        now_s : float
            mission time [s]
        est : StateEstimate
            current estimate (NED)
        from_estimate : bool, optional
            True: the blend starts from the estimate's position and velocity (bumpless after
            a manual flight, with the controllers engaged from the vehicle's state); False: from
            the current reference (continuous after an autonomous hold). Default: the estimate
            after ``hold(manual=True)`` or when not holding, else the reference.

        Returns
        -------
        bool
            False when done (nothing changed)
        """
        if self._mode == _DONE:
            return False
        use_est = self._auto_from_estimate() if from_estimate is None else from_estimate
        s0 = self._start_state(now_s, est, use_est)
        self._manual = False
        if self._aborted or self._mode == _LAND_NOW:
            return self._plan_land(now_s, s0, est)
        if self._mode == _NOMINAL:
            self._tau_pause = max(now_s - self._offset_s, 0.0)
            self._coast_s = 0.0
        self._tau_pause = self._nearest_tau(s0, self._tau_pause, self._coast_s)
        self._coast_s = 0.0
        s1 = self.trajectory.sample(self._tau_pause)
        self._blend = self._resume_blend(s0, s1)
        self._blend_t0 = now_s
        self._mode = _RESUME
        self._td_since = None
        return True

    def _nearest_tau(self, s0: State, tau0: float, window_s: float) -> float:
        """The trajectory time in ``[tau0, tau0 + window]`` whose position is nearest ``s0``."""
        if window_s <= 0.0:
            return tau0
        best, best_d = tau0, math.inf
        n = 40
        for k in range(n + 1):
            tau = min(tau0 + window_s * k / n, self.trajectory.duration_s)
            s = self.trajectory.sample(tau)
            d = (s[0] - s0[0]) ** 2 + (s[1] - s0[1]) ** 2 + (s[2] - s0[2]) ** 2
            if d < best_d - 1e-12:
                best, best_d = tau, d
        return best

    @staticmethod
    def _resume_blend(s0: State, s1: State) -> QuinticPiece:
        dist = math.sqrt((s1[0] - s0[0]) ** 2 + (s1[1] - s0[1]) ** 2 + (s1[2] - s0[2]) ** 2)
        dv = math.sqrt((s1[3] - s0[3]) ** 2 + (s1[4] - s0[4]) ** 2 + (s1[5] - s0[5]) ** 2)
        dyaw = abs(wrap_pi(s1[9] - s0[9]))
        T = max(
            L.RESUME_BLEND_MIN_S,
            SMOOTH_PEAK_RATE * dist / L.RESUME_SPEED_M_S,
            math.sqrt(MIN_JERK_PEAK_ACCEL * dist / L.RESUME_ACCEL_M_S2),
            2.0 * dv / L.RESUME_ACCEL_M_S2,
            SMOOTH_PEAK_RATE * dyaw / L.MAX_YAW_RATE_RAD_S,
        )
        piece = QuinticPiece(s0, s1, T)
        while T < L.BLEND_MAX_S:
            vmax, amax = piece.peak()
            if (
                amax <= L.RESUME_MAX_ACCEL_M_S2
                and vmax <= max(L.RESUME_SPEED_M_S, _speed(s0), _speed(s1)) * 1.5
            ):
                break
            T *= 1.25
            piece = QuinticPiece(s0, s1, T)
        return piece

    def land_now(self, now_s: float, est: StateEstimate, *, from_estimate: bool | None = None) -> bool:
        """Abort to a landing: stop smoothly at the current position, then descend.

        Parameters
        ----------
        now_s : float
            mission time [s]
        est : StateEstimate
            current estimate (NED)
        from_estimate : bool, optional
            start from the estimate instead of the current reference (default: only after
            ``hold(manual=True)``)

        Returns
        -------
        bool
            False when done or already landing (nothing changed)
        """
        if self._mode in (_DONE, _LAND_NOW):
            return False
        if (
            self._mode == _NOMINAL
            and self.trajectory.piece_at(max(now_s - self._offset_s, 0.0)).phase == "land"
        ):
            return False  # the mission's own landing is under way
        use_est = self._manual if from_estimate is None else from_estimate
        self._manual = False
        return self._plan_land(now_s, self._start_state(now_s, est, use_est), est)

    def _plan_land(self, now_s: float, s0: State, est: StateEstimate) -> bool:
        stop = self._stop_blend(s0, est)
        e = stop.end()
        top = (e[0], e[1], e[2])
        floor = (e[0], e[1], L.LAND_REF_FLOOR_M)
        d = floor[2] - top[2]
        descent = MovePiece(top, floor, SCurve(d, self._land.descent_speed_m_s, self._land.accel_m_s2),
                            YawMove(e[9], None))  # fmt: skip
        self._plan = [(0.0, stop), (stop.duration_s, descent)]
        self._plan_t0 = now_s
        self._mode = _LAND_NOW
        self._aborted = True
        self._blend = None
        self._td_since = None
        return True
