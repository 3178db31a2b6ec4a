"""Safety scenarios end to end on the lockstep simulator (issue 9), judged from the log."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
SAFETY = ROOT / "missions" / "safety"


def _run(name: str, tmp: Path) -> tuple[int, dict[str, np.ndarray], list[tuple[float, str, str]], str]:
    log = tmp / f"{name}.csv"
    out = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "run", str(SAFETY / f"{name}.yaml"), "--log", str(log)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    with open(log, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for k in rows[0]:
        if k in ("mode", "phase"):
            cols[k] = np.array([r[k] for r in rows])
        else:
            cols[k] = np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])
    with open(str(log) + ".events.csv", newline="") as fh:
        events = [(float(r["t_s"]), r["event"], r["detail"]) for r in csv.DictReader(fh)]
    return out.returncode, cols, events, out.stdout + out.stderr


def _first(events: list[tuple[float, str, str]], event: str, needle: str) -> float:
    return next(t for t, e, d in events if e == event and needle in d)


def test_override_mid_circle_reengages_only_after_gate_without_jump(tmp_path: Path) -> None:
    code, c, ev, out = _run("override_circle", tmp_path)
    assert code == 0, out
    t_take = _first(ev, "pilot", "take_over")
    t_release = _first(ev, "pilot", "release")
    t_gate = _first(ev, "gate", "open")
    t_manual = _first(ev, "mode", "->manual")
    assert t_manual == t_take  # handed over on the same tick
    assert t_gate >= t_release  # never before the pilot let go
    modes = c["mode"]
    t = c["t_s"]
    manual = modes == "manual"
    assert t[manual][0] == t_take and t[manual][-1] < t_gate + 0.011
    # while manual, the stack sends nothing: no thrust / torque commands logged
    assert np.all(np.isnan(c["thrust_n"][manual]))
    # on re-engagement the reference starts at the vehicle, and neither it nor the estimate jumps
    k = int(np.argmax((t >= t_gate) & (modes == "hold")))
    assert abs(c["x_ref_m"][k] - c["x_m"][k]) < 0.05 and abs(c["y_ref_m"][k] - c["y_m"][k]) < 0.05
    auto = ~manual & np.isin(modes, ["mission", "hold"])
    for ax in ("x", "y", "z"):
        ref_steps = np.abs(np.diff(c[f"{ax}_ref_m"]))[auto[1:] & auto[:-1]]
        assert ref_steps.max() < 0.02, (ax, ref_steps.max())
        est_steps = np.abs(np.diff(c[f"{ax}_m"]))
        assert est_steps.max() < 0.05, (ax, est_steps.max())
    assert rows_end_disarmed(c)


def rows_end_disarmed(c: dict[str, np.ndarray]) -> bool:
    return bool(c["mode"][-1] == "disarmed" and abs(c["z_true_m"][-1]) < 0.05)


def test_flow_loss_holds_then_lands_inside_the_fence(tmp_path: Path) -> None:
    code, c, ev, out = _run("flow_loss", tmp_path)
    assert code == 0, out  # the mission names the failsafe it expects
    t_fs = _first(ev, "failsafe", "estimator_unhealthy")
    assert 15.0 <= t_fs <= 16.0  # flow lost at 15 s; the rule's set time is 0.5 s
    t_hold = _first(ev, "mode", "->hold")
    t_land = _first(ev, "mode", "->land")
    assert t_fs <= t_hold < t_land
    assert rows_end_disarmed(c)
    assert -2.0 <= c["x_true_m"][-1] <= 2.0 and -2.0 <= c["y_true_m"][-1] <= 2.0


def test_frozen_loop_drops_autonomy_within_deadline(tmp_path: Path) -> None:
    code, c, ev, out = _run("loop_freeze", tmp_path)
    assert code == 0, out
    t_manual = _first(ev, "mode", "->manual")
    assert 10.0 < t_manual <= 10.0 + 0.1 + 0.021  # loop timeout 0.1 s + one watchdog period
    assert _first(ev, "failsafe", "loop_stalled") == t_manual
    assert _first(ev, "gate", "open") > _first(ev, "pilot", "release")
    assert rows_end_disarmed(c)


def test_unexpected_failsafe_exits_1(tmp_path: Path) -> None:
    text = (
        (SAFETY / "flow_loss.yaml").read_text().replace("failsafe: estimator_unhealthy", "no_failsafe: true")
    )
    m = tmp_path / "flow_loss_unexpected.yaml"
    m.write_text(text)
    log = tmp_path / "u.csv"
    out = subprocess.run([sys.executable, "-m", "flightstack.cli", "run", str(m), "--log", str(log)],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert out.returncode == 1, out.stdout + out.stderr
    assert "estimator_unhealthy" in out.stdout
