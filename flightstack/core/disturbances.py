"""Disturbance signals at the paper's injection points (pure, time passed in).

Injection points (``point``):
- ``roll_ref``, ``pitch_ref``: angle [rad] added to the position controller's roll/pitch
  reference output (paper Case III(a), Case V: "added to the x and y controllers' outputs";
  the x controller outputs pitch, the y controller roll).
- ``tau_roll``, ``tau_pitch``, ``tau_yaw``: torque [N m] added to the attitude controller's
  output (Case III(b)).
- ``force_x``, ``force_y``, ``force_z``: force [N] on the body, NED world frame (simulator only).

Signals: a step (``magnitude`` between ``start_s`` and ``end_s``) or a sinusoid
(``amplitude * sin(2 pi f (t - start_s) + phase)`` between ``start_s`` and ``end_s``).
Times are mission time (``t_s`` = 0 at mission start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INJECTION_POINTS = (
    "roll_ref",
    "pitch_ref",
    "tau_roll",
    "tau_pitch",
    "tau_yaw",
    "force_x",
    "force_y",
    "force_z",
)


@dataclass(frozen=True, slots=True, kw_only=True)
class Disturbance:
    name: str
    point: str
    kind: str  # "step" | "sinusoid"
    start_s: float
    end_s: float = math.inf
    magnitude: float = 0.0  # step value, in the point's unit (rad, N m, N)
    amplitude: float = 0.0  # sinusoid amplitude, in the point's unit
    frequency_hz: float = 0.0
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.point not in INJECTION_POINTS:
            raise ValueError(f"unknown injection point {self.point!r}; one of {', '.join(INJECTION_POINTS)}")
        if self.kind not in ("step", "sinusoid"):
            raise ValueError(f"unknown disturbance kind {self.kind!r}; 'step' or 'sinusoid'")
        if not self.end_s > self.start_s:
            raise ValueError("end_s must be after start_s")

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def value(self, t_s: float) -> float:
        if not (self.start_s <= t_s < self.end_s):
            return 0.0
        if self.kind == "step":
            return self.magnitude
        return self.amplitude * math.sin(
            2.0 * math.pi * self.frequency_hz * (t_s - self.start_s) + self.phase_rad
        )


class DisturbanceSet:
    """Sum of disturbances per injection point. ``values(t_s)`` -> dict point -> value."""

    __slots__ = ("items", "_by_point")

    def __init__(self, items: tuple[Disturbance, ...] = ()) -> None:
        self.items = tuple(items)
        self._by_point: dict[str, tuple[Disturbance, ...]] = {
            p: tuple(d for d in self.items if d.point == p) for p in INJECTION_POINTS
        }

    def at(self, point: str, t_s: float) -> float:
        total = 0.0
        for d in self._by_point[point]:
            total += d.value(t_s)
        return total

    def has(self, point: str) -> bool:
        return bool(self._by_point[point])
