"""The online hover-thrust estimate that maps newtons to PX4's normalised thrust."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.px4_backend import HoverThrustEstimator
from flightstack.core.errors import ConfigError

G = 9.80665


def fly(
    est: HoverThrustEstimator,
    true_hover: float,
    seconds: float,
    rng: np.random.Generator,
    *,
    in_air: bool = True,
    t0: float = 0.0,
    lag_s: float = 0.03,
) -> float:
    """A vehicle whose thrust follows the command with a lag; the accelerometer measures it."""
    dt = 0.01
    thrust = true_hover
    t = t0
    for _ in range(int(seconds / dt)):
        t += dt
        # the controller wobbles the command around hover (climbs, sinks, turns)
        cmd = true_hover * (1.0 + 0.3 * math.sin(2.0 * math.pi * 0.7 * t)) + rng.normal(0.0, 0.01)
        thrust += dt / lag_s * (cmd - thrust) if lag_s > 0 else cmd - thrust
        acc_z = -G * thrust / true_hover + rng.normal(0.0, 0.3)  # specific force, FRD
        est.update(t, cmd, acc_z, in_air)
    return t


def test_converges_to_the_true_hover_thrust_from_a_wrong_prior() -> None:
    # given the PX4 parameter says 0.28 but the vehicle (heavier, weaker rotors) needs 0.337
    rng = np.random.default_rng(1)
    est = HoverThrustEstimator(0.28)
    # when it flies 20 s
    fly(est, 0.337, 20.0, rng)
    # then the estimate is within 2 % of the truth
    assert est.value == pytest.approx(0.337, rel=0.02)
    assert est.samples > 1000


def test_ground_samples_do_not_move_it() -> None:
    rng = np.random.default_rng(2)
    est = HoverThrustEstimator(0.3)
    fly(est, 0.5, 10.0, rng, in_air=False)
    assert est.value == 0.3 and est.samples == 0


def test_idle_and_free_fall_are_ignored() -> None:
    idle = HoverThrustEstimator(0.3)
    falling = HoverThrustEstimator(0.3)
    for k in range(500):
        idle.update(0.01 * k, 0.0, -G, True)  # idle command while "in air" (e.g. a bad landed flag)
        falling.update(0.01 * k, 0.3, -0.5, True)  # thrust commanded, but almost no specific force
    assert idle.value == 0.3 and falling.value == 0.3


def test_estimate_is_bounded_around_the_prior() -> None:
    rng = np.random.default_rng(3)
    est = HoverThrustEstimator(0.3, bound_frac=0.5)
    fly(est, 0.9, 30.0, rng)
    assert est.value == pytest.approx(0.45)


def test_non_finite_input_restarts_the_filters_without_poisoning() -> None:
    rng = np.random.default_rng(4)
    est = HoverThrustEstimator(0.3)
    t = fly(est, 0.35, 10.0, rng)
    v = est.value
    est.update(t + 0.01, math.nan, -G, True)
    est.update(t + 0.02, 0.35, math.inf, True)
    assert est.value == v and math.isfinite(est.value)


@pytest.mark.parametrize("prior", [0.0, 0.01, 0.99, math.nan])
def test_implausible_prior_is_a_config_error(prior: float) -> None:
    with pytest.raises(ConfigError):
        HoverThrustEstimator(prior)
