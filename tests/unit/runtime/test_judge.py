"""``judge``: the outcome line and exit code of a flight, from constructed outcomes on logs written
by the real FlightLog (a clean flight, a fly-away, a hard landing).

The flights themselves (a fly-away pushed out of the fence, a disk that fills) are in
tests/integration/runtime/test_honest_outcomes.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightstack.core.errors import LinkLost
from flightstack.log.writer import FlightLog
from flightstack.mission.schema import load_mission
from flightstack.runtime.app import FlightOutcome
from flightstack.runtime.run import EXIT_BACKEND, EXIT_FAIL, EXIT_OK, judge

ROOT = Path(__file__).resolve().parents[3]
SPEC = load_mission(ROOT / "missions" / "examples" / "takeoff_land.yaml")
FENCE = {
    "x_min_m": -3.0,
    "x_max_m": 3.0,
    "y_min_m": -3.0,
    "y_max_m": 3.0,
    "radius_m": None,
    "max_altitude_m": 2.5,
}


def _log(path: Path, *, climb_to_m: float = 0.7, touchdown_m_s: float = 0.3) -> Path:
    """Take-off 0-2 s, hover (mission) 2-7 s with truth rising to ``climb_to_m`` by 7 s, land at
    ``touchdown_m_s``; 100 Hz rows, truth = estimate except for the climb."""
    with FlightLog(path, truth=True) as log:
        log.write_meta({"backend": "sim", "seed": 0, "mission": {"geofence": FENCE}})
        t = 0.0
        h_true = 0.0
        while True:
            if t < 2.0:
                mode, ref_h, h_true, vz = "takeoff", 0.35 * t, 0.35 * t, -0.35
            elif t < 7.0:
                mode, ref_h = "mission", 0.7
                h_true = 0.7 + (climb_to_m - 0.7) * (t - 2.0) / 5.0
                vz = -(climb_to_m - 0.7) / 5.0
            else:
                mode, ref_h = "land", max(0.0, h_true - touchdown_m_s * 0.01)
                h_true = max(0.0, h_true - touchdown_m_s * 0.01)
                vz = touchdown_m_s if h_true > 0.0 else 0.0
            row: dict[str, object] = {c: 0.0 for c in log.columns}
            row.update(t_s=round(t, 2), mode=mode, phase="", range_m=0.25 + h_true)
            row.update(z_ref_m=-ref_h, z_m=-min(ref_h, 0.7), z_true_m=-h_true, vz_true_m_s=vz)
            log.write_row([row[c] for c in log.columns])  # type: ignore[misc]
            if mode == "land" and h_true == 0.0:
                break
            t += 0.01
    return path


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _log(tmp_path_factory.mktemp("j") / "clean.csv")


@pytest.fixture(scope="module")
def flyaway(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _log(tmp_path_factory.mktemp("j") / "flyaway.csv", climb_to_m=40.0)


def _done(**kw: object) -> FlightOutcome:
    o = FlightOutcome(completed=True, end_mode="disarmed", landed_disarmed=True)
    o.stats = {"position": {"rate_hz": 100.0}}
    for k, v in kw.items():
        setattr(o, k, v)
    return o


def test_a_clean_flight_exits_0(clean: Path) -> None:
    r = judge(SPEC, _done(), clean, None)
    assert (r.exit_code, r.message) == (
        EXIT_OK,
        "mission completed; expectations held (position loop 100 Hz)",
    )
    assert r.warnings == []
    assert "whole flight     max excursion" in r.render()


def test_takeoff_failed(clean: Path) -> None:
    r = judge(
        SPEC, _done(completed=False, takeoff_failed="not airborne within 5 s of take-off thrust"), clean, None
    )
    assert (r.exit_code, r.message) == (
        EXIT_FAIL,
        "take-off failed: not airborne within 5 s of take-off thrust",
    )
    r = judge(SPEC, _done(takeoff_failed="take-off failed: sonar did not rise"), clean, None)
    assert r.message == "take-off failed: sonar did not rise"


@pytest.mark.parametrize("stop", ["land_now", "stop"])
def test_an_operator_stop_is_never_exit_0(clean: Path, stop: str) -> None:
    # reproducer 8: SIGINT "land now" ended exit 0 "mission completed; expectations held"
    r = judge(SPEC, _done(operator_stop=stop), clean, None)
    assert (r.exit_code, r.message) == (EXIT_FAIL, "stopped by operator: landed")
    r = judge(
        SPEC,
        _done(operator_stop=stop, landed_disarmed=False, end_mode="manual", safe_actions=["hand_over"]),
        clean,
        None,
    )
    assert r.exit_code == EXIT_FAIL
    assert r.message.startswith(f"stopped by operator: {stop.replace('_', ' ')}, not landed and disarmed")
    assert "ended in manual; safe path: hand_over" in r.message


def test_truth_outside_the_fence_exits_1_and_is_named(flyaway: Path) -> None:
    r = judge(SPEC, _done(), flyaway, None)
    assert r.exit_code == EXIT_FAIL
    assert r.message.startswith(
        "mission flown, but the flight failed; fly_away: truth left the geofence by up to"
    )
    assert r.summary is not None and r.summary["whole_flight"]["max_altitude_true_m"] == pytest.approx(
        40.0, abs=0.01
    )
    # on top of another failure the fly-away is still named in the outcome line
    r = judge(SPEC, _done(failsafes=["estimator_unhealthy"]), flyaway, None)
    assert r.message.startswith("failsafe: estimator_unhealthy; fly_away: ")
    # link lost stays exit 3 (3 wins over 1), and says it
    r = judge(SPEC, _done(link_lost=True, error=LinkLost("no heartbeat for 1.5 s")), flyaway, None)
    assert r.exit_code == EXIT_BACKEND and "fly_away" in r.message


def test_dropped_rows_exit_1_even_when_the_meta_does_not_say(clean: Path) -> None:
    r = judge(SPEC, _done(), clean, None, rows_dropped=4251)
    assert r.exit_code == EXIT_FAIL
    assert r.message.endswith("; rows_dropped: 4251 log rows could not be written (log writer)")


def test_a_hard_landing_is_printed_but_not_a_failure(tmp_path: Path) -> None:
    r = judge(SPEC, _done(), _log(tmp_path / "hard.csv", touchdown_m_s=1.8), None)
    assert r.exit_code == EXIT_OK
    assert [w.split(":")[0] for w in r.warnings] == ["hard_landing"]
    assert "warning: hard_landing: touchdown at 1.80 m/s" in r.render()


def test_no_mission_rows_is_judged_not_crashed(tmp_path: Path) -> None:
    # a take-off + land mission used to fail with "could not evaluate the log: no rows in mode
    # 'mission'"; now the tracking limits fail on null figures and the whole flight is reported
    path = tmp_path / "t.csv"
    with FlightLog(path, truth=True) as log:
        log.write_meta({"backend": "sim", "seed": 0, "mission": {"geofence": FENCE}})
        for i in range(300):
            row: dict[str, object] = {c: 0.0 for c in log.columns}
            h = 0.7 * math.sin(math.pi * i / 299)
            row.update(t_s=i / 100, mode="takeoff" if i < 150 else "land", phase="", z_m=-h, z_true_m=-h)
            log.write_row([row[c] for c in log.columns])  # type: ignore[misc]
    r = judge(SPEC, _done(), path, None)
    assert r.exit_code == EXIT_FAIL and r.message == "mission flown; expectations failed"
    assert r.failures == ["rmse_m.x: not in the report over the mission rows (limit 0.1 m)"] + [
        f"rmse_m.{a}: not in the report over the mission rows (limit {v:g} m)"
        for a, v in (("y", 0.1), ("z", 0.05))
    ]
    assert r.summary is not None and r.summary["whole_flight"]["airborne"] is True
