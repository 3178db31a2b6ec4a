"""The AscTec vehicle emulator as a separate process on a real pty, for integration tests."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 60.0  # first start on a fresh clone may compile the plant kernel


@dataclass
class Emulator:
    proc: subprocess.Popen[str]
    path: str
    report_path: Path

    def toggle_serial_enable(self) -> None:
        self.proc.send_signal(signal.SIGUSR1)

    def unplug(self) -> None:
        """SIGTERM: the emulator closes the pty master, as a pulled cable."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def report(self, timeout_s: float = 10.0) -> dict[str, Any]:
        self.unplug()
        self.proc.wait(timeout_s)
        return json.loads(self.report_path.read_text())


def _readline(proc: subprocess.Popen[str], timeout_s: float) -> str:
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


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Any]:
    started: list[Emulator] = []

    def start(
        mode: str = "ll",
        baud: int = 57600,
        pilot: str = "",
        extra: tuple[str, ...] = (),
        duration_s: float = 60.0,
    ) -> Emulator:
        rep = tmp_path / f"emulator{len(started)}.json"
        cmd = [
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
            str(rep),
            "--pilot",
            pilot,
            *extra,
        ]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        emu = Emulator(proc, _readline(proc, START_TIMEOUT_S), rep)
        started.append(emu)
        return emu

    yield start
    for e in started:
        if e.proc.poll() is None:
            e.proc.send_signal(signal.SIGTERM)
            try:
                e.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                e.proc.kill()
                e.proc.wait(5.0)
