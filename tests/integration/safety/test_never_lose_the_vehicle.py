"""The eight reproducers of "never lose the vehicle" (issue 14), each a flight that once lost or
hurt the vehicle with no failsafe catching it, now asserted to end safely.

Flights run through the real runtime: in lockstep with the in-process simulator, or (R1) as two
processes talking over a pty (the AscTec emulator) and UDP (the simulated PX4 vehicle). The
simulator's truth is read here only to judge the flight.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

REPO = Path(__file__).resolve().parents[3]
FLIGHTSTACK = [sys.executable, "-m", "flightstack.cli"]


def _fly(tmp: Path, name: str, doc: dict[str, Any], seed: int = 0, **kw: Any) -> tuple[Any, list[dict[str, str]], list[dict[str, str]]]:
    mission = tmp / f"{name}.yaml"
    mission.write_text(yaml.safe_dump(doc, sort_keys=False))
    spec = load_mission(mission)
    log = tmp / f"{name}.csv"
    res = fly_mission(
        spec, mission_path=str(mission), uri=parse_backend_uri(kw.pop("backend", "sim")), flow_url=None,
        log_path=log, seed=seed, realtime=False, **kw,
    )  # fmt: skip
    with log.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    with Path(str(log) + ".events.csv").open(newline="") as fh:
        events = list(csv.DictReader(fh))
    return res, rows, events


def _f(r: dict[str, str], k: str) -> float:
    v = r.get(k, "")
    return float(v) if v not in ("", None) else math.nan


def _ended_on_ground_disarmed(rows: list[dict[str, str]]) -> bool:
    return rows[-1]["mode"] == "disarmed" and _f(rows[-1], "z_true_m") > -0.05


def _never_disarmed_in_air(rows: list[dict[str, str]]) -> bool:
    return not any(r["mode"] == "disarmed" and _f(r, "z_true_m") < -0.10 for r in rows)


def _touchdown_speed(rows: list[dict[str, str]]) -> float:
    z = [_f(r, "z_true_m") for r in rows]
    vz = [_f(r, "vz_true_m_s") for r in rows]
    air = [i for i, v in enumerate(z) if v < -0.05]
    if not air:
        return 0.0
    last = air[-1]
    near = [abs(vz[i]) for i in range(max(last - 50, 0), min(last + 6, len(z))) if z[i] > -0.05]
    return max(near) if near else 0.0


def _base(name: str, segments: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "name": name,
        "vehicle": "hummingbird",
        "sensors": "default",
        "controller": {"position": "ude", "attitude": "ude", "params": "paper"},
        "estimator": {"mode": "fused"},
        "segments": segments,
        "geofence": {"x_m": [-3.0, 3.0], "y_m": [-3.0, 3.0], "max_altitude_m": 2.5},
        "expect": {"no_failsafe": False},
    }
    doc.update(extra)
    return doc


HOVER_LAND = [{"takeoff": {"altitude_m": 1.0}}, {"hover": {"duration_s": 10.0}}, {"land": {}}]


# ----------------------------------------------------------------------------- R2


def test_r2_one_sonar_spike_cannot_capture_height(tmp_path: Path) -> None:
    # before: paper + pid, seed 3: a spike was accepted, every true reading rejected after it;
    # the vehicle fell from 1.2 m, hit at 2.8 m/s, and the flight ran to its time limit armed
    doc = _base("r2", HOVER_LAND, estimator={"mode": "paper"}, controller={"position": "pid", "attitude": "ude", "params": "paper"})
    res, rows, _ = _fly(tmp_path, "r2", doc, seed=3)
    assert res.exit_code == 0, res.message
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)
    assert _touchdown_speed(rows) <= 1.0
    # the height estimate stayed with the truth while airborne
    err = [abs(_f(r, "z_m") - _f(r, "z_true_m")) for r in rows if r["mode"] == "mission"]
    assert max(err) < 0.3


# ----------------------------------------------------------------------------- R3


def test_r3_frozen_height_is_never_flown_into_a_fly_away(tmp_path: Path) -> None:
    # before: paper + pid, a circle through side gusts: z froze at take-off, hold and land flew
    # on it, the vehicle climbed to 69 m and drifted 18 m; the geofence never tripped
    segs = [
        {"takeoff": {"altitude_m": 1.0}},
        {"circle": {"diameter_m": 2.0, "period_s": 12.0, "laps": 2}},
        {"land": {}},
    ]
    doc = _base(
        "r3", segs, estimator={"mode": "paper"}, controller={"position": "pid", "attitude": "ude", "params": "paper"},
        sim={"gust_sigma_m_s": 1.0}, faults=[{"name": "side_force", "start_s": 6.0, "end_s": 10.0, "value": 1.0}],
    )  # fmt: skip
    res, rows, events = _fly(tmp_path, "r3", doc)
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)
    # never above the fence, never far outside it
    assert max(-_f(r, "z_true_m") for r in rows) < 2.5 + 1.0
    assert max(max(abs(_f(r, "x_true_m")), abs(_f(r, "y_true_m"))) for r in rows) < 3.0 + 1.0
    assert _touchdown_speed(rows) <= 1.0


# ----------------------------------------------------------------------------- R4


def test_r4_a_diverged_estimate_is_not_flown_back(tmp_path: Path) -> None:
    # before: a 10 N side push for 4 s; the estimate ran to 215 m while hold flew the vehicle
    # back at about 9 m/s
    doc = _base(
        "r4", HOVER_LAND, estimator={"mode": "paper"},
        disturbances=[{"name": "push", "kind": "step", "point": "force_x", "magnitude_n": 10.0, "start_s": 5.0, "end_s": 9.0}],
        geofence={"x_m": [-50.0, 50.0], "y_m": [-50.0, 50.0], "max_altitude_m": 5.0},
    )  # fmt: skip
    res, rows, events = _fly(tmp_path, "r4", doc)
    assert res.exit_code == 1
    # the estimate was judged untrusted and the descent was blind: no hold on it
    assert any(e["event"] == "failsafe" and e["detail"] in ("estimate_untrusted", "speed_exceeded") for e in events)
    assert any(e["event"] == "blind_descent" or "blind descent" in e["detail"] for e in events)
    # after the push the vehicle is not flown anywhere fast (it drifts, it is not flown back)
    after = [r for r in rows if _f(r, "t_s") > 9.5]
    fast = max(math.hypot(_f(r, "vx_true_m_s"), _f(r, "vy_true_m_s")) for r in after if r["mode"] != "disarmed")
    assert fast < 12.0  # the push's own momentum, decaying; not a fly-back (there is none)
    toward_home = [r for r in after if _f(r, "vx_true_m_s") < -3.0]
    assert not toward_home, "flown back towards the start on a diverged estimate"
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)


# ----------------------------------------------------------------------------- R5


def test_r5_a_vehicle_that_cannot_lift_fails_its_take_off(tmp_path: Path) -> None:
    # before: max altitude 0.0 m; take-off, mission, land and touchdown all declared; exit 0
    doc = _base("r5", HOVER_LAND, sim={"mismatch": {"mass_frac": 0.5, "thrust_constant_frac": -0.5}})
    res, rows, events = _fly(tmp_path, "r5", doc)
    assert res.exit_code == 1
    assert "take-off failed" in res.message
    assert res.outcome.takeoff_failed
    assert max(-_f(r, "z_true_m") for r in rows) < 0.05
    assert _ended_on_ground_disarmed(rows)
    # take-off was never declared done (the land detector never confirmed it)
    assert not any(e["event"] == "mode" and "takeoff->mission" in e["detail"] for e in events)
    assert float(rows[-1]["t_s"]) < 15.0


# ----------------------------------------------------------------------------- R6


def test_r6_a_loop_frozen_for_good_ends_through_the_safe_path(tmp_path: Path) -> None:
    # before: loop_freeze from 10 s with no end ran past 1144 s; the time limit, SIGTERM and
    # SIGINT were ignored; no rows after the freeze; LOG.meta.json never closed
    doc = _base("r6", HOVER_LAND, faults=[{"name": "loop_freeze", "start_s": 6.0}])
    res, rows, events = _fly(tmp_path, "r6", doc)
    assert res.exit_code == 1 and "stalled" in res.message
    assert any(e["event"] == "error" and "position loop stalled" in e["detail"] for e in events)
    # the blind descent's rows after the freeze, ending landed and disarmed, in bounded time
    assert any(_f(r, "t_s") > 7.0 for r in rows)
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)
    assert float(rows[-1]["t_s"]) < 40.0
    meta = json.loads(Path(str(tmp_path / "r6.csv") + ".meta.json").read_text())
    assert meta["log"]["rows"] == len(rows)


@pytest.mark.parametrize("fault", [{"name": "loop_freeze", "start_s": 6.0, "end_s": 6.5}, {"name": "imu_loss", "start_s": 6.0, "end_s": 6.5}])
def test_r6_short_faults_without_a_pilot_do_not_leave_the_vehicle_in_manual(tmp_path: Path, fault: dict[str, Any]) -> None:
    # before: a 0.5 s freeze or IMU loss with no pilot to cycle the switch left the vehicle in
    # manual forever (the simulated pilot drifted 17 m outside a 2 m fence)
    doc = _base("r6b", HOVER_LAND, faults=[fault], geofence={"x_m": [-2.0, 2.0], "y_m": [-2.0, 2.0], "max_altitude_m": 2.0})
    res, rows, events = _fly(tmp_path, "r6b", doc)
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)
    assert max(max(abs(_f(r, "x_true_m")), abs(_f(r, "y_true_m"))) for r in rows) < 2.0 + 1.0
    assert _touchdown_speed(rows) <= 1.0
    assert float(rows[-1]["t_s"]) < 40.0


def _realtime_run(tmp: Path, doc: dict[str, Any], sig: signal.Signals, at_s: float) -> tuple[int, float, list[dict[str, str]]]:
    mission = tmp / "rt.yaml"
    mission.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = tmp / "rt.csv"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [*FLIGHTSTACK, "run", str(mission), "--realtime", "--quiet", "--log", str(log)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60.0:
            if log.exists() and log.stat().st_size > 0:
                with log.open() as fh:
                    last = fh.read().rstrip().rsplit("\n", 1)[-1]
                if last and not last.startswith("t_s") and float(last.split(",")[0]) >= at_s:
                    break
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        t_sig = time.monotonic()
        proc.send_signal(sig)
        proc.wait(timeout=60.0)
        took = time.monotonic() - t_sig
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
    with log.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return proc.returncode, took, rows


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_r6_signals_are_honoured_with_the_loop_frozen(tmp_path: Path, sig: signal.Signals) -> None:
    # the loop freezes at 3.0 s for good; the signal arrives 0.3 s later (before the watchdog's
    # own 1 s stall limit): the process ends through the safe path, within its bound + 2 s
    doc = _base("rt", [{"takeoff": {"altitude_m": 0.7}}, {"hover": {"duration_s": 20.0}}, {"land": {}}],
                faults=[{"name": "loop_freeze", "start_s": 3.0}])  # fmt: skip
    code, took, rows = _realtime_run(tmp_path, doc, sig, at_s=2.9)
    assert code == 1
    assert took < 30.0 + 2.0  # the blind descent's bound plus 2 s
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)


# ----------------------------------------------------------------------------- R7


def test_r7_simulated_link_loss_lands_the_vehicle(tmp_path: Path) -> None:
    # before: exit 3 at once, no failsafe logged, the vehicle left hovering at 0.69 m
    doc = _base("r7", HOVER_LAND, faults=[{"name": "link_loss", "start_s": 5.0}])
    res, rows, events = _fly(tmp_path, "r7", doc)
    assert res.exit_code == 3
    assert any(e["event"] == "failsafe" and e["detail"] == "link_lost" for e in events) or res.outcome.link_lost
    assert any(e["event"] == "safe_path" and "landed and disarmed itself" in e["detail"] for e in events)
    assert _ended_on_ground_disarmed(rows) and _never_disarmed_in_air(rows)
    assert _touchdown_speed(rows) <= 1.0


# ----------------------------------------------------------------------------- R8


def test_r8_sigint_land_now_is_not_a_completed_mission(tmp_path: Path) -> None:
    # before: SIGINT "land now" ended exit 0 "mission completed; expectations held"
    doc = _base("rt", [{"takeoff": {"altitude_m": 0.7}}, {"hover": {"duration_s": 20.0}}, {"land": {}}])
    code, took, rows = _realtime_run(tmp_path, doc, signal.SIGINT, at_s=3.0)
    assert code == 1
    assert _ended_on_ground_disarmed(rows)
    assert float(rows[-1]["t_s"]) < 15.0


def test_r8_takeoff_then_land_passes_check_and_flies(tmp_path: Path) -> None:
    # before: takeoff + land passed check, then run exited 1 after refusing touchdown
    doc = _base("tl", [{"takeoff": {"altitude_m": 0.7}}, {"land": {}}], expect={"no_failsafe": True})
    mission = tmp_path / "tl.yaml"
    mission.write_text(yaml.safe_dump(doc, sort_keys=False))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    chk = subprocess.run([*FLIGHTSTACK, "check", str(mission)], cwd=REPO, capture_output=True, text=True, env=env, timeout=60)
    assert chk.returncode == 0, chk.stderr
    res, rows, _ = _fly(tmp_path, "tl", doc)
    assert res.exit_code == 0, res.message
    assert _ended_on_ground_disarmed(rows)


# ----------------------------------------------------------------------------- R1


def _asctec_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO))


@pytest.mark.timeout(180)
def test_r1_sigterm_in_the_air_on_asctec_hands_over_without_a_motor_stop(tmp_path: Path) -> None:
    # before: SIGTERM at 8 s of a hover on asctec: thrust 0 plus the motor-stop stick were sent,
    # the vehicle fell at 2.6 m/s and the motors cut at 0.31 m
    sys.path.insert(0, str(REPO / "tests" / "integration" / "asctec"))
    from asctec_helpers import free_udp_port, readline

    port = free_udp_port()
    report = tmp_path / "emulator.json"
    veh = subprocess.Popen(
        [sys.executable, "-m", "sim_backend.asctec_vehicle", "--mode", "ll", "--baud", "57600",
         "--flow", f"udpout:127.0.0.1:{port}", "--report", str(report)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_asctec_env(),
    )  # fmt: skip
    try:
        pty = readline(veh)
        doc = _base("r1", [{"takeoff": {"altitude_m": 0.7}}, {"hover": {"duration_s": 30.0}}, {"land": {}}])
        mission = tmp_path / "r1.yaml"
        mission.write_text(yaml.safe_dump(doc, sort_keys=False))
        log = tmp_path / "r1.csv"
        run = subprocess.Popen(
            [*FLIGHTSTACK, "run", str(mission), "--backend", f"asctec:{pty}", "--flow",
             f"udpin:127.0.0.1:{port}", "--log", str(log), "--quiet"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_asctec_env(),
        )  # fmt: skip
        t0 = time.monotonic()
        while time.monotonic() - t0 < 90.0 and run.poll() is None:
            if log.exists():
                with log.open() as fh:
                    last = fh.read().rstrip().rsplit("\n", 1)[-1]
                if last and not last.startswith("t_s") and float(last.split(",")[0]) >= 8.0:
                    break
            time.sleep(0.1)
        run.send_signal(signal.SIGTERM)
        out, err = run.communicate(timeout=30.0)
        # the emulated vehicle is handed back to its pilot (none here: it lands itself)
        time.sleep(6.0)
    finally:
        for p in (veh,):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(15.0)
                except subprocess.TimeoutExpired:
                    p.kill()
    rep = json.loads(report.read_text())
    with Path(str(log) + ".events.csv").open(newline="") as fh:
        events = list(csv.DictReader(fh))
    assert any(e["event"] == "safe_path" and "never disarm" in e["detail"] for e in events), events[-10:]
    # the vehicle was handed to its (emulated) pilot, who, with nobody at the sticks, landed it
    # and stopped the motors on the ground; the stack sent no motor-stop sequence in the air:
    # the toggles are the arming one plus the pilot's after each landing
    assert rep["auto_land"] and all(a[1] for a in rep["auto_land"]), rep
    assert rep["motor_toggles"] <= 1 + len(rep["auto_land"]), rep
    assert rep["truth_end"][2] > -0.05  # on the ground at the end, not dropped in the air


@pytest.mark.timeout(150)
def test_r1_max_duration_in_the_air_on_px4_sends_no_disarm(tmp_path: Path) -> None:
    # before: on a real PX4 SITL, --max-duration ended in a disarm attempt in the air (PX4
    # refused it). Against the simulated PX4 vehicle (its event log records every command).
    sys.path.insert(0, str(REPO / "tests" / "integration" / "px4"))
    from drivers.px4_watchdog import free_udp_port

    p, q = free_udp_port(), free_udp_port()
    ev_log = tmp_path / "vehicle.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO), MAVLINK20="1")
    veh = subprocess.Popen(
        [sys.executable, "-m", "sim_backend.mavlink_vehicle", "--mavlink", f"udpout:127.0.0.1:{p}",
         "--flow", f"udpout:127.0.0.1:{q}", "--event-log", str(ev_log)],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    log = tmp_path / "px4.csv"
    try:
        r = subprocess.run(
            [*FLIGHTSTACK, "run", "missions/paper/case2_hover.yaml", "--backend", f"px4:udpin://127.0.0.1:{p}",
             "--flow", f"udpin:127.0.0.1:{q}", "--log", str(log), "--quiet", "--max-duration", "8"],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        time.sleep(1.0)
    finally:
        if veh.poll() is None:
            veh.send_signal(signal.SIGTERM)
            try:
                veh.wait(10.0)
            except subprocess.TimeoutExpired:
                veh.kill()
    assert r.returncode == 1, r.stdout + r.stderr
    with Path(str(log) + ".events.csv").open(newline="") as fh:
        events = list(csv.DictReader(fh))
    assert any(e["event"] == "safe_path" and "never disarm" in e["detail"] for e in events), events[-8:]
    recs = [json.loads(line) for line in ev_log.read_text().splitlines() if line.strip()]
    truth = [x for x in recs if x["event"] == "truth"]
    assert truth and min(x["pos"][2] for x in truth) < -0.5  # it flew
    for c in recs:
        if c["event"] == "command" and c.get("command") == 400 and c.get("p1") == 0.0:
            before = [x for x in truth if x["mono_s"] <= c["mono_s"]]
            assert not before or before[-1]["pos"][2] > -0.1, f"disarm commanded in the air: {c}"
