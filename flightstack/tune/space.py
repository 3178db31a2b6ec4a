"""The tuned parameters: what the search moves, its bounds, and what it keeps fixed.

Searched in log space (every parameter is a positive rate, time constant or gain, and the
sensible ranges span decades). x and y share one design, as roll and pitch do (the vehicle is
symmetric); yaw keeps the paper's channel (nothing in the cost excites it).

Fixed, physical input gains: x/y ``b = 1/g`` rad per m/s^2 (the tilt a unit acceleration needs),
roll/pitch ``b = I_xx`` N m per rad/s^2, so lambda, k and T carry the loop shape in their own
units. The z gain ``b_z`` is searched: the sonar's rate and delay, not physics, bound it
(flightstack/control/params.py). The feed-forward is ``full``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flightstack.control.params import G_STANDARD_M_S2, NOMINAL_HUMMINGBIRD


@dataclass(frozen=True)
class Dim:
    """One searched parameter: override keys it sets (shared axes), bounds and the start."""

    name: str
    keys: tuple[str, ...]
    lo: float
    hi: float
    start: float


SPACE: tuple[Dim, ...] = (
    Dim("xy.lambda_per_s", ("x.lambda_per_s", "y.lambda_per_s"), 0.2, 8.0, 1.5),
    Dim("xy.k_per_s", ("x.k_per_s", "y.k_per_s"), 0.2, 10.0, 2.5),
    Dim("xy.T_s", ("x.T_s", "y.T_s"), 0.03, 2.0, 0.3),
    Dim("z.lambda_per_s", ("z.lambda_per_s",), 0.2, 8.0, 3.0),
    Dim("z.k_per_s", ("z.k_per_s",), 0.2, 10.0, 3.0),
    Dim("z.T_s", ("z.T_s",), 0.02, 2.0, 0.15),
    Dim("z.b", ("z.b",), 0.05, 1.0, 0.5),
    Dim("rp.k_per_s", ("roll.k_per_s", "pitch.k_per_s"), 2.0, 60.0, 15.0),
    Dim("rp.T_s", ("roll.T_s", "pitch.T_s"), 0.005, 0.1, 0.025),
)

#: what every candidate has besides the searched values
FIXED: dict[str, Any] = {
    "x.b": 1.0 / G_STANDARD_M_S2,
    "y.b": 1.0 / G_STANDARD_M_S2,
    "roll.b": NOMINAL_HUMMINGBIRD.inertia_xx_kg_m2,
    "pitch.b": NOMINAL_HUMMINGBIRD.inertia_yy_kg_m2,
    "roll.lambda_per_s": 2.0,
    "pitch.lambda_per_s": 2.0,
    "feedforward": "full",
    # the landing's ground hold (flightstack/control/position.py): level and x, y frozen once the
    # landing reference is 2 cm below the ground with the thrust at its floor
    "ground_hold_depth_m": 0.02,
}


def start_vector() -> list[float]:
    """The starting design in the search's coordinates (natural log)."""
    return [math.log(d.start) for d in SPACE]


def clip(u: list[float]) -> list[float]:
    """Coordinates clipped into the bounds."""
    return [min(math.log(d.hi), max(math.log(d.lo), float(v))) for d, v in zip(SPACE, u, strict=True)]


def values_of(u: list[float]) -> dict[str, Any]:
    """The full value map (searched + fixed) of a coordinate vector."""
    out: dict[str, Any] = dict(FIXED)
    for d, v in zip(SPACE, clip(u), strict=True):
        val = round(math.exp(v), 6)
        for k in d.keys:
            out[k] = val
    return out


def overrides_of(values: dict[str, Any]) -> dict[str, float]:
    """The per-axis entries of ``values`` (a mission's ``controller.overrides``)."""
    return {k: float(v) for k, v in values.items() if "." in k}
