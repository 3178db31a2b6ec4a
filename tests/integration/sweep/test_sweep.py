"""``flightstack sweep`` end to end: the smoke campaign on the process pool (with report and
replay), the same flights on a Dask LocalCluster giving identical rows, a worker killed
mid-campaign, Ctrl-C and --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from flightstack.sweep import results as R
from flightstack.sweep.campaign import load_campaign
from flightstack.sweep.runners import run_campaign, run_pool
from flightstack.sweep.worker import fly_sample

ROOT = Path(__file__).resolve().parents[3]
SMOKE = ROOT / "missions" / "campaigns" / "smoke.yaml"
CLI = [sys.executable, "-m", "flightstack.cli"]


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _what(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without where/how long each flight ran."""
    return [{k: v for k, v in r.items() if k not in R.RUN_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("smoke") / "run"
    r = _cli("sweep", str(SMOKE), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_smoke_campaign_flies_every_sample_into_the_table(smoke_dir: Path) -> None:
    c = load_campaign(SMOKE)
    rows = R.read_table(smoke_dir)
    assert [r["index"] for r in rows] == list(range(c.total))
    outcomes = {r["outcome"] for r in rows}
    assert outcomes <= {"completed", "failsafe", "lost", "crashed", "timeout", "refused"}
    assert "completed" in outcomes
    done = [r for r in rows if r["outcome"] == "completed"]
    for r in done:
        assert r["exit_code"] in (0, 1) and r["flight_time_s"] > 5.0
        assert 0.0 < r["rmse_true_x_m"] < 1.0 and r["max_excursion_m"] >= r["max_err_true_x_m"] - 1e-9
        assert r["touchdown_speed_m_s"] >= 0.0
    # parameters are columns; the base missions and grid cells are all there
    assert {"p_mass_frac", "p_estimator", "p_fault"} <= set(rows[0])
    assert {r["mission"] for r in rows} == {"takeoff_land", "default"}
    assert {r["p_estimator"] for r in rows} == {"paper", "fused"}
    # logs: every failure's, plus the worst completed ones (keep_logs: worst: 3)
    kept = [r for r in rows if r["log_dir"]]
    assert all((Path(r["log_dir"]) / "flight.csv").exists() for r in kept)
    assert {r["index"] for r in rows if r["outcome"] != "completed"} <= {r["index"] for r in kept}
    assert len([r for r in kept if r["outcome"] == "completed"]) == min(3, len(done))
    assert len(list((smoke_dir / "logs").iterdir())) == len(kept)
    meta = json.loads((smoke_dir / "campaign.json").read_text())
    assert meta["sha256"] == c.sha256 and meta["flights"] == c.total


def test_report_json_counts_with_wilson_intervals_and_figures(smoke_dir: Path, tmp_path: Path) -> None:
    md = tmp_path / "robustness.md"
    r = _cli("sweep", "report", str(smoke_dir), "--json", "--markdown", str(md))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    n = s["flights"]
    assert sum(x["count"] for x in s["outcomes"].values()) == n
    for x in s["outcomes"].values():
        lo, hi = x["ci95"]
        assert 0.0 <= lo <= x["rate"] <= hi <= 1.0
    assert len(s["cells"]) == 4 and s["worst"] and s["cost"]["flights_per_core_hour"] > 0
    for f in s["figures"]:
        assert Path(f).stat().st_size > 1000
    text = md.read_text()
    assert "| completed |" in text and "flightstack sweep report" in text and "--scheduler" in text


def test_replay_reflies_one_sample_identically_with_its_log(smoke_dir: Path) -> None:
    rows = R.read_table(smoke_dir)
    idx = next(r["index"] for r in rows if r["outcome"] == "completed")
    r = _cli("sweep", "replay", str(smoke_dir), str(idx))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "identical to the campaign's row" in r.stdout
    dest = smoke_dir / "replay" / f"{idx:06d}"
    assert (dest / "flight.csv").exists() and (dest / "report").is_dir()


def test_process_pool_and_dask_localcluster_give_identical_rows(tmp_path: Path) -> None:
    # both runs here, back to back (the fixture's run is minutes older: another code version
    # in a tree that is being edited would differ for that reason alone)
    c = load_campaign(SMOKE)
    n = 8
    run_campaign(c, tmp_path / "pool", workers=2, progress=False, limit=n)
    run_campaign(c, tmp_path / "dask", workers=2, executor="dask", progress=False, limit=n)
    pool_rows, dask_rows = R.read_table(tmp_path / "pool"), R.read_table(tmp_path / "dask")
    assert [r["index"] for r in dask_rows] == [r["index"] for r in pool_rows] == list(range(n))
    assert _what(pool_rows) == _what(dask_rows)
    assert {r["worker"] for r in dask_rows} != {r["worker"] for r in pool_rows}  # really elsewhere


# ---------------------------------------------------------------------------- dying workers


def _dies_on(task: dict[str, Any]) -> dict[str, Any]:
    """fly_sample, except that flight 1 kills its worker on the first attempt and flight 2 on
    every attempt (a real SIGKILL of the worker process, as the OOM killer would)."""
    marker = Path(task["log_dir"] + ".died")
    if task["index"] == 2 or (task["index"] == 1 and not marker.exists()):
        marker.write_text("x")
        os.kill(os.getpid(), signal.SIGKILL)
    return fly_sample(task)


def test_pool_retries_a_killed_worker_once_then_records_crashed(tmp_path: Path) -> None:
    c = load_campaign(SMOKE)
    out = tmp_path / "kill"
    run_campaign(c, out, workers=2, progress=False, limit=4, fly=_dies_on, start_method="fork")
    rows = {r["index"]: r for r in R.read_table(out)}
    assert sorted(rows) == [0, 1, 2, 3]
    assert rows[1]["attempts"] == 2 and "worker process died" not in rows[1]["message"]
    assert rows[2]["outcome"] == "crashed" and rows[2]["attempts"] == 2
    assert "worker process died on this flight 2 times (last: signal 9)" in rows[2]["message"]
    assert rows[0]["attempts"] == 1 and rows[3]["attempts"] == 1


def test_killing_a_worker_process_mid_campaign_from_outside(tmp_path: Path) -> None:
    """The campaign runs as the user runs it; a worker process is SIGKILLed while it flies."""
    import psutil

    out = tmp_path / "ext"
    p = subprocess.Popen([*CLI, "sweep", str(SMOKE), "--out", str(out), "--quiet", "--limit", "8"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        victims: list[Any] = []
        while time.monotonic() < deadline and not victims:
            journal = out / "rows.jsonl"
            if journal.exists() and journal.read_text().count("\n") >= 1:
                # the pool's workers (not the resource tracker); both, so a busy one is hit
                victims = [
                    k for k in psutil.Process(p.pid).children() if "spawn_main" in " ".join(k.cmdline())
                ]
            time.sleep(0.05)
        assert victims, "no worker process found"
        for v in victims:
            v.kill()
        stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stdout + stderr
    rows = R.read_table(out)
    assert [r["index"] for r in rows] == list(range(8))
    assert any(r["attempts"] == 2 for r in rows)  # the flight in the killed worker flew again


def test_ctrl_c_keeps_what_is_done_and_resume_finishes(tmp_path: Path) -> None:
    out = tmp_path / "stop"
    p = subprocess.Popen([*CLI, "sweep", str(SMOKE), "--out", str(out), "--quiet", "--limit", "10"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    journal = out / "rows.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (journal.exists() and journal.read_text().count("\n") >= 2):
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr
    assert "stopped" in stderr and "--resume" in stderr
    first = R.read_table(out)
    assert 2 <= len(first) < 10
    r = _cli("sweep", str(SMOKE), "--out", str(out), "--quiet", "--limit", "10")
    assert r.returncode == 2 and "--resume" in r.stderr  # refuses to overwrite
    r = _cli("sweep", str(SMOKE), "--out", str(out), "--quiet", "--resume", "--limit", "4")
    assert r.returncode == 0, r.stderr
    rows = R.read_table(out)
    assert [x["index"] for x in rows] == list(range(len(first) + 4))  # the missing ones, in order
    assert _what(rows[: len(first)]) == _what(first)


def test_pool_of_no_tasks_is_a_no_op() -> None:
    got: list[Any] = []
    run_pool([], got.append, workers=2)
    assert got == []
