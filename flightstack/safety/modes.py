"""Flight modes, the events that move between them, and the one transition table.

The table is the whole state machine: ``TRANSITIONS[(mode, event)]`` is the next mode, and a
(mode, event) pair that is not in it is refused (the supervisor keeps the current mode and
records the refusal). That is the fail-closed map of the sans-I/O protocol machines (h2): an
unforeseen combination never falls through to some default behaviour.

A few transitions have *guards* the table cannot express (ARM needs a passed pre-arm check,
OPERATOR_KILL_CONFIRM needs a recent OPERATOR_KILL, DISARM needs the vehicle on the ground by
the land detector);
those live in :mod:`flightstack.safety.supervisor` and refuse the same way. Events marked
internal in :data:`INTERNAL_EVENTS` are raised only by the supervisor itself (so no caller can
open the re-engagement gate or declare a failsafe cleared); ``Supervisor.handle`` refuses them.

The mode values are the flight log's ``mode`` column (docs/log-format.md). A blind descent is
mode ``land`` with the log's ``phase`` column ``blind_descent``.
"""

from __future__ import annotations

from enum import Enum, StrEnum


class Mode(StrEnum):
    """Flight mode; the value is the flight log's ``mode`` string."""

    DISARMED = "disarmed"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    HOLD = "hold"
    LAND = "land"
    MANUAL = "manual"
    EMERGENCY = "emergency"


class Event(Enum):
    """Things that happen to the mode machine. The value is the lower-case name used in logs."""

    # runtime / mission runner
    ARM = "arm"
    ARM_REFUSED = "arm_refused"
    TAKEOFF_START = "takeoff_start"
    TAKEOFF_DONE = "takeoff_done"
    MISSION_DONE = "mission_done"
    TOUCHDOWN = "touchdown"
    DISARM = "disarm"
    # safety pilot (from RC / link status, detected in Supervisor.update)
    PILOT_OVERRIDE = "pilot_override"
    PILOT_RELEASE = "pilot_release"
    # operator (CLI keys or signals)
    OPERATOR_HAND_OVER = "operator_hand_over"
    OPERATOR_LAND = "operator_land"
    OPERATOR_KILL = "operator_kill"
    OPERATOR_KILL_CONFIRM = "operator_kill_confirm"
    # supervisor-internal
    GATE_OPEN = "gate_open"
    RESUME = "resume"
    FAILSAFE_HOLD = "failsafe_hold"
    FAILSAFE_LAND = "failsafe_land"
    FAILSAFE_BLIND = "failsafe_blind"
    FAILSAFE_MANUAL = "failsafe_manual"
    FAILSAFE_EMERGENCY = "failsafe_emergency"
    FAILSAFE_CLEARED = "failsafe_cleared"
    VEHICLE_DISARMED = "vehicle_disarmed"


#: Events only the supervisor raises; ``Supervisor.handle`` refuses them from callers.
INTERNAL_EVENTS: frozenset[Event] = frozenset(
    {
        Event.PILOT_RELEASE,
        Event.GATE_OPEN,
        Event.RESUME,
        Event.FAILSAFE_HOLD,
        Event.FAILSAFE_LAND,
        Event.FAILSAFE_BLIND,
        Event.FAILSAFE_MANUAL,
        Event.FAILSAFE_EMERGENCY,
        Event.FAILSAFE_CLEARED,
        Event.VEHICLE_DISARMED,
    }
)

#: Modes in which the stack may send autonomous commands (unless the pilot overrides).
AUTONOMOUS_MODES: frozenset[Mode] = frozenset({Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND})

#: Modes in which the vehicle is (supposed to be) armed.
ARMED_MODES: frozenset[Mode] = frozenset(
    {Mode.ARMED, Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND, Mode.MANUAL}
)

_D, _A, _T, _M, _H, _L, _P, _E = (
    Mode.DISARMED,
    Mode.ARMED,
    Mode.TAKEOFF,
    Mode.MISSION,
    Mode.HOLD,
    Mode.LAND,
    Mode.MANUAL,
    Mode.EMERGENCY,
)

TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    # ---- arming (ARM is guarded by a passed pre-arm check)
    (_D, Event.ARM): _A,
    (_D, Event.ARM_REFUSED): _D,
    (_A, Event.TAKEOFF_START): _T,
    (_A, Event.DISARM): _D,
    (_A, Event.VEHICLE_DISARMED): _D,
    # on the ground any failsafe just disarms: nothing is flying yet
    (_A, Event.FAILSAFE_HOLD): _D,
    (_A, Event.FAILSAFE_LAND): _D,
    (_A, Event.FAILSAFE_MANUAL): _D,
    (_A, Event.FAILSAFE_BLIND): _D,
    (_A, Event.FAILSAFE_EMERGENCY): _E,
    (_A, Event.PILOT_OVERRIDE): _P,
    (_A, Event.OPERATOR_LAND): _D,
    # ---- nominal flight
    (_T, Event.TAKEOFF_DONE): _M,
    # a take-off interrupted by a hold resumes in MISSION; the runner finishes its climb there
    (_M, Event.TAKEOFF_DONE): _M,
    (_M, Event.MISSION_DONE): _L,
    (_L, Event.TOUCHDOWN): _D,
    (_L, Event.DISARM): _D,
    # the land detector found the vehicle on the ground before the landing (it never lifted, or
    # it came down): the flight is over; DISARM in TAKEOFF is guarded by the land detector too
    (_T, Event.TOUCHDOWN): _D,
    (_M, Event.TOUCHDOWN): _D,
    (_H, Event.TOUCHDOWN): _D,
    (_T, Event.DISARM): _D,
    # ---- hold and its way back
    (_T, Event.FAILSAFE_HOLD): _H,
    (_M, Event.FAILSAFE_HOLD): _H,
    (_H, Event.FAILSAFE_CLEARED): _M,
    (_H, Event.RESUME): _M,
    (_H, Event.MISSION_DONE): _L,
    # ---- failsafe landing (a HOLD never interrupts a LAND: LAND is the more severe action)
    (_T, Event.FAILSAFE_LAND): _L,
    (_M, Event.FAILSAFE_LAND): _L,
    (_H, Event.FAILSAFE_LAND): _L,
    # ---- blind descent: a LAND without a position estimate (Decision.blind); from MANUAL only
    # where nobody else can fly (SupervisorParams.manual_fallback False)
    (_T, Event.FAILSAFE_BLIND): _L,
    (_M, Event.FAILSAFE_BLIND): _L,
    (_H, Event.FAILSAFE_BLIND): _L,
    (_L, Event.FAILSAFE_BLIND): _L,
    (_P, Event.FAILSAFE_BLIND): _L,
    # ---- leave autonomy (pilot, operator, or a failsafe the stack cannot fly through)
    (_T, Event.PILOT_OVERRIDE): _P,
    (_M, Event.PILOT_OVERRIDE): _P,
    (_H, Event.PILOT_OVERRIDE): _P,
    (_L, Event.PILOT_OVERRIDE): _P,
    (_T, Event.OPERATOR_HAND_OVER): _P,
    (_M, Event.OPERATOR_HAND_OVER): _P,
    (_H, Event.OPERATOR_HAND_OVER): _P,
    (_L, Event.OPERATOR_HAND_OVER): _P,
    (_T, Event.FAILSAFE_MANUAL): _P,
    (_M, Event.FAILSAFE_MANUAL): _P,
    (_H, Event.FAILSAFE_MANUAL): _P,
    (_L, Event.FAILSAFE_MANUAL): _P,
    # ---- operator land now
    (_T, Event.OPERATOR_LAND): _L,
    (_M, Event.OPERATOR_LAND): _L,
    (_H, Event.OPERATOR_LAND): _L,
    # ---- manual: the pilot flies; release alone does not re-engage, only the gate does
    (_P, Event.PILOT_OVERRIDE): _P,
    (_P, Event.PILOT_RELEASE): _P,
    (_P, Event.GATE_OPEN): _H,
    (_P, Event.TOUCHDOWN): _P,
    (_P, Event.DISARM): _D,
    (_P, Event.FAILSAFE_EMERGENCY): _E,
    # ---- the vehicle disarmed itself (auto-disarm, pilot kill switch, vehicle failsafe)
    (_T, Event.VEHICLE_DISARMED): _D,
    (_M, Event.VEHICLE_DISARMED): _D,
    (_H, Event.VEHICLE_DISARMED): _D,
    (_L, Event.VEHICLE_DISARMED): _D,
    (_P, Event.VEHICLE_DISARMED): _D,
    # ---- emergency (kill). OPERATOR_KILL only opens the confirmation window (self-loop).
    (_T, Event.FAILSAFE_EMERGENCY): _E,
    (_M, Event.FAILSAFE_EMERGENCY): _E,
    (_H, Event.FAILSAFE_EMERGENCY): _E,
    (_L, Event.FAILSAFE_EMERGENCY): _E,
    **{(m, Event.OPERATOR_KILL): m for m in (_A, _T, _M, _H, _L, _P)},
    **{(m, Event.OPERATOR_KILL_CONFIRM): _E for m in (_A, _T, _M, _H, _L, _P)},
    # EMERGENCY is absorbing: nothing leaves it. A new flight builds a new Supervisor.
}


def next_mode(mode: Mode, event: Event) -> Mode | None:
    """Return the table's next mode for ``(mode, event)``, or None when the pair is refused."""
    return TRANSITIONS.get((mode, event))
