"""Runtime, mission and operator events; task crash; the vehicle's own armed state."""

from __future__ import annotations

import pytest

from flightstack.safety import Action, Decision, Event, Mode
from tests.unit.safety.safety_world import DT_S, fly_to_mission, make_world

TICK = DT_S + 1e-9


def refused(d: Decision) -> list[str]:
    return [v for e, v in d.events if e == "refused"]


def test_nominal_flight_walks_the_table_and_logs_every_transition() -> None:
    # given a fresh supervisor
    w = make_world()
    # when the runtime flies a whole mission
    fly_to_mission(w)
    w.run_for(1.0)
    w.handle(Event.MISSION_DONE)
    w.run_for(1.0)
    w.on_ground = True
    d = w.handle(Event.TOUCHDOWN)
    # then every mode change is in the log with its reason
    assert d.mode is Mode.DISARMED and not d.autonomous
    assert [v.split(":")[0] for v in w.events("mode")] == [
        "disarmed->armed",
        "armed->takeoff",
        "takeoff->mission",
        "mission->land",
        "land->disarmed",
    ]
    assert w.sup.refusal_count == 0


def test_arm_without_a_passed_prearm_check_is_refused() -> None:
    # given a fresh supervisor and no pre-arm check
    w = make_world()
    w.tick()
    # when the runtime asks to arm
    d = w.handle(Event.ARM)
    # then it is refused and recorded
    assert d.mode is Mode.DISARMED
    assert refused(d) == ["disarmed+arm: no passed pre-arm check within 1 s"]
    assert w.sup.refusal_count == 1 and w.sup.last_refusal is not None


def test_arm_long_after_the_prearm_check_is_refused() -> None:
    # given a passed pre-arm check
    w = make_world()
    w.tick()
    assert w.sup.prearm_check(w.inputs(), True, True, True) == []
    # when the runtime arms 2 s later
    w.run_for(2.0)
    d = w.handle(Event.ARM)
    # then refused: the checks are stale
    assert d.mode is Mode.DISARMED and refused(d)


def test_arm_refused_is_logged_with_the_failed_check() -> None:
    # given a failed pre-arm check
    w = make_world()
    w.battery_v = 10.0
    w.tick()
    fails = w.sup.prearm_check(w.inputs(), True, True, True)
    assert fails == ["battery"]
    # when the runtime reports the refusal
    d = w.handle(Event.ARM_REFUSED, "battery")
    # then the log names it and arming stays impossible
    assert ("arm_refused", "battery") in d.events
    assert w.handle(Event.ARM).mode is Mode.DISARMED


def test_vehicle_that_does_not_arm_returns_to_disarmed() -> None:
    # given an accepted ARM
    w = make_world()
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    t0 = w.now_s
    # when the vehicle never reports armed
    t_d, d = w.run_until(lambda d: d.mode is Mode.DISARMED, limit_s=5.0)
    # then back to DISARMED after the confirmation timeout
    assert t_d - t0 == pytest.approx(w.sup.params.arm_confirm_timeout_s, abs=TICK)
    assert "vehicle did not arm" in d.reason


def test_takeoff_before_the_vehicle_reports_armed_is_refused() -> None:
    # given an accepted ARM the vehicle has not confirmed
    w = make_world()
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.tick()
    # when the runtime starts the take-off
    d = w.handle(Event.TAKEOFF_START)
    # then refused
    assert d.mode is Mode.ARMED and refused(d) == ["armed+takeoff_start: vehicle does not report armed"]


def test_vehicle_disarming_itself_in_flight_ends_the_flight() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the vehicle reports disarmed (pilot's kill switch, vehicle failsafe)
    w.armed = False
    d = w.tick()
    # then DISARMED at once: nothing to command
    assert d.mode is Mode.DISARMED and not d.autonomous and "vehicle disarmed" in d.reason


def test_disarm_in_the_air_is_refused_on_the_ground_accepted() -> None:
    # given a vehicle landing, still in the air
    w = make_world()
    fly_to_mission(w)
    w.handle(Event.MISSION_DONE)
    w.tick()
    # when the runtime asks to disarm
    d = w.handle(Event.DISARM)
    # then refused
    assert d.mode is Mode.LAND and refused(d) == ["land+disarm: airborne: use operator kill"]
    # when it is on the ground
    w.on_ground = True
    w.tick()
    assert w.handle(Event.DISARM).mode is Mode.DISARMED


def test_disarm_from_mission_is_refused() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when something asks to disarm
    d = w.handle(Event.DISARM)
    # then the table refuses it
    assert d.mode is Mode.MISSION and refused(d) == ["mission+disarm: no transition"]


def test_operator_hand_over_gives_the_pilot_control() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the operator hands over
    d = w.handle(Event.OPERATOR_HAND_OVER)
    # then MANUAL, and the gate waits for the pilot to cycle the switch
    assert d.mode is Mode.MANUAL and not d.autonomous
    assert ("operator", "hand_over") in d.events
    d = w.run_for(3.0)
    assert d.mode is Mode.MANUAL and d.gate.startswith("waiting: pilot has not cycled")
    # when the pilot cycles the switch with sticks centred
    w.rc_override = True
    w.run_for(0.5)
    w.rc_override = False
    _, d = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    # then the stack re-engages
    assert d.autonomous


def test_operator_land_now_lands_and_the_landing_survives_an_override() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the operator asks to land now
    d = w.handle(Event.OPERATOR_LAND)
    # then LAND
    assert d.mode is Mode.LAND and ("operator", "land") in d.events
    # and after an override and re-engagement the stack lands again
    w.rc_override = True
    w.run_for(1.0)
    w.rc_override = False
    w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    assert w.tick().mode is Mode.LAND


def test_operator_land_while_the_pilot_flies_is_refused() -> None:
    # given the pilot flying
    w = make_world()
    fly_to_mission(w)
    w.rc_override = True
    w.tick()
    # when the operator asks to land
    d = w.handle(Event.OPERATOR_LAND)
    # then refused: the pilot has control
    assert d.mode is Mode.MANUAL and refused(d)


def test_kill_needs_a_confirmation_within_the_window() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the operator asks to kill
    d = w.handle(Event.OPERATOR_KILL)
    # then nothing happens yet
    assert d.mode is Mode.MISSION and d.autonomous
    # when confirmed within the window
    w.run_for(w.sup.params.kill_confirm_window_s - 0.5)
    d = w.handle(Event.OPERATOR_KILL_CONFIRM)
    # then EMERGENCY (disarm), latched
    assert d.mode is Mode.EMERGENCY and d.action is Action.EMERGENCY and not d.autonomous
    assert w.run_for(1.0).mode is Mode.EMERGENCY


def test_kill_confirmed_too_late_is_refused() -> None:
    # given a kill request
    w = make_world()
    fly_to_mission(w)
    w.handle(Event.OPERATOR_KILL)
    # when the confirmation comes after the window
    w.run_for(w.sup.params.kill_confirm_window_s + 0.5)
    d = w.handle(Event.OPERATOR_KILL_CONFIRM)
    # then refused
    assert d.mode is Mode.MISSION and refused(d) == [
        "mission+operator_kill_confirm: no kill request within 3 s"
    ]


def test_kill_confirm_without_a_request_is_refused() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when a confirmation arrives alone
    d = w.handle(Event.OPERATOR_KILL_CONFIRM)
    # then refused
    assert d.mode is Mode.MISSION and refused(d)


@pytest.mark.parametrize(
    ("backend_kind", "mode"),
    [
        ("px4_companion_estimate", Mode.MANUAL),
        ("px4_vehicle_estimate", Mode.MANUAL),
        ("asctec", Mode.MANUAL),
        ("sim", Mode.MANUAL),
        ("sim-nopilot", Mode.LAND),
    ],
)
def test_task_crash_in_the_air_takes_the_backend_safe_path_and_never_resumes(
    backend_kind: str, mode: Mode
) -> None:
    # given a vehicle flying its mission (the simulator without a pilot: nobody else can fly)
    if backend_kind == "sim-nopilot":
        w = make_world(backend_kind="sim", manual_fallback=False)
    else:
        w = make_world(backend_kind=backend_kind)
    fly_to_mission(w)
    # when a runtime task crashes
    d = w.sup.on_crash(w.now_s, "estimator task: ZeroDivisionError")
    # then the backend's safe path: nothing autonomous, or (nobody else can fly) the blind
    # descent the runtime's safe path flies
    assert d.mode is mode and (d.blind if mode is Mode.LAND else not d.autonomous)
    assert ("crash", "estimator task: ZeroDivisionError") in d.events
    assert "task crash" in d.reason
    # and even a perfect pilot release never re-engages
    w.rc_override = True
    w.run_for(1.0)
    w.rc_override = False
    d = w.run_for(5.0)
    assert d.mode is mode and (d.blind if mode is Mode.LAND else not d.autonomous)
    if mode is Mode.MANUAL:
        assert d.gate == "waiting: a task crashed, the stack cannot fly"


def test_task_crash_while_armed_on_the_ground_disarms() -> None:
    # given an armed vehicle on the ground
    w = make_world(backend_kind="asctec")
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.armed = True
    w.tick()
    # when a task crashes
    d = w.sup.on_crash(w.now_s, "log writer: OSError")
    # then it disarms
    assert d.mode is Mode.DISARMED


def test_touchdown_resets_latches_for_the_next_flight() -> None:
    # given a battery-low landing (latched)
    w = make_world()
    fly_to_mission(w)
    w.battery_v = 10.0
    w.run_until(lambda d: d.mode is Mode.LAND, limit_s=5.0)
    # when it touches down with a fresh battery swapped in
    w.on_ground = True
    w.handle(Event.TOUCHDOWN)
    w.armed = False
    w.battery_v = 12.4
    d = w.tick()
    # then the flight's failsafes are gone and a new pre-arm can pass
    assert d.mode is Mode.DISARMED and d.action is Action.NONE and d.failsafes == ()
    assert w.sup.prearm_check(w.inputs(), True, True, True) == []
    assert w.handle(Event.ARM).mode is Mode.ARMED
