"""The AscTec vehicle emulator as a separate process on a real pty, for integration tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

# The suite runs with --import-mode=importlib: make the helpers next to this file importable.
sys.path.insert(0, str(Path(__file__).resolve().parent))

from asctec_helpers import REPO, START_TIMEOUT_S, readline  # noqa: E402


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
        emu = Emulator(proc, readline(proc, START_TIMEOUT_S), rep)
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
