"""Mixer: inverse of eq 2, rotor numbering, saturation priorities, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.mixer import Mixer
from flightstack.control.params import NOMINAL_HUMMINGBIRD
from flightstack.core.errors import ControlInputError

V = NOMINAL_HUMMINGBIRD
MIX = Mixer(V)
HOVER_N = V.mass_kg * V.g


def test_hover_is_four_equal_rotors() -> None:
    w = MIX.mix(HOVER_N, 0.0, 0.0, 0.0)
    assert w == pytest.approx((math.sqrt(HOVER_N / (4 * V.thrust_coeff_n_s2)),) * 4)
    assert w[0] == pytest.approx(440.0, abs=1.0)  # 453 rad/s at RotorS' 0.716 kg, 440 at 0.675 kg


def test_rotor_numbering_follows_eq2() -> None:
    w = MIX.mix(HOVER_N, 0.0, 0.05, 0.0)  # nose up: front (1) faster than rear (3)
    assert w[0] > w[2] and w[1] == pytest.approx(w[3])
    w = MIX.mix(HOVER_N, 0.05, 0.0, 0.0)  # right side down: left (4) faster than right (2)
    assert w[3] > w[1] and w[0] == pytest.approx(w[2])
    w = MIX.mix(HOVER_N, 0.0, 0.0, 0.01)  # yaw right: counter-clockwise rotors 2, 4 faster
    assert w[1] > w[0] and w[3] > w[2] and w[1] == pytest.approx(w[3])


def test_round_trip_without_saturation() -> None:
    # given random demands well inside the rotor range (from 4 N: every rotor stays above the
    # 1100 rpm idle floor, 0.11 N, with the largest roll and yaw demands)
    rng = np.random.default_rng(2)
    for f, tr, tp, ty in zip(
        rng.uniform(4.0, 15.0, 500),
        rng.uniform(-0.15, 0.15, 500),
        rng.uniform(-0.15, 0.15, 500),
        rng.uniform(-0.02, 0.02, 500),
        strict=True,
    ):
        # when mixed and put back through eq 2
        out = MIX.mix_full(float(f), float(tr), float(tp), float(ty))
        # then the demand comes back exactly and nothing saturated
        assert not out.saturated
        assert (out.thrust_n, out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm) == pytest.approx(
            (f, tr, tp, ty), rel=1e-9, abs=1e-12
        )


def test_yaw_is_given_up_first() -> None:
    # given a yaw demand far beyond what hover thrust leaves, with some roll and pitch
    out = MIX.mix_full(HOVER_N, 0.1, -0.08, 0.5)
    # then thrust, roll and pitch are exact and yaw gets what is left (a rotor at its limit)
    assert out.saturated
    assert (out.thrust_n, out.tau_roll_nm, out.tau_pitch_nm) == pytest.approx((HOVER_N, 0.1, -0.08), rel=1e-9)
    assert 0.0 < out.tau_yaw_nm < 0.5
    assert min(out.rotor_speed_rad_s) == pytest.approx(V.rotor_speed_min_rad_s, abs=1e-6)


def test_thrust_gives_way_to_roll_and_pitch_at_full_throttle() -> None:
    # given full collective plus a large roll demand
    out = MIX.mix_full(23.5, 0.4, 0.0, 0.05)
    # then roll is exact, thrust is reduced until it fits, yaw goes
    assert out.saturated
    assert out.tau_roll_nm == pytest.approx(0.4, rel=1e-9)
    assert out.thrust_n < 23.5
    assert max(out.rotor_speed_rad_s) == pytest.approx(V.rotor_speed_max_rad_s)
    assert abs(out.tau_yaw_nm) < 1e-9


def test_thrust_is_raised_to_fit_roll_at_idle() -> None:
    out = MIX.mix_full(0.2, 0.2, 0.0, 0.0)
    assert out.tau_roll_nm == pytest.approx(0.2, rel=1e-9)
    assert out.thrust_n > 0.2 and out.saturated


def test_roll_and_pitch_beyond_the_range_keep_their_ratio() -> None:
    out = MIX.mix_full(HOVER_N, 3.0, 1.5, 0.2)
    assert out.saturated
    assert out.tau_roll_nm / out.tau_pitch_nm == pytest.approx(2.0, rel=1e-9)
    assert out.tau_yaw_nm == pytest.approx(0.0, abs=1e-9)
    w = out.rotor_speed_rad_s
    assert max(w) == pytest.approx(V.rotor_speed_max_rad_s)
    assert min(w) == pytest.approx(V.rotor_speed_min_rad_s, abs=1e-6)  # the idle floor


@pytest.mark.parametrize("slot", range(4))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises(slot: int, bad: float) -> None:
    args = [HOVER_N, 0.0, 0.0, 0.0]
    args[slot] = bad
    with pytest.raises(ControlInputError, match="not finite"):
        MIX.mix(*args)
