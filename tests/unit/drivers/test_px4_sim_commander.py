"""The simulated PX4 vehicle's commander model: scripted timelines, time passed in (no sockets).

Each test is one scenario of docs/px4.md#px4-v115-offboard-behaviour / docs/protocols.md#px4-offboard-over-mavlink /
PX4 Commander.cpp.
"""

from __future__ import annotations

import math

import pytest

from drivers.px4_params import Px4Mode
from flightstack.core.errors import ConfigError
from sim_backend.mavlink_vehicle import (
    ALTCTL_B,
    DESCEND_B,
    HOLD_B,
    IDLE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    OFFBOARD_B,
    OFFBOARD_SETTLE_S,
    ModeController,
    Px4Commander,
    normalize_pilot_script,
)

CENTRED = (0.0, 0.0, 0.0, 0.5)
G = 9.80665


def stream(c: Px4Commander, t0: float, t1: float, rate_hz: float = 50.0) -> float:
    t = t0
    while t < t1:
        c.on_setpoint(t)
        t += 1.0 / rate_hz
    return t


def flying_offboard(
    params: dict[str, float] | None = None, *, has_position: bool = False, rc_present: bool = True
) -> tuple[Px4Commander, float]:
    """A commander armed in OFFBOARD and airborne at the returned time."""
    c = Px4Commander(params or {}, has_position=has_position, rc_present=rc_present)
    t = stream(c, 0.0, 0.5)
    assert c.request_mode(t, Px4Mode.OFFBOARD).result == MAV_RESULT_ACCEPTED
    assert c.request_arm(t).result == MAV_RESULT_ACCEPTED
    t = stream(c, t, t + 3.0)
    c.update(t, on_ground=False, sticks=CENTRED)
    return c, t


# ----------------------------------------------------------------------------- entering offboard


def test_offboard_is_refused_without_a_setpoint_stream() -> None:
    c = Px4Commander({}, has_position=False, rc_present=True)
    out = c.request_mode(1.0, Px4Mode.OFFBOARD)
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED
    assert "offboard" in out.text
    assert c.mode is Px4Mode.POSCTL


def test_offboard_needs_the_stream_to_have_lasted_the_settle_time() -> None:
    # given one setpoint and the mode request right behind it (no pre-stream)
    c = Px4Commander({}, has_position=False, rc_present=True)
    c.on_setpoint(1.0)
    assert c.request_mode(1.001, Px4Mode.OFFBOARD).result == MAV_RESULT_TEMPORARILY_REJECTED
    # when the stream has run for the settle time it is accepted
    t = stream(c, 1.02, 1.0 + OFFBOARD_SETTLE_S + 0.02)
    assert c.request_mode(t, Px4Mode.OFFBOARD).result == MAV_RESULT_ACCEPTED
    assert c.mode is Px4Mode.OFFBOARD and c.changed


def test_a_gap_longer_than_the_loss_timeout_restarts_the_settle_time() -> None:
    c = Px4Commander({}, has_position=False, rc_present=True)
    stream(c, 0.0, 1.0)
    c.on_setpoint(3.0)  # 2 s gap > COM_OF_LOSS_T
    assert not c.offboard_ready(3.01)


# ----------------------------------------------------------------------------- arming


def test_arming_in_offboard_with_setpoints_and_rc() -> None:
    c = Px4Commander({}, has_position=False, rc_present=True)
    t = stream(c, 0.0, 0.3)
    c.request_mode(t, Px4Mode.OFFBOARD)
    assert c.request_arm(t).result == MAV_RESULT_ACCEPTED
    assert c.armed
    # spool-up: nothing is flown for COM_SPOOLUP_TIME
    assert c.behaviour(t + 0.5) == IDLE
    assert c.behaviour(t + 1.01) == OFFBOARD_B


def test_arming_is_refused_without_the_pilots_rc() -> None:
    c = Px4Commander({}, has_position=False, rc_present=False)
    t = stream(c, 0.0, 0.3)
    c.request_mode(t, Px4Mode.OFFBOARD)
    out = c.request_arm(t)
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and "manual control" in out.text
    assert not c.armed


def test_rc_loss_exception_in_offboard_allows_arming_without_rc() -> None:
    c = Px4Commander({"COM_RCL_EXCEPT": 4}, has_position=False, rc_present=False)
    t = stream(c, 0.0, 0.3)
    c.request_mode(t, Px4Mode.OFFBOARD)
    assert c.request_arm(t).result == MAV_RESULT_ACCEPTED


def test_arming_in_position_mode_needs_a_vehicle_position() -> None:
    c = Px4Commander({}, has_position=False, rc_present=True)
    out = c.request_arm(0.0)  # the initial mode is POSCTL
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and "position" in out.text
    c2 = Px4Commander({}, has_position=True, rc_present=True)
    assert c2.request_arm(0.0).result == MAV_RESULT_ACCEPTED


def test_disarm_in_the_air_is_refused_unless_forced() -> None:
    c, t = flying_offboard()
    out = c.request_disarm(t, forced=False, landed=False)
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and "not landed" in out.text
    assert c.request_disarm(t, forced=True, landed=False).result == MAV_RESULT_ACCEPTED
    assert not c.armed


def test_after_landing_the_vehicle_returns_to_offboard_and_refuses_to_arm_without_setpoints() -> None:
    # given a flight in OFFBOARD that lands and stops streaming (docs/px4.md#quirk-1-back-in-offboard-after-landing)
    c, t = flying_offboard()
    t_land = t + 1.0
    c.update(t_land, on_ground=True, sticks=CENTRED)
    stream(c, t, t_land)
    # when it sits on the ground for the land detector + COM_DISARM_LAND
    c.update(t_land + 0.5 + 2.0 + 0.01, on_ground=True, sticks=CENTRED)
    # then it auto-disarmed back into OFFBOARD ...
    assert not c.armed and c.mode is Px4Mode.OFFBOARD
    assert any(k == "disarmed" and "landed" in d for k, d in c.events)
    # ... and arming without a fresh stream is refused
    out = c.request_arm(t_land + 5.0)
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and "OFFBOARD" in out.text
    # with a stream again it arms
    t2 = stream(c, t_land + 5.0, t_land + 5.3)
    assert c.request_arm(t2).result == MAV_RESULT_ACCEPTED


def test_no_takeoff_after_arming_disarms_after_the_preflight_timeout() -> None:
    c = Px4Commander({}, has_position=False, rc_present=True)
    t = stream(c, 0.0, 0.3)
    c.request_mode(t, Px4Mode.OFFBOARD)
    c.request_arm(t)
    t_end = stream(c, t, t + 10.2)
    c.update(t + 9.9, on_ground=True, sticks=CENTRED)
    assert c.armed
    c.update(t_end, on_ground=True, sticks=CENTRED)
    assert not c.armed


# ----------------------------------------------------------------------------- offboard loss


def test_offboard_loss_without_position_but_with_rc_degrades_to_altitude() -> None:
    # given COM_OBL_RC_ACT = 0 (Position) and no PX4 position estimate
    c, t = flying_offboard()
    # when setpoints stop for more than COM_OF_LOSS_T
    c.update(t + 0.9, on_ground=False, sticks=CENTRED)
    assert c.mode is Px4Mode.OFFBOARD
    c.update(t + 1.05, on_ground=False, sticks=CENTRED)
    # then PX4 flies Altitude mode on the pilot's sticks
    assert c.failsafe == "offboard_loss"
    assert c.mode is Px4Mode.ALTCTL and c.behaviour(t + 1.05) == ALTCTL_B


def test_offboard_loss_without_position_or_rc_descends_while_saying_posctl() -> None:
    # docs/px4.md#quirk-2-offboard-loss-with-no-rc (COM_RCL_EXCEPT lets it arm without RC)
    c, t = flying_offboard(params={"COM_RCL_EXCEPT": 4}, rc_present=False)
    c.update(t + 1.1, on_ground=False, sticks=CENTRED)
    assert c.mode is Px4Mode.POSCTL and c.behaviour(t + 1.1) == DESCEND_B


def test_offboard_loss_with_position_and_hold_action_holds() -> None:
    c, t = flying_offboard(params={"COM_OBL_RC_ACT": 5}, has_position=True)
    c.update(t + 1.1, on_ground=False, sticks=CENTRED)
    assert c.mode is Px4Mode.HOLD and c.behaviour(t + 1.1) == HOLD_B


def test_offboard_loss_failsafe_is_latched_until_a_mode_change() -> None:
    c, t = flying_offboard()
    c.update(t + 1.1, on_ground=False, sticks=CENTRED)
    stream(c, t + 1.1, t + 2.0)  # setpoints come back
    c.update(t + 2.0, on_ground=False, sticks=CENTRED)
    assert c.failsafe == "offboard_loss" and c.mode is Px4Mode.ALTCTL
    assert c.request_mode(t + 2.0, Px4Mode.OFFBOARD).result == MAV_RESULT_ACCEPTED
    assert c.failsafe is None and c.mode is Px4Mode.OFFBOARD


@pytest.mark.parametrize("action", [6, 7])
def test_terminate_or_disarm_on_offboard_loss_drops_the_vehicle(action: int) -> None:
    c, t = flying_offboard(params={"COM_OBL_RC_ACT": action})
    c.update(t + 1.1, on_ground=False, sticks=CENTRED)
    assert not c.armed


# ----------------------------------------------------------------------------- pilot and RC


def test_rc_loss_in_offboard_lands_unless_excepted() -> None:
    c, t = flying_offboard()
    c.set_rc(t, False)
    c.update(t + 0.6, on_ground=False, sticks=CENTRED)
    # NAV_RCL_ACT = 2 (Return) needs a position: PX4 descends
    assert c.failsafe == "rc_loss" and c.mode is Px4Mode.LAND and c.behaviour(t + 0.6) == DESCEND_B
    c.set_rc(t + 1.0, True)
    assert c.failsafe is None and c.mode is Px4Mode.OFFBOARD

    c2, t2 = flying_offboard(params={"COM_RCL_EXCEPT": 4})
    c2.set_rc(t2, False)
    c2.update(t2 + 0.6, on_ground=False, sticks=CENTRED)
    assert c2.failsafe is None and c2.mode is Px4Mode.OFFBOARD


def test_stick_override_needs_bit_1_of_com_rc_override() -> None:
    c, t = flying_offboard()  # COM_RC_OVERRIDE = 1: auto modes only
    c.update(t, on_ground=False, sticks=(0.6, 0.0, 0.0, 0.5))
    assert c.mode is Px4Mode.OFFBOARD
    c2, t2 = flying_offboard(params={"COM_RC_OVERRIDE": 3})
    c2.update(t2, on_ground=False, sticks=(0.2, 0.0, 0.0, 0.5))  # below COM_RC_STICK_OV 30 %
    assert c2.mode is Px4Mode.OFFBOARD
    c2.update(t2, on_ground=False, sticks=(0.0, -0.6, 0.0, 0.5))
    assert c2.mode is Px4Mode.ALTCTL


def test_pilot_mode_switch_needs_the_modes_requirements_while_armed() -> None:
    c, t = flying_offboard()
    assert c.request_mode(t, Px4Mode.HOLD, "rc").result == MAV_RESULT_TEMPORARILY_REJECTED  # no position
    assert c.request_mode(t, Px4Mode.ALTCTL, "rc").result == MAV_RESULT_ACCEPTED
    assert c.mode is Px4Mode.ALTCTL


def test_land_is_always_accepted_and_descends_without_position() -> None:
    c, t = flying_offboard(params={"COM_RCL_EXCEPT": 4}, rc_present=False)
    assert c.request_mode(t, Px4Mode.ALTCTL).result == MAV_RESULT_TEMPORARILY_REJECTED  # no RC
    assert c.request_mode(t, Px4Mode.LAND).result == MAV_RESULT_ACCEPTED
    assert c.behaviour(t) == DESCEND_B


def test_unknown_parameter_override_is_a_config_error() -> None:
    with pytest.raises(ConfigError):
        Px4Commander({"COM_BOGUS": 1.0}, has_position=False, rc_present=True)


# ----------------------------------------------------------------------------- pilot scripts


def test_pilot_script_accepts_tuples_and_mission_like_objects() -> None:
    class Act:
        def __init__(self, t_s: float, action: str, roll_norm: float = 0.0) -> None:
            self.t_s, self.action, self.roll_norm = t_s, action, roll_norm

    steps = normalize_pilot_script(
        [
            (5.0, "release"),
            (2.0, "take_over"),
            (3.0, "mode:hold"),
            (4.0, "sticks:0.5,0,0,0.5"),
            Act(3.5, "sticks", roll_norm=2.0),
        ]
    )
    assert [s.kind for s in steps] == ["take_over", "mode", "sticks", "sticks", "release"]
    assert steps[1].mode is Px4Mode.HOLD
    assert steps[2].sticks == (1.0, 0.0, 0.0, 0.5)  # clamped
    assert steps[3].sticks == (0.5, 0.0, 0.0, 0.5)


@pytest.mark.parametrize(
    "bad", [[(1.0, "dance")], [(math.nan, "take_over")], [(1.0, "sticks:1,2")], [(1.0, "mode:warp")]]
)
def test_bad_pilot_scripts_are_config_errors(bad: list[tuple[float, str]]) -> None:
    with pytest.raises(ConfigError):
        normalize_pilot_script(bad)


# ----------------------------------------------------------------------------- vehicle-side control


def test_hold_at_rest_is_level_at_hover_thrust() -> None:
    mc = ModeController(mass_kg=0.675, max_thrust_n=24.0, hover_norm=0.276)
    roll, pitch, yaw, thrust, _ = mc.step(
        HOLD_B, 0.001, (1.0, 2.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5), CENTRED, (0.0, 0.0), 0.7
    )
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert yaw == pytest.approx(0.5)
    assert thrust == pytest.approx(0.276 * 24.0, rel=1e-6)


def test_position_error_north_pitches_nose_down_and_east_rolls_right() -> None:
    mc = ModeController(mass_kg=0.675, max_thrust_n=24.0, hover_norm=0.276)
    mc.step(HOLD_B, 0.001, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), CENTRED, (0.0, 0.0), 0.7)
    # the hold setpoint is the entry point; now the vehicle sits 1 m south-west of it
    roll, pitch, _, thrust, _ = mc.step(
        HOLD_B, 0.001, (-1.0, -1.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), CENTRED, (0.0, 0.0), 0.7
    )
    assert pitch < -0.05 and roll > 0.05
    assert thrust > 0.276 * 24.0  # tilted: more thrust for the same lift


def test_descend_is_level_and_below_hover_until_it_sinks_at_land_speed() -> None:
    mc = ModeController(mass_kg=0.675, max_thrust_n=24.0, hover_norm=0.276)
    roll, pitch, _, thrust, _ = mc.step(
        DESCEND_B,
        0.001,
        (0.0, 0.0, -1.0),
        (0.0, 0.0, 0.0),
        (0.1, 0.1, 0.0),
        (0.9, 0.9, 0.0, 0.9),
        (0.0, 0.0),
        0.7,
    )
    assert (roll, pitch) == (0.0, 0.0)  # the pilot's sticks do nothing in a descend
    assert thrust < 0.276 * 24.0
    _, _, _, thrust2, _ = mc.step(
        DESCEND_B, 0.001, (0.0, 0.0, -1.0), (0.0, 0.0, 0.7), (0.0, 0.0, 0.0), CENTRED, (0.0, 0.0), 0.7
    )
    assert thrust2 == pytest.approx(0.276 * 24.0, rel=0.05)


def test_hover_learning_follows_a_heavier_vehicle() -> None:
    mc = ModeController(mass_kg=0.675, max_thrust_n=24.0, hover_norm=0.276)
    # the commanded 7.0 N only gives 0.9 g of specific force: hover needs 7.0 / 0.9 N
    for _ in range(20000):
        mc.observe(7.0, -0.9 * G, 0.001, in_air=True)
    assert mc.hover_thrust_n == pytest.approx(7.0 / 0.9, rel=1e-3)
    before = mc.hover_thrust_n
    mc.observe(20.0, -G, 0.001, in_air=False)  # on the ground: ignored
    assert mc.hover_thrust_n == before
