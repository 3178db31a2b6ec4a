"""Every shipped mission loads, passes ``flightstack check``, and says what the issues ask."""

from __future__ import annotations

import io
import math
from pathlib import Path

import pytest

from flightstack.mission.check import check_main
from flightstack.mission.schema import load_mission, nominal_trajectory
from flightstack.mission.spec import CircleSegment, HoverSegment, MissionSpec
from flightstack.mission.trajectory import ground_contact_time

ROOT = Path(__file__).resolve().parents[3]
MISSIONS = sorted(p for p in (ROOT / "missions").rglob("*.yaml") if "campaigns" not in p.parts)  # campaigns: flightstack sweep
REQUIRED = [
    "default.yaml",
    "paper/case1_attitude.yaml",
    "paper/case2_hover.yaml",
    "paper/case3a_position_disturbance.yaml",
    "paper/case3b_attitude_disturbance.yaml",
    "paper/case4_circle.yaml",
    "paper/case5_ude.yaml",
    "paper/case5_pid.yaml",
    "safety/override_circle.yaml",
    "safety/flow_loss.yaml",
    "examples/square.yaml",
    "examples/figure_eight.yaml",
    "examples/waypoint_survey.yaml",
    "examples/takeoff_land.yaml",
]


def _load(rel: str) -> MissionSpec:
    return load_mission(ROOT / "missions" / rel)


def _hover_span(spec: MissionSpec) -> tuple[float, float]:
    """(start, end) mission time of the longest hover segment."""
    traj = nominal_trajectory(spec)
    spans = [
        (t.start_s, t.end_s)
        for t, s in zip(traj.timings, spec.segments, strict=True)
        if isinstance(s, HoverSegment)
    ]
    return max(spans, key=lambda ab: ab[1] - ab[0])


def test_every_required_mission_exists() -> None:
    have = {p.relative_to(ROOT / "missions").as_posix() for p in MISSIONS}
    assert set(REQUIRED) <= have


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_mission_loads_and_has_expectations(path: Path) -> None:
    spec = load_mission(path)
    assert spec.name
    assert spec.segments[0].kind == "takeoff" and spec.segments[-1].kind == "land"
    e = spec.expect
    # every shipped mission is a CI test: it limits something
    assert e.limits or e.disturbances or e.events or e.failsafe is not None
    # windows and event times fall inside the flight (before the landing reaches the ground)
    end = ground_contact_time(nominal_trajectory(spec))
    for lim in e.limits:
        if lim.window_s is not None:
            assert 0.0 <= lim.window_s[0] < lim.window_s[1] <= end


def test_check_main_accepts_every_mission() -> None:
    out, err = io.StringIO(), io.StringIO()
    assert check_main([str(p) for p in MISSIONS], out=out, err=err) == 0
    assert err.getvalue() == ""
    assert out.getvalue().splitlines() == [f"OK {p}" for p in MISSIONS]


def test_default_mission_is_short() -> None:
    spec = _load("default.yaml")
    assert 20.0 <= nominal_trajectory(spec).duration_s <= 40.0
    assert spec.segments[0].z_m == pytest.approx(-0.7)  # type: ignore[union-attr]


def test_case2_hover_is_60s_at_0p7m_with_the_papers_rmse() -> None:
    spec = _load("paper/case2_hover.yaml")
    a, b = _hover_span(spec)
    assert b - a == pytest.approx(60.0)
    assert spec.segments[0].z_m == pytest.approx(-0.7)  # type: ignore[union-attr]
    assert spec.estimator.mode == "paper"
    lim = spec.expect.limits[0]
    assert lim.rmse_m is not None and (lim.rmse_m.x, lim.rmse_m.y, lim.rmse_m.z) == (0.030, 0.038, 0.017)
    assert lim.rmse_true_m is not None and max(v for _, v in lim.rmse_true_m.items()) <= 0.15
    assert lim.window_s is not None and a <= lim.window_s[0] and lim.window_s[1] <= b


def test_case3a_disturbances_follow_the_papers_timeline() -> None:
    spec = _load("paper/case3a_position_disturbance.yaml")
    d = {x.point: x for x in spec.disturbances}
    assert (d["pitch_ref"].start_s, d["pitch_ref"].end_s) == (10.0, 40.0)
    assert (d["roll_ref"].start_s, d["roll_ref"].end_s) == (25.0, 55.0)
    assert d["pitch_ref"].magnitude == pytest.approx(math.radians(8.0))
    assert d["roll_ref"].magnitude == pytest.approx(math.radians(8.0))
    a, b = _hover_span(spec)
    assert a < 10.0 - 5.0 and b >= 80.0  # hovering well before the first step, about 80 s in all
    (dl,) = spec.expect.disturbances
    assert dl.min_peak_m == pytest.approx(0.566 * 0.75, abs=0.01)
    assert dl.max_peak_m == pytest.approx(0.670 * 1.25, abs=0.01)
    assert dl.max_recovery_s == 5.0


def test_case3b_torques_are_0p225nm() -> None:
    spec = _load("paper/case3b_attitude_disturbance.yaml")
    d = {x.point: x for x in spec.disturbances}
    assert abs(d["tau_pitch"].magnitude) == pytest.approx(0.225)
    assert abs(d["tau_roll"].magnitude) == pytest.approx(0.225)
    assert (d["tau_pitch"].start_s, d["tau_pitch"].end_s, d["tau_roll"].start_s, d["tau_roll"].end_s) == (
        10.0,
        40.0,
        25.0,
        55.0,
    )


def test_case4_is_a_1p6m_circle_at_0p7m_with_a_flyable_period() -> None:
    spec = _load("paper/case4_circle.yaml")
    (circle,) = [s for s in spec.segments if isinstance(s, CircleSegment)]
    assert circle.diameter_m == 1.6
    assert 10.0 <= circle.period_s <= 30.0
    assert spec.segments[0].z_m == pytest.approx(-0.7)  # type: ignore[union-attr]
    # the measurement window is within the laps at full speed
    traj = nominal_trajectory(spec)
    (main,) = [tp for tp in traj.pieces if tp.label == "circle" and tp.role == "main"]
    lim = spec.expect.limits[0]
    assert lim.window_s is not None and main.t0_s < lim.window_s[0] and lim.window_s[1] < main.t1_s


@pytest.mark.parametrize("which", ["ude", "pid"])
def test_case5_pair_differs_only_in_the_position_controller(which: str) -> None:
    spec = _load(f"paper/case5_{which}.yaml")
    other = _load(f"paper/case5_{'pid' if which == 'ude' else 'ude'}.yaml")
    assert spec.controller.position == which
    assert spec.controller.params == "paper_case5"
    assert spec.segments == other.segments and spec.disturbances == other.disturbances
    a, b = _hover_span(spec)
    assert b - 0.0 >= 130.0
    for d in spec.disturbances:
        assert d.kind == "sinusoid" and d.start_s == 10.0
        assert d.amplitude == pytest.approx(math.radians(5.0)) and d.frequency_hz == 0.1
    assert {d.point for d in spec.disturbances} == {"pitch_ref", "roll_ref"}


def test_safety_missions_script_the_pilot_and_the_fault() -> None:
    oc = _load("safety/override_circle.yaml")
    acts = [(p.t_s, p.action) for p in oc.pilot]
    assert acts[0][1] == "take_over" and acts[-1][1] == "release"
    assert acts[-1][0] - acts[0][0] == pytest.approx(5.0)
    traj = nominal_trajectory(oc)
    (main,) = [tp for tp in traj.pieces if tp.label == "circle" and tp.role == "main"]
    assert main.t0_s < acts[0][0] < main.t1_s  # mid-circle
    fl = _load("safety/flow_loss.yaml")
    (f,) = fl.faults
    assert f.name == "flow_loss" and f.end_s - f.start_s == pytest.approx(3.0)
    assert fl.expect.failsafe == "estimator_unhealthy" and not fl.expect.no_failsafe
