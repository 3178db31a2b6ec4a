"""Timeline tests for every failsafe rule, on simulated time at the runtime's 100 Hz tick.

Each test: the condition appears, the action is taken within its deadline, the condition clears,
and the behaviour after that is the documented one (docs/safety.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from flightstack.safety import Action, Decision, Event, Mode
from flightstack.safety.rules import LINK_LOSS_ACTION
from tests.unit.safety.safety_world import DT_S, fly_to_mission, make_world

TICK = DT_S + 1e-9  # "within one tick" slack for deadlines


def is_mode(m: Mode) -> Callable[[Decision], bool]:
    return lambda d: d.mode is m


# ----------------------------------------------------------------------------- estimator


def test_flow_quality_lost_holds_then_lands_and_stays_landing_after_recovery() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when flow quality drops to 0 (poor texture) and stays there for 3 s
    t0 = w.now_s
    w.flow_quality = 0
    t_hold, d = w.run_until(is_mode(Mode.HOLD), limit_s=2.0)
    # then HOLD within the set time, with the rule named
    assert t_hold - t0 <= p.estimator_set_s + TICK
    assert t_hold - t0 >= p.estimator_set_s - TICK
    assert d.action is Action.HOLD and d.autonomous
    assert "estimator_unhealthy" in d.reason and "flow quality 0" in d.reason
    assert ("failsafe", "estimator_unhealthy") in d.events
    # and LAND once it has persisted
    t_land, d = w.run_until(is_mode(Mode.LAND), limit_s=3.0)
    assert t_land - t_hold == pytest.approx(p.estimator_land_after_s, abs=TICK)
    assert d.action is Action.LAND and "persisted" in d.reason
    # when flow comes back after 3 s in total
    w.run_for(max(0.0, 3.0 - (w.now_s - t0)))
    w.flow_quality = 200
    d = w.run_for(3.0)
    # then the landing, once begun for a persistent fault, is finished (latched)
    assert d.mode is Mode.LAND and d.action is Action.LAND
    assert w.events("failsafe_cleared") == []
    # and touchdown ends the flight and clears the latch
    w.on_ground = True
    d = w.handle(Event.TOUCHDOWN)
    assert d.mode is Mode.DISARMED
    assert ("failsafe_cleared", "estimator_unhealthy") in d.events


def test_short_flow_quality_dip_holds_then_mission_resumes_after_clear_time() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when flow quality is lost for 1.0 s (less than set + land_after)
    w.flow_quality = 0
    w.run_until(is_mode(Mode.HOLD), limit_s=1.0)
    w.run_for(1.0 - p.estimator_set_s)
    w.flow_quality = 200
    t_ok = w.now_s
    # then HOLD persists for the clear time, then the mission resumes
    t_resume, d = w.run_until(is_mode(Mode.MISSION), limit_s=3.0)
    assert t_resume - t_ok == pytest.approx(p.estimator_clear_s, abs=TICK)
    assert d.autonomous and d.action is Action.NONE
    assert ("failsafe_cleared", "estimator_unhealthy") in d.events
    assert any(v.startswith("hold->mission: failsafe cleared") for v in w.events("mode"))
    assert "land" not in [v.split("->")[1].split(":")[0] for v in w.events("mode")]


def test_sonar_samples_stop_holds_within_timeout_plus_set_time() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the sonar stops sending
    t0 = w.now_s
    w.range_stopped_at_s = t0
    t_hold, d = w.run_until(is_mode(Mode.HOLD), limit_s=3.0)
    # then HOLD once it is older than its timeout for the set time
    assert t_hold - t0 == pytest.approx(p.range_timeout_s + p.estimator_set_s, abs=2 * TICK)
    assert "sonar lost" in d.reason


def test_flow_samples_stop_holds() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the PX4FLOW stops sending
    t0 = w.now_s
    w.flow_stopped_at_s = t0
    t_hold, d = w.run_until(is_mode(Mode.HOLD), limit_s=3.0)
    # then HOLD after timeout + set time
    assert t_hold - t0 == pytest.approx(p.flow_timeout_s + p.estimator_set_s, abs=2 * TICK)
    assert "flow lost" in d.reason


def test_estimator_reporting_unhealthy_holds_with_its_reason() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the estimator flags itself unhealthy
    w.est_kw = {"healthy": False, "reason": "innovation gate"}
    _, d = w.run_until(is_mode(Mode.HOLD), limit_s=1.0)
    # then HOLD, with the estimator's reason in the log
    assert "innovation gate" in d.reason


def test_estimate_stops_updating_holds() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the estimate freezes (estimator task stuck)
    t0 = w.now_s
    w.estimate_frozen_at_s = t0
    t_hold, d = w.run_until(is_mode(Mode.HOLD), limit_s=2.0)
    # then HOLD after the estimate timeout plus the set time
    assert t_hold - t0 == pytest.approx(p.estimate_timeout_s + p.estimator_set_s, abs=2 * TICK)
    assert "estimate stale" in d.reason


def test_non_finite_estimate_is_never_flown_again_blind_descent() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the estimate goes NaN
    w.est_kw = {"vx_m_s": math.nan}
    _, d = w.run_until(is_mode(Mode.LAND), limit_s=1.0)
    # then a blind descent (no HOLD on an estimate that is not finite), latched
    assert d.blind and d.action is Action.BLIND_DESCENT and "not finite" in d.reason
    w.est_kw = {}
    d = w.run_for(3.0)
    assert d.mode is Mode.LAND and d.blind


def test_integrity_failure_latches_blind_descent_and_the_gate_stays_shut() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the estimator flags an integrity failure for one tick only
    w.est_kw = {"integrity": "kinematics", "healthy": False, "reason": "kinematics"}
    t0 = w.now_s
    t_b, d = w.run_until(lambda d: d.blind, limit_s=1.0)
    assert t_b - t0 == pytest.approx(w.sup.params.untrusted_set_s, abs=TICK)
    w.est_kw = {}
    # then the blind descent holds even when the estimate looks good again, and a pilot's
    # take-over and release never re-opens the gate this flight
    w.rc_override = True
    d = w.run_for(1.0)
    assert d.mode is Mode.MANUAL
    w.rc_override = False
    d = w.run_for(5.0)
    assert d.mode is Mode.MANUAL and "not trusted" in d.gate


def test_height_unknown_is_untrusted_but_flow_loss_is_a_hold() -> None:
    w = make_world()
    fly_to_mission(w)
    w.est_kw = {"healthy": False, "reason": "range_lost"}
    _, d = w.run_until(lambda d: d.blind, limit_s=1.0)
    assert "height unknown" in d.reason
    w2 = make_world()
    fly_to_mission(w2)
    w2.est_kw = {"healthy": False, "reason": "flow_lost"}
    _, d2 = w2.run_until(is_mode(Mode.HOLD), limit_s=1.0)
    assert not d2.blind


def test_speed_beyond_the_mission_limit_is_a_blind_descent() -> None:
    w = make_world(max_speed_m_s=2.0)
    fly_to_mission(w)
    w.est_kw = {"vx_m_s": 9.0}
    _, d = w.run_until(lambda d: d.blind, limit_s=1.0)
    assert d.mode is Mode.LAND and "estimated speed" in d.reason


def test_manual_without_a_fallback_becomes_blind_descent() -> None:
    # given the in-process simulator with no scripted pilot
    w = make_world(manual_fallback=False)
    fly_to_mission(w)
    # when the link to the vehicle is lost (MANUAL on most backends)
    w.imu_stopped_at_s = w.now_s - 1.0
    d = w.tick()
    # then the stack descends blind instead of handing over to nobody
    assert d.mode is Mode.LAND and d.blind and d.autonomous


def test_low_flow_quality_below_sonar_minimum_during_takeoff_is_not_a_fault() -> None:
    # given a vehicle taking off, still inside the sonar's dead zone (0.1 m)
    w = make_world()
    fly_to_mission(w)
    w.est_kw = {"z_m": -0.1, "range_m": 0.1}
    # when the flow camera, out of focus this close to the ground, reports quality 0
    w.flow_quality = 0
    d = w.run_for(3.0)
    # then no failsafe: the estimator bridges the dead zone
    assert d.mode is Mode.MISSION and d.action is Action.NONE
    assert w.events("failsafe") == []


def test_estimator_rule_silent_on_the_ground_while_armed() -> None:
    # given an armed vehicle on the ground, sonar below its minimum and flow out of focus
    w = make_world()
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.armed = True
    w.flow_quality = 0
    # when time passes
    d = w.run_for(3.0)
    # then nothing triggers
    assert d.mode is Mode.ARMED and d.action is Action.NONE


# ----------------------------------------------------------------------------- IMU


def test_imu_stale_leaves_autonomy_at_once() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when IMU samples stop
    t0 = w.now_s
    w.imu_stopped_at_s = t0
    t_m, d = w.run_until(is_mode(Mode.MANUAL), limit_s=1.0)
    # then autonomy is left as soon as the IMU is older than its timeout
    assert t_m - t0 == pytest.approx(p.imu_timeout_s, abs=2 * TICK)
    assert not d.autonomous and d.action is Action.MANUAL
    # and after it recovers the rule clears but the mode waits for the pilot's gate
    w.imu_stopped_at_s = None
    d = w.run_for(p.imu_clear_s + 0.5)
    assert d.action is Action.NONE and d.mode is Mode.MANUAL
    assert "imu_stale" in w.events("failsafe_cleared")


# ----------------------------------------------------------------------------- link


@pytest.mark.parametrize(
    ("backend_kind", "mode"),
    [
        ("px4_companion_estimate", Mode.MANUAL),
        ("px4_vehicle_estimate", Mode.HOLD),
        ("asctec", Mode.MANUAL),
        ("sim", Mode.LAND),
    ],
)
def test_heartbeat_lost_takes_the_backend_action_within_the_timeout(backend_kind: str, mode: Mode) -> None:
    # given a vehicle flying its mission on this backend
    w = make_world(backend_kind=backend_kind)
    fly_to_mission(w)
    p = w.sup.params
    # when the heartbeats stop
    t0 = w.now_s
    w.link_stopped_at_s = t0
    t_act, d = w.run_until(is_mode(mode), limit_s=5.0)
    # then the documented per-backend action, as soon as the heartbeat is older than the timeout
    assert d.action is LINK_LOSS_ACTION[backend_kind]
    assert t_act - t0 == pytest.approx(p.link_timeout_s, abs=2 * TICK)
    assert d.autonomous is (mode in (Mode.HOLD, Mode.LAND))
    assert "heartbeat lost" in d.reason


def test_px4_vehicle_estimate_link_back_resumes_mission_after_clear_time() -> None:
    # given a PX4 vehicle using its own estimate, holding after a link loss
    w = make_world(backend_kind="px4_vehicle_estimate")
    fly_to_mission(w)
    p = w.sup.params
    w.link_stopped_at_s = w.now_s
    w.run_until(is_mode(Mode.HOLD), limit_s=5.0)
    # when the link returns
    w.link_stopped_at_s = None
    t_back = w.now_s
    t_resume, d = w.run_until(is_mode(Mode.MISSION), limit_s=5.0)
    # then the mission resumes after the clear time
    assert t_resume - t_back == pytest.approx(p.link_clear_s, abs=2 * TICK)
    assert ("failsafe_cleared", "link_lost") in d.events


def test_asctec_link_back_stays_manual_until_gate() -> None:
    # given an AscTec vehicle handed back to RC after a link loss
    w = make_world(backend_kind="asctec")
    fly_to_mission(w)
    w.link_connected = False
    d = w.tick()
    assert d.mode is Mode.MANUAL and "link down" in d.reason
    # when the link returns and stays up
    w.link_connected = True
    d = w.run_for(5.0)
    # then the rule clears but autonomy does not resume by itself (no pilot switch cycle)
    assert d.mode is Mode.MANUAL and d.action is Action.NONE
    assert d.gate.startswith("waiting: pilot has not cycled")


def test_sim_link_back_keeps_landing() -> None:
    # given the simulator landing after a link loss
    w = make_world(backend_kind="sim")
    fly_to_mission(w)
    w.link_present = False
    d = w.tick()
    assert d.mode is Mode.LAND
    # when the link returns
    w.link_present = True
    d = w.run_for(5.0)
    # then the rule clears and the landing goes on (a LAND is never undone)
    assert d.mode is Mode.LAND and d.action is Action.NONE


# ----------------------------------------------------------------------------- loops


def test_position_loop_stall_drops_autonomy_within_its_limit() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the position loop stops ticking (the runtime's watchdog keeps calling update)
    t0 = w.now_s
    w.position_loop_stopped_at_s = t0
    t_m, d = w.run_until(lambda d: not d.autonomous, limit_s=1.0)
    # then autonomy is dropped as soon as the loop is older than its limit
    assert t_m - t0 == pytest.approx(p.position_loop_timeout_s, abs=2 * TICK)
    assert d.mode is Mode.MANUAL and "position loop stalled" in d.reason


def test_attitude_loop_stall_drops_autonomy_within_its_limit() -> None:
    # given a vehicle flying its mission with the UDE attitude loop on the companion
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the attitude loop overruns 60 ms
    w.attitude_loop_age_s = p.attitude_loop_timeout_s + 0.01
    d = w.tick()
    # then on that very tick
    assert d.mode is Mode.MANUAL and not d.autonomous
    assert "attitude loop stalled" in d.reason
    # when it recovers, the rule clears after its clear time; the mode stays MANUAL
    w.attitude_loop_age_s = 0.002
    t_ok = w.now_s
    t_clear, d = w.run_until(lambda d: d.action is Action.NONE, limit_s=3.0)
    assert t_clear - t_ok == pytest.approx(p.loop_clear_s, abs=2 * TICK)
    assert d.mode is Mode.MANUAL


def test_attitude_loop_not_run_by_the_stack_is_not_checked() -> None:
    # given a PX4 vehicle whose own attitude loop is the inner loop
    w = make_world(backend_kind="px4_companion_estimate")
    w.attitude_loop_age_s = None
    fly_to_mission(w)
    # when time passes
    d = w.run_for(2.0)
    # then no loop failsafe
    assert d.mode is Mode.MISSION and d.action is Action.NONE


# ----------------------------------------------------------------------------- geofence


def test_geofence_breach_is_a_blind_descent_by_default() -> None:
    # given a vehicle flying its mission (default fence action: the breach is measured on the
    # estimate, which may itself be wrong)
    w = make_world()
    fly_to_mission(w)
    w.est_kw = {"x_m": w.sup.params.fence_x_max_m + 0.2}
    _, d = w.run_until(is_mode(Mode.LAND), limit_s=1.0)
    assert d.blind and "outside fence" in d.reason


def test_geofence_breach_holds_then_lands_if_still_outside() -> None:
    # given a vehicle flying near the fence edge (fence action HOLD)
    w = make_world(fence_action=Action.HOLD)
    fly_to_mission(w)
    p = w.sup.params
    # when the estimate crosses the fence
    t0 = w.now_s
    w.est_kw = {"x_m": p.fence_x_max_m + 0.2}
    t_hold, d = w.run_until(is_mode(Mode.HOLD), limit_s=1.0)
    # then HOLD after the set time
    assert t_hold - t0 == pytest.approx(p.fence_set_s, abs=TICK)
    assert d.action is Action.HOLD and "outside fence" in d.reason
    # and LAND if it is still outside after fence_land_after_s
    t_land, d = w.run_until(is_mode(Mode.LAND), limit_s=p.fence_land_after_s + 1.0)
    assert t_land - t_hold == pytest.approx(p.fence_land_after_s, abs=TICK)


def test_geofence_breach_lands_when_configured() -> None:
    # given fence_action LAND
    w = make_world(fence_action=Action.LAND)
    fly_to_mission(w)
    # when the vehicle leaves the fence in y
    w.est_kw = {"y_m": -11.0}
    _, d = w.run_until(lambda d: d.mode is not Mode.MISSION, limit_s=1.0)
    # then it lands directly
    assert d.mode is Mode.LAND and d.action is Action.LAND


def test_geofence_ceiling_breach_holds_and_clears_when_back_inside() -> None:
    # given a vehicle flying its mission (fence action HOLD)
    w = make_world(fence_action=Action.HOLD)
    fly_to_mission(w)
    p = w.sup.params
    # when it climbs above the fence ceiling, then comes back down
    w.est_kw = {"z_m": -(p.fence_alt_max_m + 0.5)}
    _, d = w.run_until(is_mode(Mode.HOLD), limit_s=1.0)
    assert "above fence" in d.reason
    w.est_kw = {}
    t_in = w.now_s
    # then the rule clears after its clear time and the mission resumes
    t_resume, d = w.run_until(is_mode(Mode.MISSION), limit_s=3.0)
    assert t_resume - t_in == pytest.approx(p.fence_clear_s, abs=TICK)


# ----------------------------------------------------------------------------- attitude


def test_attitude_beyond_limits_is_a_latched_blind_descent_never_a_kill() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when it rolls past the limit (flipping)
    t0 = w.now_s
    w.est_kw = {"roll_rad": p.max_tilt_rad + 0.2}
    t_e, d = w.run_until(lambda d: d.blind, limit_s=1.0)
    # then a blind descent after the set time (level attitude: the recovery), never a disarm
    assert t_e - t0 == pytest.approx(p.tilt_set_s, abs=TICK)
    assert d.mode is Mode.LAND and d.action is Action.BLIND_DESCENT and d.autonomous
    # and it stays there whatever happens next; a DISARM in the air is refused
    w.est_kw = {}
    d = w.run_for(2.0)
    assert d.mode is Mode.LAND and d.blind
    assert w.handle(Event.DISARM).mode is Mode.LAND


def test_short_tilt_spike_is_not_an_emergency() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the pitch exceeds the limit for less than the set time
    w.est_kw = {"pitch_rad": -(p.max_tilt_rad + 0.1)}
    w.run_for(p.tilt_set_s - 2 * DT_S)
    w.est_kw = {}
    d = w.run_for(1.0)
    # then nothing happens
    assert d.mode is Mode.MISSION and w.events("failsafe") == []


def test_nan_attitude_is_an_estimator_fault_not_a_flip() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the attitude estimate goes NaN
    w.est_kw = {"roll_rad": math.nan}
    d = w.run_for(1.0)
    # then HOLD for the estimator, never a motor kill
    assert d.mode is Mode.HOLD and d.action is Action.HOLD
    assert "attitude_exceeded" not in w.events("failsafe")


# ----------------------------------------------------------------------------- battery


def test_battery_low_lands_and_stays_latched_when_voltage_recovers() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the battery sags below the threshold and stays there
    t0 = w.now_s
    w.battery_v = p.battery_low_v - 0.2
    t_land, d = w.run_until(is_mode(Mode.LAND), limit_s=5.0)
    # then LAND after the set time
    assert t_land - t0 == pytest.approx(p.battery_set_s, abs=TICK)
    assert "battery" in d.reason
    # when the voltage recovers as the load drops, the landing goes on
    w.battery_v = p.battery_low_v + 0.5
    d = w.run_for(3.0)
    assert d.mode is Mode.LAND and d.action is Action.LAND
    assert "battery_low" in d.failsafes


def test_battery_sag_shorter_than_set_time_is_ignored() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    p = w.sup.params
    # when the voltage dips under load for less than the set time
    w.battery_v = p.battery_low_v - 0.3
    w.run_for(p.battery_set_s - 0.1)
    w.battery_v = 12.0
    d = w.run_for(1.0)
    # then nothing happens
    assert d.mode is Mode.MISSION and w.events("failsafe") == []


def test_no_battery_telemetry_is_not_a_failsafe_in_flight() -> None:
    # given a vehicle flying its mission whose battery stops reporting
    w = make_world()
    fly_to_mission(w)
    w.battery_v = None
    # when time passes
    d = w.run_for(3.0)
    # then no failsafe (pre-arm requires the battery; in flight absence is not low voltage)
    assert d.mode is Mode.MISSION


# ----------------------------------------------------------------------------- RC


def test_rc_lost_warns_by_default_and_clears() -> None:
    # given a vehicle flying its mission with a safety pilot
    w = make_world()
    fly_to_mission(w)
    # when the pilot's RC link drops
    w.rc_present = False
    d = w.tick()
    # then a warning, no mode change (PX4 and AscTec act on RC loss themselves)
    assert d.action is Action.WARN and d.mode is Mode.MISSION and d.autonomous
    assert ("failsafe", "rc_lost") in d.events
    # when it returns, the warning clears after its clear time
    w.rc_present = True
    d = w.run_for(w.sup.params.rc_clear_s + 0.1)
    assert d.action is Action.NONE and "rc_lost" in w.events("failsafe_cleared")


def test_rc_lost_action_is_configurable() -> None:
    # given rc_loss_action LAND
    w = make_world(rc_loss_action=Action.LAND)
    fly_to_mission(w)
    # when the pilot's RC link drops
    w.rc_present = False
    d = w.tick()
    # then LAND
    assert d.mode is Mode.LAND


# ----------------------------------------------------------------------------- combination


def test_most_severe_active_action_wins() -> None:
    # given a vehicle flying its mission
    w = make_world(backend_kind="asctec", fence_action=Action.HOLD)
    fly_to_mission(w)
    p = w.sup.params
    # when the fence (HOLD) and the battery (LAND) trip together
    w.est_kw = {"x_m": p.fence_x_max_m + 1.0}
    w.battery_v = p.battery_low_v - 1.0
    d = w.run_for(p.battery_set_s + 0.1)
    # then LAND wins
    assert d.mode is Mode.LAND and d.action is Action.LAND
    assert set(d.failsafes) == {"geofence_breach", "battery_low"}
    # and a link loss (MANUAL on AscTec) wins over both
    w.link_connected = False
    d = w.tick()
    assert d.mode is Mode.MANUAL and d.action is Action.MANUAL and not d.autonomous


def test_failsafe_while_armed_on_the_ground_disarms() -> None:
    # given an armed vehicle on the ground
    w = make_world()
    w.tick()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    w.armed = True
    w.tick()
    # when the position loop stalls
    w.position_loop_stopped_at_s = w.now_s
    _, d = w.run_until(lambda d: d.mode is not Mode.ARMED, limit_s=1.0)
    # then it disarms rather than taking off
    assert d.mode is Mode.DISARMED and "loop_stalled" in d.reason


def test_each_failsafe_is_logged_once_not_every_tick() -> None:
    # given a vehicle holding for a persistent fence breach
    w = make_world(fence_action=Action.HOLD)
    fly_to_mission(w)
    w.est_kw = {"x_m": 12.0}
    # when 5 s pass
    w.run_for(5.0)
    # then one failsafe row and one mode row for it
    assert w.events("failsafe") == ["geofence_breach"]
    assert len([v for v in w.events("mode") if v.startswith("mission->hold")]) == 1
