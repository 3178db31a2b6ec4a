"""Pilot override and the gated re-engagement, as timelines on simulated time."""

from __future__ import annotations

import pytest

from flightstack.safety import Action, Event, Mode
from tests.unit.safety.safety_world import DT_S, World, fly_to_mission, make_world

TICK = DT_S + 1e-9


def take_over_and_release(w: World, fly_s: float = 5.0) -> float:
    """The pilot flips the switch, flies ``fly_s`` with sticks off centre, releases. Returns release time."""
    w.rc_override = True
    d = w.tick()
    assert d.mode is Mode.MANUAL
    w.sticks = (0.4, -0.3, 0.2)
    w.autonomy_accepted = False
    w.vehicle_mode = "POSCTL"
    w.run_for(fly_s)
    w.rc_override = False
    w.sticks = (0.0, 0.0, 0.0)
    t_release = w.now_s
    return t_release


def test_rc_override_stops_autonomy_on_the_same_tick() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the pilot flips the override switch
    w.rc_override = True
    d = w.tick()
    # then MANUAL at once, nothing autonomous, and the log says who and why
    assert d.mode is Mode.MANUAL and not d.autonomous and d.override
    assert ("pilot", "take_over") in d.events
    assert ("mode", "mission->manual: pilot override") in d.events


def test_pilot_takes_over_mid_mission_and_autonomy_resumes_only_after_the_gate() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the pilot takes over, flies 5 s and releases with the sticks centred
    t_release = take_over_and_release(w)
    w.autonomy_accepted = True  # the backend re-enters OFFBOARD once we command again
    w.vehicle_mode = "OFFBOARD"
    t_hold, d = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=5.0)
    # then HOLD exactly one dwell after the release, autonomous again
    assert t_hold - t_release == pytest.approx(p.gate_dwell_s, abs=TICK)
    assert d.autonomous and not d.override
    assert any(v.startswith("open:") for v in w.events("gate"))
    # and the mission resumes after the re-engagement hold
    t_mission, d = w.run_until(lambda d: d.mode is Mode.MISSION, limit_s=5.0)
    assert t_mission - t_hold == pytest.approx(p.resume_hold_s, abs=TICK)
    assert w.events("pilot") == ["take_over", "release"]
    modes = [v.split(":")[0] for v in w.events("mode")]
    assert modes[-3:] == ["mission->manual", "manual->hold", "hold->mission"]


def test_gate_waits_while_sticks_are_off_centre() -> None:
    # given a pilot who released the switch but still holds the sticks
    w = make_world()
    fly_to_mission(w)
    take_over_and_release(w)
    w.sticks = (0.3, 0.0, 0.0)
    # when time passes
    d = w.run_for(3.0)
    # then the mission waits, and says why
    assert d.mode is Mode.MANUAL and not d.autonomous
    assert d.gate == "waiting: sticks not centred"
    # when the sticks are centred
    w.sticks = (0.05, -0.05, 0.0)
    t0 = w.now_s
    t_hold, _ = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    # then the gate opens after the dwell
    assert t_hold - t0 == pytest.approx(w.sup.params.gate_dwell_s, abs=TICK)


@pytest.mark.parametrize(
    ("est_kw", "gate"),
    [
        ({"healthy": False, "reason": "flow lost"}, "waiting: estimate unhealthy: flow lost"),
        ({"x_m": 10.5}, "waiting: outside fence at x=10.50 y=0.00 m"),
        ({"roll_rad": 0.5}, "waiting: attitude beyond gate limit"),
        ({"vx_m_s": 1.5}, "waiting: speed beyond gate limit"),
        ({"vz_m_s": -0.8}, "waiting: speed beyond gate limit"),
    ],
)
def test_gate_stays_shut_until_estimate_fence_attitude_and_speed_are_within_limits(
    est_kw: dict[str, object], gate: str
) -> None:
    # given a pilot who released with sticks centred, but one vehicle condition is not met
    w = make_world()
    fly_to_mission(w)
    take_over_and_release(w)
    w.est_kw = est_kw
    # when time passes
    d = w.run_for(5.0)
    # then the gate stays shut and names the condition
    assert d.mode is Mode.MANUAL and d.gate == gate
    # when the condition is met
    w.est_kw = {}
    _, d = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    # then it opens
    assert d.autonomous


def test_gate_dwell_restarts_when_a_condition_breaks() -> None:
    # given a released pilot, gate dwelling
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    take_over_and_release(w)
    w.run_for(p.gate_dwell_s * 0.8)
    # when the sticks leave centre briefly
    w.sticks = (0.0, 0.5, 0.0)
    w.tick()
    w.sticks = (0.0, 0.0, 0.0)
    t0 = w.now_s
    # then the gate needs a full dwell from then
    t_hold, _ = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    assert t_hold - t0 == pytest.approx(p.gate_dwell_s, abs=TICK)


def test_px4_leaving_offboard_is_an_override() -> None:
    # given a PX4 vehicle in OFFBOARD flying its mission
    w = make_world(backend_kind="px4_companion_estimate")
    fly_to_mission(w)
    # when the pilot's mode switch (not mapped to rc.override) takes PX4 to POSCTL
    w.autonomy_accepted = False
    w.vehicle_mode = "POSCTL"
    d = w.tick()
    # then MANUAL on that tick
    assert d.mode is Mode.MANUAL and not d.autonomous
    assert "vehicle left autonomy (POSCTL)" in d.reason
    # and the gate needs the pilot's switch cycle, so PX4 returning by itself is not enough
    w.autonomy_accepted = True
    d = w.run_for(3.0)
    assert d.mode is Mode.MANUAL and d.gate.startswith("waiting: pilot has not cycled")


def test_vehicle_that_never_accepts_autonomy_is_handed_back_after_the_engage_timeout() -> None:
    # given a vehicle that refuses OFFBOARD
    w = make_world(backend_kind="px4_companion_estimate")
    w.autonomy_accepted = False
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.armed = True
    w.tick()
    # when the stack starts commanding
    t0 = w.now_s
    d = w.handle(Event.TAKEOFF_START)
    assert d.autonomous
    w.on_ground = False
    t_m, d = w.run_until(lambda d: d.mode is Mode.MANUAL, limit_s=5.0)
    # then after the engage timeout the stack stops
    assert t_m - t0 == pytest.approx(w.sup.params.engage_timeout_s, abs=TICK)
    assert "did not accept autonomy" in d.reason


def test_asctec_emergency_status_is_an_override() -> None:
    # given an AscTec vehicle flying its mission
    w = make_world(backend_kind="asctec")
    fly_to_mission(w)
    # when the LL reports emergency mode (RC lost, serial disabled)
    w.emergency = True
    d = w.tick()
    # then manual control at once
    assert d.mode is Mode.MANUAL and not d.autonomous and "vehicle emergency" in d.reason


def test_override_during_the_final_landing_lands_after_the_gate() -> None:
    # given a vehicle landing at the end of its mission
    w = make_world()
    fly_to_mission(w)
    assert w.handle(Event.MISSION_DONE).mode is Mode.LAND
    # when the pilot takes over and releases
    take_over_and_release(w, fly_s=2.0)
    w.autonomy_accepted = True
    _, d = w.run_until(lambda d: d.mode is not Mode.MANUAL, limit_s=3.0)
    # then the stack re-engages in HOLD and goes straight back to landing
    assert d.mode is Mode.HOLD
    d = w.tick()
    assert d.mode is Mode.LAND and "mission had finished" in d.reason


def test_override_during_a_failsafe_landing_keeps_landing_after_the_gate() -> None:
    # given a failsafe landing (battery low, latched)
    w = make_world()
    fly_to_mission(w)
    w.battery_v = 10.0
    w.run_until(lambda d: d.mode is Mode.LAND, limit_s=5.0)
    # when the pilot takes over and releases
    take_over_and_release(w, fly_s=2.0)
    w.autonomy_accepted = True
    _, d = w.run_until(lambda d: d.mode is Mode.HOLD, limit_s=3.0)
    d = w.tick()
    # then the landing continues
    assert d.mode is Mode.LAND and d.action is Action.LAND


def test_gate_stays_shut_while_a_manual_failsafe_is_active() -> None:
    # given a pilot who took over, and the position loop stalled meanwhile
    w = make_world()
    fly_to_mission(w)
    take_over_and_release(w)
    w.position_loop_stopped_at_s = w.now_s
    # when time passes
    d = w.run_for(3.0)
    # then autonomy does not resume on a stalled loop
    assert d.mode is Mode.MANUAL and d.gate == "waiting: failsafe loop_stalled active"


def test_gate_never_opens_on_the_ground() -> None:
    # given a pilot who took over and landed
    w = make_world()
    fly_to_mission(w)
    take_over_and_release(w)
    w.on_ground = True
    w.est_kw = {"z_m": 0.0}
    # when time passes
    d = w.run_for(3.0)
    # then the stack does not take off again on its own
    assert d.mode is Mode.MANUAL and d.gate == "waiting: on the ground"
    # and the pilot can disarm there
    assert w.handle(Event.DISARM).mode is Mode.DISARMED


def test_override_while_armed_on_the_ground_blocks_takeoff() -> None:
    # given an armed vehicle on the ground
    w = make_world()
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.armed = True
    w.tick()
    # when the pilot flips the override switch
    w.rc_override = True
    d = w.tick()
    # then the pilot has it; take-off is refused
    assert d.mode is Mode.MANUAL
    d = w.handle(Event.TAKEOFF_START)
    assert d.mode is Mode.MANUAL and any(e == "refused" for e, _ in d.events)


def test_no_autonomous_decision_while_the_switch_is_held() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the pilot holds the override through events that would otherwise re-engage
    w.rc_override = True
    decisions = [w.tick()]
    decisions.append(w.handle(Event.TAKEOFF_DONE))
    decisions.append(w.handle(Event.GATE_OPEN))
    decisions.append(w.handle(Event.PILOT_RELEASE))
    decisions.append(w.run_for(3.0))
    # then none is autonomous
    assert not any(d.autonomous for d in decisions)
    assert w.sup.mode is Mode.MANUAL
