"""AttitudeController: eq 46, yaw wrap, limits, engage, reference-derivative filter, bad input."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightstack.control.attitude import AttitudeController, RefDerivativeFilter, wrap_pi
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.core.errors import ControlInputError

V = NOMINAL_HUMMINGBIRD
DT = 0.002
PAPER = get_params("paper")


def test_zero_error_gives_zero_torque() -> None:
    out = AttitudeController(PAPER, V, DT).step(0.0, 0.0, 0.3, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
    assert out[:6] == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0) and not out.saturated


def test_first_step_is_eq46() -> None:
    # given roll/pitch/yaw errors and measured rates, first tick
    out = AttitudeController(PAPER, V, DT).step(0.05, -0.02, 0.005, 0.01, 0.0, 0.0, 0.02, -0.01, 0.001)
    assert not out.saturated
    for axis, e, ed, tau in (
        ("roll", 0.04, -0.02, out.tau_roll_nm),
        ("pitch", -0.02, 0.01, out.tau_pitch_nm),
        ("yaw", 0.005, -0.001, out.tau_yaw_nm),
    ):
        kp, ki, kd = PAPER.axis(axis).ude.pid_equivalent()
        # then tau = b (Kp e + Ki int(e) + Kd e_dot), with e_dot = 0 - measured rate
        assert tau == pytest.approx(kp * e + ki * 0.5 * DT * e + kd * ed, rel=1e-12)


def test_yaw_error_wraps_across_pi() -> None:
    # given a reference just left of +pi and a heading just right of -pi (0.02 rad apart)
    a = AttitudeController(PAPER, V, DT).step(
        0.0, 0.0, math.pi - 0.01, 0.0, 0.0, -math.pi + 0.01, 0.0, 0.0, 0.0
    )
    b = AttitudeController(PAPER, V, DT).step(0.0, 0.0, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0)
    # then it turns the short way, exactly like a -0.02 rad error
    assert a.tau_yaw_nm < 0.0
    assert a.tau_yaw_nm == pytest.approx(b.tau_yaw_nm, rel=1e-9)


def test_torques_are_limited_per_axis() -> None:
    ac = AttitudeController(PAPER, V, DT)
    out = ac.step(1.0, -1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert (out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm) == (
        PAPER.tau_roll_max_nm,
        -PAPER.tau_pitch_max_nm,
        PAPER.tau_yaw_max_nm,
    )
    assert out.saturated


def test_engage_starts_from_the_given_torque_whatever_the_errors() -> None:
    ac = AttitudeController(PAPER, V, DT)
    for _ in range(100):
        ac.step(0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ac.engage(0.01, -0.02, 0.0)
    out = ac.step(0.02, 0.01, 0.5, 0.0, 0.03, 0.4, 0.1, 0.0, -0.1)
    assert (out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm) == pytest.approx((0.01, -0.02, 0.0), abs=1e-12)
    nxt = ac.step(0.02, 0.01, 0.5, 0.0, 0.03, 0.4, 0.1, 0.0, -0.1)
    # the next tick moves by about one tick of integral action (b Ki dt e), no bump
    for axis, e, tau0, tau1 in (("roll", 0.02, 0.01, nxt.tau_roll_nm), ("yaw", 0.1, 0.0, nxt.tau_yaw_nm)):
        ki = PAPER.axis(axis).ude.pid_equivalent()[1]
        assert abs(tau1 - tau0) <= 1.05 * ki * DT * e


def test_report_achieved_corrects_the_yaw_channel_the_mixer_starved() -> None:
    # given a small yaw error (inside the per-axis limit) and a mixer that delivers no yaw
    told = AttitudeController(PAPER, V, DT)
    untold = AttitudeController(PAPER, V, DT)

    def run(n: int) -> None:
        for _ in range(n):
            told.step(0.0, 0.0, 0.0005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            told.report_achieved(0.0, 0.0, 0.0)
            untold.step(0.0, 0.0, 0.0005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    run(2000)
    told_4s = told.channels[2].state[0]  # type: ignore[attr-defined]
    untold_4s = untold.channels[2].state[0]  # type: ignore[attr-defined]
    run(2000)
    # then the told channel's integrator has settled; the untold one keeps winding up
    assert told.channels[2].state[0] == pytest.approx(told_4s, rel=1e-6)  # type: ignore[attr-defined]
    assert untold.channels[2].state[0] == pytest.approx(2 * untold_4s, rel=1e-3)  # type: ignore[attr-defined]


def test_ref_derivative_filter_tracks_a_ramp_and_unwraps_yaw() -> None:
    f = RefDerivativeFilter(20.0, DT)
    for i in range(2000):
        rd, rdd = f.update(0.5 * i * DT)
    assert rd == pytest.approx(0.5, rel=1e-3) and abs(rdd) < 1e-3
    fy = RefDerivativeFilter(20.0, DT, angle=True)
    rates = []
    for i in range(4000):
        rd, _ = fy.update(wrap_pi(3.0 + 0.8 * i * DT))  # crosses +pi repeatedly
        rates.append(rd)
    assert max(abs(r - 0.8) for r in rates[1000:]) < 1e-3


def test_filtered_mode_feeds_the_reference_rate_forward() -> None:
    p = dataclasses.replace(PAPER, attitude_ref_derivative="filtered")
    zero, filt = AttitudeController(PAPER, V, DT), AttitudeController(p, V, DT)
    # given a roll reference ramping at 0.2 rad/s that the vehicle follows exactly
    for i in range(1500):
        r = 0.2 * i * DT
        oz = zero.step(r, 0.0, 0.0, r, 0.0, 0.0, 0.2, 0.0, 0.0)
        of = filt.step(r, 0.0, 0.0, r, 0.0, 0.0, 0.2, 0.0, 0.0)
    # then the filtered mode sees no rate error (torque ~0), the zero mode fights the motion
    assert abs(of.tau_roll_nm) < 1e-3 * abs(oz.tau_roll_nm)


@pytest.mark.parametrize("slot", range(9))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises_and_changes_nothing(slot: int, bad: float) -> None:
    ac = AttitudeController(PAPER, V, DT)
    twin = AttitudeController(PAPER, V, DT)
    good = [0.1, -0.1, 0.2, 0.0, 0.0, 0.1, 0.01, 0.0, 0.0]
    for c in (ac, twin):
        c.step(*good)
    args = list(good)
    args[slot] = bad
    with pytest.raises(ControlInputError, match="not finite"):
        ac.step(*args)
    assert ac.step(*good) == twin.step(*good)


def test_reset_forgets_everything() -> None:
    ac = AttitudeController(PAPER, V, DT)
    for _ in range(100):
        ac.step(0.3, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ac.reset()
    assert ac.step(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) == AttitudeController(PAPER, V, DT).step(
        0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    )
