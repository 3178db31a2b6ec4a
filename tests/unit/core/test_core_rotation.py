"""flightstack.core.rotation: exact angle wrapping and the Euler/quaternion set."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightstack.core.rotation import (
    PI,
    TWO_PI,
    euler_to_quat,
    quat_to_dcm,
    quat_to_euler,
    unit_quat,
    wrap_pi,
    wrap_pi_array,
    wrap_pi_upper,
)

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)
in_range = st.floats(min_value=-PI, max_value=PI, exclude_max=True)


# ------------------------------------------------------------------------------------- wrap_pi


@given(in_range)
def test_wrap_pi_returns_in_range_angles_unchanged_bit_for_bit(a: float) -> None:
    assert wrap_pi(a) == a and math.copysign(1.0, wrap_pi(a)) == math.copysign(1.0, a)


def _whole_turns(a: float, r: float) -> Fraction:
    """(a - r) / TWO_PI in exact rational arithmetic."""
    return (Fraction(a) - Fraction(r)) / Fraction(TWO_PI)


@given(finite)
def test_wrap_pi_lands_in_half_open_range_exactly_whole_turns_away(a: float) -> None:
    r = wrap_pi(a)
    assert -PI <= r < PI
    assert _whole_turns(a, r).denominator == 1  # no rounding anywhere: a - n * TWO_PI exactly


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (-PI, -PI),  # the lower end is in range
        (PI, -PI),  # the upper end is not
        (TWO_PI, 0.0),
        (-TWO_PI, 0.0),
        (3.0 * PI, -PI),  # 3 * PI is exactly PI + TWO_PI in binary
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
        (1e-300, 1e-300),  # tiny angles keep every bit (the modulo form returns 0.0 here)
        (-5e-324, -5e-324),
        (math.nextafter(PI, 0.0), math.nextafter(PI, 0.0)),
        (math.nextafter(-PI, -4.0), math.nextafter(-PI, -4.0) + TWO_PI),
    ],
)
def test_wrap_pi_edge_values(a: float, expected: float) -> None:
    assert wrap_pi(a) == expected


def test_wrap_pi_small_angles_exact_where_the_modulo_form_rounds() -> None:
    a = 1e-3 + 1e-17  # below the spacing of floats near pi
    assert wrap_pi(a) == a
    assert (a + math.pi) % TWO_PI - math.pi != a  # the form it replaces loses those bits


def test_wrap_pi_never_returns_pi_just_below_minus_pi() -> None:
    a = -PI - 1e-17  # rounds to -PI: in range
    assert wrap_pi(a) == -PI
    b = math.nextafter(-PI, -4.0)
    assert (b + math.pi) % TWO_PI - math.pi == PI  # the modulo form returns the excluded end
    assert wrap_pi(b) < PI


def test_wrap_pi_large_multiples_exact() -> None:
    for k in (1, 7, 1000, 123456789, 10**15):
        a = k * TWO_PI + 0.25  # rounds for large k; the wrap of that float is exact
        r = wrap_pi(a)
        assert -PI <= r < PI
        n = _whole_turns(a, r)
        assert n.denominator == 1 and abs(int(n) - k) <= 1


@pytest.mark.parametrize("a", [math.nan, math.inf, -math.inf])
def test_wrap_pi_nan_and_inf_give_nan(a: float) -> None:
    assert math.isnan(wrap_pi(a)) and math.isnan(wrap_pi_upper(a))


def test_estimator_single_step_form_agrees_in_its_domain() -> None:
    """The estimator's former single-step wrap (subtract or add one turn) on (-3 pi, 3 pi)."""

    def single_step(a: float) -> float:
        return a - TWO_PI if a > PI else a + TWO_PI if a < -PI else a

    for a in np.linspace(-3.0 * PI + 1e-9, 3.0 * PI - 1e-9, 4001):
        a = float(a)
        if a != PI:  # the single step kept +pi, the canonical form maps it to -pi
            assert wrap_pi(a) == single_step(a)


# ------------------------------------------------------------------------------- wrap_pi_upper


@given(finite)
def test_wrap_pi_upper_range_and_agreement(a: float) -> None:
    r = wrap_pi_upper(a)
    assert -PI < r <= PI
    assert r == wrap_pi(a) or (r == PI and wrap_pi(a) == -PI)


def test_wrap_pi_upper_edges() -> None:
    assert wrap_pi_upper(PI) == PI
    assert wrap_pi_upper(-PI) == PI
    assert wrap_pi_upper(0.0) == 0.0
    assert wrap_pi_upper(1e-300) == 1e-300


# ------------------------------------------------------------------------------- wrap_pi_array


def test_wrap_pi_array_matches_scalar_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    a = np.concatenate(
        [
            rng.uniform(-1e6, 1e6, 2000),
            rng.uniform(-4.0, 4.0, 2000),
            np.array([0.0, -0.0, PI, -PI, TWO_PI, 3 * PI, 1e-300, math.nan, math.inf, -math.inf]),
            np.array([math.nextafter(PI, 0.0), math.nextafter(-PI, -4.0)]),
        ]
    )
    got = wrap_pi_array(a)
    want = np.array([wrap_pi(float(v)) for v in a])
    assert got.dtype == np.float64
    assert np.array_equal(got, want, equal_nan=True)


# --------------------------------------------------------------------------- Euler / quaternion

angle = st.floats(min_value=-PI, max_value=PI, exclude_max=True)
pitch_s = st.floats(min_value=-1.5, max_value=1.5)


@given(angle, pitch_s, angle)
def test_euler_quat_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = euler_to_quat(roll, pitch, yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    r, p, y = quat_to_euler(*q)
    assert abs(wrap_pi(r - roll)) < 1e-9 and abs(p - pitch) < 1e-9 and abs(wrap_pi(y - yaw)) < 1e-9


@given(angle, pitch_s, angle)
def test_dcm_is_the_zyx_product(roll: float, pitch: float, yaw: float) -> None:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    want = rz @ ry @ rx
    got = np.array(quat_to_dcm(*euler_to_quat(roll, pitch, yaw))).reshape(3, 3)
    assert np.allclose(got, want, atol=1e-12)


def test_quat_to_euler_pole_and_nan() -> None:
    s = math.sqrt(0.5) * (1.0 + 1e-15)  # a rounding step off unit length at pitch +90 deg
    assert quat_to_euler(s, 0.0, s, 0.0)[1] == pytest.approx(math.pi / 2, abs=1e-7)
    assert quat_to_euler(s, 0.0, -s, 0.0)[1] == pytest.approx(-math.pi / 2, abs=1e-7)
    assert all(math.isnan(v) for v in quat_to_euler(math.nan, 0.0, 0.0, 0.0))
    assert quat_to_euler(1.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_unit_quat_normalises_and_rejects_zero_or_non_finite() -> None:
    w, x, y, z = unit_quat(2.0, 0.0, 0.0, 0.0)
    assert (w, x, y, z) == (1.0, 0.0, 0.0, 0.0)
    assert math.isclose(sum(c * c for c in unit_quat(1.0, 2.0, 3.0, 4.0)), 1.0, rel_tol=1e-15)
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 0.0), (math.inf, 0.0, 0.0, 0.0)):
        with pytest.raises(ValueError, match="quaternion"):
            unit_quat(*bad)
