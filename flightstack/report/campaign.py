"""One flight's row for a campaign table (``flightstack sweep``): figures and outcome class.

This is report code: it may read simulator truth (the log's ``*_true_*`` columns and what the
simulator latched about touchdowns) because it only describes a flight that is over; nothing
here feeds back into flying.

Outcome classes, first match wins:

- ``crashed``: a touchdown harder than the vehicle's hard-landing speed (including the fall of
  a vehicle disarmed in the air, see :func:`sim_facts`), a runtime task crash,
  or (set by the campaign runner) a worker process that died twice on the flight;
- ``lost``: the link was lost, or the flight ended with the vehicle still in the air and no
  longer under the stack's control (handed over with nobody flying it; with the motors off it
  is ``crashed``);
- ``refused``: the stack refused to arm or to take off (pre-arm checks, take-off failure);
- ``timeout``: the flight overran its time limit;
- ``failsafe``: a failsafe or a safe-path action was taken and the vehicle came down safely;
- ``completed``: the mission ran to touchdown with no failsafe.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

G_M_S2 = 9.80665
OUTCOMES = ("completed", "failsafe", "lost", "crashed", "timeout", "refused")
AXES = ("x", "y", "z")


def _axis(d: dict[str, Any] | None, axis: str) -> float:
    if not d:
        return math.nan
    v = d.get(axis)
    return math.nan if v is None else float(v)


def log_figures(log_path: str, summary: dict[str, Any] | None) -> dict[str, float]:
    """RMSE and max error per axis (estimate and truth vs reference, mission rows) from the
    flight's summary, plus the maximum excursion: the largest 3-D distance of the true
    position from the reference over the whole log (take-off, failsafes and landing too)."""
    out: dict[str, float] = {}
    s = summary or {}
    for key, col in (("rmse_m", "rmse"), ("max_error_m", "max_err"), ("rmse_true_m", "rmse_true"),
                     ("max_error_true_m", "max_err_true")):  # fmt: skip
        for a in AXES:
            out[f"{col}_{a}_m"] = _axis(s.get(key), a)
    out["max_excursion_m"] = math.nan
    out["flight_time_s"] = math.nan
    try:
        from flightstack.report.metrics import load_log

        log = load_log(log_path)
    except Exception:  # a flight refused before its first row has no log to read
        return out
    if log.n_rows:
        out["flight_time_s"] = float(log.t_s[-1] - log.t_s[0])
    if log.has_truth and log.n_rows:
        ref = np.stack([log[f"{a}_ref_m"] for a in AXES], axis=1)
        tru = np.stack([log[f"{a}_true_m"] for a in AXES], axis=1)
        d = np.linalg.norm(tru - ref, axis=1)
        d = d[np.isfinite(d)]
        if d.size:
            out["max_excursion_m"] = float(d.max())
    return out


def sim_facts(backend: Any) -> dict[str, Any]:
    """What the simulator recorded: hard landing (and its speed), the latest touchdown speed,
    and whether the vehicle is on the ground when the flight ends. A vehicle left in the air
    with its motors off (disarmed on a false touchdown, an emergency stop) falls after the
    simulation stops: its impact speed is projected from height and vertical speed,
    ``sqrt(vz^2 + 2 g h)``, and judged against the same hard-landing speed."""
    sim = getattr(backend, "sim", None)
    if sim is None:
        return {"hard_landing": False, "touchdown_speed_m_s": math.nan, "on_ground_end": True, "fall_m": 0.0}
    hard = bool(sim.hard_landing)
    td = float(sim.hard_landing_touchdown_speed_m_s if hard else sim.touchdown_speed_m_s)
    facts: dict[str, Any] = {
        "hard_landing": hard,
        "touchdown_speed_m_s": abs(td) if math.isfinite(td) else math.nan,
        "on_ground_end": bool(sim.on_ground),
        "fall_m": 0.0,
    }
    if not sim.on_ground and not sim.armed:
        t = sim.truth()
        h = max(0.0, -float(t.pos_ned_m[2]))
        vz = float(t.vel_ned_m_s[2])
        impact = math.sqrt(vz * vz + 2.0 * G_M_S2 * h)  # energy: a climb comes back down as fast
        facts["fall_m"] = h
        facts["touchdown_speed_m_s"] = impact
        facts["on_ground_end"] = True  # it will be, a moment later
        if impact > float(backend.config.vehicle.hard_landing_speed_m_s):
            facts["hard_landing"] = True
    return facts


def classify(outcome: Any, exit_code: int, facts: dict[str, Any]) -> str:
    """The outcome class (module docstring) of a finished flight.

    Reads the :class:`~flightstack.runtime.app.FlightOutcome` fields that exist (older
    outcomes lack ``takeoff_failed``, ``operator_stop``, ``safe_actions``, ``landed_disarmed``)."""
    aborted = getattr(outcome, "aborted", None) or ""
    if facts.get("hard_landing") or aborted.startswith("task crashed"):
        return "crashed"
    if getattr(outcome, "link_lost", False) or exit_code == 3:
        return "lost"
    if getattr(outcome, "refused", None) or getattr(outcome, "takeoff_failed", None):
        return "refused"
    if "time limit" in aborted:
        return "timeout"
    landed = getattr(outcome, "landed_disarmed", None)
    on_ground = (
        facts.get("on_ground_end", True) if landed is None else (landed or facts.get("on_ground_end", True))
    )
    if not on_ground:
        # motors off in the air (emergency / disarmed) falls: a crash; otherwise nobody flies it
        return "crashed" if getattr(outcome, "end_mode", "") in ("emergency", "disarmed") else "lost"
    if getattr(outcome, "failsafes", None) or getattr(outcome, "safe_actions", None):
        return "failsafe"
    if getattr(outcome, "completed", False):
        return "completed"
    # ended on the ground without completing and without a named failsafe (an operator stop,
    # a landing the supervisor forced): the stack's safe path, not a completed mission
    return "failsafe"
