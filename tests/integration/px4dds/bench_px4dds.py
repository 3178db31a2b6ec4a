"""Benchmark (prints numbers; not a test): the px4dds backend on PX4 SIH, stock PX4 and with the
build changes. For each build variant it boots a SITL of its own, flies Case I (the paper's
whole cascade, companion estimator on a truth-made PX4FLOW) with ``flightstack run`` and prints
setpoint rate, feedback rates, the round trip of tagged torque setpoints (builds that echo
``vehicle_torque_setpoint``), companion CPU, attitude-loop lateness, attitude and truth RMSE.

    PX4DDS_SITL_DIR=DIR nice -n 10 .venv/bin/python tests/integration/px4dds/bench_px4dds.py \
        stock=DIR/bin/stock/px4 echo=DIR/bin/echo/px4 fast=DIR/bin/fast/px4

A variant ``name=path[@SIH_HZ]`` names a px4 binary of the same tree (see docs/px4-dds.md); rows
are also appended as JSON to ``PX4DDS_RESULTS`` (default /tmp/px4dds_bench.jsonl).
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "px4"))

from sitl import SihTruth, TruthFlowSender, _free_udp_block, read_log, truth_rmse  # noqa: E402
from sitl_dds import DOC_PARAMS, HUMMINGBIRD_SIH, Px4DdsSitl, sitl_root  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
MISSION = "missions/paper/case1_attitude.yaml"
WINDOW = (10.0, 40.0)
# runs the CLI in-process and writes the runtime's loop statistics next to the log
WRAPPER = (
    "import json, sys\n"
    "import flightstack.runtime.app as app\n"
    "orig = app.Flight.run\n"
    "async def run(self, *a, **k):\n"
    "    out = await orig(self, *a, **k)\n"
    "    json.dump(out.stats, open(sys.argv[-1], 'w'))\n"
    "    return out\n"
    "app.Flight.run = run\n"
    "from flightstack.cli import main\n"
    "sys.exit(main(sys.argv[1:-1]))\n"
)


def fly(name: str, binary: Path, tmp: Path) -> dict[str, object]:
    root = sitl_root()
    assert root is not None, "set PX4DDS_SITL_DIR (docs/px4-dds.md)"
    sitl = Px4DdsSitl(root, tmp / name, params={**DOC_PARAMS, **HUMMINGBIRD_SIH}, px4_bin=binary)
    sitl.start(param_cache=tmp / "parameters.bson")
    truth = SihTruth(sitl.truth_port)
    sender = TruthFlowSender(truth, _free_udp_block(1)[0])
    log, stats = tmp / f"{name}.csv", tmp / f"{name}.stats.json"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    try:
        r = subprocess.run(
            [sys.executable, "-c", WRAPPER, "run", MISSION, "--backend", sitl.backend_uri(), "--flow",
             f"udpin:127.0.0.1:{sender.port}", "--rc", "optional", "--log", str(log), "--quiet", str(stats)],
            cwd=REPO, env={**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}, capture_output=True,
            text=True, timeout=400,
        )
        wall = time.monotonic() - t0
    finally:
        sender.close()
        truth.close()
        sitl.stop()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    rows = read_log(log)
    meta = json.loads(Path(str(log) + ".meta.json").read_text())
    ls = meta.get("link_stats", {})
    flown = [x for x in rows if x["mode"] in ("takeoff", "mission", "land", "hold")]
    dur = (flown[-1]["t_s"] - flown[0]["t_s"]) if flown else math.nan
    sel = [x for x in rows if WINDOW[0] <= x["t_s"] <= WINDOW[1] and x["mode"] in ("mission", "hold")]
    att = {k: math.degrees(math.sqrt(sum((x[f"{k}_rad"] - x[f"{k}_ref_rad"]) ** 2 for x in sel) / len(sel)))
           for k in ("roll", "pitch")} if sel else {}
    try:
        pos = truth_rmse(rows, truth, t0, WINDOW)
    except AssertionError as exc:
        pos = {"error": str(exc)}
    loops = json.loads(stats.read_text()) if stats.exists() else {}
    zero_tau = sum(1 for x in sel if x["tau_roll_nm"] == 0.0 and x["tau_pitch_nm"] == 0.0) / max(len(sel), 1)
    return {
        "variant": name, "exit": r.returncode, "flight_s": wall,
        "setpoints_per_s": ls.get("setpoints_sent", 0.0) / wall,
        "attitude_hz": ls.get("rx_vehicle_attitude_n", 0.0) / wall,
        "angular_velocity_hz": ls.get("rx_vehicle_angular_velocity_n", 0.0) / wall,
        "odometry_hz": ls.get("rx_vehicle_odometry_n", 0.0) / wall,
        "echo_rtt_ms": [ls.get("echo_rtt_min_ms"), ls.get("echo_rtt_p50_ms"), ls.get("echo_rtt_p90_ms")],
        "companion_cpu_pct": 100.0 * cpu / wall,
        "attitude_loop": loops.get("attitude", {}),
        "att_rmse_deg": att, "truth_rmse_m": pos, "zero_torque_rows_frac": zero_tau,
        "allocator_saturated": ls.get("allocator_saturated"), "hover_learned": ls.get("hover_thrust_norm"),
        "flown_s": dur, "stderr": r.stdout[-600:] + r.stderr[-600:],
    }


def main(argv: list[str]) -> int:
    tmp = Path(os.environ.get("PX4DDS_BENCH_TMP", "/tmp/px4dds_bench"))
    tmp.mkdir(parents=True, exist_ok=True)
    out = Path(os.environ.get("PX4DDS_RESULTS", "/tmp/px4dds_bench.jsonl"))
    for spec in argv:
        name, _, path = spec.partition("=")
        res = fly(name, Path(path), tmp)
        with out.open("a") as f:
            f.write(json.dumps(res) + "\n")
        al = res["attitude_loop"]
        print(f"{name}: exit {res['exit']} setpoints {res['setpoints_per_s']:.0f}/s "
              f"att {res['attitude_hz']:.0f} Hz angvel {res['angular_velocity_hz']:.0f} Hz "
              f"odom {res['odometry_hz']:.0f} Hz echo rtt min/p50/p90 {res['echo_rtt_ms']} ms "
              f"cpu {res['companion_cpu_pct']:.0f} % late p99 {al.get('period_err_p99_ms', math.nan):.2f} ms "
              f"att rmse {res['att_rmse_deg']} zero-torque {res['zero_torque_rows_frac']:.2f} "
              f"truth {res['truth_rmse_m']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
