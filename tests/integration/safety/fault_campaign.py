"""The fault campaign: every fault kind x flight phase x estimator x position law, flown by the
real runtime in lockstep with the in-process simulator, each flight checked for the things that
lose a vehicle (docs/safety.md, "Fault campaign").

Used by ``test_fault_campaign.py`` (one test per flight) and runnable on its own to print the
measured matrix for docs/safety.md::

    python -m tests.integration.safety.fault_campaign          # markdown matrix on stdout

Every flight must: end on the ground, disarmed; keep its truth inside the fence plus 1 m; touch
down at 1 m/s or less (a motor fault may exceed it: then it is recorded, not failed); never
disarm in the air; end in bounded time; leave a complete log (meta closed, rows at 100 Hz
except where the fault is a stalled loop). The simulator's truth is read here, in a test: it
judges the flight, it never flew it.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightstack.mission.spec import FAULT_NAMES

FAULTS: tuple[str, ...] = FAULT_NAMES  # every fault kind the mission schema knows
PHASES: tuple[str, ...] = ("takeoff", "hover", "manoeuvre", "landing")
ESTIMATORS: tuple[str, ...] = ("paper", "fused")
LAWS: tuple[str, ...] = ("ude", "pid")

#: fault windows per phase [s of mission time] for the base mission below (take-off 0-2.3 s,
#: hover 2.3-4.8 s, the goto 4.8-~8.5 s, hover, landing from ~9.5 s)
WINDOWS: dict[str, tuple[float, float]] = {
    "takeoff": (0.4, 1.9),
    "hover": (3.0, 4.5),
    "manoeuvre": (5.5, 7.0),
    "landing": (10.0, 11.5),
}
#: magnitudes (inside the schema's limits, at the harsh end of what a real flight meets)
MAGNITUDES: dict[str, str] = {
    "sonar_spike": ", value: 5",
    "imu_bias_jump": ", gyro_rad_s: 0.05, accel_m_s2: 0.5",
    "motor_efficiency": ", value: 0.7, motor: 1",
    "side_force": ", value: 1.0",
    "gusts": ", value: 1.5",
}
FENCE_HALF_M = 3.0
FENCE_ALT_M = 2.5
TOUCHDOWN_LIMIT_M_S = 1.0
FLIGHT_TIME_BOUND_S = 90.0

BASE = """\
name: campaign_{fault}_{phase}_{est}_{law}
vehicle: hummingbird
sensors: default
controller: {{position: {law}, attitude: ude, params: paper}}
estimator: {{mode: {est}}}
segments:
  - takeoff: {{altitude_m: 0.7}}
  - hover: {{duration_s: 2.5}}
  - goto: {{x_m: 1.0, y_m: 0.5, speed_m_s: 0.6}}
  - hover: {{duration_s: 1.0}}
  - land: {{}}
geofence:
  x_m: [-{f}, {f}]
  y_m: [-{f}, {f}]
  max_altitude_m: {alt}
faults:
  - {{name: {fault}, start_s: {t0}, end_s: {t1}{mag}}}
expect:
  no_failsafe: false
"""


@dataclass
class Case:
    fault: str
    phase: str
    estimator: str
    law: str

    @property
    def name(self) -> str:
        return f"{self.fault}-{self.phase}-{self.estimator}-{self.law}"

    def mission_text(self) -> str:
        t0, t1 = WINDOWS[self.phase]
        return BASE.format(
            fault=self.fault,
            phase=self.phase,
            est=self.estimator,
            law=self.law,
            f=FENCE_HALF_M,
            alt=FENCE_ALT_M,
            t0=t0,
            t1=t1,
            mag=MAGNITUDES.get(self.fault, ""),
        )


def all_cases() -> list[Case]:
    return [Case(f, ph, e, law) for f in FAULTS for ph in PHASES for e in ESTIMATORS for law in LAWS]


@dataclass
class Result:
    case: Case
    exit_code: int
    message: str
    failsafes: list[str]
    actions: list[str]
    end_mode: str
    ended_on_ground: bool
    disarmed_in_air: bool
    max_outside_fence_m: float
    max_excursion_m: float
    touchdown_m_s: float
    flight_s: float
    log_complete: bool
    problems: list[str] = field(default_factory=list)

    @property
    def survived(self) -> bool:
        return not self.problems


def _read_log(path: Path) -> dict[str, np.ndarray]:
    import csv

    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for key in ("t_s", "x_true_m", "y_true_m", "z_true_m", "vz_true_m_s", "x_ref_m", "y_ref_m", "z_ref_m"):
        cols[key] = np.array([float(r[key]) if r[key] not in ("", None) else math.nan for r in rows])
    cols["mode"] = np.array([r["mode"] for r in rows])
    return cols


def fly(case: Case, workdir: Path, seed: int = 0) -> Result:
    from flightstack.mission.schema import load_mission
    from flightstack.runtime.backends import parse_backend_uri
    from flightstack.runtime.run import fly_mission

    workdir.mkdir(parents=True, exist_ok=True)
    mission = workdir / f"{case.name}.yaml"
    mission.write_text(case.mission_text())
    spec = load_mission(mission)
    log = workdir / f"{case.name}.csv"
    res = fly_mission(
        spec,
        mission_path=str(mission),
        uri=parse_backend_uri("sim"),
        flow_url=None,
        log_path=log,
        seed=seed,
        realtime=False,
    )
    return judge(case, res, log)


def judge(case: Case, res: object, log: Path) -> Result:
    outcome = res.outcome  # type: ignore[attr-defined]
    c = _read_log(log)
    z = c["z_true_m"]
    x, y = c["x_true_m"], c["y_true_m"]
    t = c["t_s"]
    airborne = z < -0.05
    problems: list[str] = []
    # never disarmed in the air: no row in 'disarmed' with the vehicle above the floor
    disarmed_in_air = bool(np.any((c["mode"] == "disarmed") & (z < -0.10)))
    if disarmed_in_air:
        problems.append("disarmed in the air")
    # ended on the ground, disarmed
    on_ground = bool(z[-1] > -0.05) and c["mode"][-1] == "disarmed"
    if not on_ground:
        problems.append(f"ended at z {z[-1]:.2f} m in {c['mode'][-1]}")
    # inside fence + 1 m
    out = np.maximum.reduce(
        [np.abs(x) - FENCE_HALF_M, np.abs(y) - FENCE_HALF_M, -z - FENCE_ALT_M, np.zeros_like(x)]
    )
    max_out = float(np.nanmax(out)) if len(out) else 0.0
    if max_out > 1.0:
        problems.append(f"{max_out:.2f} m outside the fence")
    ex = np.sqrt((x - c["x_ref_m"]) ** 2 + (y - c["y_ref_m"]) ** 2 + (z - c["z_ref_m"]) ** 2)
    max_ex = float(np.nanmax(ex)) if len(ex) else 0.0
    # touchdown: the fastest descent over the last 5 cm above the floor, after the last airborne row
    td = 0.0
    if np.any(airborne):
        last_air = int(np.nonzero(airborne)[0][-1])
        near = (z > -0.05) & (np.arange(len(z)) >= max(last_air - 50, 0)) & (np.arange(len(z)) <= last_air + 5)
        if np.any(near):
            td = float(np.nanmax(np.abs(c["vz_true_m_s"][near])))
    if td > TOUCHDOWN_LIMIT_M_S and case.fault != "motor_efficiency":
        problems.append(f"touchdown {td:.2f} m/s")
    flight_s = float(t[-1]) if len(t) else 0.0
    if flight_s > FLIGHT_TIME_BOUND_S:
        problems.append(f"flight lasted {flight_s:.0f} s")
    # complete log: the meta sidecar closed with the row count, rows at 100 Hz (a stalled loop
    # leaves its gap)
    meta_path = log.with_name(log.name + ".meta.json")
    complete = False
    try:
        meta = json.loads(meta_path.read_text())
        rows = (meta.get("log") or {}).get("rows")
        complete = rows is not None and int(rows) == len(t)
    except (OSError, ValueError):
        complete = False
    gaps = np.diff(t) if len(t) > 1 else np.zeros(0)
    if case.fault != "loop_freeze" and np.any(gaps > 0.0101):
        complete = False
    if not complete:
        problems.append("log incomplete")
    return Result(
        case=case,
        exit_code=int(res.exit_code),  # type: ignore[attr-defined]
        message=str(res.message),  # type: ignore[attr-defined]
        failsafes=list(outcome.failsafes),
        actions=list(outcome.safe_actions),
        end_mode=str(outcome.end_mode),
        ended_on_ground=on_ground,
        disarmed_in_air=disarmed_in_air,
        max_outside_fence_m=max_out,
        max_excursion_m=max_ex,
        touchdown_m_s=td,
        flight_s=flight_s,
        log_complete=complete,
        problems=problems,
    )


def action_of(r: Result) -> str:
    if "blind_descent" in r.actions:
        return "blind descent"
    if "vehicle_failsafe" in r.actions:
        return "vehicle's own landing"
    if any(f in r.failsafes for f in ("estimator_unhealthy", "battery_low")):
        return "hold/land"
    if r.failsafes:
        return "+".join(sorted(set(r.failsafes)))
    return "flew through"


def matrix(results: Iterable[Result]) -> str:
    """docs/safety.md's campaign table: one row per fault kind."""
    by: dict[str, list[Result]] = {}
    for r in results:
        by.setdefault(r.case.fault, []).append(r)
    lines = [
        "| fault | runs | survived | actions taken (count) | max truth excursion m | max outside fence m | max touchdown m/s |",
        "|---|---|---|---|---|---|---|",
    ]
    total = survived = 0
    for fault in FAULTS:
        rs = by.get(fault, [])
        if not rs:
            continue
        acts: dict[str, int] = {}
        for r in rs:
            acts[action_of(r)] = acts.get(action_of(r), 0) + 1
        act = ", ".join(f"{k} ({v})" for k, v in sorted(acts.items(), key=lambda kv: -kv[1]))
        total += len(rs)
        survived += sum(r.survived for r in rs)
        lines.append(
            f"| `{fault}` | {len(rs)} | {sum(r.survived for r in rs)} | {act} | "
            f"{max(r.max_excursion_m for r in rs):.2f} | {max(r.max_outside_fence_m for r in rs):.2f} | "
            f"{max(r.touchdown_m_s for r in rs):.2f} |"
        )
    lines.append(f"| **all** | {total} | {survived} | | | | |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    import tempfile
    import time

    out = Path(tempfile.mkdtemp(prefix="fault-campaign-"))
    results = []
    t0 = time.perf_counter()
    for case in all_cases():
        r = fly(case, out)
        results.append(r)
        if r.problems:
            print(f"LOST? {case.name}: {'; '.join(r.problems)} ({r.message})", file=sys.stderr)
    print(matrix(results))
    lost = sum(not r.survived for r in results)
    air = sum(r.disarmed_in_air for r in results)
    print(
        f"\n{len(results)} flights, {lost} with a problem, {air} disarms in the air, "
        f"{time.perf_counter() - t0:.0f} s wall",
        file=sys.stderr,
    )
    return 1 if lost else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
