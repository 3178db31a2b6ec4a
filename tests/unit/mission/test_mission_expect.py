"""``expect:`` judged on report summaries and events: what passes, what fails, and why."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from flightstack.mission.expect import evaluate, windows_needed
from flightstack.mission.schema import load_mission
from flightstack.mission.spec import (
    AttitudeLimits,
    AxisLimits,
    DisturbanceLimits,
    EventExpectation,
    Expectations,
    TrackingLimits,
)

ROOT = Path(__file__).resolve().parents[3]


def summary(
    rmse: float = 0.02,
    avme: float = 0.05,
    truth: bool = True,
    deg: float = 0.2,
    window: tuple[float, float] = (5.0, 62.0),
    disturbances: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """A report summary (flightstack/report/metrics.py ``summary``) with the same figure on every axis."""
    xyz = {"x": rmse, "y": rmse, "z": rmse}
    s: dict[str, Any] = {
        "window_s": list(window),
        "rmse_m": xyz,
        "avme_m": {k: avme for k in "xyz"},
        "max_error_m": {k: -avme for k in "xyz"},
        "rmse_true_m": None,
        "avme_true_m": None,
        "max_error_true_m": None,
        "rmse_deg": {"roll": deg, "pitch": deg, "yaw": deg},
        "avme_deg": {"roll": 3 * deg, "pitch": 3 * deg, "yaw": 3 * deg},
        "max_error_deg": {"roll": 3 * deg, "pitch": -3 * deg, "yaw": 3 * deg},
        "disturbances": disturbances or [],
    }
    if truth:
        s["rmse_true_m"] = {k: 2 * rmse for k in "xyz"}
        s["avme_true_m"] = {k: 2 * avme for k in "xyz"}
        s["max_error_true_m"] = {k: 2 * avme for k in "xyz"}
    return s


CASE2 = load_mission(ROOT / "missions/paper/case2_hover.yaml").expect
CASE3A = load_mission(ROOT / "missions/paper/case3a_position_disturbance.yaml").expect
FLOW = load_mission(ROOT / "missions/safety/flow_loss.yaml").expect
OVERRIDE = load_mission(ROOT / "missions/safety/override_circle.yaml").expect


def test_windows_needed() -> None:
    assert windows_needed(CASE2) == [(5.0, 62.0)]
    assert windows_needed(CASE3A) == [(20.0, 25.0), (35.0, 40.0), (60.0, 80.0), None]
    assert windows_needed(FLOW) == []
    e = Expectations(
        limits=(
            TrackingLimits(rmse_m=AxisLimits(x=1.0)),
            TrackingLimits(window_s=(1.0, 2.0), rmse_m=AxisLimits(x=1.0)),
            TrackingLimits(rmse_m=AxisLimits(y=1.0)),
        )
    )
    assert windows_needed(e) == [None, (1.0, 2.0)]


def test_case2_passes_on_a_good_flight() -> None:
    s = summary(rmse=0.015, avme=0.05)
    assert evaluate(CASE2, {(5.0, 62.0): s, None: s}, []) == []
    # a single summary (the report's JSON object) serves its own window too
    assert evaluate(CASE2, s, []) == []


def test_case2_fails_per_axis_with_the_figure_and_the_window() -> None:
    s = summary(rmse=0.015, avme=0.05)
    s["rmse_m"] = {"x": 0.031, "y": 0.02, "z": 0.01}
    s["avme_m"]["z"] = 0.09
    s["rmse_true_m"]["y"] = 0.2
    out = evaluate(CASE2, {(5.0, 62.0): s}, [])
    assert out == [
        "rmse_m.x = 0.031 m > 0.03 m over [5, 62] s",
        "max_error_m.z = 0.09 m > 0.07 m over [5, 62] s",
        "rmse_true_m.y = 0.2 m > 0.15 m over [5, 62] s",
    ]


def test_truth_limits_are_skipped_without_truth_but_missing_figures_fail() -> None:
    s = summary(rmse=0.01, avme=0.05, truth=False)
    assert evaluate(CASE2, {(5.0, 62.0): s}, []) == []
    s["rmse_m"]["z"] = None  # an axis with no samples
    s["avme_m"]["y"] = math.nan
    s["max_error_m"]["y"] = None
    out = evaluate(CASE2, {(5.0, 62.0): s}, [])
    assert len(out) == 2 and "rmse_m.z: not in the report" in out[0] and "max_error_m.y" in out[1]


def test_max_error_uses_the_magnitude_of_the_signed_figure_when_avme_is_absent() -> None:
    e = Expectations(
        limits=(
            TrackingLimits(
                max_error_m=AxisLimits(x=0.1), max_error_att=AttitudeLimits(pitch_rad=math.radians(0.5))
            ),
        )
    )
    s = summary(avme=0.2, deg=0.1)
    del s["avme_m"], s["avme_deg"]
    out = evaluate(e, {None: s}, [])
    assert out == ["max_error_m.x = 0.2 m > 0.1 m over the mission rows"]
    s["max_error_deg"]["pitch"] = -0.6
    assert evaluate(e, {None: s}, [])[-1] == "max_error_deg.pitch = 0.6 deg > 0.5 deg over the mission rows"


def test_attitude_limits_are_compared_in_degrees() -> None:
    e = Expectations(limits=(TrackingLimits(rmse_att=AttitudeLimits(roll_rad=math.radians(0.4))),))
    assert evaluate(e, {None: summary(deg=0.39)}, []) == []
    assert evaluate(e, {None: summary(deg=0.41)}, []) == [
        "rmse_deg.roll = 0.41 deg > 0.4 deg over the mission rows"
    ]


def test_a_window_the_runtime_did_not_compute_fails_loudly() -> None:
    out = evaluate(CASE2, {None: summary()}, [])
    assert out == ["no report summary for [5, 62] s (the runtime must compute every windows_needed)"]


def _dist(name: str, peak: float | None, rec: float | None) -> dict[str, Any]:
    return {"name": name, "start_s": 10.0, "end_s": 40.0, "peak_m": peak, "recovery_s": rec}


def test_case3a_disturbance_peaks_and_recovery() -> None:
    windows = {w: summary(rmse=0.01, deg=0.1) for w in windows_needed(CASE3A) if w is not None}
    good = summary(disturbances=[_dist("case3a_x", 0.58, 3.1), _dist("case3a_y", 0.66, 4.2)])
    assert evaluate(CASE3A, {**windows, None: good}, []) == []
    bad = summary(disturbances=[_dist("case3a_x", 0.30, 3.1), _dist("case3a_y", 0.90, None)])
    assert evaluate(CASE3A, {**windows, None: bad}, []) == [
        "disturbance 'case3a_x': peak 0.300 m < min_peak_m 0.42 m",
        "disturbance 'case3a_y': peak 0.900 m > max_peak_m 0.84 m",
        "disturbance 'case3a_y': never recovered (max_recovery_s 5 s)",
    ]
    slow = summary(disturbances=[_dist("case3a_x", -0.6, 5.5), _dist("case3a_y", 0.6, 1.0)])
    assert evaluate(CASE3A, {**windows, None: slow}, []) == [
        "disturbance 'case3a_x': recovery 5.50 s > max_recovery_s 5 s"
    ]
    none = summary(disturbances=[])
    assert evaluate(CASE3A, {**windows, None: none}, []) == [
        "disturbances: not in the report (no disturbance_on event logged?)"
    ]


def test_named_disturbance_limit_only_checks_that_one() -> None:
    e = Expectations(disturbances=(DisturbanceLimits(name="a", max_peak_m=0.5),))
    s = summary(disturbances=[_dist("a", 0.4, 1.0), _dist("b", 2.0, 1.0)])
    assert evaluate(e, {None: s}, []) == []
    s = summary(disturbances=[_dist("b", 0.4, 1.0)])
    assert evaluate(e, {None: s}, []) == [
        "disturbance 'a': not in the report (no disturbance_on event logged?)"
    ]


def test_no_failsafe_by_default() -> None:
    s = summary(rmse=0.01)
    assert evaluate(CASE2, {(5.0, 62.0): s}, [(1.0, "mode", "armed->takeoff")]) == []
    out = evaluate(CASE2, {(5.0, 62.0): s}, [(30.5, "failsafe", "geofence_breach action=hold")])
    assert out == ["failsafe 'geofence_breach' at 30.50 s (expect: no failsafe)"]
    tolerant = Expectations(no_failsafe=False)
    assert evaluate(tolerant, {}, [(30.5, "failsafe", "geofence_breach action=hold")]) == []


def test_expected_failsafe_must_happen_and_no_other() -> None:
    ok = [
        (15.4, "failsafe", "estimator_unhealthy flow quality 0 action=hold"),
        (15.4, "mode", "mission->hold: estimator_unhealthy"),
        (17.5, "mode", "hold->land: estimator_unhealthy"),
    ]
    assert evaluate(FLOW, {}, ok) == []
    assert evaluate(FLOW, {}, [(15.4, "failsafe", "estimator_unhealthy: flow")] + ok[1:]) == []
    assert evaluate(FLOW, {}, []) == [
        "expected failsafe 'estimator_unhealthy' did not happen",
        "event 'mode' with '->hold' in [15, 19] s did not happen",
        "event 'mode' with '->land' in [15, 30] s did not happen",
    ]
    other = ok + [(16.0, "failsafe", "geofence_breach")]
    assert evaluate(FLOW, {}, other) == [
        "unexpected failsafe 'geofence_breach' at 16.00 s (expected 'estimator_unhealthy')"
    ]


def test_events_match_name_word_and_window() -> None:
    good = [
        (20.02, "mode", "mission->manual: pilot override"),
        (27.5, "mode", "manual->mission: gate passed"),
    ]
    assert evaluate(OVERRIDE, {}, good) == []
    # the time must be in the window; '->mission' is the mode entered, not the one left
    late = [(21.5, "mode", "mission->manual"), (27.5, "mode", "mission->hold: geofence")]
    assert evaluate(OVERRIDE, {}, late) == [
        "event 'mode' with '->manual' in [20, 21] s did not happen",
        "event 'mode' with '->mission' in [25, 40] s did not happen",
    ]
    # a word must be whole: 'manual' is not in 'manual_hold'
    word = Expectations(events=(EventExpectation(event="mode", detail="manual"),))
    assert evaluate(word, {}, [(1.0, "mode", "x->manual_hold")]) == [
        "event 'mode' with 'manual' did not happen"
    ]
    assert evaluate(word, {}, [(1.0, "mode", "x->manual: pilot")]) == []
    e = Expectations(events=(EventExpectation(event="fault_on"),))
    assert evaluate(e, {}, [(3.0, "fault_on", "flow_loss")]) == []
    assert evaluate(e, {}, [(3.0, "fault_off", "flow_loss")]) == ["event 'fault_on' did not happen"]


@pytest.mark.parametrize("path", sorted(p for p in (ROOT / "missions").rglob("*.yaml") if "campaigns" not in p.parts), ids=lambda p: p.name)
def test_every_shipped_expectation_can_pass_and_can_fail(path: Path) -> None:
    """No shipped expect: is vacuous: a perfect flight passes, a bad one fails."""
    spec = load_mission(path)
    e = spec.expect
    names = [d.name for d in spec.disturbances]
    perfect_d = [_dist(n, 0.6, 1.0) for n in names]
    perfect = {w: summary(rmse=1e-4, avme=1e-3, deg=1e-3, disturbances=perfect_d) for w in windows_needed(e)}
    events = [(ee.window_s[0] if ee.window_s else 1.0, ee.event, ee.detail or "x") for ee in e.events]
    if e.failsafe:
        events.append((15.0, "failsafe", e.failsafe))
    bad_d = [_dist(n, 5.0, None) for n in names]
    bad = {w: summary(rmse=5.0, avme=9.0, deg=50.0, disturbances=bad_d) for w in windows_needed(e)}
    # a perfect flight passes only if the disturbance peaks it expects are the ones it got
    out = evaluate(e, perfect, events)
    assert [m for m in out if "peak" not in m] == []
    assert evaluate(e, bad, [(9.0, "failsafe", "battery_low")]) != []
