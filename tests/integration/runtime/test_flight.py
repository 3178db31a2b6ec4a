"""End-to-end flights through the runtime on the lockstep simulator."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.log.columns import REQUIRED_COLUMNS, TRUTH_COLUMNS
from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

ROOT = Path(__file__).resolve().parents[3]
MISSIONS = ROOT / "missions"


def _cli(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flightstack.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_default_mission_completes_with_every_column(tmp_path: Path) -> None:
    log = tmp_path / "default.csv"
    out = _cli("run", str(MISSIONS / "default.yaml"), "--log", str(log))
    assert out.returncode == 0, out.stdout + out.stderr
    rows = _rows(log)
    header = list(rows[0].keys())
    for col in (*REQUIRED_COLUMNS, *TRUTH_COLUMNS):
        assert col in header
    modes = {r["mode"] for r in rows}
    assert {"takeoff", "mission", "land"} <= modes
    assert rows[-1]["mode"] == "disarmed"
    # ends on the ground
    assert abs(float(rows[-1]["z_true_m"])) < 0.05
    meta = json.loads((tmp_path / "default.csv.meta.json").read_text())
    assert meta["backend"] == "sim" and meta["seed"] == 0 and len(meta["mission_sha256"]) == 64
    events = (tmp_path / "default.csv.events.csv").read_text()
    assert "takeoff->mission" in events


def test_same_seed_same_log_different_seed_differs(tmp_path: Path) -> None:
    spec = load_mission(MISSIONS / "examples" / "takeoff_land.yaml")
    logs = []
    for i, seed in enumerate((5, 5, 6)):
        p = tmp_path / f"l{i}.csv"
        fly_mission(
            spec, mission_path=str(MISSIONS / "examples" / "takeoff_land.yaml"), uri=parse_backend_uri("sim"),
            flow_url=None, log_path=p, seed=seed, realtime=False,
        )  # fmt: skip
        logs.append(p.read_bytes())
    assert logs[0] == logs[1]
    assert logs[0] != logs[2]


def test_task_crash_takes_safe_path_and_keeps_every_row(tmp_path: Path) -> None:
    spec = load_mission(MISSIONS / "paper" / "case2_hover.yaml")
    log = tmp_path / "crash.csv"
    crash_at = 8.0

    def tick(mt: float) -> None:
        if mt >= crash_at:
            raise RuntimeError("injected failure")

    res = fly_mission(
        spec, mission_path=str(MISSIONS / "paper" / "case2_hover.yaml"), uri=parse_backend_uri("sim"),
        flow_url=None, log_path=log, seed=1, realtime=False, test_hooks={"position_tick": tick},
    )  # fmt: skip
    assert res.exit_code == 1
    assert "injected failure" in res.message
    rows = _rows(log)
    ts = [float(r["t_s"]) for r in rows]
    # every position tick up to the failure is on disk, at 100 Hz without gaps
    before = [t for t in ts if t < crash_at]
    assert before[-1] == pytest.approx(crash_at - 0.01, abs=0.011)
    assert len(before) == pytest.approx(crash_at * 100, abs=2)
    assert all(b - a == pytest.approx(0.01, abs=1e-6) for a, b in zip(before, before[1:], strict=False))
    # then the safe path in the air with nobody else to fly: a logged blind descent, never a
    # disarm in the air, down to the land detector's landed, then the disarm
    events = (tmp_path / "crash.csv.events.csv").read_text()
    assert "task crash" in events and "safe_path" in events and "blind descent landed" in events
    after = [r for r in rows if float(r["t_s"]) >= crash_at]
    assert after and all(r["phase"] == "blind_descent" for r in after[:-1])
    assert rows[-1]["mode"] == "disarmed" and float(rows[-1]["z_true_m"]) > -0.05
    assert float(ts[-1]) - crash_at < 15.0


def test_lockstep_is_much_faster_than_real_time(tmp_path: Path) -> None:
    import time

    spec = load_mission(MISSIONS / "paper" / "case2_hover.yaml")
    t0 = time.perf_counter()
    res = fly_mission(
        spec, mission_path=str(MISSIONS / "paper" / "case2_hover.yaml"), uri=parse_backend_uri("sim"),
        flow_url=None, log_path=tmp_path / "h.csv", seed=0, realtime=False, max_duration_s=20.0,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    rows = _rows(tmp_path / "h.csv")
    sim_s = float(rows[-1]["t_s"])
    assert sim_s >= 19.9
    # not a timing target (the benchmark reports those), just "lockstep, not paced": a paced
    # run could not finish 20 s of flight in under 20 s of wall time
    assert wall < sim_s
    assert res.outcome.stats["attitude"]["rate_hz"] == pytest.approx(500.0, rel=1e-6)
    assert res.outcome.stats["position"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)


def test_realtime_mode_runs_paced(tmp_path: Path) -> None:
    import time

    spec = load_mission(MISSIONS / "examples" / "takeoff_land.yaml")
    t0 = time.perf_counter()
    res = fly_mission(
        spec, mission_path="missions/examples/takeoff_land.yaml", uri=parse_backend_uri("sim"),
        flow_url=None, log_path=tmp_path / "rt.csv", seed=0, realtime=True, max_duration_s=3.0,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    assert wall >= 3.0  # paced: wall time at least flight time
    st = res.outcome.stats["attitude"]
    assert st["ticks"] > 1000
    assert 450.0 < st["rate_hz"] < 550.0
    rows = _rows(tmp_path / "rt.csv")
    assert float(rows[-1]["t_s"]) >= 2.9


@pytest.mark.parametrize(
    ("args", "code", "needle"),
    [
        (["run", "missions/default.yaml", "--seed", "-3"], 2, "seed"),
        (["run", "missions/default.yaml", "--backend", "warp:9"], 2, "unknown backend"),
        (["run", "missions/nope.yaml"], 2, "nope.yaml"),
        (
            ["run", "missions/default.yaml", "--backend", "px4:udpin://127.0.0.1:1", "--max-duration", "x"],
            2,
            "positive",
        ),
        (["check", "missions/default.yaml"], 0, ""),
        (["report", "does/not/exist.csv"], 2, "exist"),
    ],
)
def test_cli_errors_are_one_line(args: list[str], code: int, needle: str) -> None:
    out = _cli(*args)
    assert out.returncode == code, out.stderr
    if code:
        lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1, out.stderr
        assert needle in lines[0]
        assert "Traceback" not in out.stderr


def test_log_values_are_round_trip_floats(tmp_path: Path) -> None:
    log = tmp_path / "rt.csv"
    out = _cli("run", str(MISSIONS / "examples" / "takeoff_land.yaml"), "--log", str(log))
    assert out.returncode == 0, out.stdout + out.stderr
    for r in _rows(log)[:50]:
        v = r["x_true_m"]
        assert repr(float(v)) == v
        assert math.isfinite(float(r["t_s"]))
