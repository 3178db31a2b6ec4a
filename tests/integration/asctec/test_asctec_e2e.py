"""End to end: ``flightstack run`` with ``--backend asctec:PTY --flow udpin:...`` against
``flightstack sim-vehicle --asctec --flow udpout:...`` (the emulator in its own process, paced pty).

CI flies shortened Case II hovers (LL at 57600, HL at 921600) and compares tracking (estimate vs
reference) with the in-process simulator at the same command level (``sim:attitude``); the
full-length flights are ``@pytest.mark.long``. Also: the pilot's serial-enable switch mid-flight
(log shows manual, no mission rows while the switch is off) and the pty closing mid-flight
(exit code 3, the log complete up to that moment).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from asctec_helpers import REPO, free_udp_port, readline

FLIGHTSTACK = [sys.executable, "-m", "flightstack.cli"]
pytestmark = pytest.mark.timeout(240)


def _mission(
    tmp: Path,
    hover_s: float,
    window: tuple[float, float],
    pilot: list[dict[str, Any]] | None = None,
    name: str = "case2_short",
) -> Path:
    spec = yaml.safe_load((REPO / "missions/paper/case2_hover.yaml").read_text())
    spec["name"] = name
    for seg in spec["segments"]:
        if "hover" in seg:
            seg["hover"]["duration_s"] = hover_s
    spec["expect"] = {"no_failsafe": True}
    if pilot:
        spec["pilot"] = pilot
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(spec))
    return p


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO))


def _start_vehicle(
    mode: str, baud: int, flow_port: int, extra: tuple[str, ...] = ()
) -> tuple[subprocess.Popen[str], str]:
    cmd = [
        *FLIGHTSTACK,
        "sim-vehicle",
        "--asctec",
        "--mode",
        mode,
        "--baud",
        str(baud),
        "--flow",
        f"udpout:127.0.0.1:{flow_port}",
        *extra,
    ]
    proc = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
    )
    return proc, readline(proc)


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)


def _run(
    mission: Path,
    backend: str,
    log: Path,
    *,
    flow_port: int | None,
    timeout_s: float,
    max_duration_s: float | None = None,
) -> subprocess.CompletedProcess[str]:
    cmd = [*FLIGHTSTACK, "run", str(mission), "--backend", backend, "--log", str(log), "--quiet"]
    if flow_port is not None:
        cmd += ["--flow", f"udpin:127.0.0.1:{flow_port}"]
    if max_duration_s is not None:
        cmd += ["--max-duration", str(max_duration_s)]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout_s, env=_env())


def _report(log: Path, window: tuple[float, float]) -> dict[str, Any]:
    r = subprocess.run(
        [*FLIGHTSTACK, "report", str(log), "--json", "--window", f"{window[0]}:{window[1]}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _rows(log: Path) -> list[dict[str, str]]:
    with log.open() as f:
        return list(csv.DictReader(f))


def _events(log: Path) -> list[dict[str, str]]:
    with Path(str(log) + ".events.csv").open() as f:
        return list(csv.DictReader(f))


def _fly_asctec(
    tmp_path: Path, mode: str, baud: int, hover_s: float, window: tuple[float, float]
) -> dict[str, Any]:
    mission = _mission(tmp_path, hover_s, window)
    port = free_udp_port()
    proc, pty = _start_vehicle(mode, baud, port)
    try:
        log = tmp_path / f"asctec_{mode}.csv"
        backend = f"asctec:{pty}?mode={mode}&baud={baud}"
        r = _run(mission, backend, log, flow_port=port, timeout_s=hover_s + 90)
        assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    finally:
        _stop(proc)
    rep_asctec = _report(log, window)
    sim_log = tmp_path / "sim_attitude.csv"
    r = _run(mission, "sim:attitude", sim_log, flow_port=None, timeout_s=120)
    assert r.returncode == 0, r.stderr
    rep_sim = _report(sim_log, window)
    print(f"\n{mode} {baud}: rmse asctec {rep_asctec['rmse_m']} sim:attitude {rep_sim['rmse_m']}")
    for ax in ("x", "y", "z"):
        # twice the in-process simulator's, with a 5 mm floor so a near-perfect sim run is not a
        # zero-width target
        assert rep_asctec["rmse_m"][ax] <= 2.0 * rep_sim["rmse_m"][ax] + 0.005, ax
    return rep_asctec


@pytest.mark.slow
def test_case2_hover_ll_57600_short(tmp_path):
    _fly_asctec(tmp_path, "ll", 57600, hover_s=10.0, window=(5.0, 12.0))


@pytest.mark.slow
def test_case2_hover_hl_921600_short(tmp_path):
    _fly_asctec(tmp_path, "hl", 921600, hover_s=10.0, window=(5.0, 12.0))


@pytest.mark.long
@pytest.mark.parametrize(("mode", "baud"), [("ll", 57600), ("hl", 921600)])
def test_case2_hover_full(tmp_path, mode, baud):
    _fly_asctec(tmp_path, mode, baud, hover_s=60.0, window=(5.0, 62.0))


@pytest.mark.slow
def test_serial_enable_off_mid_flight_shows_manual(tmp_path):
    # the pilot's script rides in the mission file (pilot: section), read by sim-vehicle --pilot
    pilot = [{"t_s": 7.0, "action": "take_over"}, {"t_s": 10.0, "action": "release"}]
    mission = _mission(tmp_path, 10.0, (4.0, 12.0), pilot=pilot, name="override_short")
    port = free_udp_port()
    proc, pty = _start_vehicle("ll", 57600, port, extra=("--pilot", str(mission)))
    try:
        log = tmp_path / "override.csv"
        r = _run(mission, f"asctec:{pty}", log, flow_port=port, timeout_s=120, max_duration_s=16.0)
    finally:
        _stop(proc)
    rows = _rows(log)
    manual = [float(x["t_s"]) for x in rows if x["mode"] == "manual"]
    assert manual, f"no manual rows; exit {r.returncode}\n{r.stderr}"
    t_manual = manual[0]
    # the emulator's script counts from the motor start; the mission clock starts when arm()
    # returns, once LL_STATUS shows the motors on (one or two poll cycles later)
    assert 6.8 <= t_manual <= 7.3
    # while the switch is off nothing flies the mission
    assert not [x for x in rows if 7.3 <= float(x["t_s"]) <= 9.5 and x["mode"] == "mission"]
    ev = _events(log)
    assert any("manual" in e["detail"] for e in ev if e["event"] == "mode")
    # the backend's own events reach the flight's event log
    assert any(e["event"] == "asctec_connected" and "LL" in e["detail"] for e in ev), ev
    over = [float(e["t_s"]) for e in ev if e["event"] == "asctec_override" and "serial-enable" in e["detail"]]
    assert over and 6.8 <= over[0] <= 7.3, ev


@pytest.mark.slow
def test_pty_closed_mid_flight_exit_3_log_complete(tmp_path):
    mission = _mission(tmp_path, 20.0, (4.0, 12.0), name="unplug_short")
    port = free_udp_port()
    proc, pty = _start_vehicle("ll", 57600, port)
    log = tmp_path / "unplug.csv"
    cmd = [
        *FLIGHTSTACK,
        "run",
        str(mission),
        "--backend",
        f"asctec:{pty}",
        "--log",
        str(log),
        "--quiet",
        "--flow",
        f"udpin:127.0.0.1:{port}",
    ]
    run = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
    )
    try:
        t0 = time.monotonic()
        # wait until the flight log has rows past 6 s of mission time, then pull the cable
        while time.monotonic() - t0 < 60.0:
            if log.exists():
                rows = _rows(log)
                if rows and float(rows[-1]["t_s"]) > 6.0:
                    break
            if run.poll() is not None:
                break
            time.sleep(0.2)
        _stop(proc)
        out, err = run.communicate(timeout=30.0)
    finally:
        if run.poll() is None:
            run.kill()
        _stop(proc)
    assert run.returncode == 3, f"{out}\n{err}"
    rows = _rows(log)
    assert float(rows[-1]["t_s"]) > 6.0
    ev = _events(log)
    assert any("link" in (e["event"] + e["detail"]).lower() for e in ev)


@pytest.mark.parametrize(("mode", "baud"), [("ll", 57600), ("hl", 921600)])
def test_probe_cli_shows_decoded_values_and_link_stats(mode, baud):
    from sim_backend.config import default_sim_config

    port = free_udp_port()
    proc, pty = _start_vehicle(mode, baud, port, extra=("--seed", "3"))
    try:
        # the heading is the emulator's initial one (0); attitude level, battery full, RC centred
        r = subprocess.run(
            [*FLIGHTSTACK, "probe", f"asctec:{pty}?mode={mode}&baud={baud}", "--seconds", "2", "--json"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
            env=_env(),
        )
    finally:
        _stop(proc)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert abs(out["roll_deg"]) < 2.0 and abs(out["pitch_deg"]) < 2.0 and abs(out["yaw_deg"]) < 2.0
    assert out["battery_v"] == pytest.approx(default_sim_config().battery.full_voltage_v, abs=0.1)
    assert out["rc"]["present"] and not out["rc"]["override"]
    rates = out["rates_hz"]
    if mode == "ll":
        assert rates["poll"] == pytest.approx(34.0, rel=0.1)
        assert rates["imu"] == pytest.approx(34.0, rel=0.15)
        assert rates["command"] == 0.0  # probe commands nothing
    else:
        assert rates["imu"] == pytest.approx(200.0, rel=0.15)
        assert rates["rc"] == pytest.approx(100.0, rel=0.15)
        assert rates["command"] == 0.0
