"""What the attitude and position controllers need from a per-axis law (UDE or PID).

The controllers validate their inputs once and then call the channels' unchecked methods, with
one signature for both laws: ``(e, e_dot, r_dot, r_ddot)``; the UDE ignores ``r_dot`` (it is
inside ``e_dot``), the PID ignores ``r_ddot``.
"""

from __future__ import annotations

from typing import Protocol

from flightstack.control.params import AxisParams
from flightstack.control.pid import PidChannel
from flightstack.control.ude import UdeChannel


class AxisLaw(Protocol):
    """A channel with ``command``/``commit`` semantics (see ``UdeChannel``)."""

    @property
    def lumped_estimate(self) -> float: ...

    @property
    def state(self) -> tuple[float, ...]: ...

    def reset(self) -> None: ...

    def _command(self, e: float, e_dot: float, r_dot: float, r_ddot: float) -> float: ...

    def _commit(self, u_applied: float) -> None: ...

    def _report(self, u_achieved: float) -> None: ...

    def _engage(self, u_now: float | None, e: float, e_dot: float, r_dot: float, r_ddot: float) -> None: ...


def make_channel(axis: AxisParams, law: str, dt_s: float) -> AxisLaw:
    """The channel for one axis: ``law`` ``"ude"`` or ``"pid"``, discretised at ``dt_s`` [s]."""
    if law == "pid":
        return PidChannel.from_params(axis.pid, dt_s)
    return UdeChannel.from_params(axis.ude, dt_s)
