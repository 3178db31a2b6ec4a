"""The report's whole-flight section and its warnings, on logs written by the real FlightLog.

Each log is a flight shaped to show one thing (a fly-away whose mission window is 0.7 s long, a
hard landing, a vehicle that never lifts, a drifting estimate, a hardware log without truth);
the expected figures are computed here independently of flightstack.report.metrics.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from flightstack.log.writer import FlightLog, meta_path
from flightstack.report import metrics
from flightstack.report.cli import report_main
from flightstack.report.metrics import load_log, summarize_file, summary

RATE_HZ = 100
FENCE = {
    "x_min_m": -3.0,
    "x_max_m": 3.0,
    "y_min_m": -3.0,
    "y_max_m": 3.0,
    "radius_m": None,
    "max_altitude_m": 2.5,
}

# A row function: t -> (mode, ref xyz, estimate xyz, truth xyz, truth vz, range)
RowFn = Callable[[float], tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]]


def write_flight(
    path: Path, rows: RowFn, t_end_s: float, *, truth: bool = True, fence: dict | None = FENCE
) -> Path:
    n = int(round(t_end_s * RATE_HZ)) + 1
    with FlightLog(path, truth=truth) as log:
        meta: dict = {"backend": "sim" if truth else "px4:udpin://0.0.0.0:14540", "seed": 0}
        if fence is not None:
            meta["mission"] = {"name": "synthetic", "geofence": fence}
        log.write_meta(meta)
        last = None
        for i in range(n):
            t = i / RATE_HZ
            mode, ref, est, tru, vz, rng = rows(t)
            if mode != last:
                log.event(t, "mode", f"{last}->{mode}: synthetic")
                last = mode
            v: dict[str, object] = {c: 0.0 for c in log.columns}
            v.update(t_s=t, mode=mode, phase="", range_m=rng)
            v.update(x_ref_m=ref[0], y_ref_m=ref[1], z_ref_m=ref[2], x_m=est[0], y_m=est[1], z_m=est[2])
            if truth:
                v.update(x_true_m=tru[0], y_true_m=tru[1], z_true_m=tru[2], vz_true_m_s=vz)
            log.write_row([v[c] for c in log.columns])  # type: ignore[misc]
    return path


def fly_away(t: float) -> tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
    """Reproducer 8's shape: take-off 0-2 s, 0.7 s of mission, then hold on a frozen estimate
    while the vehicle climbs at 2 m/s to 69 m and drifts north 18 m; lands at 0.3 m/s from 60 s."""
    ref = (0.0, 0.0, -0.7)
    est = (0.0, 0.0, -0.48)  # frozen
    if t < 2.0:
        h = 0.35 * t
        return "takeoff", (0.0, 0.0, -0.35 * t), (0.0, 0.0, -h), (0.0, 0.0, -h), -0.35, h + 0.25
    if t < 2.7:
        return "mission", ref, (0.0, 0.0, -0.7), (0.0, 0.0, -0.7), 0.0, 0.95
    if t < 36.8:
        h = 0.7 + 2.0 * (t - 2.7)
        x = min(18.0, 0.6 * (t - 2.7))
        return "hold", ref, est, (x, 0.0, -h), -2.0, 4.0
    if t < 60.0:
        return "hold", ref, est, (18.0, 0.0, -68.9), 0.0, 4.0
    h = max(0.0, 68.9 - 0.3 * (t - 60.0))
    mode = "land" if h > 0.0 else "disarmed"
    return mode, ref, est, (18.0, 0.0, -h), 0.3 if h > 0 else 0.0, 4.0


@pytest.fixture(scope="module")
def flyaway_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_flight(tmp_path_factory.mktemp("fa") / "flyaway.csv", fly_away, 300.0)


def test_a_fly_away_is_in_the_whole_flight_section_and_the_warnings(flyaway_log: Path) -> None:
    # Reproducer 8: the mission window covers 0.7 s and its figures look fine; the whole-flight
    # section shows the 69 m climb and the 18 m drift out of the fence, and warnings name it.
    log = flyaway_log
    s = summary(load_log(log))
    assert s["duration_s"] == pytest.approx(0.69, abs=0.011)  # the mission window alone hides it
    wf = s["whole_flight"]
    assert wf["max_altitude_true_m"] == pytest.approx(68.9)
    # farthest from the fence: 15 m north of x_max and 66.4 m above max_altitude
    assert wf["max_outside_fence_true_m"] == pytest.approx(math.hypot(18.0 - 3.0, 68.9 - 2.5), rel=1e-9)
    assert wf["first_outside_fence_true_t_s"] == pytest.approx(2.7 + (2.5 - 0.7) / 2.0, abs=0.011)
    assert wf["max_excursion_true_m"] == pytest.approx(math.hypot(18.0, 68.9 - 0.7), rel=1e-9)
    assert wf["max_divergence_m"] == pytest.approx(math.hypot(18.0, 68.9 - 0.48), rel=1e-9)
    assert wf["max_outside_fence_m"] == 0.0  # the estimate never left: why the fence never tripped
    assert wf["touchdown_speed_true_m_s"] == pytest.approx(0.3)
    assert wf["touchdowns_true"] == 1
    assert wf["ended_on_ground_true"] is True
    # airborne while above 0.05 m: from 0.05 / 0.35 s after take-off to 0.05 / 0.3 s before touchdown
    t_land = 60.0 + 68.9 / 0.3
    assert wf["time_airborne_true_s"] == pytest.approx(t_land - 0.05 / 0.3 - 0.05 / 0.35, abs=0.02)
    assert wf["warnings"] == ["fly_away", "estimate_divergence"]
    assert any(w.startswith("fly_away: truth left the geofence by up to 68.07 m") for w in s["warnings"])
    assert metrics.failing_warnings(s) and metrics.failing_warnings(s)[0].startswith("fly_away")
    json.dumps(s, allow_nan=False)


def test_the_cli_prints_and_emits_the_whole_flight_section(
    flyaway_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = flyaway_log
    assert report_main(str(log), None, None, True) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["whole_flight"]["warnings"][0] == "fly_away"
    assert report_main(str(log), None, None, False) == 0
    text = capsys.readouterr().out
    assert "whole flight" in text and "68.900 m" in text
    assert "warnings: fly_away, estimate_divergence" in text
    assert "warning: fly_away: truth left the geofence" in text


@pytest.mark.parametrize(("which", "chunk_rows"), [("landing", 1), ("landing", 7), ("flyaway", 97)])
def test_whole_flight_figures_do_not_depend_on_chunk_boundaries(
    flyaway_log: Path, tmp_path: Path, which: str, chunk_rows: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # touchdown detection and airborne time carry one row of state across chunks
    log = flyaway_log if which == "flyaway" else write_flight(tmp_path / "l.csv", _landing(1.6), 9.0)
    expected = summary(load_log(log))["whole_flight"]
    assert expected["touchdowns_true"] == 1
    monkeypatch.setattr(metrics, "CHUNK_ROWS", chunk_rows)
    streamed, _ = summarize_file(log)
    got = streamed[None]["whole_flight"]
    assert list(got) == list(expected)
    for k, v in expected.items():
        if isinstance(v, float):
            assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-9), k
        else:
            assert got[k] == v, k


def _landing(speed_m_s: float) -> RowFn:
    def rows(t: float) -> tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
        if t < 2.0:
            h = 0.5 * t
            return "takeoff", (0.0, 0.0, -h), (0.0, 0.0, -h), (0.0, 0.0, -h), -0.5, h
        if t < 4.0:
            return "mission", (0.0, 0.0, -1.0), (0.0, 0.0, -1.0), (0.0, 0.0, -1.0), 0.0, 1.0
        h = max(0.0, 1.0 - speed_m_s * (t - 4.0))
        vz = speed_m_s if h > 0.0 else 0.0  # the gear stops the vehicle on contact
        return ("land" if h > 0 else "disarmed"), (0.0, 0.0, -h), (0.0, 0.0, -h), (0.0, 0.0, -h), vz, h

    return rows


@pytest.mark.parametrize(("speed", "hard"), [(0.3, False), (1.6, True)])
def test_touchdown_speed_and_hard_landing(tmp_path: Path, speed: float, hard: bool) -> None:
    s = summary(load_log(write_flight(tmp_path / "l.csv", _landing(speed), 9.0)))
    wf = s["whole_flight"]
    assert wf["touchdown_speed_true_m_s"] == pytest.approx(speed)
    assert wf["touchdowns_true"] == 1
    assert ("hard_landing" in wf["warnings"]) is hard
    assert not metrics.failing_warnings(s)  # a hard landing is reported, not a lost vehicle


def test_a_vehicle_that_never_lifts_is_never_airborne(tmp_path: Path) -> None:
    # Reproducer 5's shape: take-off commanded, the estimate climbs (it drifts), truth stays at 0
    def rows(t: float) -> tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
        mode = "takeoff" if t < 2.0 else "mission" if t < 8.0 else "land"
        h = min(0.7, 0.35 * t)
        return mode, (0.0, 0.0, -h), (0.0, 0.0, -h), (0.0, 0.0, 0.0), 0.0, 0.25

    for truth in (True, False):
        s = summary(load_log(write_flight(tmp_path / f"n{truth}.csv", rows, 10.0, truth=truth)))
        wf = s["whole_flight"]
        assert wf["airborne"] is False and wf["airborne_source"] == ("truth" if truth else "sonar")
        assert "never_airborne" in wf["warnings"]
        assert any(w.startswith("never_airborne") for w in metrics.failing_warnings(s))
        if truth:
            assert wf["time_airborne_true_s"] == 0.0 and wf["max_altitude_true_m"] == 0.0
            assert wf["touchdowns_true"] == 0 and wf["touchdown_speed_true_m_s"] is None


def test_without_truth_the_truth_figures_are_null_and_say_why(tmp_path: Path) -> None:
    s = summary(load_log(write_flight(tmp_path / "hw.csv", _landing(0.3), 9.0, truth=False)))
    wf = s["whole_flight"]
    for k in (
        "max_excursion_true_m",
        "max_outside_fence_true_m",
        "max_altitude_true_m",
        "touchdown_speed_true_m_s",
        "time_airborne_true_s",
        "max_divergence_m",
    ):
        assert wf[k] is None, k
    assert "no truth columns" in wf["truth_note"]
    assert wf["max_altitude_m"] == pytest.approx(1.0)  # the estimate's figures are still there
    assert wf["airborne"] is True and wf["airborne_source"] == "sonar"
    assert wf["warnings"] == []


def test_estimate_divergence_and_excursion_fly_away_inside_a_big_fence(tmp_path: Path) -> None:
    big = {**FENCE, "x_min_m": -50.0, "x_max_m": 50.0, "y_min_m": -50.0, "y_max_m": 50.0}

    def rows(t: float) -> tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
        if t < 1.0:
            return "takeoff", (0.0, 0.0, -0.7 * t), (0.0, 0.0, -0.7 * t), (0.0, 0.0, -0.7 * t), -0.7, 0.7 * t
        drift = min(4.0, 0.5 * (t - 1.0))  # truth pushed 4 m east; the estimate follows it at 80 %
        return "mission", (0.0, 0.0, -0.7), (0.0, 0.8 * drift, -0.7), (0.0, drift, -0.7), 0.0, 0.7

    s = summary(load_log(write_flight(tmp_path / "d.csv", rows, 12.0, fence=big)))
    wf = s["whole_flight"]
    assert wf["max_outside_fence_true_m"] == 0.0
    assert wf["max_excursion_true_m"] == pytest.approx(4.0)
    assert wf["max_divergence_m"] == pytest.approx(0.8)
    assert wf["warnings"] == ["fly_away", "estimate_divergence"]
    assert "from the reference" in s["warnings"][0] and "limit 3 m" in s["warnings"][0]
    assert wf["ended_on_ground_true"] is False  # the log ends in the air: said so


def test_dropped_rows_and_a_missing_fence_are_reported(tmp_path: Path) -> None:
    log = write_flight(tmp_path / "r.csv", _landing(0.3), 9.0, fence=None)
    mp = meta_path(log)
    meta = json.loads(mp.read_text())
    assert meta["log"]["dropped_rows"] == 0
    meta["log"]["dropped_rows"] = 4251  # what the writer counts when the disk fills (test_judge flies one)
    mp.write_text(json.dumps(meta))
    s = summary(load_log(log))
    wf = s["whole_flight"]
    assert wf["rows_dropped"] == 4251 and "rows_dropped" in wf["warnings"]
    assert any("4251 log rows" in w for w in metrics.failing_warnings(s))
    assert wf["fence"] is None and "no mission.geofence" in wf["fence_note"]
    assert wf["max_outside_fence_true_m"] is None


def test_no_mission_rows_still_reports_the_whole_flight(tmp_path: Path) -> None:
    # a take-off that never completed: the tracking figures are null, the whole flight is there
    def rows(t: float) -> tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
        return (
            ("takeoff" if t < 3.0 else "disarmed"),
            (0.0, 0.0, -0.5),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            0.0,
            0.25,
        )

    s = summary(load_log(write_flight(tmp_path / "t.csv", rows, 4.0)))
    assert s["n_samples"] == 0 and s["window_s"] is None and s["rmse_m"]["x"] is None
    assert any("no rows in mode 'mission'" in w for w in s["warnings"])
    assert s["whole_flight"]["warnings"] == ["never_airborne"]
    assert np.isfinite(s["whole_flight"]["max_excursion_true_m"])
