"""Benchmark: achieved poll and command rates of :class:`drivers.asctec_backend.AsctecBackend`.

Runs the AscTec emulator (``python -m sim_backend.asctec_vehicle``) in its own process on a pty
paced to ``baud``, connects the backend, arms, and streams attitude/thrust commands at the
runtime's 100 Hz position-loop rate for ``seconds``, then reads both ends' counters. Prints
nothing; ``python -m drivers.asctec_bench`` prints a table for 57600 and 921600 baud.

The figures (this 2-core machine, see docs/asctec.md): LL at 57600 polls and commands at the
planned 34 Hz (link ~85 % busy), HL at 921600 sends CONTROL_LL at 200 Hz with IMU at 200 Hz.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from drivers.asctec_backend import AsctecBackend
from flightstack.core.errors import BackendUnreachable
from flightstack.core.types import AttitudeThrustCommand

_REPO = Path(__file__).resolve().parents[1]
COMMAND_RATE_HZ = 100.0  # what the runtime's position loop sends
START_TIMEOUT_S = 60.0


def _start_emulator(
    mode: str, baud: int, report: str, duration_s: float
) -> tuple[subprocess.Popen[str], str]:
    env = dict(os.environ, PYTHONPATH=str(_REPO))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_backend.asctec_vehicle",
            "--mode",
            mode,
            "--baud",
            str(baud),
            "--duration",
            str(duration_s),
            "--report",
            report,
        ],
        cwd=_REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            return proc, proc.stdout.readline().strip()
        if proc.poll() is not None:
            break
    proc.kill()
    raise BackendUnreachable("AscTec emulator did not start")


async def _measure(path: str, mode: str, baud: int, seconds: float) -> dict[str, float]:
    b = AsctecBackend(path, mode=mode, baud=baud)
    await b.connect()
    run = asyncio.ensure_future(b.run())
    try:
        await b.arm()
        # a thrust just under the hover estimate keeps the emulated vehicle on the ground: the
        # link does the same work whether it flies or not
        thrust_n = 0.5 * b.thrust_map.cmd_to_thrust_n(round(b.hover_thrust_cmd))
        t_end = time.monotonic() + seconds
        stats: dict[str, float] = {}
        t_next = time.monotonic()
        while time.monotonic() < t_end:
            b.send_attitude_nowait(AttitudeThrustCommand(time.monotonic(), 0.0, 0.0, 0.0, thrust_n))
            t_next += 1.0 / COMMAND_RATE_HZ
            await asyncio.sleep(max(0.0, t_next - time.monotonic()))
            if run.done():
                run.result()
        stats = b.link_stats()
        return stats
    finally:
        run.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await run
        await b.close()


def poll_and_command_rates(baud: int, mode: str, seconds: float = 5.0) -> dict[str, Any]:
    """Measure the backend's achieved rates against the emulator at ``baud`` (``mode`` "ll"/"hl").

    Returns ``baud``, ``mode``, ``poll_hz`` (LL only), ``command_hz`` (commands with ctrl bits
    sent), ``ack_hz``, ``imu_hz``, ``status_hz``, ``rc_hz`` (backend side, last 2 s),
    ``vehicle_command_hz`` (commands the emulator received per second while commanding),
    ``planned_cycle_hz``, ``planned_downlink_utilisation``, ``crc_errors``, ``dropped_frames``.
    """
    if mode not in ("ll", "hl"):
        raise ValueError(f"mode must be 'll' or 'hl', got {mode!r}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError("seconds must be > 0")
    with tempfile.TemporaryDirectory() as td:
        report = os.path.join(td, "emulator.json")
        proc, path = _start_emulator(mode, baud, report, seconds + 30.0)
        try:
            stats = asyncio.run(_measure(path, mode, baud, seconds))
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)
        rep = json.loads(Path(report).read_text()) if os.path.exists(report) else {}
    out: dict[str, Any] = {"baud": baud, "mode": mode}
    for k in (
        "poll_hz",
        "command_hz",
        "ack_hz",
        "imu_hz",
        "status_hz",
        "rc_hz",
        "planned_cycle_hz",
        "planned_downlink_utilisation",
        "crc_errors",
        "dropped_frames",
    ):
        if k in stats:
            out[k] = round(stats[k], 3)
    first, last = rep.get("command_first_mono_s"), rep.get("command_last_mono_s")
    if first is not None and last is not None and last > first:
        out["vehicle_command_hz"] = round((rep["commands"] - 1) / (last - first), 2)
    return out


def main() -> int:
    for baud, mode in ((57600, "ll"), (57600, "hl"), (921600, "ll"), (921600, "hl")):
        print(json.dumps(poll_and_command_rates(baud, mode, seconds=5.0)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
