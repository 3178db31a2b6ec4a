"""The transition table: completeness, reachability, and refusal of everything not in it."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import pytest

from flightstack.safety import TRANSITIONS, Event, Mode
from flightstack.safety.modes import ARMED_MODES, AUTONOMOUS_MODES, INTERNAL_EVENTS, next_mode
from tests.unit.safety.safety_world import World, fly_to_mission, make_world

EXTERNAL_EVENTS = [e for e in Event if e not in INTERNAL_EVENTS]


def reachable_from(start: Mode) -> set[Mode]:
    seen = {start}
    todo = deque([start])
    while todo:
        m = todo.popleft()
        for (src, _), dst in TRANSITIONS.items():
            if src is m and dst not in seen:
                seen.add(dst)
                todo.append(dst)
    return seen


def test_every_mode_is_reachable_from_disarmed() -> None:
    # given the table
    # when walking it from DISARMED
    # then every mode is reachable
    assert reachable_from(Mode.DISARMED) == set(Mode)


def test_every_mode_can_end_the_flight_and_emergency_is_absorbing() -> None:
    # given the table
    # then from every mode the flight can end (DISARMED or EMERGENCY)
    for m in Mode:
        assert reachable_from(m) & {Mode.DISARMED, Mode.EMERGENCY}, m
    # and nothing leaves EMERGENCY
    assert not [k for k in TRANSITIONS if k[0] is Mode.EMERGENCY]


def test_table_keys_and_values_are_modes_and_events() -> None:
    for (src, ev), dst in TRANSITIONS.items():
        assert isinstance(src, Mode) and isinstance(ev, Event) and isinstance(dst, Mode)


def test_table_design_invariants() -> None:
    # no way out of MANUAL into autonomy except through the gate, or a blind descent (raised
    # only where nobody else can fly: SupervisorParams.manual_fallback False)
    for (src, ev), dst in TRANSITIONS.items():
        if src is Mode.MANUAL and dst in AUTONOMOUS_MODES:
            assert (ev, dst) in ((Event.GATE_OPEN, Mode.HOLD), (Event.FAILSAFE_BLIND, Mode.LAND))
    # the mission resumes only from HOLD, and only on RESUME or FAILSAFE_CLEARED
    into_mission = {
        (s, e) for (s, e), d in TRANSITIONS.items() if d is Mode.MISSION and s is not Mode.MISSION
    }
    assert into_mission == {
        (Mode.TAKEOFF, Event.TAKEOFF_DONE),
        (Mode.HOLD, Event.RESUME),
        (Mode.HOLD, Event.FAILSAFE_CLEARED),
    }
    # every armed mode can always leave autonomy / be killed
    for m in ARMED_MODES:
        assert next_mode(m, Event.OPERATOR_KILL_CONFIRM) is Mode.EMERGENCY
    for m in AUTONOMOUS_MODES:
        assert next_mode(m, Event.PILOT_OVERRIDE) is Mode.MANUAL
        assert next_mode(m, Event.FAILSAFE_MANUAL) is Mode.MANUAL
        assert next_mode(m, Event.FAILSAFE_EMERGENCY) is Mode.EMERGENCY
    # a HOLD never interrupts a landing
    assert next_mode(Mode.LAND, Event.FAILSAFE_HOLD) is None


# ----------------------------------------------------------------------------- driving into each mode


def to_disarmed(w: World) -> None:
    w.tick()


def to_armed(w: World) -> None:
    w.tick()
    assert w.sup.prearm_check(w.inputs(), True, True, True) == []
    w.handle(Event.ARM)
    w.armed = True
    w.tick()


def to_takeoff(w: World) -> None:
    to_armed(w)
    w.handle(Event.TAKEOFF_START)
    w.on_ground = False
    w.tick()


def to_mission(w: World) -> None:
    fly_to_mission(w)


def to_hold(w: World) -> None:
    fly_to_mission(w)
    w.flow_quality = 0
    w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=2.0)


def to_land(w: World) -> None:
    fly_to_mission(w)
    w.handle(Event.OPERATOR_LAND)
    w.tick()


def to_manual(w: World) -> None:
    fly_to_mission(w)
    w.rc_override = True
    w.tick()


def to_emergency(w: World) -> None:
    fly_to_mission(w)
    w.handle(Event.OPERATOR_KILL)
    w.handle(Event.OPERATOR_KILL_CONFIRM)


DRIVERS: dict[Mode, Callable[[World], None]] = {
    Mode.DISARMED: to_disarmed,
    Mode.ARMED: to_armed,
    Mode.TAKEOFF: to_takeoff,
    Mode.MISSION: to_mission,
    Mode.HOLD: to_hold,
    Mode.LAND: to_land,
    Mode.MANUAL: to_manual,
    Mode.EMERGENCY: to_emergency,
}


def world_in(mode: Mode) -> World:
    w = make_world()
    DRIVERS[mode](w)
    assert w.sup.mode is mode
    return w


def satisfy_guard(w: World, event: Event) -> None:
    """Meet the guard of a guarded event, so only the table decides."""
    if event is Event.ARM and w.sup.mode is Mode.DISARMED:
        assert w.sup.prearm_check(w.inputs(), True, True, True) == []
    elif event is Event.OPERATOR_KILL_CONFIRM:
        w.handle(Event.OPERATOR_KILL)
    elif event is Event.DISARM:
        w.on_ground = True
        w.est_kw["z_m"] = 0.0
        w.tick()


@pytest.mark.parametrize(
    ("mode", "event"),
    [(m, e) for m in Mode for e in EXTERNAL_EVENTS if (m, e) in TRANSITIONS],
    ids=lambda x: x.value,
)
def test_every_external_transition_in_the_table_happens(mode: Mode, event: Event) -> None:
    # given a supervisor in `mode` with the event's guard met
    w = world_in(mode)
    satisfy_guard(w, event)
    before = w.sup.refusal_count
    # when the event arrives
    d = w.handle(event, "test")
    # then the table's next mode, no refusal; a change is logged with its reason
    assert d.mode is TRANSITIONS[(mode, event)]
    assert w.sup.refusal_count == before
    if d.mode is not mode:
        assert ("mode", f"{mode.value}->{d.mode.value}: test") in d.events


@pytest.mark.parametrize(
    ("mode", "event"),
    [(m, e) for m in Mode for e in EXTERNAL_EVENTS if (m, e) not in TRANSITIONS],
    ids=lambda x: x.value,
)
def test_every_pair_not_in_the_table_is_refused_and_recorded(mode: Mode, event: Event) -> None:
    # given a supervisor in `mode`, guards met where they apply
    w = world_in(mode)
    satisfy_guard(w, event)
    before = w.sup.refusal_count
    # when an event the table has no row for arrives
    d = w.handle(event)
    # then the mode stays, the refusal is counted and logged
    assert d.mode is mode
    assert w.sup.refusal_count == before + 1
    assert w.sup.last_refusal is not None and w.sup.last_refusal[1:3] == (mode, event)
    assert ("refused", f"{mode.value}+{event.value}: no transition") in d.events


@pytest.mark.parametrize("event", sorted(INTERNAL_EVENTS, key=str), ids=str)
@pytest.mark.parametrize("mode", [Mode.MANUAL, Mode.HOLD, Mode.DISARMED], ids=str)
def test_internal_events_are_refused_from_callers(mode: Mode, event: Event) -> None:
    # given a supervisor in `mode`
    w = world_in(mode)
    # when a caller tries an event only the supervisor may raise (e.g. opening the gate)
    d = w.handle(event)
    # then refused
    assert d.mode is mode
    assert (
        "refused",
        f"{mode.value}+{event.value}: internal event, raised only by the supervisor",
    ) in d.events


def test_unknown_event_object_is_refused() -> None:
    # given a supervisor in MISSION
    w = world_in(Mode.MISSION)
    # when something that is not an Event arrives
    d = w.sup.handle(w.now_s, "land", "typo")  # type: ignore[arg-type]
    # then refused, no exception
    assert d.mode is Mode.MISSION and [e for e, _ in d.events] == ["refused"]
