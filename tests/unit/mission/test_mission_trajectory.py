"""Trajectories are continuous to the second derivative (paper eq 24 ff.) and within limits.

Sampled at 1 kHz: successive samples of position, velocity and acceleration differ by at
most (bound x dt), the finite differences of position and velocity match the analytic
velocity and acceleration, and at every join the two pieces agree exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.mission import limits as L
from flightstack.mission.schema import load_mission, nominal_trajectory
from flightstack.mission.spec import (
    CircleSegment,
    FigureEightSegment,
    GotoSegment,
    HoverSegment,
    LandSegment,
    LineSegment,
    Point,
    Segment,
    TakeoffSegment,
    WaypointsSegment,
)
from flightstack.mission.trajectory import (
    MIN_JERK_PEAK_ACCEL,
    SMOOTH_PEAK_RATE,
    MinJerk,
    QuinticPiece,
    SCurve,
    Trajectory,
    build_trajectory,
    ground_contact_time,
    wrap_pi,
)

ROOT = Path(__file__).resolve().parents[3]
DT_S = 1e-3
JERK_BOUND_M_S3 = 60.0  # far above anything a mission here asks; a step in acceleration breaks it
SNAP_BOUND_M_S4 = 3000.0  # bounds the central-difference error of the acceleration
FINE = [
    "missions/default.yaml",
    "missions/paper/case4_circle.yaml",
    "missions/examples/square.yaml",
    "missions/examples/figure_eight.yaml",
    "missions/examples/waypoint_survey.yaml",
    "missions/safety/override_circle.yaml",
    "tests/fixtures/missions/good_everything.yaml",
]


def _samples(traj: Trajectory, dt: float = DT_S) -> np.ndarray:
    n = int(traj.duration_s / dt) + 1
    return np.array([traj.sample(k * dt) for k in range(n)])


def assert_continuous(traj: Trajectory, dt: float = DT_S) -> None:
    s = _samples(traj, dt)
    p, v, a = s[:, 0:3], s[:, 3:6], s[:, 6:9]
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    da = np.linalg.norm(np.diff(a, axis=0), axis=1)
    vmax = math.hypot(L.MAX_SPEED_M_S, L.MAX_CLIMB_SPEED_M_S)
    assert dp.max() <= vmax * dt + 1e-12
    assert dv.max() <= L.MAX_ACCEL_M_S2 * dt + 1e-12
    assert da.max() <= JERK_BOUND_M_S3 * dt
    # bounded second derivative
    assert np.linalg.norm(a, axis=1).max() <= L.MAX_ACCEL_M_S2 + 1e-9
    # the analytic derivatives are the derivatives (central differences, error ~ jerk dt^2 / 6)
    fd_v = (p[2:] - p[:-2]) / (2 * dt)
    fd_a = (v[2:] - v[:-2]) / (2 * dt)
    assert np.abs(fd_v - v[1:-1]).max() <= JERK_BOUND_M_S3 * dt * dt / 6.0 + 1e-9
    assert np.abs(fd_a - a[1:-1]).max() <= SNAP_BOUND_M_S4 * dt * dt / 6.0 + 1e-9
    # heading: continuous (wrapped), rate consistent
    yaw, rate = s[:, 9], s[:, 10]
    dyaw = (np.diff(yaw) + math.pi) % (2.0 * math.pi) - math.pi
    assert np.abs(dyaw).max() <= L.MAX_YAW_RATE_RAD_S * dt * (1 + 1e-6)
    assert np.abs(dyaw / dt - 0.5 * (rate[1:] + rate[:-1])).max() <= L.MAX_YAW_ACCEL_RAD_S2 * dt
    assert np.abs(np.diff(rate)).max() <= L.MAX_YAW_ACCEL_RAD_S2 * dt * (1 + 1e-6)
    # joins: both sides agree
    for left, right in zip(traj.pieces, traj.pieces[1:], strict=False):
        end = np.array(left.piece.at(left.piece.duration_s))
        start = np.array(right.piece.at(0.0))
        assert np.allclose(end[:9], start[:9], atol=1e-9), (left.label, right.label, end - start)
        assert abs(wrap_pi(end[9] - start[9])) < 1e-9 and abs(end[10] - start[10]) < 1e-9


@pytest.mark.parametrize("rel", FINE)
def test_shipped_trajectories_are_c2_at_1khz(rel: str) -> None:
    spec = load_mission(ROOT / rel)
    assert_continuous(nominal_trajectory(spec))


@pytest.mark.parametrize("path", sorted(p for p in (ROOT / "missions").rglob("*.yaml") if "campaigns" not in p.parts), ids=lambda p: p.name)
def test_every_trajectory_starts_on_the_ground_at_rest_and_ends_below_it(path: Path) -> None:
    traj = nominal_trajectory(load_mission(path), 0.5, -0.25, 1.0)
    s0 = traj.sample(0.0)
    assert s0[:9] == (0.5, -0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) and s0[9] == pytest.approx(1.0)
    s1 = traj.sample(traj.duration_s)
    assert s1[2] == pytest.approx(L.LAND_REF_FLOOR_M) and s1[3:9] == pytest.approx((0.0,) * 6, abs=1e-12)
    assert_continuous(traj, dt=1e-2)  # coarser step for the long hovers


def test_takeoff_climbs_through_the_sonar_dead_zone() -> None:
    spec = load_mission(ROOT / "missions/examples/takeoff_land.yaml")
    traj = nominal_trajectory(spec)
    # when the reference leaves the dead zone (0.3 m) it climbs at (nearly) the climb speed
    t = np.arange(0.0, 3.0, DT_S)
    z = np.array([traj.sample(x)[2] for x in t])
    k = int(np.argmax(z < -L.SONAR_MIN_RANGE_M))
    vz = traj.sample(t[k])[5]
    assert -vz > 0.9 * L.DEFAULT_CLIMB_SPEED_M_S
    assert t[k] < 1.2  # about a second from the ground to the sonar's minimum range
    assert traj.sample(3.0)[2] == pytest.approx(-0.7)


def test_land_descends_through_the_dead_zone_and_past_the_ground() -> None:
    spec = load_mission(ROOT / "missions/examples/takeoff_land.yaml")
    traj = nominal_trajectory(spec)
    tc = ground_contact_time(traj)
    for h in (L.SONAR_MIN_RANGE_M, 0.1, 0.0):  # at 0.3 m, 0.1 m and the ground: full descent speed
        t = next(x for x in np.arange(traj.land_start_s, traj.duration_s, DT_S) if traj.sample(x)[2] >= -h)
        assert traj.sample(t)[5] == pytest.approx(L.DEFAULT_DESCENT_SPEED_M_S, rel=1e-6)
    assert traj.sample(tc)[2] == pytest.approx(0.0, abs=1e-9)
    assert traj.piece_at(tc).phase == "land"


def test_altitude_convenience_is_negative_z(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(
        "name: t\nsegments:\n  - takeoff: {altitude_m: 1.1}\n  - goto: {x_m: 1, z_m: -0.8}\n  - land\n"
    )
    spec = load_mission(path)
    traj = nominal_trajectory(spec)
    assert spec.segments[0].z_m == -1.1  # type: ignore[union-attr]
    assert traj.sample(traj.timing(0).end_s)[2] == pytest.approx(-1.1)
    assert traj.sample(traj.timing(1).end_s)[:3] == pytest.approx((1.0, 0.0, -0.8))


def test_circle_direction_and_geometry() -> None:
    # given: a clockwise circle entered at its north point (angle 0 from north towards east)
    segs: list[Segment] = [
        TakeoffSegment(z_m=-0.7),
        CircleSegment(
            centre_x_m=0.0,
            centre_y_m=0.0,
            diameter_m=1.6,
            period_s=15.0,
            laps=1.0,
            direction="cw",
            start_angle_rad=0.0,
        ),
        LandSegment(),
    ]
    traj = build_trajectory(segs)
    (main,) = [tp for tp in traj.pieces if tp.role == "main" and tp.label.endswith("circle")]
    # then: seen from above it heads east first (clockwise), stays on the circle, reaches the
    # cruise speed pi d / period, and ends where it started
    s = main.piece.at(0.5 * main.piece.duration_s)
    assert math.hypot(s[0], s[1]) == pytest.approx(0.8)
    assert math.hypot(s[3], s[4]) == pytest.approx(math.pi * 1.6 / 15.0)
    early = main.piece.at(1.0)
    assert early[4] > 0.0 and early[1] > 0.0  # moving and displaced east
    assert main.piece.at(main.piece.duration_s)[:2] == pytest.approx((0.8, 0.0), abs=1e-9)
    ccw = build_trajectory(
        [segs[0], CircleSegment(diameter_m=1.6, period_s=15.0, start_angle_rad=0.0), segs[2]]
    )
    (m2,) = [tp for tp in ccw.pieces if tp.role == "main" and tp.label.endswith("circle")]
    assert m2.piece.at(1.0)[1] < 0.0  # counter-clockwise heads west first


def test_scurve_profile() -> None:
    p = SCurve(2.0, 0.5, 1.0)
    ta = SMOOTH_PEAK_RATE * 0.5 / 1.0
    assert p.duration_s == pytest.approx(2 * ta + (2.0 - 0.5 * ta) / 0.5)
    t = np.linspace(0, p.duration_s, 20001)
    v = np.array([p.at(x) for x in t])
    assert v[:, 1].max() == pytest.approx(0.5)
    assert np.abs(v[:, 2]).max() == pytest.approx(1.0, rel=1e-4)
    assert p.at(p.duration_s) == (2.0, 0.0, 0.0) and p.at(-1.0) == (0.0, 0.0, 0.0)
    short = SCurve(0.1, 3.0, 1.0)  # too short to reach the cruise speed
    assert short.peak_speed < 3.0 and short.at(short.duration_s)[0] == 0.1


def test_min_jerk_profile_peaks() -> None:
    p = MinJerk(1.0, 2.0)
    t = np.linspace(0, 2.0, 20001)
    v = np.array([p.at(x) for x in t])
    assert v[:, 1].max() == pytest.approx(SMOOTH_PEAK_RATE * 0.5, rel=1e-6)
    assert np.abs(v[:, 2]).max() == pytest.approx(MIN_JERK_PEAK_ACCEL * 0.25, rel=1e-4)


state = st.tuples(*[st.floats(-3.0, 3.0) for _ in range(11)])


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(s0=state, s1=state, T=st.floats(0.5, 10.0))
def test_quintic_blend_matches_both_end_states(
    s0: tuple[float, ...], s1: tuple[float, ...], T: float
) -> None:
    q = QuinticPiece(s0, s1, T)  # type: ignore[arg-type]
    a, b = q.at(0.0), q.at(T)
    assert a[:9] == pytest.approx(s0[:9], abs=1e-9)
    assert b[:9] == pytest.approx(s1[:9], abs=1e-7)
    assert abs(wrap_pi(a[9] - s0[9])) < 1e-9 and abs(wrap_pi(b[9] - s1[9])) < 1e-7
    assert a[10] == pytest.approx(s0[10]) and b[10] == pytest.approx(s1[10], abs=1e-7)


coord = st.floats(-2.0, 2.0, allow_nan=False)
alt = st.floats(-2.0, -0.5)
yaw = st.one_of(st.none(), st.floats(-math.pi, math.pi))


@st.composite
def segment(draw: st.DrawFn) -> Segment:
    kind = draw(st.sampled_from(["hover", "goto", "goto_t", "waypoints", "line", "circle", "eight"]))
    if kind == "hover":
        return HoverSegment(duration_s=draw(st.floats(0.1, 3.0)), yaw_rad=draw(yaw))
    if kind == "goto":
        return GotoSegment(
            x_m=draw(coord),
            y_m=draw(coord),
            z_m=draw(st.one_of(st.none(), alt)),
            speed_m_s=draw(st.floats(0.2, 1.5)),
            accel_m_s2=draw(st.floats(0.3, 1.5)),
            yaw_rad=draw(yaw),
        )
    if kind == "goto_t":
        return GotoSegment(
            x_m=draw(coord), y_m=draw(coord), speed_m_s=None, duration_s=draw(st.floats(4.0, 10.0))
        )
    if kind == "waypoints":
        pts = tuple(
            Point(x_m=draw(coord), y_m=draw(coord), z_m=draw(st.one_of(st.none(), alt)), yaw_rad=draw(yaw))
            for _ in range(draw(st.integers(1, 3)))
        )
        return WaypointsSegment(
            points=pts, speed_m_s=draw(st.floats(0.2, 1.0)), dwell_s=draw(st.floats(0.0, 1.0))
        )
    if kind == "line":
        return LineSegment(
            start=Point(x_m=draw(coord), y_m=draw(coord)),
            end=Point(x_m=draw(coord), y_m=draw(coord), z_m=draw(alt)),
            speed_m_s=draw(st.floats(0.2, 1.0)),
            yaw_rad=draw(yaw),
        )
    if kind == "circle":
        return CircleSegment(
            centre_x_m=draw(coord),
            centre_y_m=draw(coord),
            diameter_m=draw(st.floats(0.3, 2.0)),
            period_s=draw(st.floats(8.0, 20.0)),
            laps=draw(st.floats(0.25, 2.0)),
            direction=draw(st.sampled_from(["cw", "ccw"])),
            start_angle_rad=draw(st.one_of(st.none(), st.floats(-math.pi, math.pi))),
            yaw_rad=draw(yaw),
        )
    return FigureEightSegment(
        centre_x_m=draw(coord),
        centre_y_m=draw(coord),
        length_m=draw(st.floats(0.5, 2.0)),
        width_m=draw(st.floats(0.2, 1.0)),
        axis_rad=draw(st.floats(-math.pi, math.pi)),
        period_s=draw(st.floats(12.0, 25.0)),
        laps=draw(st.floats(0.5, 1.5)),
    )


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(
    middle=st.lists(segment(), min_size=1, max_size=4), start=st.tuples(coord, coord, st.floats(-3.0, 3.0))
)
def test_any_sequence_of_segments_is_c2(middle: list[Segment], start: tuple[float, float, float]) -> None:
    segs: list[Segment] = [TakeoffSegment(z_m=-1.0), *middle, LandSegment()]
    traj = build_trajectory(segs, *start)
    assert_continuous(traj, dt=5e-3)
