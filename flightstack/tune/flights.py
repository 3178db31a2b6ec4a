"""The flights a candidate is judged by, and the cost terms read from their logs.

Every flight is a mission flown by ``flightstack.sweep.worker.fly_sample`` (the campaign
engine's flight: the real runtime in lockstep with the in-process simulator, default sensors,
fused estimator), so a candidate meets the same estimator, loop delays, motor lag and sensor
noise as a user's flight. Terms (all from truth, which the simulator logs for reports; the
controllers never see it):

- ``eight_rmse_m``: the worst per-axis truth RMSE on a 2.4 x 1.2 m figure eight at 1.8 m/s peak
  (5.9 s per eight, three eights), mission rows;
- ``drop_peak_m``: the peak |z_true - z_ref| after a 0.2 kg payload drop in a 0.7 m hover (to
  the estimator's ``sonar_vs_thrust`` trip, which the drop causes by design about 0.5 s later);
- ``spread_rmse_m``: the worst per-axis truth RMSE over the parameter spread (a 1.0 m/s
  figure eight on a vehicle 30 % heavier with 30 % more inertia and 1.5 m/s of wind, and one
  25 % lighter with 30 % less inertia and 20 % less rotor thrust constant);
- ``noise``: the command noise in the steady hover before the drop, the RMS tick-to-tick change
  of the tilt references [rad] over ``NOISE_TILT_REF_RAD`` plus that of the thrust [N] over
  ``NOISE_THRUST_REF_N`` (the paper set's figures: 1.0 is "as noisy as the paper set");
- ``saturated_frac``: the share of mission rows with the tilt or thrust command at its limit;
- ``failed``: a flight that ended in a failsafe, was refused or did not complete.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.core.errors import ConfigError

# The paper set's hover command noise with the default sensors (``paper`` with the physical
# feed-forward on the payload-drop flight, seed 1: 1.53e-3 rad, 0.028 N): normalises the noise term.
NOISE_TILT_REF_RAD = 1.5e-3
NOISE_THRUST_REF_N = 2.8e-2

DROP_T_S = 8.0  # mission time of the payload drop
HOVER_NOISE_WINDOW_S = (4.0, 7.9)


@dataclass(frozen=True)
class CostFlight:
    """One flight of the cost: its mission text and what it measures."""

    name: str
    yaml: str
    kind: str  # "eight", "drop", "spread"
    max_duration_s: float


def _base_set(values: dict[str, Any]) -> str:
    """The named set a candidate's mission starts from. A mission's overrides are per axis only,
    so a top-level value other than the feed-forward (a mission key) reaches the flight only
    through a set that has it: ``paper`` for none, ``tuned_hummingbird`` for its ground hold
    (every per-axis value the search moves or fixes is overridden, so nothing else of it flies)."""
    from flightstack.control.params import PARAM_SETS

    top = {k: v for k, v in values.items() if "." not in k and k != "feedforward"}
    if not top:
        return "paper"
    tuned = PARAM_SETS.get("tuned_hummingbird")
    if tuned is not None and all(getattr(tuned, k, None) == v for k, v in top.items()):
        return "tuned_hummingbird"
    raise ConfigError(
        f"a mission cannot carry {sorted(top)} (overrides are per axis); the tuned_hummingbird set "
        "must have the same values",
        where="flightstack/tune/space.py FIXED",
    )


def _controller_yaml(values: dict[str, Any], position_law: str) -> str:
    entries = {k: float(v) for k, v in values.items() if "." in k}
    base = _base_set(values)
    if position_law == "pid":
        # the tracking PID of each UDE channel, as the named set carries it
        from flightstack.control.params import params_from_values

        p = params_from_values(values)
        for a in ("x", "y", "z"):
            pid = p.axis(a).pid
            entries.update({f"{a}.kp": pid.kp, f"{a}.ki": pid.ki, f"{a}.kd": pid.kd,
                            f"{a}.ref_rate_weight": pid.ref_rate_weight})  # fmt: skip
    ov = ", ".join(f"{k}: {v!r}" for k, v in sorted(entries.items()))
    ff = values.get("feedforward", "full")
    return (
        f"controller: {{position: {position_law}, attitude: ude, params: {base}, feedforward: {ff},"
        f" overrides: {{{ov}}}}}\n"
    )


_FENCE = "geofence: {x_m: [-4.0, 4.0], y_m: [-4.0, 4.0], max_altitude_m: 2.5}\n"


def _eight(name: str, period_s: float, laps: int, sim: str, ctrl: str) -> str:
    return (
        f"name: {name}\n{ctrl}estimator: {{mode: fused}}\n"
        "segments:\n  - takeoff: {altitude_m: 0.8}\n  - hover: {duration_s: 2}\n"
        "  - figure_eight: {name: eight, centre: {x_m: 0.0, y_m: 0.0}, length_m: 2.4, width_m: 1.2,"
        f" axis_deg: 0, period_s: {period_s}, laps: {laps}}}\n"
        "  - hover: {duration_s: 1}\n  - land: {}\n" + _FENCE + sim
    )


def cost_flights(values: dict[str, Any], position_law: str = "ude") -> list[CostFlight]:
    """The cost's missions for one candidate (``values``: ``space.values_of``)."""
    ctrl = _controller_yaml(values, position_law)
    heavy = "sim: {mismatch: {mass_frac: 0.3, inertia_frac: 0.3}, wind_ned_m_s: [1.5, 0.0, 0.0]}\n"
    light = "sim: {mismatch: {mass_frac: -0.25, inertia_frac: -0.3, thrust_constant_frac: -0.2}}\n"
    drop = (
        f"name: tune_drop\n{ctrl}estimator: {{mode: fused}}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 10}\n  - land: {}\n"
        + _FENCE
        + f"sim: {{payload_change: {{t_s: {DROP_T_S}, mass_kg: -0.2}}}}\n"
    )
    return [
        CostFlight("eight_1.8m_s", _eight("tune_eight_fast", 5.9, 3, "", ctrl), "eight", 60.0),
        CostFlight("payload_drop", drop, "drop", 40.0),
        CostFlight("spread_heavy_wind", _eight("tune_spread_heavy", 10.0, 2, heavy, ctrl), "spread", 60.0),
        CostFlight("spread_light", _eight("tune_spread_light", 10.0, 2, light, ctrl), "spread", 60.0),
    ]


def fly(flight: CostFlight, seed: int, log_root: str | None = None) -> dict[str, Any]:
    """Fly one cost flight; returns its measurements (``failed``, the terms its kind gives)."""
    from flightstack.sweep.worker import fly_sample

    with tempfile.TemporaryDirectory(prefix="fs-tune-", dir=log_root) as tmp:
        log_dir = Path(tmp) / "flight"
        task = {
            "campaign_sha256": "tune",
            "index": 0,
            "draw": 0,
            "cell": flight.name,
            "mission": flight.name,
            "seed": seed,
            "params": {},
            "mission_yaml": flight.yaml,
            "sim_overrides": [],
            "max_duration_s": flight.max_duration_s,
            "log_dir": str(log_dir),
        }
        row = fly_sample(task)
        out: dict[str, Any] = {
            "flight": flight.name,
            "outcome": row.get("outcome"),
            "failed": row.get("outcome") != "completed",
            "message": row.get("message", ""),
        }
        log_path = log_dir / "flight.csv"
        if log_path.exists():
            out.update(measure_log(str(log_path), flight.kind))
            trip = first_integrity_trip(str(log_path))
            out["integrity_trip"] = trip
            fs, land = first_failsafe_and_landing(str(log_path))
            if out["failed"] and fs is not None and land is not None and fs > land + 1.0:
                # trouble after the landing reference reached the ground (a touchdown the land
                # detector never confirms: docs/control.md) is marked, and counts as a failure:
                # the landing is part of what a set must fly
                out["landing_trouble"] = True
            if (
                flight.kind == "drop"
                and trip is not None
                and trip[1] == "sonar_vs_thrust"
                and trip[0] >= DROP_T_S
            ):
                # the drop is a sudden 4.1 m/s^2 the thrust model does not explain: the estimator's
                # sonar_vs_thrust monitor trips on it by design whatever the controller does
                # (docs/control.md); the peak is measured up to the trip, the flight not failed
                out["failed"] = False
        else:
            out["failed"] = True
        return out


def first_failsafe_and_landing(log_path: str) -> tuple[float | None, float | None]:
    """(time of the first failsafe, time the landing reference reached the ground) from the
    log's events (None where absent)."""
    import csv

    ev = Path(log_path + ".events.csv")
    fs = land = None
    if ev.exists():
        with ev.open(newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                if row.get("event") == "failsafe" and fs is None:
                    fs = float(row["t_s"])
                if row.get("event") == "touchdown_candidate" and land is None:
                    land = float(row["t_s"])
    return fs, land


def first_integrity_trip(log_path: str) -> tuple[float, str] | None:
    """(time, monitor) of the first ``estimator_integrity`` event in the log's events, or None."""
    import csv

    ev = Path(log_path + ".events.csv")
    if not ev.exists():
        return None
    with ev.open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            if row.get("event") == "estimator_integrity":
                return float(row["t_s"]), str(row.get("detail", "")).split(":", 1)[0]
    return None


def measure_log(log_path: str, kind: str) -> dict[str, Any]:
    """The cost terms a flight's log gives (see the module docstring)."""
    from flightstack.report.metrics import load_log

    log = load_log(log_path)
    t = np.asarray(log.t_s, dtype=float)
    mode = np.asarray(log["mode"]).astype(str)
    mission = mode == "mission"
    out: dict[str, Any] = {}
    err = {
        a: np.asarray(log[f"{a}_true_m"], dtype=float) - np.asarray(log[f"{a}_ref_m"], dtype=float)
        for a in "xyz"
    }
    if kind in ("eight", "spread"):
        sel = mission & np.all([np.isfinite(err[a]) for a in "xyz"], axis=0)
        out["rmse_m"] = {
            a: float(np.sqrt(np.mean(err[a][sel] ** 2))) if sel.any() else math.inf for a in "xyz"
        }
        out["worst_rmse_m"] = max(out["rmse_m"].values())
    if kind == "drop":
        after = mission & (t >= DROP_T_S)
        ez = np.abs(err["z"][after])
        out["drop_peak_m"] = float(np.nanmax(ez)) if ez.size else math.inf
        hov = mission & (t >= HOVER_NOISE_WINDOW_S[0]) & (t <= HOVER_NOISE_WINDOW_S[1])
        rr = np.asarray(log["roll_ref_rad"], dtype=float)[hov]
        pr = np.asarray(log["pitch_ref_rad"], dtype=float)[hov]
        th = np.asarray(log["thrust_n"], dtype=float)[hov]
        if rr.size > 3:
            tilt = math.sqrt(float(np.mean(np.diff(rr) ** 2 + np.diff(pr) ** 2)))
            thr = math.sqrt(float(np.mean(np.diff(th) ** 2)))
            out["noise_tilt_rad"] = tilt
            out["noise_thrust_n"] = thr
            out["noise"] = 0.5 * (tilt / NOISE_TILT_REF_RAD + thr / NOISE_THRUST_REF_N)
        else:
            out["noise"] = math.inf
    # saturation: tilt reference at the disc's edge or thrust at a limit (default limits)
    from flightstack.control.params import get_params

    p = get_params("paper")
    rr = np.asarray(log["roll_ref_rad"], dtype=float)[mission]
    pr = np.asarray(log["pitch_ref_rad"], dtype=float)[mission]
    th = np.asarray(log["thrust_n"], dtype=float)[mission]
    if th.size:
        sat = (
            (np.hypot(rr, pr) >= 0.98 * p.max_tilt_rad)
            | (th >= 0.995 * p.thrust_max_n)
            | (th <= 1.005 * p.thrust_min_n)
        )
        out["saturated_frac"] = float(np.mean(sat))
    else:
        out["saturated_frac"] = 1.0
    return out


# ------------------------------------------------------------------------------ the cost

#: what each term is worth (its target, or the paper set's level, scores 1)
EIGHT_TARGET_M = 0.05
DROP_TARGET_M = 0.15
SPREAD_SCALE_M = 0.10
NOISE_WEIGHT = 0.3
SATURATION_WEIGHT = 5.0
FAILURE_COST = 50.0


def combine(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The scalar cost of one candidate from its flights' measurements, with its terms."""
    eight = [r for r in results if r["flight"].startswith("eight")]
    spread = [r for r in results if r["flight"].startswith("spread")]
    drop = [r for r in results if r["flight"] == "payload_drop"]
    failed = sum(1 for r in results if r.get("failed"))
    terms = {
        "eight_rmse_m": max((r.get("worst_rmse_m", math.inf) for r in eight), default=math.inf),
        "spread_rmse_m": max((r.get("worst_rmse_m", math.inf) for r in spread), default=math.inf),
        "drop_peak_m": max((r.get("drop_peak_m", math.inf) for r in drop), default=math.inf),
        "noise": max((r.get("noise", math.inf) for r in drop), default=math.inf),
        "saturated_frac": max((r.get("saturated_frac", 1.0) for r in results), default=1.0),
        "failed_flights": failed,
    }
    cost = (
        min(terms["eight_rmse_m"], 10.0) / EIGHT_TARGET_M
        + min(terms["drop_peak_m"], 10.0) / DROP_TARGET_M
        + min(terms["spread_rmse_m"], 10.0) / SPREAD_SCALE_M
        + NOISE_WEIGHT * min(terms["noise"], 100.0)
        + SATURATION_WEIGHT * terms["saturated_frac"]
        + FAILURE_COST * failed
    )
    return {"cost": float(cost), "terms": terms}
