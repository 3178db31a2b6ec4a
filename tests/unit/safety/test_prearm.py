"""Pre-arm checks: each refusal names the check that failed."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from flightstack.safety import Event, Mode
from tests.unit.safety.safety_world import World, make_world


def ready() -> World:
    w = make_world()
    w.tick()
    return w


def test_all_checks_pass_with_the_sonar_below_its_minimum_on_the_ground() -> None:
    # given a vehicle on the ground: sonar reads 0.1 m (below its 0.3 m minimum), flow out of focus
    w = ready()
    w.flow_quality = 0
    i = w.inputs()
    assert i.estimate is not None and i.estimate.range_m < 0.3
    # when the checks run
    fails = w.sup.prearm_check(i, mission_ok=True, mission_inside_fence=True, backend_has_rc=True)
    # then all pass: that reading is what a sonar shows on the ground
    assert fails == []


def _set(attr: str, value: object) -> Callable[[World], None]:
    return lambda w: setattr(w, attr, value)


@pytest.mark.parametrize(
    ("name", "mutate"),
    [
        ("imu_fresh", lambda w: setattr(w, "imu_stopped_at_s", w.now_s - 1.0)),
        ("flow_fresh", lambda w: setattr(w, "flow_stopped_at_s", w.now_s - 1.0)),
        ("sonar_fresh", lambda w: setattr(w, "range_stopped_at_s", w.now_s - 1.0)),
        ("estimator_converged", _set("estimate_present", False)),
        ("estimator_converged", lambda w: w.est_kw.update(healthy=False, reason="initialising")),
        ("estimator_converged", lambda w: w.est_kw.update(pos_std_m=(0.5, 0.5, 0.05))),
        ("estimator_converged", lambda w: setattr(w, "estimate_frozen_at_s", w.now_s - 1.0)),
        ("attitude_level", lambda w: w.est_kw.update(roll_rad=0.6)),
        ("vehicle_inside_fence", lambda w: w.est_kw.update(x_m=20.0)),
        ("on_ground", _set("on_ground", False)),
        ("vehicle_disarmed", _set("armed", True)),
        ("link_ok", _set("link_present", False)),
        ("link_ok", _set("link_connected", False)),
        ("link_ok", _set("emergency", True)),
        ("rc_present", _set("rc_has_pilot", False)),
        ("rc_present", _set("rc_present", False)),
        ("rc_override_off", _set("rc_override", True)),
        ("battery", _set("battery_v", 10.9)),
        ("battery", _set("battery_v", None)),
        ("loops_running", lambda w: setattr(w, "position_loop_stopped_at_s", w.now_s - 1.0)),
        ("loops_running", _set("attitude_loop_age_s", 0.5)),
    ],
)
def test_each_failed_check_is_named(name: str, mutate: Callable[[World], None]) -> None:
    # given a ready vehicle with one thing wrong
    w = ready()
    mutate(w)
    # when the checks run
    fails = w.sup.prearm_check(w.inputs(), mission_ok=True, mission_inside_fence=True, backend_has_rc=True)
    # then exactly that check fails, and arming is refused
    assert fails == [name]
    assert w.handle(Event.ARM).mode is Mode.DISARMED


@pytest.mark.parametrize(
    ("mission_ok", "inside", "expected"),
    [
        (False, True, ["mission_valid"]),
        (True, False, ["mission_inside_fence"]),
        (False, False, ["mission_valid", "mission_inside_fence"]),
    ],
)
def test_mission_checks_are_named(mission_ok: bool, inside: bool, expected: list[str]) -> None:
    # given a ready vehicle
    w = ready()
    # when the mission is invalid or leaves the fence
    fails = w.sup.prearm_check(w.inputs(), mission_ok, inside, backend_has_rc=True)
    # then those checks are named
    assert fails == expected


def test_flow_quality_checked_on_the_ground_only_when_configured() -> None:
    # given a supervisor that requires flow quality on the ground
    w = make_world(prearm_min_flow_quality=100)
    w.tick()
    w.flow_quality = 50
    # when the checks run
    fails = w.sup.prearm_check(w.inputs(), True, True, True)
    # then flow_quality fails
    assert fails == ["flow_quality"]


def test_backend_without_rc_skips_the_pilot_checks() -> None:
    # given a backend with no pilot input
    w = ready()
    w.rc_has_pilot = False
    # when the checks run
    fails = w.sup.prearm_check(w.inputs(), True, True, backend_has_rc=False)
    # then they pass
    assert fails == []


def test_failures_carry_details_for_the_message() -> None:
    # given a low battery
    w = ready()
    w.battery_v = 10.2
    # when the details are asked for
    fails = w.sup.prearm_failures(w.inputs(), True, True, True)
    # then the detail says how far off it is
    assert fails == [("battery", "battery 10.2 V below 11.1 V")]


def test_prearm_refused_when_not_disarmed() -> None:
    # given an armed vehicle
    w = ready()
    w.sup.prearm_check(w.inputs(), True, True, True)
    w.handle(Event.ARM)
    # when the checks run again
    fails = w.sup.prearm_check(w.inputs(), True, True, True)
    # then the mode check fails
    assert fails == ["mode_disarmed"]
