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
         timeout_s: float = 300.0, prefix: tuple[str, ...] = (FLIGHTSTACK,)) -> tuple[Any, Path, float]:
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


class StatusWatch:
    """An observer of PX4's vehicle_status on DDS (its own participant): (monotonic time,
    nav_state, armed) at every change."""

    def __init__(self, sitl: Px4DdsSitl) -> None:
        from drivers.px4dds_link import DdsLink

        self.changes: list[tuple[float, int, bool]] = []
        self._link = DdsLink(sitl.domain, sitl.namespace, self._on)
        self._link.start()

    def _on(self, name: str, s: Any, now: float) -> None:
        if name != "vehicle_status":
            return
        key = (int(s.nav_state), int(s.arming_state) == 2)
        if not self.changes or self.changes[-1][1:] != key:
            self.changes.append((now, *key))

    def close(self) -> None:
        self._link.stop()


FREEZE = (
    "import json, sys, time\n"
    "from drivers.px4dds_backend import Px4DdsBackend as B\n"
    "out = open(sys.argv[-1], 'a')\n"
    "orig_send, orig_event = B.send_thrust_torque_nowait, B._event\n"
    "st = {'t0': None, 'done': False}\n"
    "def send(self, cmd):\n"
    "    if st['t0'] is None and self._engaged: st['t0'] = time.monotonic()\n"
    "    if not st['done'] and st['t0'] is not None and time.monotonic() - st['t0'] > FREEZE_AFTER_S:\n"
    "        st['done'] = True\n"
    "        out.write(json.dumps([time.monotonic(), 'freeze', '']) + '\\n'); out.flush()\n"
    "        time.sleep(2.0)  # the attitude thread stalls; the watchdog thread runs on\n"
    "    return orig_send(self, cmd)\n"
    "def event(self, kind, detail):\n"
    "    out.write(json.dumps([time.monotonic(), kind, detail]) + '\\n'); out.flush()\n"
    "    return orig_event(self, kind, detail)\n"
    "B.send_thrust_torque_nowait, B._event = send, event\n"
    "from flightstack.cli import main\n"
    "sys.exit(main(sys.argv[1:-1]))\n"
)


def _after(changes: list[tuple[float, int, bool]], t: float) -> list[tuple[float, int, bool]]:
    return [c for c in changes if c[0] >= t]


def test_frozen_attitude_loop_in_flight(px4: Any, tmp_path: Path) -> None:
    """The attitude thread blocks for 2 s in a hover: the backend's watchdog takes PX4 out of
    offboard; PX4 flew the last torque from the freeze until it left offboard."""
    sitl, truth = px4
    watch = StatusWatch(sitl)
    ev_path = tmp_path / "events.jsonl"
    log = tmp_path / "flight.csv"
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    try:
        r = subprocess.run(
            [sys.executable, "-c", FREEZE.replace("FREEZE_AFTER_S", "12.0"), "run", "missions/paper/case2_hover.yaml",
             "--backend", sitl.backend_uri(), "--flow", f"udpin:127.0.0.1:{sender.port}", "--rc", "optional",
             "--log", str(log), "--quiet", str(ev_path)],
            cwd=REPO, env=ENV, capture_output=True, text=True, timeout=200,
        )
        time.sleep(3.0)
    finally:
        sender.close()
        watch.close()
    evs = [json.loads(x) for x in ev_path.read_text().splitlines()]
    t_freeze = next(t for t, k, _ in evs if k == "freeze")
    # whichever acts first: the runtime's supervisor (attitude loop stalled) releasing control, or
    # the backend's own watchdog thread
    t_act, how = next((t, k) for t, k, _ in evs if t > t_freeze and k in ("px4dds_watchdog_trip", "px4dds_released",
                                                                         "px4dds_release_refused"))
    left = next(c for c in _after(watch.changes, t_freeze) if c[1] != 14)
    zs = [s.d_m for s in _frozen(truth).samples if t_freeze <= s.mono_s <= t_freeze + 3.0]
    z0 = zs[0] if zs else math.nan
    res = {"test": "frozen_attitude_loop", "exit": r.returncode, "first_action": how,
           "action_after_freeze_s": t_act - t_freeze, "px4_left_offboard_after_freeze_s": left[0] - t_freeze,
           "px4_nav_state_after": left[1],
           "z_change_in_3s_m": (max(zs) - z0, min(zs) - z0) if zs else None,
           "status_changes": [(round(c[0] - t_freeze, 3), c[1], c[2]) for c in watch.changes]}
    _record(**res)
    assert t_act - t_freeze <= 0.35, res  # the watchdog's 0.3 s at the latest
    assert left[0] - t_freeze <= 0.5, res  # out of offboard: PX4 flew the stale torque at most this long


def test_killed_stack_in_flight(px4: Any, tmp_path: Path) -> None:
    """SIGKILL of the whole stack in a hover: PX4 flies the last torque until COM_OF_LOSS_T, then
    fails over (no position: descends) and lands; the figures go to the results file."""
    sitl, truth = px4
    watch = StatusWatch(sitl)
    log = tmp_path / "flight.csv"
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    try:
        p = subprocess.Popen(
            [FLIGHTSTACK, "run", "missions/paper/case2_hover.yaml", "--backend", sitl.backend_uri(), "--flow",
             f"udpin:127.0.0.1:{sender.port}", "--rc", "optional", "--log", str(log), "--quiet"],
            cwd=REPO, env=ENV, stdout=open(tmp_path / "stack.out", "wb"), stderr=subprocess.STDOUT,  # noqa: SIM115
            start_new_session=True,
        )
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any(c[1] == 14 and c[2] for c in watch.changes):
            time.sleep(0.2)
        time.sleep(12.0)
        t_kill = time.monotonic()
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
        time.sleep(30.0)
    finally:
        sender.close()
        watch.close()
    after = _after(watch.changes, t_kill)
    zs = [(s.mono_s - t_kill, s.d_m) for s in _frozen(truth).samples if s.mono_s >= t_kill - 0.5]
    left = next((c for c in after if c[1] != 14), None)
    disarmed = next((c for c in after if not c[2]), None)
    res = {"test": "killed_stack", "com_of_loss_t_s": DOC_PARAMS["COM_OF_LOSS_T"],
           "px4_left_offboard_after_kill_s": left[0] - t_kill if left else None,
           "px4_mode_after": left[1] if left else None,
           "disarmed_after_kill_s": disarmed[0] - t_kill if disarmed else None,
           "z_at_kill_m": zs[0][1] if zs else None, "z_min_max_after_m": (min(z for _, z in zs), max(z for _, z in zs)),
           "status_changes": [(round(c[0] - t_kill, 3), c[1], c[2]) for c in after]}
    _record(**res)
    res["stack_out"] = (tmp_path / "stack.out").read_text(errors="replace")[-1500:]
    assert left is not None and left[0] - t_kill <= DOC_PARAMS["COM_OF_LOSS_T"] + 1.0, res
    assert disarmed is not None, res
