"""Floods on the vehicle ports during a real-time flight (issue 19 item 3 / Must show): garbage and
hostile frames at line rate, bounded in count and time, while ``flightstack run`` flies a short
hover against the simulated vehicle.

- PX4: datagrams to the backend's own pymavlink socket (the router/watchdog link the MAVSDK leg
  hangs off): random bytes, truncated MAVLink 2 frames, and well-formed hostile frames (another
  system's heartbeats claiming an armed autopilot, its absurd attitude and an "RC lost"
  RC_CHANNELS, a non-autopilot component of the vehicle's own system, NaN attitude / IMU / local
  position under the vehicle's own system id, and finite but absurd attitude, rates, specific
  force, position, velocity, a 0 V battery and time stamps that go back or leap ahead). The
  issue's flow-port flood was 18,500 datagrams in 3 s: the same rate here, for 1.5 s in
  `make test` and the full 3 s in `make test-long`.
- AscTec: the emulator itself interleaves garbage bytes and hostile frames (valid CRC, absurd
  values, unknown descriptors) into its LL serial stream on the pty, at half the 57600 baud line
  rate for 3 s, into every gap between the real answers to the backend's polls (which plan to
  use 85 % of the line: the flood fills the rest, so the line is saturated).

Each must keep the vehicle link (no link loss, exit code not 3) and either keep autonomy (the
mission completes) or end in a clean estimator failsafe (a blind descent that lands and disarms),
with the drops counted in the log's link stats and the implausible values reported in its events.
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
FLOOD_RATE_HZ = 18_500 / 3.0  # the flow-port flood: 18,500 datagrams in 3 s


def _mission(hover_s: float) -> str:
    return f"name: flood\nsegments:\n  - takeoff: {{altitude_m: 0.7}}\n  - hover: {{duration_s: {hover_s:g}}}\n  - land\n"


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
        out.extend(absurd_own_frames(own))
    rng.shuffle(out)
    return out


def absurd_own_frames(own: Any) -> list[bytes]:
    """Well-formed frames under the vehicle's own system id with finite but absurd values, and
    plausible values with a time stamp that goes back to boot or leaps a day ahead."""
    return [
        own.attitude_encode(1, 40.0, -40.0, 1e3, 0.0, 0.0, 0.0).pack(own),  # angles beyond pi
        own.attitude_encode(1, 0.0, 0.0, 0.0, 1e4, -1e4, 0.0).pack(own),  # rates beyond a gyro's range
        own.highres_imu_encode(1, 1e4, 0.0, -1e4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x7).pack(own),  # 1000 g
        own.local_position_ned_encode(1, 1e7, -1e7, 5.0, 0.0, 0.0, 0.0).pack(own),  # 10,000 km away
        own.local_position_ned_encode(1, 0.0, 0.0, -0.5, 300.0, 0.0, 0.0).pack(own),  # 300 m/s
        own.sys_status_encode(0x3F, 0x3F, 0x3F, 200, 0, -1, 5, 0, 0, 0, 0, 0, 0).pack(own),  # 0 V battery
        own.attitude_encode(1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(own),  # time back to 1 ms after boot
        own.attitude_encode(86_400_000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(own),  # a day ahead
    ]


def _px4_flood(port: int, seed: int, flood_s: float) -> dict[str, int]:
    rng = random.Random(seed)
    hostile = _hostile_frames(rng)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = {"garbage": 0, "truncated": 0, "hostile": 0, "dropped_by_kernel": 0}
    t0 = time.monotonic()
    try:
        n = int(round(FLOOD_RATE_HZ * flood_s))
        for i in range(n):
            k = i % 4
            if k == 0:
                data, kind = rng.randbytes(rng.randint(8, 280)), "garbage"
            elif k == 1:
                f = hostile[i % len(hostile)]
                data, kind = f[: rng.randint(3, len(f) - 1)], "truncated"
            else:  # every hostile frame in turn (i itself would only ever pick half of them)
                data, kind = hostile[sent["hostile"] % len(hostile)], "hostile"
            try:
                sock.sendto(data, ("127.0.0.1", port))
                sent[kind] += 1
            except BlockingIOError:
                sent["dropped_by_kernel"] += 1
            due = t0 + (i + 1) / FLOOD_RATE_HZ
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


def _run_cmd(tmp_path: Path, backend: str, flow_port: int, log: Path) -> list[str]:
    """`flightstack run` of the flood mission on ``backend`` with the flow on ``flow_port``."""
    return [
        sys.executable, "-m", "flightstack.cli", "run", str(tmp_path / "m.yaml"), "--backend", backend,
        "--flow", f"udpin:127.0.0.1:{flow_port}", "--log", str(log), "--quiet",
    ]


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


def test_px4_vehicle_port_flood_short(tmp_path: Path) -> None:
    """In `make test`: 1.5 s of the flood (9,250 datagrams) in a 4 s hover."""
    _px4_flood_flight(tmp_path, hover_s=4.0, flood_s=1.5)


@pytest.mark.long
def test_px4_vehicle_port_flood_keeps_the_link(tmp_path: Path) -> None:
    """The issue's full flood: 18,500 datagrams in 3 s in an 8 s hover."""
    _px4_flood_flight(tmp_path, hover_s=8.0, flood_s=3.0)


def _px4_flood_flight(tmp_path: Path, hover_s: float, flood_s: float) -> None:
    (tmp_path / "m.yaml").write_text(_mission(hover_s))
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
            _run_cmd(tmp_path, f"px4:udpin://127.0.0.1:{port}", flow_port, log),
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        _wait_for(Path(str(log) + ".events.csv"), "takeoff_confirmed", run, 40.0)
        sent = _px4_flood(port, seed=19, flood_s=flood_s)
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
    assert sum(sent.values()) == int(round(FLOOD_RATE_HZ * flood_s))
    assert stats["errors"] > 0 and stats["bad_content"] > 0, stats  # the drops are counted
    assert stats["other_system"] > 0, stats
    # the absurd own-id samples were dropped, counted by kind and reported in the event log
    for kind in ("attitude", "rates", "accel", "position", "velocity", "battery", "time"):
        assert stats.get(f"implausible_{kind}", 0) > 0, (kind, stats)
    assert "px4_implausible" in Path(str(log) + ".events.csv").read_text()


def test_asctec_serial_flood_short(tmp_path: Path) -> None:
    """In `make test`: 1.5 s of the saturating flood in a 4 s hover."""
    _asctec_flood_flight(tmp_path, hover_s=4.0, flood_s=1.5)


@pytest.mark.long
def test_asctec_serial_flood_keeps_the_link(tmp_path: Path) -> None:
    _asctec_flood_flight(tmp_path, hover_s=8.0, flood_s=3.0)


def _asctec_flood_flight(tmp_path: Path, hover_s: float, flood_s: float) -> None:
    (tmp_path / "m.yaml").write_text(_mission(hover_s))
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
                f"after_motors_s=3,duration_s={flood_s:g},fraction=0.5",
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
            _run_cmd(tmp_path, f"asctec:{pty}", flow_port, log),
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
    spare_b = (1.0 - stats["planned_downlink_utilisation"]) * 5760.0 * flood_s
    assert flood["bytes"] >= 0.8 * spare_b and flood["chunks"].get("hostile", 0) > 0, (flood, spare_b)
    assert flood["end_s"] - flood["start_s"] <= flood_s + 0.5, flood  # bounded in time
    bad = sum(v for k, v in stats.items() if k.startswith(("crc_errors", "dropped_frames", "garbage_bytes")))
    assert bad > 0, stats  # counted
    # The emulator's valid-CRC frames with absurd angles or a 0 V battery were dropped, not flown
    # on. Most of its hostile chunks land inside the real frames' byte stream and die with them
    # (CRC), so 1.5 s of flood may leave none whole: the count is required of the full 3 s only.
    if flood_s >= 3.0:
        assert stats.get("implausible", 0) > 0, stats
        assert "asctec_implausible" in Path(str(log) + ".events.csv").read_text()
