"""Honest outcomes on real lockstep flights (issue 14 item 9, reproducer 8; issue 20 item 4), and
``check`` agreeing with ``run`` on edge missions (issue 14 item 9).

- a 10 N side force pushes the vehicle out of the fence: the outcome line, the whole-flight
  section and the warnings say fly_away, exit 1;
- a log file that stops growing (RLIMIT_FSIZE, the per-process form of a full disk): the flight
  flies on, the outcome line names the dropped rows, exit 1;
- every edge mission ``check`` refuses, ``run`` refuses with the same one-line error before
  anything is armed (no log); every one ``check`` accepts, ``run`` flies (not exit 2).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import EXIT_FAIL, fly_mission

ROOT = Path(__file__).resolve().parents[3]

FLYAWAY = """name: side_force_flyaway
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 8}
  - land: {}
disturbances:
  - {name: shove, point: force_y, kind: step, magnitude_n: 10, start_s: 4.0, end_s: 8.0}
"""


def _cli(*args: str, preexec: object = None, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flightstack.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        preexec_fn=preexec,  # type: ignore[arg-type]
    )


def test_a_side_force_fly_away_is_named_and_exits_1(tmp_path: Path) -> None:
    mission = tmp_path / "flyaway.yaml"
    mission.write_text(FLYAWAY)
    log = tmp_path / "flyaway.csv"
    res = fly_mission(
        load_mission(mission), mission_path=str(mission), uri=parse_backend_uri("sim"), flow_url=None,
        log_path=log, seed=0, realtime=False,
    )  # fmt: skip
    assert res.exit_code == EXIT_FAIL
    assert "fly_away: truth left the geofence by up to" in res.message
    assert res.summary is not None
    wf = res.summary["whole_flight"]
    assert wf["max_outside_fence_true_m"] > 1.0 and "fly_away" in wf["warnings"]
    # the same from the report of the log on its own (printed and JSON)
    out = _cli("report", str(log), "--json")
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    assert obj["whole_flight"]["max_outside_fence_true_m"] == pytest.approx(wf["max_outside_fence_true_m"])
    assert any(w.startswith("fly_away:") for w in obj["warnings"])
    text = _cli("report", str(log)).stdout
    assert "whole flight" in text and "warnings: fly_away" in text


def _small_files() -> None:
    # files this process writes stop growing at 400 kB: the CSV fills up mid-flight, the events
    # and meta files (a few kB) are still written; Python ignores SIGXFSZ, so writes fail (EFBIG)
    resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))


def test_a_full_log_keeps_flying_and_says_so(tmp_path: Path) -> None:
    log = tmp_path / "full.csv"
    out = _cli(
        "run", "missions/examples/takeoff_land.yaml", "--log", str(log), "--quiet", preexec=_small_files
    )
    assert out.returncode == EXIT_FAIL, out.stdout + out.stderr
    first = out.stdout.splitlines()[0]
    assert "rows_dropped: " in first and "log rows could not be written" in first
    meta = json.loads(Path(str(log) + ".meta.json").read_text())
    dropped = meta["log"]["dropped_rows"]
    assert dropped > 100
    assert f"rows_dropped: {dropped} log rows" in first
    # the flight itself went on to the end: the events file has the touchdown's mode change
    events = Path(str(log) + ".events.csv").read_text()
    assert "->land" in events


# (file name, mission text); the refused ones come with the text their error must contain
EDGE_REFUSED = {
    "bad_override_value.yaml": (
        "name: e1\ncontroller: {overrides: {x.lambda_per_s: -1.0}}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 2}\n  - land: {}\n",
        ":2: controller.overrides.x.lambda_per_s: lambda_per_s: must be a finite number > 0",
    ),
    "unknown_override.yaml": (
        "name: e2\ncontroller:\n  overrides:\n    y.nonsense_m: 1.0\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 2}\n  - land: {}\n",
        ":4: controller.overrides.y.nonsense_m: unknown parameter",
    ),
    "payload_too_heavy.yaml": (
        "name: e3\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 2}\n  - land: {}\n"
        "sim: {payload_change: {t_s: 1.0, mass_kg: 5.0}}\n",
        ":6: sim.payload_change.mass_kg:",
    ),
}
EDGE_ACCEPTED = {
    # the lead makes take-off straight into land fly; check must not refuse it
    "takeoff_land_only.yaml": "name: e4\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - land: {}\n",
    "override_ok.yaml": (
        "name: e5\ncontroller: {overrides: {x.lambda_per_s: 2.0}}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 1}\n  - land: {}\n"
    ),
}


def test_check_and_run_agree_on_edge_missions(tmp_path: Path) -> None:
    for name, (text, message) in EDGE_REFUSED.items():
        path = tmp_path / name
        path.write_text(text)
        chk = _cli("check", str(path))
        assert chk.returncode == 2 and message in chk.stderr, (name, chk.stderr)
        assert len(chk.stderr.strip().splitlines()) == 1
        log = tmp_path / (name + ".csv")
        run = _cli("run", str(path), "--log", str(log), "--quiet")
        assert run.returncode == 2 and message in run.stderr, (name, run.stdout + run.stderr)
        assert not log.exists()  # refused before the backend: nothing armed, no log
    for name, text in EDGE_ACCEPTED.items():
        path = tmp_path / name
        path.write_text(text)
        chk = _cli("check", str(path))
        assert chk.returncode == 0 and chk.stdout.strip() == f"OK {path}", (name, chk.stderr)
        log = tmp_path / (name + ".csv")
        run = _cli("run", str(path), "--log", str(log), "--quiet", "--max-duration", "30")
        assert run.returncode != 2, (name, run.stdout + run.stderr)
        assert log.exists()  # it flew (armed, logged)
