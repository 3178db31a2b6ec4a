"""Closed-loop error dynamics of the discrete UDE block against eq 42 (and eq 44's final value).

Plant: the channel model itself, a double integrator ``y_ddot = u/b + D(t)`` with the block's
own ``b`` (so the only mismatch is D), r = 0, integrated exactly over each zero-order-held
control period. Reference: eq 42, ``E(s) = (G - 1)/(s^2 + (lambda + k) s + lambda k) D(s)``,
computed with ``scipy.signal.lsim``.

Stated tolerance: at the attitude-loop rate (500 Hz) the discrete error stays within 2 % of the
continuous error's peak; the difference is the zero-order hold's half-period delay, so it halves
when the period halves (checked).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from flightstack.control.ude import FilterTF, UdeChannel, first_order_filter, internal_model_filter

B = 0.0067  # any b: the plant uses the same one


def _disturbance_increments(kind: str, amp: float, w: float, t: float, h: float) -> tuple[float, float]:
    """Exact (int D, double int D) over [t, t+h] for a step or ``amp sin(w t)``."""
    if kind == "step":
        return amp * h, 0.5 * amp * h * h
    c0 = math.cos(w * t)
    i1 = amp * (c0 - math.cos(w * (t + h))) / w
    i2 = amp * (h * c0 / w - (math.sin(w * (t + h)) - math.sin(w * t)) / (w * w))
    return i1, i2


def _discrete_loop(
    lam: float, k: float, tf: FilterTF, dt: float, kind: str, amp: float, w: float, t_end: float
):
    ch = UdeChannel(lambda_per_s=lam, k_per_s=k, b=B, filter_tf=tf, dt_s=dt)
    y = v = 0.0
    n = int(round(t_end / dt))
    e = np.empty(n)
    for i in range(n):
        t = i * dt
        e[i] = -y
        acc = ch.step(-y, -v) / B
        i1, i2 = _disturbance_increments(kind, amp, w, t, dt)
        y += v * dt + 0.5 * acc * dt * dt + i2
        v += acc * dt + i1
    return np.arange(n) * dt, e


def _eq42(lam: float, k: float, tf: FilterTF, kind: str, amp: float, w: float, t: np.ndarray) -> np.ndarray:
    num, den = np.array(tf.num), np.array(tf.den)
    tt = np.linspace(0.0, t[-1], 8 * t.size + 1)
    d = np.full_like(tt, amp) if kind == "step" else amp * np.sin(w * tt)
    _, e, _ = signal.lsim((np.polysub(num, den), np.polymul(den, [1.0, lam + k, lam * k])), d, tt)
    return np.interp(t, tt, e)


CASES = {
    "first_order_step": (1.0, 10.0, first_order_filter(0.016), "step", 1.0, 0.0, 3.0),
    "first_order_sine": (1.0, 10.0, first_order_filter(0.016), "sine", 1.0, 2 * math.pi, 5.0),
    "internal_model_step": (2.0, 5.0, internal_model_filter(0.05, math.pi, 1.0), "step", 1.0, 0.0, 10.0),
    "internal_model_sine": (2.0, 5.0, internal_model_filter(0.05, math.pi, 1.0), "sine", 1.0, math.pi, 10.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_discrete_closed_loop_matches_eq42(case: str) -> None:
    lam, k, tf, kind, amp, w, t_end = CASES[case]
    # given the block at 500 Hz on the double integrator with D(t)
    t, e_disc = _discrete_loop(lam, k, tf, 0.002, kind, amp, w, t_end)
    # when compared with eq 42's continuous response
    e_cont = _eq42(lam, k, tf, kind, amp, w, t)
    peak = float(np.max(np.abs(e_cont)))
    err_2ms = float(np.max(np.abs(e_disc - e_cont))) / peak
    # then within 2 % of the peak, and first-order convergent in dt (ZOH half-period delay)
    assert err_2ms < 0.02
    t1, e_half = _discrete_loop(lam, k, tf, 0.001, kind, amp, w, t_end)
    err_1ms = float(np.max(np.abs(e_half - _eq42(lam, k, tf, kind, amp, w, t1)))) / peak
    assert 1.6 < err_2ms / err_1ms < 2.4


def _steady_amplitude(t: np.ndarray, e: np.ndarray, w: float, t0: float) -> float:
    sel = t >= t0
    basis = np.column_stack([np.ones(sel.sum()), np.sin(w * t[sel]), np.cos(w * t[sel])])
    coef, *_ = np.linalg.lstsq(basis, e[sel], rcond=None)
    return float(math.hypot(coef[1], coef[2]))


def test_internal_model_filter_drives_a_sinusoidal_disturbance_error_to_zero() -> None:
    # given a 0.5 Hz sinusoidal lumped disturbance, at the attitude rate
    lam, k, w = 2.0, 5.0, math.pi
    t, e_fo = _discrete_loop(lam, k, first_order_filter(0.05), 0.002, "sine", 1.0, w, 20.0)
    _, e_im = _discrete_loop(lam, k, internal_model_filter(0.05, w, 1.0), 0.002, "sine", 1.0, w, 20.0)
    # when the transients have decayed
    a_fo = _steady_amplitude(t, e_fo, w, 12.0)
    a_im = _steady_amplitude(t, e_im, w, 12.0)
    # then the first-order filter leaves eq 42's |(G - 1)/(...)| at jw, the internal model ~0
    tf = first_order_filter(0.05)
    s = 1j * w
    g = complex(np.polyval(tf.num, s) / np.polyval(tf.den, s))
    want: float = abs((g - 1.0) / (s * s + (lam + k) * s + lam * k))
    assert a_fo == pytest.approx(want, rel=0.02)
    assert a_fo > 1e-3
    assert a_im < 1e-4 * a_fo


def test_case5_internal_model_at_the_position_rate_rejects_the_0p1_hz_disturbance() -> None:
    # given Case V's x channel (k 0.09, lambda 0.7, T 0.0118, w 0.2 pi, Q 1) at 100 Hz
    lam, k, w = 0.7, 0.09, 0.2 * math.pi
    t, e_fo = _discrete_loop(lam, k, first_order_filter(0.0118), 0.01, "sine", 1.0, w, 150.0)
    _, e_im = _discrete_loop(lam, k, internal_model_filter(0.0118, w, 1.0), 0.01, "sine", 1.0, w, 150.0)
    # then after the slow pole (-k = -0.09 1/s) has decayed the internal model leaves ~nothing
    a_fo = _steady_amplitude(t, e_fo, w, 100.0)
    a_im = _steady_amplitude(t, e_im, w, 100.0)
    assert a_im < 1e-3 * a_fo
