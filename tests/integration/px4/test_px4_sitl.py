"""The stack against a real PX4 v1.15 SITL (SIH quadrotor): issue 15's "Must show".

Marked ``px4_sitl``: they run when ``PX4_SITL_DIR`` points at a PX4 build (docs/px4.md) and
skip with a clear message otherwise, so CI runs without one (``make test-px4-sitl`` runs them).
Each test starts its own PX4 instance on ports of its own, with stock parameters plus those
docs/px4.md names, and flies ``flightstack run`` as a user would (``rc: optional``: SITL has no
RC). Truth is SIH's own HIL_STATE_QUATERNION, for the figures only.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl import (  # noqa: E402
    Px4Sitl,
    SihTruth,
    TruthFlowSender,
    _free_udp_block,
    read_log,
    sitl_dir,
    truth_rmse,
)

from drivers.px4_watchdog import open_mavlink  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
FLIGHTSTACK = str(Path(sys.executable).with_name("flightstack"))
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
#: the parameter set docs/px4.md recommends for flying the stack on PX4 v1.15 (on top of stock)
DOC_PARAMS: dict[str, float] = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4, "EKF2_HGT_REF": 2, "EKF2_RNG_CTRL": 2}

pytestmark = [
    pytest.mark.px4_sitl,
    pytest.mark.skipif(
        sitl_dir() is None,
        reason="PX4_SITL_DIR is not set to a PX4 v1.15 SITL build (docs/px4.md: 'A real PX4 SITL')",
    ),
]


@pytest.fixture
def px4(tmp_path: Path) -> Any:
    root = sitl_dir()
    assert root is not None
    sitl = Px4Sitl(root, tmp_path / "px4", params=dict(DOC_PARAMS))
    sitl.start()
    truth = SihTruth(sitl.truth_port)
    yield sitl, truth
    truth.close()
    sitl.stop()


def _run(tmp: Path, sitl: Px4Sitl, mission: str, *extra: str, flow_port: int = 0,
         timeout_s: float = 300.0) -> tuple[Any, Path, float]:
    log = tmp / "flight.csv"
    t0 = time.monotonic()
    if flow_port:  # the companion estimator on the truth-derived PX4FLOW
        backend = f"px4:udpin://127.0.0.1:{sitl.offboard_port}"
        extra = ("--flow", f"udpin:127.0.0.1:{flow_port}", *extra)
    else:
        backend = f"px4:udpin://127.0.0.1:{sitl.offboard_port}?position=vehicle"
    r = subprocess.run(
        [FLIGHTSTACK, "run", mission, "--backend", backend, "--rc", "optional", "--log", str(log), "--quiet",
         *extra],
        cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout_s,
    )
    return r, log, t0


def sim_truth_rmse(mission: str, tmp: Path, window: tuple[float, float]) -> dict[str, float]:
    """The in-process simulator's truth vs reference RMSE on the same mission, window and modes."""
    log = tmp / "sim.csv"
    r = subprocess.run([FLIGHTSTACK, "run", mission, "--log", str(log), "--quiet"], cwd=REPO, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    acc = {"x": 0.0, "y": 0.0, "z": 0.0}
    n = 0
    for row in read_log(log):
        if not window[0] <= row["t_s"] <= window[1] or row["mode"] not in FLOWN_MODES:
            continue
        for k in acc:
            acc[k] += (row[f"{k}_true_m"] - row[f"{k}_ref_m"]) ** 2
        n += 1
    return {k: math.sqrt(v / n) for k, v in acc.items()}


def growth_ratio(rows: list[dict[str, Any]], window: tuple[float, float]) -> float:
    """Path length of the estimate's horizontal position over that of its own velocity (1: the
    position integrates the velocity it reports)."""
    sel = [r for r in rows if window[0] <= r["t_s"] <= window[1] and r["mode"] in FLOWN_MODES]
    dp = dv = 0.0
    for a, b in zip(sel, sel[1:], strict=False):
        dt = b["t_s"] - a["t_s"]
        dp += math.hypot(b["x_m"] - a["x_m"], b["y_m"] - a["y_m"])
        dv += math.hypot(a["vx_m_s"], a["vy_m_s"]) * dt
    return dp / dv if dv > 0 else math.nan


FLOWN_MODES = ("mission", "takeoff", "hold", "land")
MISSIONS = [("missions/paper/case2_hover.yaml", (5.0, 62.0)), ("missions/paper/case4_circle.yaml", (10.0, 53.0)),
            ("missions/default.yaml", (5.0, 25.0))]
RESULTS = Path(os.environ.get("PX4_SITL_RESULTS", "/tmp/px4_sitl_results.jsonl"))


@pytest.mark.parametrize("source", ["flow", "vehicle"])
@pytest.mark.parametrize(("mission", "window"), MISSIONS)
def test_mission_on_sitl(px4: Any, tmp_path: Path, mission: str, window: tuple[float, float], source: str) -> None:
    """Armed, flown, landed, disarmed, exit 0; with the companion estimator on the truth-derived
    PX4FLOW the truth RMSE is within 1.5x of the in-process simulator's on the same mission."""
    sitl, truth = px4
    sender = TruthFlowSender(truth, _free_udp_block(1)[0]) if source == "flow" else None
    try:
        r, log, t0 = _run(tmp_path, sitl, mission, flow_port=sender.port if sender else 0)
    finally:
        if sender is not None:
            sender.close()
    events = Path(str(log) + ".events.csv").read_text()
    rows = read_log(log)
    try:
        got = truth_rmse(rows, truth, t0 + 3.0, window)
    except (AssertionError, ValueError, IndexError) as exc:  # still record the flight
        got = {"error": str(exc)}  # type: ignore[dict-item]
    ref = sim_truth_rmse(mission, tmp_path, window)
    meta = json.loads(Path(str(log) + ".meta.json").read_text()) if Path(str(log) + ".meta.json").exists() else {}
    ls = meta.get("link_stats", {}) if isinstance(meta, dict) else {}
    rec = {"mission": mission, "source": source, "exit": r.returncode, "truth_rmse": got, "sim_truth_rmse": ref,
           "growth_ratio": growth_ratio(rows, window), "clock_rate": ls.get("clock_rate"),
           "sender": sender.stats.__dict__ if sender else None, "stdout": r.stdout[-1500:]}
    with open(RESULTS, "a") as f:
        f.write(json.dumps(rec) + "\n")
    print(json.dumps(rec, indent=1))
    assert "px4_vehicle_armed" in events and "px4_vehicle_disarmed" in events
    assert "takeoff_done" in events and "touchdown" in events
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    if source == "flow":
        assert "error" not in got, got
        for k in ("x", "y", "z"):
            assert got[k] <= 1.5 * ref[k], (k, got, ref)


#: SIGKILL cases: (id, position source, extra parameters on top of DOC_PARAMS). SIH's EKF2 always
#: has GNSS here: without it (EKF2_GPS_CTRL 0) PX4 v1.15 fails "Preflight Fail: Yaw estimate
#: error" and sends no ATTITUDE, so the stack cannot arm (measured), and PX4's own choice with no
#: position could not be flown on SIH.
KILL_CASES = [
    ("doc_flow", "flow", {}),
    ("doc_vehicle", "vehicle", {}),
    ("hold_flow", "flow", {"COM_OBL_RC_ACT": 5}),
    ("stock_flow", "flow", {"COM_OBL_RC_ACT": 0, "COM_OF_LOSS_T": 1.0}),
    ("altitude_flow", "flow", {"COM_OBL_RC_ACT": 1}),
]


@pytest.mark.parametrize(("case", "source", "extra"), KILL_CASES, ids=[c[0] for c in KILL_CASES])
def test_sigkill_of_the_stack_in_the_air(tmp_path: Path, case: str, source: str, extra: dict[str, float]) -> None:
    """The stack is killed (SIGKILL) hovering at 0.7 m; PX4 is on its own: mode sequence, landed,
    disarmed and the highest point after the kill, measured. The documented set must land and
    disarm without climbing."""
    root = sitl_dir()
    assert root is not None
    sitl = Px4Sitl(root, tmp_path / "px4", params={**DOC_PARAMS, **extra})
    sitl.start()
    truth = SihTruth(sitl.truth_port)
    sender = TruthFlowSender(truth, _free_udp_block(1)[0]) if source == "flow" else None
    try:
        _kill_and_watch(tmp_path, sitl, truth, sender, case, source, extra)
    finally:
        if sender is not None:
            sender.close()
        truth.close()
        sitl.stop()


def _kill_and_watch(tmp_path: Path, sitl: Px4Sitl, truth: SihTruth, sender: TruthFlowSender | None, case: str,
                    source: str, extra: dict[str, float]) -> None:
    from drivers.px4_params import mode_name

    log = tmp_path / "kill.csv"
    if sender is not None:
        backend = f"px4:udpin://127.0.0.1:{sitl.offboard_port}"
        fl = ["--flow", f"udpin:127.0.0.1:{sender.port}"]
    else:
        backend = f"px4:udpin://127.0.0.1:{sitl.offboard_port}?position=vehicle"
        fl = []
    proc = subprocess.Popen(
        [FLIGHTSTACK, "run", "missions/paper/case2_hover.yaml", "--backend", backend, "--rc", "optional", "--log",
         str(log), "--quiet", *fl], cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    ev = log.with_name(log.name + ".events.csv")
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not (ev.exists() and "takeoff_done" in ev.read_text()):
        time.sleep(0.2)
    time.sleep(3.0)
    ground = truth.samples[0].d_m
    z_kill = ground - truth.samples[-1].d_m
    proc.send_signal(signal.SIGKILL)
    proc.wait(5.0)
    t_kill = time.monotonic()
    # listen where the stack listened: PX4 keeps sending its onboard link there
    conn = open_mavlink(f"udpin:127.0.0.1:{sitl.offboard_port}", source_system=247, source_component=199)
    modes: list[tuple[float, str, bool]] = []
    texts: list[tuple[float, str]] = []
    landed_t = disarmed_t = None
    while time.monotonic() - t_kill < 60.0 and disarmed_t is None:
        m = conn.recv_msg()
        if m is None:
            time.sleep(0.005)
            continue
        now = round(time.monotonic() - t_kill, 2)
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            name, armed = mode_name(int(m.custom_mode)), bool(m.base_mode & 128)
            if not modes or modes[-1][1:] != (name, armed):
                modes.append((now, name, armed))
            if not armed:
                disarmed_t = now
        elif m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 1 and landed_t is None:
            landed_t = now
        elif m.get_type() == "STATUSTEXT":
            texts.append((now, str(m.text).strip()))
    conn.close()
    after = [s for s in truth.samples if s.mono_s >= t_kill]
    top = max(ground - s.d_m for s in after)
    rec = {"case": case, "source": source, "params": {**DOC_PARAMS, **extra}, "z_kill_m": round(z_kill, 2),
           "modes": modes, "landed_s": landed_t, "disarmed_s": disarmed_t, "highest_after_m": round(top, 2),
           "final_height_m": round(ground - after[-1].d_m, 2), "statustext": texts[:12]}
    with open(RESULTS, "a") as f:
        f.write(json.dumps(rec) + "\n")
    print(json.dumps(rec))
    assert z_kill >= 0.5
    if case.startswith("doc"):
        assert disarmed_t is not None and landed_t is not None, rec
        assert top < z_kill + 0.3, rec  # never climbed away
