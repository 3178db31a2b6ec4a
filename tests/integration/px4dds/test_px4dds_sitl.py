"""The paper's whole cascade (UDE position + UDE attitude) on PX4 v1.15 SIH over uXRCE-DDS.

Runs only when ``PX4DDS_SITL_DIR`` names a DDS SITL build (tests/integration/px4dds/sitl_dds.py,
docs/px4-dds.md); ``make test-px4-dds``. Each flight is ``flightstack run`` as a user runs it
(``--rc optional``: SITL has no transmitter), with the companion estimator on a PX4FLOW made from
SIH's truth (SIH simulates no optical flow). Truth is test equipment only. Results (figures) are
appended to ``PX4DDS_RESULTS`` (default /tmp/px4dds_results.jsonl) for docs/px4-dds.md.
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
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "px4"))

from sitl import SihTruth, TruthFlowSender, _free_udp_block, read_log, truth_rmse  # noqa: E402
from sitl_dds import DOC_PARAMS, HUMMINGBIRD_SIH, Px4DdsSitl, sitl_root  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
FLIGHTSTACK = str(Path(sys.executable).with_name("flightstack"))
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
RESULTS = Path(os.environ.get("PX4DDS_RESULTS", "/tmp/px4dds_results.jsonl"))
FLOWN = ("mission", "takeoff", "hold", "land")

pytestmark = [
    pytest.mark.px4_dds,
    pytest.mark.skipif(
        sitl_root() is None,
        reason="PX4DDS_SITL_DIR is not set to a PX4 v1.15 DDS SITL build with the Micro XRCE-DDS Agent "
        "(docs/px4-dds.md: 'A SITL to test against')",
    ),
]


@pytest.fixture
def px4(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A fresh PX4 per test (a fallback landing can leave SIH's vehicle tipped over); after the
    first boot the saved parameters make a boot take seconds."""
    pytest.importorskip("cyclonedds", reason="cyclonedds (pip install -e '.[px4dds]') is not installed")
    root = sitl_root()
    assert root is not None
    sitl = Px4DdsSitl(root, tmp_path_factory.mktemp("px4dds"), params={**DOC_PARAMS, **HUMMINGBIRD_SIH})
    sitl.start(param_cache=tmp_path_factory.getbasetemp() / "px4dds_parameters.bson")
    truth = SihTruth(sitl.truth_port)
    yield sitl, truth
    truth.close()
    sitl.stop()


def _record(**kw: Any) -> None:
    with RESULTS.open("a") as f:
        f.write(json.dumps(kw) + "\n")


def _fly(tmp: Path, sitl: Px4DdsSitl, truth: SihTruth, mission: str, *extra: str,
         timeout_s: float = 300.0, prefix: tuple[str, ...] = ()) -> tuple[Any, Path, float]:
    log = tmp / "flight.csv"
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    t0 = time.monotonic()
    try:
        r = subprocess.run(
            [*prefix, "run", mission, "--backend", sitl.backend_uri(), "--flow",
             f"udpin:127.0.0.1:{sender.port}", "--rc", "optional", "--log", str(log), "--quiet", *extra],
            cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout_s,
        )
    finally:
        sender.close()
    return r, log, t0


def _frozen(truth: SihTruth) -> Any:
    """The truth samples so far, as an object truth_rmse reads (the live one keeps appending)."""
    import copy

    snap = copy.copy(truth)
    snap.samples = list(truth.samples)
    return snap


def _att_rmse_deg(rows: list[dict[str, Any]], window: tuple[float, float]) -> dict[str, float]:
    sel = [r for r in rows if window[0] <= r["t_s"] <= window[1] and r["mode"] in FLOWN]
    out = {}
    for k in ("roll", "pitch"):
        out[k] = math.degrees(math.sqrt(sum((r[f"{k}_rad"] - r[f"{k}_ref_rad"]) ** 2 for r in sel) / len(sel)))
    yaw = [math.atan2(math.sin(r["yaw_rad"] - r["yaw_ref_rad"]), math.cos(r["yaw_rad"] - r["yaw_ref_rad"]))
           for r in sel]
    out["yaw"] = math.degrees(math.sqrt(sum(e * e for e in yaw) / len(yaw)))
    return out


def _sim(mission: str, tmp: Path, window: tuple[float, float]) -> tuple[dict[str, float], dict[str, float]]:
    log = tmp / "sim.csv"
    r = subprocess.run([FLIGHTSTACK, "run", mission, "--log", str(log), "--quiet"], cwd=REPO, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    rows = read_log(log)
    acc = {"x": 0.0, "y": 0.0, "z": 0.0}
    n = 0
    for row in rows:
        if window[0] <= row["t_s"] <= window[1] and row["mode"] in FLOWN:
            for k in acc:
                acc[k] += (row[f"{k}_true_m"] - row[f"{k}_ref_m"]) ** 2
            n += 1
    return {k: math.sqrt(v / n) for k, v in acc.items()}, _att_rmse_deg(rows, window)


CASES = [
    ("missions/paper/case1_attitude.yaml", (10.0, 40.0)),
    ("missions/paper/case2_hover.yaml", (5.0, 62.0)),
    ("missions/paper/case3b_attitude_disturbance.yaml", (5.0, 40.0)),
    ("missions/paper/case4_circle.yaml", (10.0, 53.0)),
]


@pytest.mark.parametrize(("mission", "window"), CASES, ids=[Path(c[0]).stem for c in CASES])
def test_paper_case_on_px4_sih_over_dds(px4: Any, tmp_path: Path, mission: str, window: tuple[float, float]) -> None:
    """Exit 0; truth position RMSE (and Case I attitude RMSE) within 1.5x of the in-process
    simulator's on the same mission."""
    sitl, truth = px4
    r, log, t0 = _fly(tmp_path, sitl, truth, mission)
    rows = read_log(log)
    events = Path(str(log) + ".events.csv").read_text() if Path(str(log) + ".events.csv").exists() else ""
    assert r.returncode == 0, f"exit {r.returncode}: {r.stdout[-1500:]} {r.stderr[-1500:]}\n{events[-3000:]}"
    got = truth_rmse(rows, _frozen(truth), t0, window)
    att = _att_rmse_deg(rows, window)
    sim_pos, sim_att = _sim(mission, tmp_path, window)
    meta = json.loads(Path(str(log) + ".meta.json").read_text()) if Path(str(log) + ".meta.json").exists() else {}
    _record(test="case", mission=Path(mission).stem, backend="px4dds", truth_rmse_m=got, att_rmse_deg=att,
            sim_truth_rmse_m=sim_pos, sim_att_rmse_deg=sim_att, link_stats=meta.get("link_stats", {}))
    for k in ("x", "y", "z"):
        assert got[k] <= 1.5 * sim_pos[k] + 0.02, (k, got, sim_pos)
    if "case1" in mission:
        for k in ("roll", "pitch", "yaw"):
            assert att[k] <= 1.5 * sim_att[k] + 0.05, (k, att, sim_att)


def test_frozen_attitude_loop_in_flight(px4: Any, tmp_path: Path) -> None:
    """The attitude thread blocks for 2 s in a hover: the backend's watchdog takes PX4 out of
    offboard within 0.3 s (+ the mode command's round trip); how long PX4 flew the last torque
    and what it did then are recorded."""
    sitl, truth = px4
    freeze = (
        "import time, sys\n"
        "from drivers.px4dds_backend import Px4DdsBackend as B\n"
        "orig = B.send_thrust_torque_nowait\n"
        "st = {'t0': None, 'done': False}\n"
        "def patched(self, cmd):\n"
        "    if st['t0'] is None and self._engaged: st['t0'] = time.monotonic()\n"
        "    if not st['done'] and st['t0'] is not None and time.monotonic() - st['t0'] > 12.0:\n"
        "        st['done'] = True\n"
        "        open(sys.argv[-1], 'w').write(repr(time.monotonic()))\n"
        "        time.sleep(2.0)\n"
        "    return orig(self, cmd)\n"
        "B.send_thrust_torque_nowait = patched\n"
        "from flightstack.cli import main\n"
        "sys.exit(main(sys.argv[1:-1]))\n"
    )
    stamp = tmp_path / "freeze_t"
    log = tmp_path / "flight.csv"
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    try:
        r = subprocess.run(
            [sys.executable, "-c", freeze, "run", "missions/paper/case2_hover.yaml", "--backend", sitl.backend_uri(),
             "--flow", f"udpin:127.0.0.1:{sender.port}", "--rc", "optional", "--log", str(log), "--quiet",
             str(stamp)],
            cwd=REPO, env=ENV, capture_output=True, text=True, timeout=200,
        )
    finally:
        sender.close()
    events = Path(str(log) + ".events.csv").read_text()
    assert "px4dds_watchdog_trip" in events, events[-3000:]
    t_freeze = float(stamp.read_text())
    px4_out = sitl.output()
    _record(test="frozen_attitude_loop", exit=r.returncode, events=events[-4000:], t_freeze=t_freeze,
            px4_tail=px4_out[-3000:])
    assert r.returncode in (0, 1, 3, 4), r.stderr[-2000:]


def test_killed_stack_in_flight(px4: Any, tmp_path: Path) -> None:
    """SIGKILL of the whole stack in a hover: PX4 keeps the last torque until COM_OF_LOSS_T, then
    fails over (no position: descends) and lands; the figures go to the results file."""
    sitl, truth = px4
    log = tmp_path / "flight.csv"
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    try:
        p = subprocess.Popen(
            [FLIGHTSTACK, "run", "missions/paper/case2_hover.yaml", "--backend", sitl.backend_uri(), "--flow",
             f"udpin:127.0.0.1:{sender.port}", "--rc", "optional", "--log", str(log), "--quiet"],
            cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if log.exists() and "mission" in log.read_text()[-4000:]:
                break
            time.sleep(0.5)
        time.sleep(8.0)
        n_before = len(truth.samples)
        z_kill = truth.samples[-1].d_m
        t_kill = time.monotonic()
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
        out_before = len(sitl.output())
        time.sleep(25.0)
    finally:
        sender.close()
    tail = sitl.output()[out_before:]
    after = truth.samples[n_before:]
    z_after = [s.d_m for s in after]
    _record(test="killed_stack", t_kill=t_kill, z_kill_m=z_kill, z_min_m=min(z_after), z_max_m=max(z_after),
            z_end_m=z_after[-1], px4_after=tail[-3000:])
    assert "failsafe" in tail.lower() or "offboard" in tail.lower(), tail[-2000:]
