"""Full feed-forward (issue 18 item 2): reference jerk into the attitude loop's reference rates."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.control.cascade import Cascade, attitude_rate_ff_step
from flightstack.control.params import NOMINAL_HUMMINGBIRD as V
from flightstack.control.params import get_params, params_from_values
from flightstack.control.position import JERK_ABS_MAX_M_S3, PositionController
from flightstack.core.types import Reference, StateEstimate
from flightstack.tune import space
from tests.unit.control.control_quad_model import fly

DT = 0.01
G = V.g


def _est(**kw: float) -> StateEstimate:
    base = dict(
        timestamp_s=0.0, x_m=0.0, y_m=0.0, z_m=-0.7, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
        roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0, rate_x_rad_s=0.0, rate_y_rad_s=0.0, rate_z_rad_s=0.0,
    )  # fmt: skip
    base.update(kw)
    return StateEstimate(**base)  # type: ignore[arg-type]


def _circle(t: float, r: float = 0.8, period_s: float = 4.0) -> Reference:
    w = 2 * math.pi / period_s
    c, s = math.cos(w * t), math.sin(w * t)
    return Reference(
        x_m=r * c, y_m=r * s, z_m=-0.7, vx_m_s=-r * w * s, vy_m_s=r * w * c,
        ax_m_s2=-r * w * w * c, ay_m_s2=-r * w * w * s,
    )  # fmt: skip


def test_full_rates_are_the_derivative_of_the_tilt_feedforward() -> None:
    """On the reference (zero error) the angle references are the feed-forward alone, and the
    rate references equal their time derivative (central difference of the angle outputs)."""
    p = dataclasses.replace(get_params("paper"), feedforward="full")
    pc = PositionController(p, V, DT)
    outs = []
    for i in range(200):
        t = i * DT
        ref = _circle(t)
        # the estimate sits on the reference: the channels see zero error
        est = _est(x_m=ref.x_m, y_m=ref.y_m, vx_m_s=ref.vx_m_s, vy_m_s=ref.vy_m_s)
        outs.append(pc.step(ref, est))
    roll = np.array([o.roll_ref_rad for o in outs])
    pitch = np.array([o.pitch_ref_rad for o in outs])
    r_rate = np.array([o.roll_rate_ref_rad_s for o in outs])
    p_rate = np.array([o.pitch_rate_ref_rad_s for o in outs])
    assert r_rate[0] == p_rate[0] == 0.0  # no previous acceleration: no jerk yet
    # the backward difference of a_ref is the derivative half a tick back
    d_roll = (roll[20:-1] - roll[19:-2]) / DT
    d_pitch = (pitch[20:-1] - pitch[19:-2]) / DT
    assert np.max(np.abs(r_rate[20:-1] - d_roll)) < 1e-3 * np.max(np.abs(d_roll)) + 1e-9
    assert np.max(np.abs(p_rate[20:-1] - d_pitch)) < 1e-3 * np.max(np.abs(d_pitch)) + 1e-9
    assert np.max(np.abs(r_rate)) > 0.2  # a 4 s circle of 0.8 m: about 0.2 rad of tilt at 1.6 rad/s


def test_physical_and_full_give_the_same_angles_and_paper_no_rates() -> None:
    base = get_params("paper")
    outs = {}
    for ff in ("paper", "physical", "full"):
        pc = PositionController(dataclasses.replace(base, feedforward=ff), V, DT)
        o = None
        for i in range(50):
            o = pc.step(_circle(i * DT), _est(x_m=0.1 * i * DT))
        outs[ff] = o
    assert outs["full"][:8] == outs["physical"][:8]
    assert outs["paper"].roll_rate_ref_rad_s == outs["physical"].pitch_rate_ref_rad_s == 0.0
    assert outs["full"].roll_rate_ref_rad_s != 0.0


def test_an_acceleration_step_is_limited_and_reset_forgets_the_last_acceleration() -> None:
    pc = PositionController(dataclasses.replace(get_params("paper"), feedforward="full"), V, DT)
    pc.step(Reference(x_m=0.0, y_m=0.0, z_m=-0.7), _est())
    out = pc.step(Reference(x_m=0.0, y_m=0.0, z_m=-0.7, ax_m_s2=3.0), _est())
    k = V.mass_kg * G / out.thrust_n
    assert out.pitch_rate_ref_rad_s == pytest.approx(-k * JERK_ABS_MAX_M_S3 / G, rel=1e-9)
    pc.reset()
    out = pc.step(Reference(x_m=0.0, y_m=0.0, z_m=-0.7, ax_m_s2=3.0), _est())
    assert out.pitch_rate_ref_rad_s == 0.0


def test_rate_feedforward_step_is_the_step_with_the_rate_error() -> None:
    p = get_params("paper")
    a = Cascade(p, V, DT, 0.002).attitude
    b = Cascade(p, V, DT, 0.002).attitude
    for i in range(30):
        oa = attitude_rate_ff_step(a, (0.1, -0.05, 0.2), (0.3, -0.2, 0.1), 0.05, 0.0, 0.1, 0.1 * i, 0.0, 0.0)
        ob = b.step(0.1, -0.05, 0.2, 0.05, 0.0, 0.1, 0.1 * i - 0.3, 0.2, -0.1)
        assert oa == ob


def test_cascade_passes_rate_refs_only_with_full_and_zero_ref_derivative() -> None:
    p = get_params("paper")
    for ff, deriv, used in (("full", "zero", True), ("full", "filtered", False), ("physical", "zero", False)):
        c = Cascade(dataclasses.replace(p, feedforward=ff, attitude_ref_derivative=deriv), V, DT, 0.002)
        c.position_step(_circle(0.0), _est())
        c.position_step(_circle(DT), _est())
        assert (c.rate_feedforward != (0.0, 0.0, 0.0)) is used, (ff, deriv)


def test_full_feedforward_tracks_a_fast_circle_better_than_physical() -> None:
    """Model-level closed loop (20 ms rotor lag, 100/500 Hz loops): on a 4 s circle of 0.8 m
    (1.26 m/s) the jerk feed-forward removes most of the lag the attitude loop leaves."""
    vals = space.values_of(space.start_vector())
    rms = {}
    for ff in ("physical", "full"):
        p = params_from_values({**vals, "feedforward": ff})
        f = fly(p, 12.0, reference=_circle, z0_m=-0.7)
        sel = f.t_s >= 6.0
        rms[ff] = float(np.sqrt(np.mean(f.x_m[sel] ** 2 + f.y_m[sel] ** 2)))
    assert rms["full"] < 0.6 * rms["physical"], rms
