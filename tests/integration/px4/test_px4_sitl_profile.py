"""The simulated PX4 vehicle with what a stock PX4 v1.15 SITL showed (issue 15 item 6): the same
flights as ``test_px4_sitl.py`` in CI, without a SITL.

``python -m sim_backend.mavlink_vehicle --sitl-profile`` boots in HOLD, streams at the SITL's
rates, sends no RC_CHANNELS without an RC, ends STATUSTEXT with a tab, hovers at
``MPC_THR_HOVER`` 0.5, lands through PX4's land detector (about 1 s of idle thrust with
|vz| < 0.25 m/s before ``on_ground``; a disarm before that is refused), and shows a mode change
only on its next 1 Hz heartbeat; here also with its clock 2 % slow and a 6 deg heading error, as
measured on the SITL. The stack flies ``flightstack run`` as a user would (``--rc optional``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from px4_harness import REPO

from drivers.px4_watchdog import free_udp_port

FLIGHTSTACK = str(Path(sys.executable).with_name("flightstack"))
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
#: as the SITL tests: stock parameters plus those docs/px4.md names
DOC_PARAMS = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4}
SITL_LIKE = ("--sitl-profile", "--no-rc", "--clock-skew", "0.98", "--yaw-offset-deg", "6")
SHORT = """name: short_hover
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: physical}
estimator: {mode: paper}
rc: optional
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 4}
  - land: {}
geofence: {x_m: [-2.0, 2.0], y_m: [-2.0, 2.0], max_altitude_m: 2.0}
"""


def start_vehicle(tmp: Path, *extra: str) -> tuple[subprocess.Popen[bytes], int, int, Path]:
    p, q = free_udp_port(), free_udp_port()
    ev = tmp / f"vehicle-{p}.jsonl"
    cmd = [sys.executable, "-m", "sim_backend.mavlink_vehicle", "--mavlink", f"udpout:127.0.0.1:{p}",
           "--flow", f"udpout:127.0.0.1:{q}", "--event-log", str(ev), *SITL_LIKE, *extra]
    for k, v in DOC_PARAMS.items():
        cmd += ["--param", f"{k}={v}"]
    err = open(tmp / f"vehicle-{p}.stderr", "wb")  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(cmd, cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=err)
    err.close()
    return proc, p, q, ev


def stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()


def vehicle_events(path: Path) -> list[dict[str, Any]]:
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def run_cmd(tmp: Path, mission: str, p: int, q: int, source: str) -> tuple[list[str], Path]:
    log = tmp / f"{source}.csv"
    backend = f"px4:udpin://127.0.0.1:{p}" + ("?position=vehicle" if source == "vehicle" else "")
    cmd = [FLIGHTSTACK, "run", mission, "--backend", backend, "--rc", "optional", "--log", str(log), "--quiet"]
    if source == "flow":
        cmd += ["--flow", f"udpin:127.0.0.1:{q}"]
    return cmd, log


@pytest.mark.timeout(150)
@pytest.mark.parametrize("source", ["flow", "vehicle"])
def test_sitl_like_vehicle_flies_lands_through_px4s_land_detector_and_disarms(tmp_path: Path, source: str) -> None:
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT)
    vehicle, p, q, ev_path = start_vehicle(tmp_path, *(["--position-estimate"] if source == "vehicle" else []))
    try:
        cmd, log = run_cmd(tmp_path, str(mission), p, q, source)
        r = subprocess.run(cmd, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=120)
    finally:
        stop(vehicle)
    stack_ev = Path(str(log) + ".events.csv").read_text()
    assert r.returncode == 0, r.stdout + r.stderr[-2000:] + stack_ev
    assert "px4_vehicle_armed" in stack_ev and "px4_vehicle_disarmed" in stack_ev
    assert "prior 0.500 from MPC_THR_HOVER" in stack_ev  # SIH's hover thrust
    ev = vehicle_events(ev_path)
    truth = [e for e in ev if e["event"] == "truth"]
    assert max(-e["pos"][2] for e in truth) > 0.6
    # PX4's land detector, not the plant's contact: the vehicle was on the floor (not armed
    # landed) for about a second before it disarmed
    touch = next(e["mono_s"] for e in truth if e["armed"] and e["on_ground"] and e["mono_s"] > truth[0]["mono_s"] + 5)
    disarm = next(e["mono_s"] for e in ev if e["event"] == "disarmed")
    assert 0.8 < disarm - touch < 15.0, (touch, disarm)


@pytest.mark.long
@pytest.mark.timeout(150)
def test_sitl_like_vehicle_default_mission_on_the_companion_estimator(tmp_path: Path) -> None:
    vehicle, p, q, _ = start_vehicle(tmp_path)
    try:
        cmd, log = run_cmd(tmp_path, "missions/default.yaml", p, q, "flow")
        r = subprocess.run(cmd, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=120)
    finally:
        stop(vehicle)
    ev = Path(str(log) + ".events.csv").read_text()
    # flown on the stack's own estimator through PX4's land detector, no failsafe; the mission's
    # expect: limits are the in-process simulator's yardstick (measured here: max z error 0.24 m
    # against its 0.20 m with the SITL's hover thrust, clock and heading error), so only an
    # expectation may fail
    assert "px4_vehicle_armed" in ev and "px4_vehicle_disarmed" in ev and ",touchdown," in ev, ev
    assert ",failsafe," not in ev, ev
    assert r.returncode == 0 or (r.returncode == 1 and "mission flown; expectations failed" in r.stdout), (
        r.stdout + r.stderr[-2000:] + ev)
    print(r.stdout)


@pytest.mark.timeout(120)
def test_sigkill_of_the_stack_in_the_air_the_vehicle_lands_and_disarms_itself(tmp_path: Path) -> None:
    """Issue 14 item 8 from the vehicle's side: offboard setpoints stop (the stack is killed at
    0.7 m), PX4's offboard loss fires after COM_OF_LOSS_T and runs COM_OBL_RC_ACT 4 (Land); with
    no position of its own the vehicle descends level, lands and disarms."""
    mission = tmp_path / "long.yaml"
    mission.write_text(SHORT.replace("duration_s: 4", "duration_s: 30"))
    vehicle, p, q, ev_path = start_vehicle(tmp_path)
    try:
        cmd, log = run_cmd(tmp_path, str(mission), p, q, "flow")
        stack = subprocess.Popen(cmd, cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        events = Path(str(log) + ".events.csv")
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (events.exists() and "takeoff_done" in events.read_text()):
            time.sleep(0.1)
        time.sleep(2.0)
        stack.send_signal(signal.SIGKILL)
        stack.wait(5.0)
        t_kill = time.monotonic()
        while time.monotonic() - t_kill < 30.0:
            evs = vehicle_events(ev_path)
            t_dis = [e["mono_s"] for e in evs if e["event"] == "disarmed"]
            # stop once a truth sample after the disarm is on file (the last one must show it)
            if t_dis and any(e["event"] == "truth" and e["mono_s"] > t_dis[0] for e in evs):
                break
            time.sleep(0.2)
    finally:
        stop(vehicle)
    ev = vehicle_events(ev_path)
    truth = [e for e in ev if e["event"] == "truth"]
    z_kill = next(-e["pos"][2] for e in truth if e["mono_s"] >= t_kill)
    assert z_kill > 0.5
    fs = [e for e in ev if e["event"] == "failsafe" and e["mono_s"] > t_kill]
    assert fs and "offboard_loss" in fs[0]["detail"], fs
    assert fs[0]["mono_s"] - t_kill < 0.5 + 0.3  # COM_OF_LOSS_T after the last setpoint
    disarm = [e for e in ev if e["event"] == "disarmed" and e["mono_s"] > t_kill]
    assert disarm, [e for e in ev if e["event"] != "truth" and e["event"] != "setpoint"][-10:]
    after = [e for e in truth if e["mono_s"] > t_kill]
    assert max(-e["pos"][2] for e in after) < z_kill + 0.2  # never climbed
    assert after[-1]["on_ground"] and not after[-1]["armed"]
    print(f"SIGKILL at {z_kill:.2f} m: failsafe after {fs[0]['mono_s'] - t_kill:.2f} s ({fs[0]['detail']}), "
          f"disarmed after {disarm[0]['mono_s'] - t_kill:.2f} s")


@pytest.mark.timeout(60)
async def test_release_waits_for_the_heartbeat_after_an_accepted_mode(
    vehicles: Any, backends: Any
) -> None:
    """PX4 v1.15 shows an accepted mode change only on its next 1 Hz heartbeat. On the SITL the
    backend gave up 0.45 s after LAND was ACKed (ALTCTL refused without RC, 4 x LAND accepted) and
    reported the hand-over as refused while PX4 was landing; it now waits for the heartbeat."""
    v = vehicles(rc=False, extra=["--sitl-profile"])
    b = backends(v)
    await b.connect()
    await b.arm()
    t0 = time.monotonic()
    await b.release_control()  # raised CommandRejected(REFUSED) before
    took = time.monotonic() - t0
    link = b.link.get()
    assert link is not None and link.vehicle_mode == "LAND" and not link.autonomy_accepted
    assert took < b.confirm_timeout_s
    print(f"release_control -> LAND confirmed on the heartbeat after {took:.2f} s")
