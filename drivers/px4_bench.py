"""Benchmark: sustained setpoint rate and end-to-end setpoint latency through the PX4 backend.

Against the simulated PX4 vehicle in its own process on loopback UDP (the real mavsdk package,
the backend's link thread, the vehicle's pymavlink parser). The vehicle logs the monotonic time
it received every SET_ATTITUDE_TARGET; ``time.monotonic`` is shared by processes on one machine,
so latency = vehicle receive time - ``send_attitude`` call time, per setpoint, matched by a
thrust value unique to each call. That is the "estimate in, setpoint on the wire" path minus
the controller's own computation (which the stack's ``cascade_tick_us`` benchmark measures).

- ``latency``: setpoints paced at ``paced_rate_hz`` (the position loop's 100 Hz); percentiles.
- ``sustained rate``: ``send_attitude`` back to back; setpoints per second that reached the vehicle.

Run: ``python -m drivers.px4_bench [seconds]`` prints the dict as JSON.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from drivers.px4_backend import Px4Backend
from drivers.px4_watchdog import free_udp_port
from flightstack.core.types import AttitudeThrustCommand

G_M_S2 = 9.80665
MASS_KG = 0.675  # nominal Hummingbird
HOVER_NORM = 0.3  # fixed prior, estimator off: the thrust sent is an exact function of the call
PACED_RATE_HZ = 100.0
START_TIMEOUT_S = 60.0
REPO = Path(__file__).resolve().parents[1]


def _f32(v: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", v))[0])


def _percentile(sorted_vals: list[float], q: float) -> float:
    if not sorted_vals:
        return float("nan")
    k = min(len(sorted_vals) - 1, max(0, int(round(q * (len(sorted_vals) - 1)))))
    return sorted_vals[k]


def _spawn(log_path: Path, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    cmd = [
        sys.executable,
        "-m",
        "sim_backend.mavlink_vehicle",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--event-log",
        str(log_path),
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"simulated vehicle exited with {proc.returncode}")
        if log_path.exists() and '"start"' in log_path.read_text():
            return proc
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError("simulated vehicle did not start")


def _received(log_path: Path) -> list[tuple[float, float]]:
    out = []
    for line in log_path.read_text().splitlines():
        if '"setpoint"' not in line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        out.append((float(rec["mono_s"]), float(rec["thrust"])))
    return out


async def _run(seconds: float, log_path: Path, port: int) -> dict[str, Any]:
    b = Px4Backend(
        f"udpin://127.0.0.1:{port}",
        mass_kg=MASS_KG,
        hover_thrust_norm=HOVER_NORM,
        estimate_hover_thrust=False,
        check_params=False,
        connect_timeout_s=15.0,
    )
    try:
        await b.connect()
        # OFFBOARD while disarmed: PX4 allows it with a live stream, and nothing has to fly
        link = b._link
        assert link is not None
        link.prestream()
        await b._prestream(b._idle_attitude(0.0))
        await b._start_offboard(link)
        calls: dict[float, float] = {}  # float32 thrust sent -> call time
        k = 0

        async def send(now: float) -> None:
            nonlocal k
            k += 1
            # a thrust unique to this call: 0.30 .. 0.40 in steps far above float32 resolution
            norm = 0.30 + (k % 50000) * 2e-6
            thrust_n = norm * MASS_KG * G_M_S2 / HOVER_NORM
            await b.send_attitude(AttitudeThrustCommand(now, 0.0, 0.0, 0.0, thrust_n))
            # the backend's own arithmetic (same operations, same order): the exact value sent
            calls.setdefault(_f32(thrust_n * HOVER_NORM / (MASS_KG * G_M_S2)), now)

        # latency: paced like the position loop
        half = seconds / 2.0
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < half:
            n += 1
            await send(time.monotonic())
            delay = t0 + n / PACED_RATE_HZ - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
        t_paced_end = time.monotonic()
        paced_calls = n
        # sustained: back to back
        t1 = time.monotonic()
        m = 0
        while time.monotonic() - t1 < half:
            m += 1
            await send(time.monotonic())
        t_burst_end = time.monotonic()
        await asyncio.sleep(0.3)  # let the tail arrive and be logged
        stats = b.link_stats()
    finally:
        await b.close()
    return {
        "calls": calls,
        "t0": t0,
        "t_paced_end": t_paced_end,
        "t1": t1,
        "t_burst_end": t_burst_end,
        "paced_calls": paced_calls,
        "burst_calls": m,
        "stats": stats,
    }


def setpoint_rate_and_latency(seconds: float = 5.0) -> dict[str, Any]:
    """Measure and return (and leave printing to the caller):

    ``setpoint_rate_hz`` (sustained, received at the vehicle), ``call_rate_hz`` (back-to-back
    ``send_attitude`` calls per second), ``paced_rate_hz``, ``latency_ms_p50/p95/p99/max`` (paced
    calls, call to vehicle receipt), ``latency_samples``, ``lost_paced`` (paced setpoints that
    never arrived), ``rx_attitude_hz`` (telemetry rate while streaming).
    """
    if not seconds > 0:
        raise ValueError("seconds must be > 0")
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="px4-bench-") as tmp:
        log_path = Path(tmp) / "vehicle.jsonl"
        proc = _spawn(log_path, port)
        try:
            r = asyncio.run(_run(seconds, log_path, port))
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(5.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
        rx = _received(log_path)
    calls: dict[float, float] = r["calls"]
    first_rx: dict[float, float] = {}
    for t_rx, thrust in rx:
        first_rx.setdefault(thrust, t_rx)  # MAVSDK's 20 Hz re-sends repeat a value: count the first
    lat = sorted(
        (first_rx[th] - t_call) * 1e3
        for th, t_call in calls.items()
        if th in first_rx and t_call < r["t_paced_end"]
    )
    paced = [th for th, t_call in calls.items() if t_call < r["t_paced_end"]]
    burst_rx = [t for t, _ in rx if r["t1"] <= t <= r["t_burst_end"] + 0.05]
    burst_s = r["t_burst_end"] - r["t1"]
    return {
        "setpoint_rate_hz": len(burst_rx) / burst_s,
        "call_rate_hz": r["burst_calls"] / burst_s,
        "paced_rate_hz": r["paced_calls"] / (r["t_paced_end"] - r["t0"]),
        "latency_ms_p50": _percentile(lat, 0.50),
        "latency_ms_p95": _percentile(lat, 0.95),
        "latency_ms_p99": _percentile(lat, 0.99),
        "latency_ms_max": lat[-1] if lat else float("nan"),
        "latency_samples": len(lat),
        "lost_paced": len(paced) - len(lat),
        "rx_attitude_hz": r["stats"].get("rx_ATTITUDE_hz", float("nan")),
    }


if __name__ == "__main__":
    secs = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    print(json.dumps(setpoint_rate_and_latency(secs), indent=2))
