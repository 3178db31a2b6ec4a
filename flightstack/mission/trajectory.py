"""Reference trajectories: position, velocity and acceleration, continuous across every join.

The paper's controllers need references that are "continuous differentiable and bounded up
to [their] second-order time derivative" (paper Sec 2 and eqs 24 ff.: the UDE position law
eq 47 feeds ``r_ddot`` forward and differentiates nothing itself). This module builds such a
reference from a mission's segments:

- every segment is a *piece* that supplies position, velocity and acceleration (NED) and a
  heading with its rate, all analytic (no numerical differentiation);
- straight moves (take-off, goto, waypoints, line, approach legs, land) follow an S-curve
  speed profile: the speed rises along a quintic smoothstep ``h(u) = 10u^3 - 15u^4 + 6u^5``
  to the cruise speed and falls the same way, so acceleration is continuous and peaks at the
  segment's ``accel_m_s2`` (``1.875 v / t_ramp``); a fixed-duration goto is a minimum-jerk
  quintic (Flash and Hogan 1985);
- circles and figure eights advance their curve angle on the same S-curve profile (the
  speed-up and slow-down are part of the laps), so they start and end at rest;
- every piece starts and ends at rest, so joins are continuous in position, velocity and
  acceleration (C2); where a segment starts elsewhere (a circle's entry point, a line's
  start) an approach leg is inserted; headings turn with minimum-jerk profiles;
- blends planned in flight (hold, resume, land now; see ``runner.py``) are quintic
  polynomials matching position, velocity and acceleration at both ends;
- two deliberate exceptions: a ``step`` segment's position jumps at its start (a step
  response: the reference is the target from the first tick, velocity and acceleration zero),
  and a ``turn`` turns the heading by a relative angle, taken as given (a full turn is 2 pi,
  not zero) at a cruise yaw rate with smoothstep ramps.

Positions are take-off relative inside a spec; ``build_trajectory`` adds the take-off point.
``z`` is NED (negative up). Pure code: plain floats on the per-tick path.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

from flightstack.core.rotation import wrap_pi
from flightstack.mission import limits as L
from flightstack.mission.spec import (
    CircleSegment,
    FigureEightSegment,
    GotoSegment,
    HoverSegment,
    LandSegment,
    LineSegment,
    Segment,
    StepSegment,
    TakeoffSegment,
    TurnSegment,
    WaypointsSegment,
    segment_label,
)

Vec3 = tuple[float, float, float]
# (x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate): NED m, m/s, m/s^2, rad, rad/s
State = tuple[float, float, float, float, float, float, float, float, float, float, float]

SMOOTH_PEAK_RATE = 1.875  # max of h'(u) = 30 u^2 (1-u)^2, at u = 1/2
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # max of h''(u) = 60 u (1-u)(1-2u): 5.7735
EPS_M = 1e-9


def _h(u: float) -> float:
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _dh(u: float) -> float:
    w = u * (1.0 - u)
    return 30.0 * w * w


def _ddh(u: float) -> float:
    return 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)


def _int_h(u: float) -> float:
    u2 = u * u
    return u2 * u2 * (2.5 + u * (-3.0 + u))


# ============================================================================ scalar profiles


class Profile(ABC):
    """Rest-to-rest progress ``s(t)`` from 0 to ``length`` over ``[0, duration_s]``."""

    __slots__ = ("length", "duration_s", "peak_speed", "peak_accel")

    def __init__(self, length: float, duration_s: float, peak_speed: float, peak_accel: float) -> None:
        self.length = length
        self.duration_s = duration_s
        self.peak_speed = peak_speed
        self.peak_accel = peak_accel

    @abstractmethod
    def at(self, t_s: float) -> tuple[float, float, float]:
        """``(s, s_dot, s_ddot)`` at local time ``t_s`` (held at the ends outside the range)."""


class SCurve(Profile):
    """Cruise at ``v_max`` with smoothstep speed ramps whose peak acceleration is ``a_max``.

    Ramp time ``t_a = 1.875 v / a_max`` covers ``v t_a / 2``; too short a distance for
    cruising lowers the peak speed to ``sqrt(length a_max / 1.875)``.
    """

    __slots__ = ("_v", "_ta", "_tc")

    def __init__(self, length: float, v_max: float, a_max: float) -> None:
        if length <= EPS_M:
            super().__init__(0.0, 0.0, 0.0, 0.0)
            self._v = self._ta = self._tc = 0.0
            return
        ta = SMOOTH_PEAK_RATE * v_max / a_max
        if v_max * ta >= length:
            v = math.sqrt(length * a_max / SMOOTH_PEAK_RATE)
            ta = SMOOTH_PEAK_RATE * v / a_max
            tc = 0.0
        else:
            v = v_max
            tc = (length - v * ta) / v
        self._v, self._ta, self._tc = v, ta, tc
        super().__init__(length, 2.0 * ta + tc, v, a_max)

    def at(self, t_s: float) -> tuple[float, float, float]:
        v, ta = self._v, self._ta
        if t_s <= 0.0 or ta == 0.0:
            return (0.0, 0.0, 0.0) if t_s <= 0.0 or self.length == 0.0 else (self.length, 0.0, 0.0)
        if t_s < ta:
            u = t_s / ta
            return v * ta * _int_h(u), v * _h(u), v / ta * _dh(u)
        t_dec = ta + self._tc
        if t_s < t_dec:
            return 0.5 * v * ta + v * (t_s - ta), v, 0.0
        if t_s >= self.duration_s:
            return self.length, 0.0, 0.0
        u = (self.duration_s - t_s) / ta
        return self.length - v * ta * _int_h(u), v * _h(u), -v / ta * _dh(u)


class MinJerk(Profile):
    """Minimum-jerk rest-to-rest move of ``length`` in ``duration_s``: ``s = length h(t/T)``."""

    __slots__ = ()

    def __init__(self, length: float, duration_s: float) -> None:
        if length <= EPS_M:
            super().__init__(0.0, duration_s, 0.0, 0.0)
            return
        super().__init__(
            length,
            duration_s,
            SMOOTH_PEAK_RATE * length / duration_s,
            MIN_JERK_PEAK_ACCEL * length / (duration_s * duration_s),
        )

    def at(self, t_s: float) -> tuple[float, float, float]:
        T = self.duration_s
        if self.length == 0.0 or t_s <= 0.0:
            return 0.0, 0.0, 0.0
        if t_s >= T:
            return self.length, 0.0, 0.0
        u = t_s / T
        return self.length * _h(u), self.length / T * _dh(u), self.length / (T * T) * _ddh(u)


def min_jerk_duration(length: float, v_max: float, a_max: float) -> float:
    """Shortest minimum-jerk duration for ``length`` within speed and acceleration limits."""
    if length <= EPS_M:
        return 0.0
    return max(SMOOTH_PEAK_RATE * length / v_max, math.sqrt(MIN_JERK_PEAK_ACCEL * length / a_max))


class YawMove:
    """Minimum-jerk heading change by ``delta_rad`` (shortest way) within the yaw rate and
    yaw acceleration limits."""

    __slots__ = ("yaw0", "delta", "duration_s")

    def __init__(self, yaw0_rad: float, yaw1_rad: float | None) -> None:
        self.yaw0 = yaw0_rad
        self.delta = 0.0 if yaw1_rad is None else wrap_pi(yaw1_rad - yaw0_rad)
        d = abs(self.delta)
        self.duration_s = max(SMOOTH_PEAK_RATE * d / L.MAX_YAW_RATE_RAD_S,
                              math.sqrt(MIN_JERK_PEAK_ACCEL * d / L.MAX_YAW_ACCEL_RAD_S2))  # fmt: skip

    @property
    def end_rad(self) -> float:
        return wrap_pi(self.yaw0 + self.delta)

    def at(self, t_s: float) -> tuple[float, float]:
        """``(yaw [-pi, pi), yaw_rate)`` at local time ``t_s``."""
        T = self.duration_s
        if T == 0.0 or t_s <= 0.0:
            return wrap_pi(self.yaw0), 0.0
        if t_s >= T:
            return self.end_rad, 0.0
        u = t_s / T
        return wrap_pi(self.yaw0 + self.delta * _h(u)), self.delta / T * _dh(u)


class YawTurn(YawMove):
    """Relative heading change by exactly ``delta_rad`` (not wrapped: ``2 pi`` is a full
    revolution) cruising at ``rate_rad_s`` with smoothstep ramps at the yaw acceleration limit."""

    __slots__ = ("_prof",)

    def __init__(self, yaw0_rad: float, delta_rad: float, rate_rad_s: float) -> None:
        self.yaw0 = yaw0_rad
        self.delta = delta_rad
        self._prof = SCurve(abs(delta_rad), rate_rad_s, L.MAX_YAW_ACCEL_RAD_S2)
        self.duration_s = self._prof.duration_s

    def at(self, t_s: float) -> tuple[float, float]:
        s, sd, _ = self._prof.at(t_s)
        sign = 1.0 if self.delta >= 0.0 else -1.0
        return wrap_pi(self.yaw0 + sign * s), sign * sd


# ============================================================================ pieces


class Piece(ABC):
    """A stretch of reference over local time ``[0, duration_s]``."""

    __slots__ = ("duration_s",)

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s

    @abstractmethod
    def at(self, t_s: float) -> State:
        """The reference state at local time ``t_s`` (clamped to the piece)."""

    def end(self) -> State:
        return self.at(self.duration_s)


class MovePiece(Piece):
    """Straight rest-to-rest move ``p0 -> p1`` on a profile, with a heading turn; optionally
    held at the end up to ``min_duration_s`` (a hover is a move of length zero)."""

    __slots__ = ("p0", "d", "profile", "yaw")

    def __init__(
        self, p0: Vec3, p1: Vec3, profile: Profile | None, yaw: YawMove, min_duration_s: float = 0.0
    ) -> None:
        dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if profile is None or dist <= EPS_M:
            profile = SCurve(0.0, 1.0, 1.0)
            self.d: Vec3 = (0.0, 0.0, 0.0)
        else:
            self.d = (dx / dist, dy / dist, dz / dist)
        self.p0 = p0
        self.profile = profile
        self.yaw = yaw
        super().__init__(max(profile.duration_s, yaw.duration_s, min_duration_s))

    def at(self, t_s: float) -> State:
        s, sd, sdd = self.profile.at(t_s)
        dx, dy, dz = self.d
        p = self.p0
        yaw, rate = self.yaw.at(t_s)
        return (
            p[0] + dx * s,
            p[1] + dy * s,
            p[2] + dz * s,
            dx * sd,
            dy * sd,
            dz * sd,
            dx * sdd,
            dy * sdd,
            dz * sdd,
            yaw,
            rate,
        )


class Curve(ABC):
    """A planar closed curve ``p(phi)`` at constant ``z`` with its first two phi-derivatives."""

    __slots__ = ("z",)

    def __init__(self, z_m: float) -> None:
        self.z = z_m

    @abstractmethod
    def at(self, phi: float) -> tuple[float, float, float, float, float, float]:
        """``(x, y, dx/dphi, dy/dphi, d2x/dphi2, d2y/dphi2)``."""

    @abstractmethod
    def max_tangent(self) -> float:
        """``max |dp/dphi|`` [m/rad]."""

    @abstractmethod
    def max_curvature_accel(self) -> float:
        """``max |d2p/dphi2|`` [m/rad^2] (the centripetal term at unit angular rate)."""


class CircleCurve(Curve):
    """``c + r (cos th, sin th)``, ``th = th0 + sign phi`` (sign +1: clockwise from above)."""

    __slots__ = ("cx", "cy", "r", "th0", "sign")

    def __init__(self, cx: float, cy: float, z: float, r: float, th0: float, sign: float) -> None:
        super().__init__(z)
        self.cx, self.cy, self.r, self.th0, self.sign = cx, cy, r, th0, sign

    def at(self, phi: float) -> tuple[float, float, float, float, float, float]:
        th = self.th0 + self.sign * phi
        c, s = math.cos(th), math.sin(th)
        r = self.r
        return (self.cx + r * c, self.cy + r * s, -self.sign * r * s, self.sign * r * c, -r * c, -r * s)

    def max_tangent(self) -> float:
        return self.r

    def max_curvature_accel(self) -> float:
        return self.r


class FigureEightCurve(Curve):
    """Lemniscate of Gerono: ``(L/2 sin phi, W/2 sin 2 phi)`` rotated by ``axis`` from north."""

    __slots__ = ("cx", "cy", "a", "b", "ca", "sa", "_tan", "_acc")

    def __init__(self, cx: float, cy: float, z: float, length: float, width: float, axis: float) -> None:
        super().__init__(z)
        self.cx, self.cy = cx, cy
        self.a, self.b = 0.5 * length, 0.5 * width
        self.ca, self.sa = math.cos(axis), math.sin(axis)
        n = 720
        tan = acc = 0.0
        for i in range(n):
            phi = 2.0 * math.pi * i / n
            _, _, dx, dy, ddx, ddy = self.at(phi)
            tan = max(tan, math.hypot(dx, dy))
            acc = max(acc, math.hypot(ddx, ddy))
        self._tan, self._acc = tan, acc

    def at(self, phi: float) -> tuple[float, float, float, float, float, float]:
        s1, c1 = math.sin(phi), math.cos(phi)
        s2, c2 = math.sin(2.0 * phi), math.cos(2.0 * phi)
        a, b = self.a, self.b
        u, du, ddu = a * s1, a * c1, -a * s1
        w, dw, ddw = b * s2, 2.0 * b * c2, -4.0 * b * s2
        ca, sa = self.ca, self.sa
        return (
            self.cx + u * ca - w * sa,
            self.cy + u * sa + w * ca,
            du * ca - dw * sa,
            du * sa + dw * ca,
            ddu * ca - ddw * sa,
            ddu * sa + ddw * ca,
        )

    def max_tangent(self) -> float:
        return self._tan

    def max_curvature_accel(self) -> float:
        return self._acc


class CurvePiece(Piece):
    """A curve flown with its angle on an S-curve profile (starts and ends at rest)."""

    __slots__ = ("curve", "profile", "yaw")

    def __init__(
        self, curve: Curve, total_angle_rad: float, rate_rad_s: float, accel_m_s2: float, yaw_rad: float
    ) -> None:
        self.curve = curve
        self.profile = SCurve(total_angle_rad, rate_rad_s, accel_m_s2 / curve.max_tangent())
        self.yaw = yaw_rad
        super().__init__(self.profile.duration_s)

    def at(self, t_s: float) -> State:
        phi, w, al = self.profile.at(t_s)
        x, y, dx, dy, ddx, ddy = self.curve.at(phi)
        w2 = w * w
        return (
            x,
            y,
            self.curve.z,
            dx * w,
            dy * w,
            0.0,
            ddx * w2 + dx * al,
            ddy * w2 + dy * al,
            0.0,
            wrap_pi(self.yaw),
            0.0,
        )


def quintic_coeffs(
    p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, T: float
) -> tuple[float, float, float, float, float, float]:
    """Coefficients ``c0..c5`` of the quintic matching value, rate and acceleration at 0 and T."""
    dp = p1 - p0
    T2 = T * T
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T2) / (2.0 * T2 * T)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T2) / (2.0 * T2 * T2)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * T - (a0 - a1) * T2) / (2.0 * T2 * T2 * T)
    return p0, v0, 0.5 * a0, c3, c4, c5


class QuinticPiece(Piece):
    """A blend between two full states (x, y, z and yaw each a quintic in time).

    Yaw is blended on the unwrapped angle (the end heading is taken the shortest way round).
    Past ``duration_s`` the end state is held with zero rates.
    """

    __slots__ = ("_c", "_end")

    def __init__(self, s0: State, s1: State, duration_s: float) -> None:
        super().__init__(duration_s)
        yaw1 = s0[9] + wrap_pi(s1[9] - s0[9])
        self._c = (
            quintic_coeffs(s0[0], s0[3], s0[6], s1[0], s1[3], s1[6], duration_s),
            quintic_coeffs(s0[1], s0[4], s0[7], s1[1], s1[4], s1[7], duration_s),
            quintic_coeffs(s0[2], s0[5], s0[8], s1[2], s1[5], s1[8], duration_s),
            quintic_coeffs(s0[9], s0[10], 0.0, yaw1, s1[10], 0.0, duration_s),
        )
        self._end = s1

    def at(self, t_s: float) -> State:
        t = min(max(t_s, 0.0), self.duration_s)
        out: list[float] = []
        for c0, c1, c2, c3, c4, c5 in self._c:
            p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
            v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
            a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
            out.extend((p, v, a))
        if t_s >= self.duration_s:
            e = self._end
            return (out[0], out[3], out[6], e[3], e[4], e[5], e[6], e[7], e[8], wrap_pi(out[9]), e[10])
        return (
            out[0],
            out[3],
            out[6],
            out[1],
            out[4],
            out[7],
            out[2],
            out[5],
            out[8],
            wrap_pi(out[9]),
            out[10],
        )

    def peak(self, n: int = 64) -> tuple[float, float]:
        """``(max speed [m/s], max acceleration [m/s^2])`` sampled over the blend."""
        vmax = amax = 0.0
        for i in range(n + 1):
            s = self.at(self.duration_s * i / n)
            vmax = max(vmax, math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5]))
            amax = max(amax, math.sqrt(s[6] * s[6] + s[7] * s[7] + s[8] * s[8]))
        return vmax, amax


def rest_state(p: Vec3, yaw_rad: float) -> State:
    """A state at rest at ``p`` with heading ``yaw_rad``."""
    return (p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, wrap_pi(yaw_rad), 0.0)


# ============================================================================ the trajectory


@dataclass(frozen=True, slots=True)
class TimedPiece:
    """A piece placed in mission time, with the segment it belongs to."""

    t0_s: float
    piece: Piece
    segment_index: int
    label: str
    phase: str  # "takeoff" | "mission" | "land"
    role: str  # "main" | "approach" | "dwell"

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.piece.duration_s


@dataclass(frozen=True, slots=True)
class SegmentTiming:
    """When a segment (approach legs included) starts and ends, in mission time [s]."""

    index: int
    label: str
    kind: str
    start_s: float
    end_s: float


class Trajectory:
    """The nominal reference of a whole mission, sampled by mission time (0 = take-off start)."""

    __slots__ = ("pieces", "_t0s", "duration_s", "land_start_s", "timings", "_last")

    def __init__(self, pieces: list[TimedPiece], timings: list[SegmentTiming]) -> None:
        if not pieces:
            raise ValueError("a trajectory needs at least one piece")
        self.pieces = tuple(pieces)
        self._t0s = [p.t0_s for p in pieces]
        self.duration_s = pieces[-1].t1_s
        self.land_start_s = next((p.t0_s for p in pieces if p.phase == "land"), self.duration_s)
        self.timings = tuple(timings)
        self._last = 0

    def index_at(self, t_s: float) -> int:
        """Index of the piece active at mission time ``t_s`` (first/last outside the range)."""
        i = self._last
        p = self.pieces[i]
        if p.t0_s <= t_s < p.t1_s:
            return i
        if i + 1 < len(self.pieces) and self.pieces[i + 1].t0_s <= t_s < self.pieces[i + 1].t1_s:
            self._last = i + 1
            return i + 1
        j = bisect.bisect_right(self._t0s, t_s) - 1
        j = min(max(j, 0), len(self.pieces) - 1)
        self._last = j
        return j

    def piece_at(self, t_s: float) -> TimedPiece:
        """The placed piece active at mission time ``t_s``."""
        return self.pieces[self.index_at(t_s)]

    def sample(self, t_s: float) -> State:
        """The reference state at mission time ``t_s`` (held at the ends outside the range)."""
        tp = self.pieces[self.index_at(t_s)]
        return tp.piece.at(t_s - tp.t0_s)

    def timing(self, index: int) -> SegmentTiming:
        """The timing of segment ``index``."""
        return self.timings[index]


def _dist(a: Vec3, b: Vec3) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


def build_trajectory(
    segments: tuple[Segment, ...] | list[Segment],
    start_x_m: float = 0.0,
    start_y_m: float = 0.0,
    start_yaw_rad: float = 0.0,
) -> Trajectory:
    """Build the nominal trajectory of a mission's segments from a take-off point.

    Parameters
    ----------
    segments : sequence of Segment
        the mission's segments, positions relative to the take-off point (``spec.py``)
    start_x_m, start_y_m : float
        take-off point in the estimator's NED frame [m]; added to every segment position
    start_yaw_rad : float
        heading at take-off [rad]; kept until a segment gives ``yaw``

    Returns
    -------
    Trajectory
        pieces in mission time, starting at 0 on the ground (z = 0)
    """
    pieces: list[TimedPiece] = []
    timings: list[SegmentTiming] = []
    pos: Vec3 = (start_x_m, start_y_m, 0.0)
    yaw = start_yaw_rad
    t = 0.0
    ox, oy = start_x_m, start_y_m

    def add(piece: Piece, i: int, label: str, phase: str, role: str) -> None:
        nonlocal t, pos, yaw
        if piece.duration_s <= 0.0:
            return  # nothing to fly (already there, no turn): a zero-length piece would only confuse lookups
        pieces.append(TimedPiece(t, piece, i, label, phase, role))
        t += piece.duration_s
        e = piece.end()
        pos = (e[0], e[1], e[2])
        yaw = e[9]

    def move(
        target: Vec3,
        profile: Profile | None,
        yaw1: float | None,
        i: int,
        label: str,
        phase: str,
        role: str,
        min_duration_s: float = 0.0,
    ) -> None:
        ym = YawMove(yaw, yaw1)
        if profile is None and ym.duration_s == 0.0 and min_duration_s == 0.0 and _dist(pos, target) <= EPS_M:
            return
        add(MovePiece(pos, target, profile, ym, min_duration_s), i, label, phase, role)

    for i, seg in enumerate(segments):
        label = segment_label(i, seg)
        t_seg = t
        if isinstance(seg, TakeoffSegment):
            target = (pos[0], pos[1], seg.z_m)
            move(
                target,
                SCurve(_dist(pos, target), seg.climb_speed_m_s, seg.accel_m_s2),
                None,
                i,
                label,
                "takeoff",
                "main",
            )
        elif isinstance(seg, HoverSegment):
            move(pos, None, seg.yaw_rad, i, label, "mission", "main", seg.duration_s)
        elif isinstance(seg, GotoSegment):
            target = (
                ox + seg.x_m if seg.x_m is not None else pos[0],
                oy + seg.y_m if seg.y_m is not None else pos[1],
                seg.z_m if seg.z_m is not None else pos[2],
            )
            d = _dist(pos, target)
            prof: Profile = (
                SCurve(d, seg.speed_m_s, seg.accel_m_s2)
                if seg.speed_m_s is not None
                else MinJerk(d, float(seg.duration_s or 0.0))
            )
            move(target, prof, seg.yaw_rad, i, label, "mission", "main", prof.duration_s)
        elif isinstance(seg, StepSegment):
            target = (
                ox + seg.x_m if seg.x_m is not None else pos[0],
                oy + seg.y_m if seg.y_m is not None else pos[1],
                seg.z_m if seg.z_m is not None else pos[2],
            )
            # the reference is at the target from the first instant: a step, held hold_s
            add(MovePiece(target, target, None, YawMove(yaw, None), seg.hold_s), i, label, "mission", "main")
        elif isinstance(seg, TurnSegment):
            add(
                MovePiece(pos, pos, None, YawTurn(yaw, seg.turn_rad, seg.yaw_rate_rad_s)),
                i,
                label,
                "mission",
                "main",
            )
        elif isinstance(seg, WaypointsSegment):
            for k, pt in enumerate(seg.points):
                target = (ox + pt.x_m, oy + pt.y_m, pt.z_m if pt.z_m is not None else pos[2])
                move(
                    target,
                    SCurve(_dist(pos, target), seg.speed_m_s, seg.accel_m_s2),
                    pt.yaw_rad,
                    i,
                    f"{label}.{k}",
                    "mission",
                    "main",
                )
                if seg.dwell_s > 0.0:
                    move(pos, None, None, i, f"{label}.{k}", "mission", "dwell", seg.dwell_s)
        elif isinstance(seg, LineSegment):
            a = (
                ox + seg.start.x_m,
                oy + seg.start.y_m,
                seg.start.z_m if seg.start.z_m is not None else pos[2],
            )
            b = (ox + seg.end.x_m, oy + seg.end.y_m, seg.end.z_m if seg.end.z_m is not None else a[2])
            move(
                a,
                SCurve(_dist(pos, a), seg.approach_speed_m_s, seg.accel_m_s2),
                seg.yaw_rad,
                i,
                label,
                "mission",
                "approach",
            )
            move(b, SCurve(_dist(a, b), seg.speed_m_s, seg.accel_m_s2), None, i, label, "mission", "main")
        elif isinstance(seg, CircleSegment):
            cx, cy = ox + seg.centre_x_m, oy + seg.centre_y_m
            z = seg.z_m if seg.z_m is not None else pos[2]
            r = 0.5 * seg.diameter_m
            if seg.start_angle_rad is not None:
                th0 = seg.start_angle_rad
            elif math.hypot(pos[0] - cx, pos[1] - cy) > 1e-6:
                th0 = math.atan2(pos[1] - cy, pos[0] - cx)
            else:
                th0 = 0.0
            entry = (cx + r * math.cos(th0), cy + r * math.sin(th0), z)
            move(
                entry,
                SCurve(_dist(pos, entry), seg.approach_speed_m_s, seg.accel_m_s2),
                seg.yaw_rad,
                i,
                label,
                "mission",
                "approach",
            )
            sign = 1.0 if seg.direction == "cw" else -1.0
            curve = CircleCurve(cx, cy, z, r, th0, sign)
            add(
                CurvePiece(
                    curve, 2.0 * math.pi * seg.laps, 2.0 * math.pi / seg.period_s, seg.accel_m_s2, yaw
                ),
                i,
                label,
                "mission",
                "main",
            )
        elif isinstance(seg, FigureEightSegment):
            cx, cy = ox + seg.centre_x_m, oy + seg.centre_y_m
            z = seg.z_m if seg.z_m is not None else pos[2]
            move(
                (cx, cy, z),
                SCurve(_dist(pos, (cx, cy, z)), seg.approach_speed_m_s, seg.accel_m_s2),
                seg.yaw_rad,
                i,
                label,
                "mission",
                "approach",
            )
            curve8 = FigureEightCurve(cx, cy, z, seg.length_m, seg.width_m, seg.axis_rad)
            add(
                CurvePiece(
                    curve8, 2.0 * math.pi * seg.laps, 2.0 * math.pi / seg.period_s, seg.accel_m_s2, yaw
                ),
                i,
                label,
                "mission",
                "main",
            )
        elif isinstance(seg, LandSegment):
            target = (pos[0], pos[1], L.LAND_REF_FLOOR_M)
            add(
                MovePiece(
                    pos,
                    target,
                    SCurve(_dist(pos, target), seg.descent_speed_m_s, seg.accel_m_s2),
                    YawMove(yaw, None),
                ),
                i,
                label,
                "land",
                "main",
            )
        timings.append(SegmentTiming(i, label, seg.kind, t_seg, t))
    if not pieces:
        pieces.append(
            TimedPiece(0.0, MovePiece(pos, pos, None, YawMove(yaw, None)), 0, "empty", "mission", "main")
        )
    return Trajectory(pieces, timings)


def ground_contact_time(traj: Trajectory) -> float:
    """Mission time at which the landing reference passes the take-off ground (z = 0)."""
    for tp in traj.pieces:
        if tp.phase != "land":
            continue
        p = tp.piece
        if p.at(p.duration_s)[2] < 0.0:
            continue
        lo, hi = 0.0, p.duration_s
        if p.at(lo)[2] >= 0.0:
            return tp.t0_s
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if p.at(mid)[2] < 0.0:
                lo = mid
            else:
                hi = mid
        return tp.t0_s + hi
    return traj.duration_s
