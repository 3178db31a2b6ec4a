"""Floods on the vehicle ports during a real-time flight (issue 19 item 3 / Must show): garbage and
hostile frames at line rate, bounded in count and time, while ``flightstack run`` flies a short
hover against the simulated vehicle.

- PX4: datagrams to the backend's own pymavlink socket (the router/watchdog link the MAVSDK leg
  hangs off): random bytes, truncated MAVLink 2 frames, and well-formed hostile frames (another
  system's heartbeats claiming an armed autopilot, its absurd attitude and an "RC lost"
  RC_CHANNELS, a non-autopilot component of the vehicle's own system, NaN attitude / IMU / local
  position under the vehicle's own system id). The issue's flow-port flood was 18,500 datagrams
  in 3 s; the same here.
- AscTec: the emulator itself interleaves garbage bytes and hostile frames (valid CRC, absurd
  values, unknown descriptors) into its LL serial stream on the pty, at half the 57600 baud line
  rate for 3 s, into every gap between the real answers to the backend's polls (which plan to
  use 85 % of the line: the flood fills the rest, so the line is saturated).

Each must keep the vehicle link (no link loss, exit code not 3) and either keep autonomy (the
mission completes) or end in a clean estimator failsafe (a blind descent that lands and disarms),
with the drops counted in the log's link stats.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4_watchdog import free_udp_port

ROOT = Path(__file__).resolve().parents[3]
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
MISSION = "name: flood\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 8}\n  - land\n"
FLOOD_DATAGRAMS = 18_500
FLOOD_S = 3.0

# real-time flights under a flood: minutes of wall time and load-sensitive; `make test-long`
pytestmark = pytest.mark.long


def _hostile_frames(rng: random.Random) -> list[bytes]:
    """Well-formed MAVLink 2 frames a hostile or broken sender could put on the vehicle port."""
    nan = math.nan
    out: list[bytes] = []
    other = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
    own_cam = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
    own = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    for _ in range(4):
        out.append(other.heartbeat_encode(2, 12, 128 | 1, 6 << 16, 4, 3).pack(other))  # armed, AUTO
        out.append(other.attitude_encode(1, 1e6, -1e6, 3e9, 1e9, -1e9, 1e9).pack(other))
        out.append(other.rc_channels_encode(1, 0, *([0] * 18), 0).pack(other))  # "RC lost"
        out.append(own_cam.heartbeat_encode(2, 12, 128, 0, 4, 3).pack(own_cam))  # not the autopilot's
        out.append(own.attitude_encode(1, nan, 0.0, nan, 0.0, nan, 0.0).pack(own))
        out.append(own.highres_imu_encode(1, nan, nan, nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x7).pack(own))
        out.append(own.local_position_ned_encode(1, nan, 0.0, nan, 0.0, 0.0, nan).pack(own))
    rng.shuffle(out)
    return out


def _px4_flood(port: int, seed: int) -> dict[str, int]:
    rng = random.Random(seed)
    hostile = _hostile_frames(rng)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = {"garbage": 0, "truncated": 0, "hostile": 0, "dropped_by_kernel": 0}
    t0 = time.monotonic()
    try:
        for i in range(FLOOD_DATAGRAMS):
            k = i % 4
            if k == 0:
                data, kind = rng.randbytes(rng.randint(8, 280)), "garbage"
            elif k == 1:
                f = hostile[i % len(hostile)]
                data, kind = f[: rng.randint(3, len(f) - 1)], "truncated"
            else:
                data, kind = hostile[i % len(hostile)], "hostile"
            try:
                sock.sendto(data, ("127.0.0.1", port))
                sent[kind] += 1
            except BlockingIOError:
                sent["dropped_by_kernel"] += 1
            due = t0 + FLOOD_S * (i + 1) / FLOOD_DATAGRAMS
            delay = due - time.monotonic()
            if delay > 0.001:
                time.sleep(delay)
    finally:
        sock.close()
    return sent


def _wait_for(path: Path, text: str, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return
        assert proc.poll() is None, f"run ended before {text!r}"
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} in {path}")


def _judge(log: Path, rc: int) -> tuple[str, dict[str, Any]]:
    ev = Path(str(log) + ".events.csv").read_text()
    meta = json.loads(Path(str(log) + ".meta.json").read_text())
    assert rc != 3 and "link_lost" not in ev and "LinkLost" not in ev, (rc, ev[-3000:])
    if rc == 0:
        outcome = "autonomy kept"
    else:
        # a clean estimator failsafe: the estimator's own rule, a blind descent, on the ground, disarmed
        assert "failsafe,estimate" in ev and "blind_descent" in ev and "->disarmed" in ev, ev[-3000:]
        outcome = "estimator failsafe, landed"
    return outcome, meta


def test_px4_vehicle_port_flood_keeps_the_link(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text(MISSION)
    port, flow_port = free_udp_port(), free_udp_port()
    vlog = tmp_path / "vehicle.stderr"
    with open(vlog, "wb") as verr:
        vehicle = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_backend.mavlink_vehicle",
                "--mavlink",
                f"udpout:127.0.0.1:{port}",
                "--flow",
                f"udpout:127.0.0.1:{flow_port}",
            ],
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=verr,
        )
    log = tmp_path / "flood.csv"
    run: subprocess.Popen[bytes] | None = None
    try:
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "flightstack.cli",
                "run",
                str(tmp_path / "m.yaml"),
                "--backend",
                f"px4:udpin://127.0.0.1:{port}",
                "--flow",
                f"udpin:127.0.0.1:{flow_port}",
                "--log",
                str(log),
                "--quiet",
            ],
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        _wait_for(Path(str(log) + ".events.csv"), "takeoff_confirmed", run, 40.0)
        sent = _px4_flood(port, seed=19)
        out, err = run.communicate(timeout=90.0)
    finally:
        if run is not None and run.poll() is None:
            run.kill()
            run.wait(10.0)
        if vehicle.poll() is None:
            vehicle.send_signal(signal.SIGINT)
            vehicle.wait(10.0)
    outcome, meta = _judge(log, run.returncode)
    stats = meta["link_stats"]
    print(
        f"px4 flood: sent {sent}; outcome {outcome} ({out.decode().strip()}); link: errors "
        f"{stats.get('errors')}, bad_content {stats.get('bad_content')}, other_system "
        f"{stats.get('other_system')}, from_vehicle {stats.get('from_vehicle')}"
    )
    assert sum(sent.values()) == FLOOD_DATAGRAMS
    assert stats["errors"] > 0 and stats["bad_content"] > 0, stats  # the drops are counted
    assert stats["other_system"] > 0, stats


def test_asctec_serial_flood_keeps_the_link(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text(MISSION)
    report = tmp_path / "vehicle.json"
    flow_port = free_udp_port()
    with open(tmp_path / "vehicle.stderr", "wb") as verr:
        vehicle = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_backend.asctec_vehicle",
                "--flow",
                f"udpout:127.0.0.1:{flow_port}",
                "--report",
                str(report),
                "--flood",
                "after_motors_s=3,duration_s=3,fraction=0.5",
            ],
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=verr,
        )
    log = tmp_path / "flood.csv"
    try:
        assert vehicle.stdout is not None
        pty = vehicle.stdout.readline().decode().strip()
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "flightstack.cli",
                "run",
                str(tmp_path / "m.yaml"),
                "--backend",
                f"asctec:{pty}",
                "--flow",
                f"udpin:127.0.0.1:{flow_port}",
                "--log",
                str(log),
                "--quiet",
            ],
            cwd=ROOT,
            env=ENV,
            capture_output=True,
            timeout=120.0,
        )
    finally:
        if vehicle.poll() is None:
            vehicle.send_signal(signal.SIGINT)
            vehicle.wait(10.0)
    outcome, meta = _judge(log, run.returncode)
    rep = json.loads(report.read_text())
    flood = rep["flood"]
    stats = meta["link_stats"]
    print(f"asctec flood: {flood}; outcome {outcome} ({run.stdout.decode().strip()}); link {stats}")
    # the line was full: the backend's poll cycle plans to use ``planned_downlink_utilisation``
    # of it, and the flood took at least 80 % of what was left for the whole 3 s
    spare_b = (1.0 - stats["planned_downlink_utilisation"]) * 5760.0 * 3.0
    assert flood["bytes"] >= 0.8 * spare_b and flood["chunks"].get("hostile", 0) > 0, (flood, spare_b)
    assert flood["end_s"] - flood["start_s"] <= 3.5, flood  # bounded in time
    bad = sum(v for k, v in stats.items() if k.startswith(("crc_errors", "dropped_frames", "garbage_bytes")))
    assert bad > 0, stats  # counted
