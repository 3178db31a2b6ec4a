"""Operator commands (keys / signals) reach the supervisor and act on the vehicle."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import flightstack.runtime.app as app
from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

ROOT = Path(__file__).resolve().parents[3]
HOVER = ROOT / "missions" / "paper" / "case2_hover.yaml"


def _fly_with_commands(
    tmp: Path, commands: list[str], flights: list[app.Flight]
) -> tuple[Any, list[dict[str, str]]]:
    sent: list[bool] = []

    def hook(mt: float) -> None:
        if mt >= 10.0 and not sent:
            for c in commands:
                flights[-1].operator(c)  # this call's flight
            sent.append(True)

    log = tmp / "op.csv"
    res = fly_mission(load_mission(HOVER), mission_path=str(HOVER), uri=parse_backend_uri("sim"), flow_url=None,
                      log_path=log, seed=0, realtime=False, test_hooks={"position_tick": hook},
                      max_duration_s=40.0)  # fmt: skip
    with open(str(log) + ".events.csv", newline="") as fh:
        return res, list(csv.DictReader(fh))


def test_land_now_lands_and_disarms(tmp_path: Path, flights: list[app.Flight]) -> None:
    res, events = _fly_with_commands(tmp_path, ["OPERATOR_LAND"], flights)
    modes = [e["detail"] for e in events if e["event"] == "mode"]
    assert any("mission->land" in m for m in modes)
    assert modes[-1].startswith("land->disarmed")
    assert res.exit_code == 1  # the mission itself did not complete


def test_kill_needs_confirmation(tmp_path: Path, flights: list[app.Flight]) -> None:
    res, events = _fly_with_commands(tmp_path, ["OPERATOR_KILL"], flights)
    assert not any("emergency" in e["detail"] for e in events if e["event"] == "mode")
    res, events = _fly_with_commands(tmp_path, ["OPERATOR_KILL", "OPERATOR_KILL_CONFIRM"], flights)
    assert any("->emergency" in e["detail"] for e in events if e["event"] == "mode")
    assert res.exit_code == 1


def test_hand_over_stops_autonomous_commands(tmp_path: Path, flights: list[app.Flight]) -> None:
    res, events = _fly_with_commands(tmp_path, ["OPERATOR_HAND_OVER"], flights)
    assert any("->manual" in e["detail"] for e in events if e["event"] == "mode")
    with open(tmp_path / "op.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["t_s"]) > 10.0]
    assert rows and all(r["mode"] == "manual" and r["thrust_n"] == "" for r in rows[:50])


def test_sigint_lands_a_real_time_flight(tmp_path: Path) -> None:
    log = tmp_path / "sig.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flightstack.cli", "run", str(HOVER), "--realtime", "--log", str(log), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(6.0)  # import + take-off (2.3 s) + a little hover
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, out + err
    events = (tmp_path / "sig.csv.events.csv").read_text()
    assert "->land" in events and "land->disarmed" in events
    assert "Traceback" not in err
