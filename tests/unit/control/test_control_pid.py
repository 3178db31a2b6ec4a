"""PidChannel: the Case V baseline law (Table 5), derivative on measurement, anti-windup."""

from __future__ import annotations

import math

import pytest

from flightstack.control.params import get_params
from flightstack.control.pid import PidChannel
from flightstack.core.errors import ControlInputError

X = get_params("paper_case5").x.pid


def test_output_is_kp_e_plus_ki_integral_minus_kd_measured_rate() -> None:
    ch = PidChannel.from_params(X, 0.01)
    # e_dot = r_dot - y_dot = 0.3 - 0.1; derivative on measurement keeps only -y_dot
    u0 = ch.step(0.2, 0.2, 0.3)
    assert u0 == pytest.approx(X.kp * 0.2 - X.kd * 0.1, rel=1e-12)
    u1 = ch.step(0.2, 0.2, 0.3)
    assert u1 - u0 == pytest.approx(X.ki * 0.01 * 0.2, rel=1e-9)


def test_reference_rate_step_gives_no_derivative_kick() -> None:
    ch = PidChannel.from_params(X, 0.01)
    a = ch.command(0.0, 0.0, 0.0)
    ch.commit(a)
    b = ch.command(0.0, 5.0, 5.0)  # the reference starts moving, the vehicle does not (yet)
    assert b == a


def test_ref_rate_weight_one_is_derivative_on_error() -> None:
    ch = PidChannel(kp=1.0, ki=0.0, kd=2.0, dt_s=0.01, ref_rate_weight=1.0)
    assert ch.command(0.0, 0.5, 0.7) == pytest.approx(1.0)


def test_default_tracking_time_is_sqrt_kd_over_ki() -> None:
    assert PidChannel.from_params(X, 0.01).tracking_time_s == pytest.approx(math.sqrt(X.kd / X.ki))
    assert PidChannel(kp=2.0, ki=1.0, kd=0.0, dt_s=0.01).tracking_time_s == pytest.approx(1.0)


def test_refused_output_keeps_the_integral_bounded_and_releases() -> None:
    ch = PidChannel.from_params(X, 0.01)
    naive = PidChannel.from_params(X, 0.01)
    for _ in range(20000):
        ch.step(1.0, 0.0, 0.0, -0.01, 0.01)
        naive.commit(naive.command(1.0, 0.0))
    assert abs(ch.state[0]) < 10.0 and naive.state[0] == pytest.approx(200.0)
    ticks = 1
    while ch.step(-0.05, 0.0, 0.0, -0.01, 0.01) >= 0.01 and ticks < 1000:
        ticks += 1
    assert ticks < 5


def test_engage_is_bumpless() -> None:
    ch = PidChannel.from_params(X, 0.01)
    ch.engage(0.05, 0.3, -0.1)
    assert ch.command(0.3, -0.1) == pytest.approx(0.05, abs=1e-15)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_inputs_raise(bad: float) -> None:
    ch = PidChannel.from_params(X, 0.01)
    with pytest.raises(ControlInputError):
        ch.command(bad, 0.0)
    with pytest.raises(ControlInputError):
        ch.command(0.0, 0.0, bad)
    ch.command(0.0, 0.0)
    with pytest.raises(ControlInputError):
        ch.commit(bad)
    assert ch.state == (0.0,)
