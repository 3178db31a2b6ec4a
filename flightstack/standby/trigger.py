"""The pilot's RC start switch as a pure state machine (time and channel value as arguments).

Rules (issue 19 item 1):
- the switch must be seen **low** (below the threshold, RC present) before it can start a flight:
  a switch left high at boot, or still high after a flight, starts nothing until it is moved low;
- it starts a flight once it has been **high for ``hold_s``** without a break (a bounce or a
  glitch restarts the hold);
- during a flight, the switch **moved** low asks the flight to land (``LAND``): from high to low,
  so a flight the switch started lands when it goes low, and a flight started by ``submit`` with
  the switch low flies on until someone moves the switch high and then low again;
- with no RC (lost, or no channel value) nothing starts, and a high that began before the loss
  does not count.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class SwitchAction(enum.Enum):
    NONE = "none"
    START = "start"
    LAND = "land"


@dataclass(slots=True)
class StartSwitchState:
    armed_low: bool = False  # seen low since standby began or since the last flight
    high_since_s: float | None = None
    in_flight: bool = False
    land_sent: bool = False
    high_in_flight: bool = False  # seen high since the flight began (or it started the flight)


def switch_step(
    state: StartSwitchState, value_norm: float | None, now_s: float, *, threshold: float, hold_s: float
) -> SwitchAction:
    """Advance ``state`` (mutated) with the channel's value in 0..1 (None: no RC) at ``now_s``."""
    if value_norm is None or not math.isfinite(value_norm):
        state.high_since_s = None
        return SwitchAction.NONE
    high = value_norm >= threshold
    if state.in_flight:
        if high:
            state.high_in_flight = True
        elif state.high_in_flight and not state.land_sent:
            state.land_sent = True
            return SwitchAction.LAND
        return SwitchAction.NONE
    if not high:
        state.armed_low = True
        state.high_since_s = None
        return SwitchAction.NONE
    if not state.armed_low:
        return SwitchAction.NONE
    if state.high_since_s is None:
        state.high_since_s = now_s
    if now_s - state.high_since_s >= hold_s:
        state.high_since_s = None
        return SwitchAction.START
    return SwitchAction.NONE


def flight_started(state: StartSwitchState, *, by_switch: bool = False) -> None:
    """A flight began (from the switch, ``by_switch``, or a submit): the switch now only lands
    it, when moved from high to low (a flight the switch started counts it high already)."""
    state.in_flight = True
    state.land_sent = False
    state.high_in_flight = by_switch


def flight_ended(state: StartSwitchState) -> None:
    """Back to standby: the switch must be seen low again before it starts the next flight."""
    state.in_flight = False
    state.land_sent = False
    state.high_in_flight = False
    state.armed_low = False
    state.high_since_s = None
