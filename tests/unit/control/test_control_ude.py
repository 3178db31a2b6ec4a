"""UdeChannel: filters, discretisation, equivalence with eq 46/47, engage, anti-windup, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.params import get_params
from flightstack.control.ude import (
    FilterTF,
    UdeChannel,
    UdeDesign,
    first_order_filter,
    internal_model_filter,
)
from flightstack.core.errors import ConfigError, ControlInputError

PAPER = get_params("paper")
CASE5 = get_params("paper_case5")


def _g(tf: FilterTF, s: complex) -> complex:
    return complex(np.polyval(tf.num, s) / np.polyval(tf.den, s))


# ----------------------------------------------------------------------------- filters


def test_first_order_filter_is_eq45() -> None:
    tf = first_order_filter(0.016)
    assert tf.num == (1.0,) and tf.den == (0.016, 1.0)
    assert _g(tf, 1j * 10.0) == pytest.approx(1.0 / (0.016j * 10.0 + 1.0))


def test_internal_model_filter_matches_eq49_and_passes_its_frequency_exactly() -> None:
    # given eq 49 with Case V's numbers
    t, w, q = 0.0118, 0.2 * math.pi, 1.0
    tf = internal_model_filter(t, w, q)
    # then G equals 1 - s/(s+1/T) (s^2+w^2)/(s^2+w/Q s+w^2) at arbitrary points, G(0) = G(jw) = 1
    for s in (0.3 + 0.1j, 2j, -0.5 + 4j, 50j):
        expected = 1.0 - s / (s + 1.0 / t) * (s * s + w * w) / (s * s + w / q * s + w * w)
        assert _g(tf, s) == pytest.approx(expected, rel=1e-12)
    assert _g(tf, 0.0) == pytest.approx(1.0, abs=1e-12)
    assert _g(tf, 1j * w) == pytest.approx(1.0, abs=1e-12)
    assert tf.prewarp_rad_s == w


@pytest.mark.parametrize(
    ("tf", "match"),
    [
        (FilterTF(num=(1.0, 1.0), den=(1.0, 1.0)), "strictly proper"),
        (FilterTF(num=(1.0,), den=(-0.1, 1.0)), "stable"),
        (FilterTF(num=(0.5,), den=(0.1, 1.0)), "G\\(0\\) must be 1"),
        (FilterTF(num=(1.0,), den=(0.1, 1.0), prewarp_rad_s=1000.0), "pre-warp"),
    ],
)
def test_design_rejects_filters_the_ude_cannot_use(tf: FilterTF, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        UdeDesign.build(1.0, 1.0, tf, 0.01)


def test_filter_constructors_reject_non_positive_values() -> None:
    with pytest.raises(ConfigError, match="T_s"):
        first_order_filter(0.0)
    with pytest.raises(ConfigError, match="omega_rad_s"):
        internal_model_filter(0.01, -1.0, 1.0)


# ----------------------------------------------------------------------------- discretisation


def _tustin_s(z: complex, dt: float, prewarp: float | None) -> complex:
    c = 2.0 / dt if prewarp is None else prewarp / math.tan(0.5 * prewarp * dt)
    return c * (z - 1.0) / (z + 1.0)


@pytest.mark.parametrize(
    ("lam", "k", "tf", "dt"),
    [
        (1.0, 10.0, first_order_filter(0.016), 0.002),
        (1.0, 1.0, first_order_filter(0.013), 0.01),
        (0.7, 0.09, internal_model_filter(0.0118, 0.2 * math.pi, 1.0), 0.01),
        (2.0, 5.0, internal_model_filter(0.05, 3.0, 2.0), 0.002),
    ],
)
def test_discrete_block_is_the_tustin_image_of_the_continuous_law(
    lam: float, k: float, tf: FilterTF, dt: float
) -> None:
    # given the block's two inputs e and eps and the continuous law u_d = H1 [eps + k (lam/s + 1) e]
    d = UdeDesign.build(lam, k, tf, dt)
    ad, cd = np.array(d.ad), np.array(d.cd)
    bd = np.column_stack([d.bd_e, d.bd_eps])
    dd = np.array([d.dd_e, d.dd_eps])
    num, den = np.array(tf.num), np.array(tf.den)
    for f_hz in (0.013, 0.07, 0.9, 7.0, 0.4 / dt):  # (not at an internal-model pole)
        z = complex(np.exp(1j * 2 * math.pi * f_hz * dt))
        s = _tustin_s(z, dt, tf.prewarp_rad_s)
        g = np.polyval(num, s) / np.polyval(den, s)
        h1 = s * g / (1.0 - g)
        cont = np.array([h1 * k * (lam / s + 1.0), h1])
        # when evaluated at z
        disc = cd @ np.linalg.solve(z * np.eye(d.n) - ad, bd) + dd
        # then equal to the continuous law at the Tustin-mapped s
        np.testing.assert_allclose(disc, cont, rtol=1e-7)


def test_internal_model_poles_sit_exactly_at_the_disturbance_frequency() -> None:
    w, dt = 0.2 * math.pi, 0.01
    d = UdeDesign.build(0.7, 0.09, internal_model_filter(0.0118, w, 1.0), dt)
    eig = np.linalg.eigvals(np.array(d.ad))
    osc = eig[np.abs(eig.imag) > 1e-9]
    np.testing.assert_allclose(np.abs(osc), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.angle(osc)), w * dt, rtol=1e-9)


def test_saturated_mode_has_the_filter_poles() -> None:
    # given eq 49: with the output held at a limit the state must obey G's (stable) poles
    tf = internal_model_filter(0.0118, 0.2 * math.pi, 1.0)
    dt = 0.01
    d = UdeDesign.build(0.7, 0.09, tf, dt)
    dtw = 2 * math.tan(0.5 * tf.prewarp_rad_s * dt) / tf.prewarp_rad_s  # type: ignore[operator]
    p = np.roots(tf.den)
    want = np.sort_complex((1 + 0.5 * dtw * p) / (1 - 0.5 * dtw * p))
    np.testing.assert_allclose(np.sort_complex(np.array(d.saturated_poles)), want, atol=1e-9)
    assert np.all(np.abs(d.saturated_poles) < 1.0)


# ----------------------------------------------------------------------------- equivalence


class ClosedFormPid:
    """Eq 46/47 as printed: b {[lk + (l+k)/T] e + (lk/T) int(e) + (l + k + 1/T) e_dot + r_ddot},
    with the trapezoidal integral Tustin gives (I[-1] = 0, e[-1] = 0)."""

    def __init__(self, lam: float, k: float, t: float, b: float, dt: float) -> None:
        self.kp = lam * k + (lam + k) / t
        self.ki = lam * k / t
        self.kd = lam + k + 1.0 / t
        self.b, self.dt = b, dt
        self.i = 0.0
        self.e_prev = 0.0

    def step(self, e: float, e_dot: float, r_ddot: float) -> float:
        self.i += 0.5 * self.dt * (e + self.e_prev)
        self.e_prev = e
        return self.b * (self.kp * e + self.ki * self.i + self.kd * e_dot + r_ddot)


@pytest.mark.parametrize(
    ("axis", "dt"), [("roll", 0.002), ("yaw", 0.002), ("x", 0.01), ("z", 0.01), ("z", 0.002)]
)
def test_first_order_ude_equals_closed_form_eq46_47_over_random_inputs(axis: str, dt: float) -> None:
    # given the paper's first-order channel and eq 46/47 written out as a PID, same initial state
    p = PAPER.axis(axis).ude
    ch = UdeChannel.from_params(p, dt)
    ref = ClosedFormPid(p.lambda_per_s, p.k_per_s, p.T_s, p.b, dt)
    rng = np.random.default_rng(46)
    worst = 0.0
    # when fed the same random errors, measured-rate errors and reference accelerations
    for e, ed, rdd in rng.normal(size=(5000, 3)):
        u_ude = ch.step(float(e), float(ed), float(rdd))
        u_pid = ref.step(float(e), float(ed), float(rdd))
        worst = max(worst, abs(u_ude - u_pid))
    # then equal to 1e-9
    assert worst < 1e-9


def test_gains_from_lambda_k_t_reproduce_the_notes_table() -> None:
    rows = {
        "roll": (697.5, 625.0, 73.5),
        "yaw": (560.0, 500.0, 61.0),
        "z": (45.4, 22.2, 24.2),
        "x": (154.8, 76.9, 78.9),
    }
    for axis, want in rows.items():
        p = PAPER.axis(axis).ude
        got = [g / p.b for g in p.pid_equivalent()]
        np.testing.assert_allclose(got, want, rtol=2e-3)


# ----------------------------------------------------------------------------- engage / reset


@pytest.mark.parametrize("params", [PAPER.roll.ude, CASE5.x.ude])
def test_engage_makes_the_next_output_equal_the_current_command(params) -> None:
    # given a channel mid-flight with arbitrary state and non-zero errors
    ch = UdeChannel.from_params(params, 0.01)
    rng = np.random.default_rng(3)
    for e, ed in rng.normal(size=(50, 2)):
        ch.step(float(e), float(ed))
    # when engaged at u_now with the current errors
    ch.engage(0.123, 0.4, -0.2, 0.05)
    # then the next command is exactly u_now
    assert ch.command(0.4, -0.2, 0.05) == pytest.approx(0.123, abs=1e-12)
    ch.commit(0.123)
    # and with the inputs held, the output moves on smoothly: the first increment after engage
    # is like the following ones (integral action only, no bump)
    outs = [0.123]
    for _ in range(4):
        outs.append(ch.step(0.4, -0.2, 0.05))
    d = np.diff(outs)
    assert np.all(np.abs(d) < 0.2 * 0.123)
    assert np.all(np.abs(d[0]) <= 1.5 * np.abs(d[1:]))
    assert np.all(np.abs(d[0]) >= np.abs(d[1:]) / 1.5)


def test_engage_none_starts_the_exact_ude_with_zero_estimate() -> None:
    # given the exact UDE of eq 20 started now: u_d(0) = 0, i.e. eq 46 minus (eps(0) + k e(0))/T
    p = PAPER.roll.ude
    e0, ed0 = 0.2, -0.3
    exact = UdeChannel.from_params(p, 0.002)
    closed = UdeChannel.from_params(p, 0.002)
    exact.engage(None, e0, ed0)
    u = exact.command(e0, ed0)
    assert exact.u_d == pytest.approx(0.0, abs=1e-12)
    assert u == pytest.approx(
        p.b * (p.lambda_per_s * ed0 + p.k_per_s * (p.lambda_per_s * e0 + ed0)), rel=1e-12
    )
    exact.commit(u)
    # then afterwards it differs from the zero-state closed form by a constant only
    u_c = closed.step(e0, ed0)
    offset = u - u_c
    eps0 = p.lambda_per_s * e0 + ed0
    # the constant is -(eps0 + k e0)/T (plus Tustin's half-sample of the integral at n = 0)
    want = -p.b * (eps0 + p.k_per_s * e0 + p.k_per_s * p.lambda_per_s * 0.001 * e0) / p.T_s
    assert offset == pytest.approx(want, rel=1e-9)
    rng = np.random.default_rng(20)
    for e, ed in rng.normal(size=(500, 2)):
        assert exact.step(float(e), float(ed)) - closed.step(float(e), float(ed)) == pytest.approx(
            offset, abs=1e-9
        )


def test_reset_returns_to_the_initial_behaviour() -> None:
    ch = UdeChannel.from_params(CASE5.x.ude, 0.01)
    fresh = UdeChannel.from_params(CASE5.x.ude, 0.01)
    for i in range(100):
        ch.step(math.sin(i), 0.1)
    ch.reset()
    assert ch.state == (0.0, 0.0, 0.0)
    for i in range(20):
        assert ch.step(0.01 * i, -0.02) == fresh.step(0.01 * i, -0.02)


# ----------------------------------------------------------------------------- anti-windup


@pytest.mark.parametrize("params", [PAPER.roll.ude, CASE5.x.ude, PAPER.z.ude])
def test_refused_output_keeps_every_state_bounded(params) -> None:
    # given a persistent error that asks for far more than the limit, and a sinusoid at the
    # internal model's frequency on top (the worst case for eq 49's undamped poles)
    dt = 0.01
    ch = UdeChannel.from_params(params, dt)
    naive = UdeChannel.from_params(params, dt)
    lim = 1e-3
    peak = 0.0
    for i in range(30000):
        e = 1.0 + 0.5 * math.sin(0.2 * math.pi * i * dt)
        # when the limit is applied and the channel is told
        u = ch.step(e, 0.0, 0.0, -lim, lim)
        assert -lim <= u <= lim
        peak = max(peak, max(abs(w) for w in ch.state))
        # (a channel that is not told what was applied winds up)
        naive.commit(naive.command(e, 0.0))
    # then the state stays bounded (and settled) while the naive one grows without bound
    assert peak < 1e3
    assert max(abs(w) for w in naive.state) > 10 * peak
    settled = ch.state
    for i in range(30000, 31000):
        ch.step(1.0 + 0.5 * math.sin(0.2 * math.pi * i * dt), 0.0, 0.0, -lim, lim)
    assert max(abs(a - b) for a, b in zip(ch.state, settled, strict=True)) < 0.1 * max(1.0, peak)


def test_anti_windup_releases_promptly_when_the_error_reverses() -> None:
    # given a roll channel held at its torque limit for 10 s
    p = PAPER.roll.ude
    ch = UdeChannel.from_params(p, 0.002)
    lim = 0.05
    for _ in range(5000):
        ch.step(0.5, 0.0, 0.0, -lim, lim)
    # when the error reverses, the output leaves the limit within a few ticks (no unwinding)
    ticks = 1
    while ch.step(-0.05, 0.0, 0.0, -lim, lim) >= lim and ticks < 200:
        ticks += 1
    assert ticks < 10


def test_report_achieved_equals_committing_that_value() -> None:
    a = UdeChannel.from_params(CASE5.x.ude, 0.01)
    b = UdeChannel.from_params(CASE5.x.ude, 0.01)
    for i in range(50):
        ua = a.command(0.3, 0.1 * i)
        a.commit(ua)
        a.report_achieved(0.5 * ua)
        ub = b.command(0.3, 0.1 * i)
        b.commit(0.5 * ub)
        assert ua == pytest.approx(ub, rel=1e-12, abs=1e-15)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300])
@pytest.mark.parametrize("slot", [0, 1, 2])
def test_non_finite_inputs_raise_and_leave_the_state_alone(bad: float, slot: int) -> None:
    ch = UdeChannel.from_params(CASE5.x.ude, 0.01)
    ch.step(0.1, 0.2)
    before = ch.state
    args = [0.1, 0.2, 0.0]
    args[slot] = bad
    with pytest.raises(ControlInputError):
        ch.command(*args)
    with pytest.raises(ControlInputError):
        ch.engage(0.0, *args)
    assert ch.state == before
    ch.command(0.1, 0.2)
    with pytest.raises(ControlInputError):
        ch.commit(bad)
    assert ch.state == before


def test_commit_without_command_is_a_usage_error() -> None:
    ch = UdeChannel.from_params(PAPER.x.ude, 0.01)
    with pytest.raises(RuntimeError, match="without a preceding command"):
        ch.commit(0.0)
