"""Shared helpers for the AscTec integration tests: repo path, emulator start-up, free ports."""

from __future__ import annotations

import selectors
import socket
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 60.0  # first start on a fresh clone may compile the plant kernel


def readline(proc: subprocess.Popen[str], timeout_s: float = START_TIMEOUT_S) -> str:
    """The process's first stdout line (the emulator's pty path), bounded in time."""
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            return proc.stdout.readline().strip()
        if proc.poll() is not None:
            break
    err = proc.stderr.read() if proc.stderr is not None and proc.poll() is not None else ""
    raise RuntimeError(f"emulator did not print its pty path (rc={proc.poll()}): {err}")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
