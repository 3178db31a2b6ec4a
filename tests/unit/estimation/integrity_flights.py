"""Fly a mission in lockstep through the real runtime and collect the estimator's integrity record.

The runtime builds its components with ``flightstack.runtime.build.build_components``; this helper
wraps that function (the real one runs) only to keep a handle on the Estimator it built, so that
after the flight its events (``take_events``) and monitor margins (``integrity_peaks``) can be read.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightstack.estimation.estimator import EVENT_INTEGRITY, EVENT_RESET
from flightstack.mission.schema import load_mission
from flightstack.runtime import build as build_mod
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission


@dataclass
class IntegrityFlight:
    exit_code: int
    message: str
    events: list[tuple[float, str, str]]  # the estimator's events, mission time
    peaks: dict[str, float]
    log_path: Path
    touchdown_mission_s: float  # mission time the truth first touched the ground while landing

    def in_flight(self) -> list[tuple[float, str, str]]:
        """Events from take-off to the landing's touchdown."""
        return [e for e in self.events if 0.0 <= e[0] <= self.touchdown_mission_s]


def fly(mission: Path, log_path: Path, *, mode: str | None = None, law: str | None = None, seed: int = 0,
        edit: Any = None) -> IntegrityFlight:
    """Fly ``mission`` (optionally with another estimator mode / position law, or ``edit(spec)``)."""
    spec = load_mission(mission)
    if mode is not None:
        spec = dataclasses.replace(spec, estimator=dataclasses.replace(spec.estimator, mode=mode))
    if law is not None:
        spec = dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, position=law))
    if edit is not None:
        spec = edit(spec)
    built: list[Any] = []
    real = build_mod.build_components

    takeoff: list[float] = []

    def keep(*a: Any, **k: Any) -> Any:
        c = real(*a, **k)
        built.append(c)
        est = c.estimator
        ground = est.set_on_ground

        def set_on_ground(t_s: float, on_ground: bool) -> None:
            if not on_ground and not takeoff:
                takeoff.append(t_s)
            ground(t_s, on_ground)

        est.set_on_ground = set_on_ground
        return c

    build_mod.build_components = keep  # type: ignore[assignment]
    try:
        res = fly_mission(spec, mission_path=str(mission), uri=parse_backend_uri("sim"), flow_url=None,
                          log_path=log_path, seed=seed, realtime=False)
    finally:
        build_mod.build_components = real  # type: ignore[assignment]
    est = built[0].estimator
    t0 = takeoff[0] if takeoff else 0.0
    # the runtime drains take_events() into LOG.events.csv (mission time); read both
    events = [(t - t0, n, d) for t, n, d in est.take_events()]
    ev_path = log_path.with_name(log_path.name + ".events.csv")
    if ev_path.exists():
        with ev_path.open() as f:
            for row in csv.reader(f):
                if len(row) >= 3 and row[1] in (EVENT_RESET, EVENT_INTEGRITY):
                    events.append((float(row[0]), row[1], row[2]))
    events.sort()
    return IntegrityFlight(res.exit_code, res.message, events, est.integrity_peaks(), log_path,
                           _touchdown(log_path))


def _touchdown(log_path: Path) -> float:
    """Mission time of the first touchdown after the vehicle was airborne (truth; a test may read it)."""
    airborne = False
    with log_path.open() as f:
        for row in csv.DictReader(f):
            z = float(row["z_true_m"])
            if z < -0.2:
                airborne = True
            elif airborne and z > -0.005:
                return float(row["t_s"])
    return math.inf
