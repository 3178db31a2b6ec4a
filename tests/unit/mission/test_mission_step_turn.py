"""Position steps and relative turns (issue 20 item 8): schema, trajectory, runner, and a short
lockstep flight of each."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import StateEstimate
from flightstack.mission import limits as L
from flightstack.mission.runner import MissionRunner
from flightstack.mission.schema import load_mission, nominal_trajectory
from flightstack.mission.spec import StepSegment, TurnSegment
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

LINE_RE = re.compile(r"^(?P<file>[^\n]+?):(?P<line>\d+): (?P<key>[^:\n]+): (?P<problem>[^\n]+)$")
HEAD = "name: t\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 1}\n"
TAIL = "  - land\n"


def _mission(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(HEAD + body + TAIL)
    return path


def _error(path: Path) -> re.Match[str]:
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    m = LINE_RE.match(str(info.value))
    assert m is not None, str(info.value)
    assert m["file"] == str(path)
    return m


def _unwrap(vals: list[float]) -> list[float]:
    out = [vals[0]]
    for v in vals[1:]:
        out.append(out[-1] + (v - out[-1] + math.pi) % (2.0 * math.pi) - math.pi)
    return out


# ----------------------------------------------------------------------------- schema
def test_step_and_turn_are_read_in_si(tmp_path: Path) -> None:
    spec = load_mission(
        _mission(
            tmp_path,
            "  - step: {name: s1, x_m: 0.5, hold_s: 4}\n  - step: {altitude_m: 1.0, hold_s: 3}\n"
            "  - turn: {turn_deg: -90, yaw_rate_deg_s: 45}\n  - turn: {turn_deg: 360}\n",
        )
    )
    s1, s2, t1, t2 = spec.segments[2:6]
    assert s1 == StepSegment(name="s1", x_m=0.5, hold_s=4.0)
    assert s2 == StepSegment(z_m=-1.0, hold_s=3.0)
    assert t1 == TurnSegment(turn_rad=-math.pi / 2, yaw_rate_rad_s=math.radians(45.0))
    assert t2 == TurnSegment(turn_rad=2.0 * math.pi, yaw_rate_rad_s=math.radians(L.DEFAULT_TURN_RATE_DEG_S))
    assert (s1.line, t1.line) == (5, 7)


@pytest.mark.parametrize(
    ("body", "line", "key", "problem"),
    [
        (
            "  - step: {x_m: 1.2, hold_s: 3}\n",
            5,
            "segments[2].step",
            r"1\.20 m horizontal step .* above the 1 m",
        ),
        (
            "  - step: {altitude_m: 1.3, hold_s: 3}\n",
            5,
            "segments[2].step",
            r"0\.60 m vertical step .* 0\.5 m",
        ),
        ("  - step: {hold_s: 3}\n", 5, "segments[2].step", r"needs at least one of x_m, y_m"),
        ("  - step: {x_m: 0.5}\n", 5, "segments[2].step.hold_s", r"missing"),
        ("  - step: {x_m: 0.5, hold_s: 0}\n", 5, "segments[2].step.hold_s", r"must be > 0 s"),
        ("  - step: {x_m: 0.5, speed_m_s: 1, hold_s: 2}\n", 5, "segments[2].step.speed_m_s", r"unknown key"),
        ("  - step: {x_m: 2.9, hold_s: 2}\n", 5, "segments[2].step.x_m", r"outside the geofence"),
        ("  - step: {altitude_m: 0.2, hold_s: 2}\n", 5, "segments[2].step.altitude_m", r"below the 0\.4 m"),
        ("  - turn: {turn_deg: 0}\n", 5, "segments[2].turn.turn_deg", r"does nothing"),
        ("  - turn: {turn_deg: 361}\n", 5, "segments[2].turn.turn_deg", r"must be <= 360 deg"),
        ("  - turn: {turn_deg: -400}\n", 5, "segments[2].turn.turn_deg", r"must be >= -360 deg"),
        ("  - turn: {yaw_rate_deg_s: 10}\n", 5, "segments[2].turn.turn_deg", r"missing"),
        (
            "  - turn: {turn_deg: 90, yaw_rate_deg_s: 120}\n",
            5,
            "segments[2].turn.yaw_rate_deg_s",
            r"<= 90 deg/s",
        ),
        ("  - turn: {turn_deg: 90, yaw_rate_deg_s: 0}\n", 5, "segments[2].turn.yaw_rate_deg_s", r"> 0 deg/s"),
        ("  - turn\n", 5, "segments[2]", r"'turn' needs options"),
        (
            "  - hover: {yaw_deg: 360}\n",
            5,
            "segments[2].hover.yaw_deg",
            r"outside \(-360, 360\).*turn_deg: 360",
        ),
        ("  - goto: {yaw_deg: -360}\n", 5, "segments[2].goto.yaw_deg", r"outside \(-360, 360\)"),
    ],
)
def test_bad_step_or_turn_is_a_one_line_error(
    tmp_path: Path, body: str, line: int, key: str, problem: str
) -> None:
    m = _error(_mission(tmp_path, body))
    assert (int(m["line"]), m["key"]) == (line, key), m.group(0)
    assert re.search(problem, m["problem"]), m.group(0)


def test_headings_just_inside_a_full_turn_are_accepted(tmp_path: Path) -> None:
    spec = load_mission(_mission(tmp_path, "  - hover: {yaw_deg: 359.5}\n  - goto: {yaw_deg: -359.5}\n"))
    assert spec.segments[2].yaw_rad == pytest.approx(math.radians(359.5))
    assert spec.segments[3].yaw_rad == pytest.approx(math.radians(-359.5))


# ----------------------------------------------------------------------------- trajectory and runner
def test_step_reference_jumps_and_holds(tmp_path: Path) -> None:
    spec = load_mission(_mission(tmp_path, "  - step: {x_m: 0.5, y_m: -0.3, hold_s: 4}\n"))
    traj = nominal_trajectory(spec, start_x_m=1.0, start_y_m=2.0)
    tm = traj.timing(2)
    assert tm.end_s - tm.start_s == pytest.approx(4.0)
    before = traj.sample(tm.start_s - 1e-6)
    assert before[:2] == pytest.approx((1.0, 2.0))
    for t in (tm.start_s, tm.start_s + 1e-6, tm.start_s + 2.0, tm.end_s - 1e-6):
        s = traj.sample(t)
        assert s[:3] == pytest.approx((1.5, 1.7, -0.7))
        assert s[3:9] == (0.0,) * 6  # at rest: the step is in position only
    # the land that follows starts from the step's target
    assert traj.sample(tm.end_s + 0.5)[:2] == pytest.approx((1.5, 1.7))


@pytest.mark.parametrize(("turn_deg", "rate_deg_s"), [(90.0, 30.0), (-360.0, 60.0), (5.0, 90.0)])
def test_turn_is_relative_at_the_given_rate(tmp_path: Path, turn_deg: float, rate_deg_s: float) -> None:
    spec = load_mission(
        _mission(
            tmp_path,
            f"  - hover: {{yaw_deg: 45}}\n  - turn: {{turn_deg: {turn_deg}, yaw_rate_deg_s: {rate_deg_s}}}\n",
        )
    )
    traj = nominal_trajectory(spec)
    tm = traj.timing(3)
    n = 400
    ts = [tm.start_s + (tm.end_s - tm.start_s) * k / n for k in range(n + 1)]
    states = [traj.sample(t) for t in ts]
    yaw = _unwrap([s[9] for s in states])
    assert math.degrees(yaw[0]) == pytest.approx(45.0)
    assert math.degrees(yaw[-1] - yaw[0]) == pytest.approx(turn_deg, abs=1e-6)  # 360 is a full turn
    rates = [math.degrees(s[10]) for s in states]
    assert max(abs(r) for r in rates) == pytest.approx(
        min(rate_deg_s, math.sqrt(abs(turn_deg) * 180.0 / 1.875)), rel=0.02
    )
    assert all(r * turn_deg >= 0.0 for r in rates)  # one way round
    assert all(s[:3] == pytest.approx(states[0][:3]) for s in states)  # in place
    # the heading at the end is held by what follows
    assert traj.sample(tm.end_s + 0.2)[9] == pytest.approx(states[-1][9])


def test_runner_flies_step_and_turn(tmp_path: Path) -> None:
    spec = load_mission(
        _mission(tmp_path, "  - step: {x_m: 0.4, hold_s: 2}\n  - turn: {turn_deg: 360, yaw_rate_deg_s: 90}\n")
    )
    runner = MissionRunner(spec, 0.0, 0.0, 0.0)
    traj = runner.trajectory
    est = StateEstimate(
        timestamp_s=0.0, x_m=0.0, y_m=0.0, z_m=-0.7, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
        roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0, rate_x_rad_s=0.0, rate_y_rad_s=0.0, rate_z_rad_s=0.0,
    )  # fmt: skip
    step_t0, turn = traj.timing(2).start_s, traj.timing(3)
    refs = []
    t = step_t0 - 0.02
    while t < turn.end_s + 0.05:
        ms = runner.step(t, est, math.nan, 6.6)
        refs.append((t, ms.segment, ms.ref))
        t += 0.01
    xs = [(t, r.x_m) for t, _, r in refs]
    assert [x for t, x in xs if t < step_t0 - 1e-9] == pytest.approx(
        [0.0] * len([1 for t, _ in xs if t < step_t0 - 1e-9])
    )
    assert all(x == pytest.approx(0.4) for t, x in xs if t >= step_t0)
    assert {seg for _, seg, _ in refs} >= {"1:hover", "2:step", "3:turn"}
    yaw = _unwrap([r.yaw_rad for _, _, r in refs])
    assert math.degrees(yaw[-1] - yaw[0]) == pytest.approx(360.0, abs=0.5)


# ----------------------------------------------------------------------------- flights (lockstep)
def _fly(tmp_path: Path, body: str) -> list[dict[str, str]]:
    path = tmp_path / "flight.yaml"
    path.write_text(HEAD.replace("name: t", "name: flight") + body + TAIL)
    log = tmp_path / "flight.csv"
    res = fly_mission(
        load_mission(path), mission_path=str(path), uri=parse_backend_uri("sim"), flow_url=None,
        log_path=log, seed=3, realtime=False,
    )  # fmt: skip
    assert res.exit_code == 0, res.message
    with open(log, newline="") as fh:
        return list(csv.DictReader(fh))


def test_step_response_flight(tmp_path: Path) -> None:
    rows = _fly(tmp_path, "  - step: {name: stepx, x_m: 0.5, hold_s: 8}\n")
    step = [r for r in rows if r["phase"] == "stepx"]
    before = [r for r in rows if r["phase"] == "1:hover"]
    # the reference jumps in one tick (a step, not a move)
    assert float(before[-1]["x_ref_m"]) == pytest.approx(0.0, abs=1e-9)
    assert float(step[0]["x_ref_m"]) == pytest.approx(0.5)
    assert all(float(r["vx_ref_m_s"]) == 0.0 and float(r["ax_ref_m_s2"]) == 0.0 for r in step)
    # the vehicle answers: rises through 90 % of the step within 2 s, overshoots at most 80 %,
    # and ends within 10 cm of the target (truth)
    t0 = float(step[0]["t_s"])
    x = [(float(r["t_s"]) - t0, float(r["x_true_m"])) for r in step]
    rise = next(t for t, v in x if v >= 0.45)
    assert rise < 2.0
    assert max(v for _, v in x) < 0.5 * 1.8
    assert abs(x[-1][1] - 0.5) < 0.1
    assert max(abs(float(r["pitch_ref_rad"])) for r in step) < math.radians(L.MAX_TILT_DEG)


def test_turn_flight(tmp_path: Path) -> None:
    rows = _fly(
        tmp_path, "  - turn: {name: t90, turn_deg: 90, yaw_rate_deg_s: 30}\n  - hover: {duration_s: 2}\n"
    )
    turn = [r for r in rows if r["phase"] == "t90"]
    t = [float(r["t_s"]) for r in turn]
    ref = _unwrap([float(r["yaw_ref_rad"]) for r in turn])
    # 90 deg at 30 deg/s: 3 s of cruise plus the ramps
    assert t[-1] - t[0] == pytest.approx(90.0 / 30.0 + 1.875 * 30.0 / L.MAX_YAW_ACCEL_DEG_S2, abs=0.02)
    rates = [math.degrees(b - a) / (tb - ta) for a, b, ta, tb in zip(ref, ref[1:], t, t[1:], strict=False)]
    assert max(rates) == pytest.approx(30.0, abs=0.5)
    # the vehicle turned with it (truth), clockwise from above (NED yaw increases)
    after = [r for r in rows if r["phase"] == "3:hover"]
    yaw_true = _unwrap([float(r["yaw_true_rad"]) for r in turn + after])
    assert math.degrees(yaw_true[-1] - yaw_true[0]) == pytest.approx(90.0, abs=3.0)
    assert abs(float(after[-1]["x_true_m"])) < 0.1 and abs(float(after[-1]["y_true_m"])) < 0.1
