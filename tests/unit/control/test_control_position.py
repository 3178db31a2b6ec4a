"""PositionController: eq 47/48, heading rotation, limits, feed-forward, engage, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.control.position import PositionController
from flightstack.core.errors import ControlInputError
from flightstack.core.types import Reference, StateEstimate

V = NOMINAL_HUMMINGBIRD
MG = V.mass_kg * V.g
DT = 0.01
PAPER = get_params("paper")
HOVER_REF = Reference(x_m=0.0, y_m=0.0, z_m=-0.7)


def est(**kw: float) -> StateEstimate:
    base = dict(
        timestamp_s=0.0,
        x_m=0.0,
        y_m=0.0,
        z_m=-0.7,
        vx_m_s=0.0,
        vy_m_s=0.0,
        vz_m_s=0.0,
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=0.0,
        rate_x_rad_s=0.0,
        rate_y_rad_s=0.0,
        rate_z_rad_s=0.0,
    )
    base.update(kw)
    return StateEstimate(**base)  # type: ignore[arg-type]


def test_hover_with_zero_error_commands_mg_and_level() -> None:
    out = PositionController(PAPER, V, DT).step(HOVER_REF, est())
    assert (out.roll_ref_rad, out.pitch_ref_rad, out.yaw_ref_rad) == (0.0, 0.0, 0.0)
    assert out.thrust_n == pytest.approx(MG, rel=1e-15)
    assert (out.ude_x_m_s2, out.ude_y_m_s2, out.ude_z_m_s2) == (0.0, 0.0, 0.0)
    assert not out.saturated


def test_signs_follow_ned_and_eq_6_to_8() -> None:
    pc = PositionController(PAPER, V, DT)
    assert pc.step(Reference(x_m=0.5, y_m=0.0, z_m=-0.7), est()).pitch_ref_rad < 0.0  # nose down to go +x
    pc.reset()
    assert pc.step(Reference(x_m=0.0, y_m=0.5, z_m=-0.7), est()).roll_ref_rad > 0.0  # right down to go +y
    pc.reset()
    assert pc.step(HOVER_REF, est(z_m=-0.5)).thrust_n > MG  # below the reference: climb


def test_first_step_is_eq47_and_eq48_at_zero_heading() -> None:
    # given errors on x, y, z and a roll angle, first tick from zero state
    pc = PositionController(PAPER, V, DT)
    ref = Reference(x_m=0.3, y_m=-0.2, z_m=-0.8, vx_m_s=0.1, ax_m_s2=0.2, az_m_s2=0.1)
    e = est(x_m=0.1, vx_m_s=-0.05, vy_m_s=0.02, z_m=-0.75, vz_m_s=0.01, roll_rad=0.05)
    out = pc.step(ref, e)

    def braces(axis: str, err: float, err_dot: float, r_ddot: float) -> float:
        u = PAPER.axis(axis).ude
        kp, ki, kd = (g / u.b for g in u.pid_equivalent())
        return kp * err + ki * 0.5 * DT * err + kd * err_dot + r_ddot  # Tustin's first integral sample

    f = MG - PAPER.z.ude.b * braces("z", -0.05, -0.01, 0.1)
    ux = PAPER.x.ude.b * braces("x", 0.2, 0.15, 0.2)
    uy = PAPER.y.ude.b * braces("y", -0.2, -0.02, 0.0)
    assert out.thrust_n == pytest.approx(f, rel=1e-12)
    assert out.pitch_ref_rad == pytest.approx(-(MG / f) * ux / math.cos(0.05), rel=1e-12)
    assert out.roll_ref_rad == pytest.approx((MG / f) * uy, rel=1e-12)


@pytest.mark.parametrize("psi", [0.3, math.pi / 2, -2.0, math.pi - 1e-3])
def test_heading_rotates_the_horizontal_demand(psi: float) -> None:
    # given the same situation seen from a vehicle with heading psi, and from one at heading 0
    # whose world axes are the first one's heading axes
    c, s = math.cos(psi), math.sin(psi)
    rng = np.random.default_rng(5)
    a = PositionController(PAPER, V, DT)
    b = PositionController(PAPER, V, DT)
    for ex, ey, vx, vy in rng.normal(0.0, 0.2, size=(50, 4)):
        ref = Reference(x_m=float(ex), y_m=float(ey), z_m=-0.7, yaw_rad=psi)
        e_a = est(vx_m_s=float(vx), vy_m_s=float(vy), yaw_rad=psi)
        ref_b = Reference(x_m=c * ex + s * ey, y_m=-s * ex + c * ey, z_m=-0.7)
        e_b = est(vx_m_s=c * vx + s * vy, vy_m_s=-s * vx + c * vy)
        # when both step
        oa, ob = a.step(ref, e_a), b.step(ref_b, e_b)
        # then they command the same body-frame tilt
        assert oa.pitch_ref_rad == pytest.approx(ob.pitch_ref_rad, rel=1e-9, abs=1e-13)
        assert oa.roll_ref_rad == pytest.approx(ob.roll_ref_rad, rel=1e-9, abs=1e-13)
        assert oa.yaw_ref_rad == pytest.approx(psi)


def test_tilt_is_limited_to_a_disc_and_thrust_to_its_range() -> None:
    pc = PositionController(PAPER, V, DT)
    for _ in range(300):
        out = pc.step(Reference(x_m=50.0, y_m=-80.0, z_m=-60.0), est())
        assert math.hypot(out.roll_ref_rad, out.pitch_ref_rad) <= PAPER.max_tilt_rad * (1 + 1e-12)
        assert PAPER.thrust_min_n <= out.thrust_n <= PAPER.thrust_max_n
        assert out.saturated
    assert math.hypot(out.roll_ref_rad, out.pitch_ref_rad) == pytest.approx(PAPER.max_tilt_rad)
    assert out.thrust_n == PAPER.thrust_max_n
    # direction of the limited demand is the demand's direction (north-west, heading 0)
    assert out.pitch_ref_rad < 0.0 and out.roll_ref_rad < 0.0
    assert out.roll_ref_rad / out.pitch_ref_rad == pytest.approx(80.0 / 50.0, rel=0.05)


def test_refused_tilt_does_not_wind_up_the_position_integrators() -> None:
    # given 20 s at the tilt limit, chasing a far reference
    pc = PositionController(PAPER, V, DT)
    for _ in range(2000):
        pc.step(Reference(x_m=30.0, y_m=0.0, z_m=-0.7), est())
    # when the vehicle arrives (error changes sign), the command leaves the limit at once
    out = pc.step(Reference(x_m=30.0, y_m=0.0, z_m=-0.7), est(x_m=30.2))
    assert out.pitch_ref_rad > -PAPER.max_tilt_rad / 2


def test_physical_feedforward_tilts_by_reference_acceleration_over_g() -> None:
    ref = Reference(x_m=0.0, y_m=0.0, z_m=-0.7, ax_m_s2=1.0, ay_m_s2=-0.5, az_m_s2=-1.0)
    phys = PositionController(dataclasses.replace(PAPER, feedforward="physical"), V, DT).step(ref, est())
    assert phys.thrust_n == pytest.approx(V.mass_kg * (V.g + 1.0))
    k = MG / phys.thrust_n
    assert phys.pitch_ref_rad == pytest.approx(-k * 1.0 / V.g, rel=1e-12)
    assert phys.roll_ref_rad == pytest.approx(k * -0.5 / V.g, rel=1e-12)
    paper = PositionController(PAPER, V, DT).step(ref, est())
    # the paper's law scales the same acceleration by b (0.1 deg per m/s^2): under 2 % of it
    assert abs(paper.pitch_ref_rad) < 0.02 * abs(phys.pitch_ref_rad)


@pytest.mark.parametrize("law", ["ude", "pid"])
@pytest.mark.parametrize("name", ["paper", "paper_case5"])
def test_engage_is_bumpless(law: str, name: str) -> None:
    # given a controller with history and a vehicle flying with some thrust and tilt
    p = get_params(name, {"position_law": law})
    pc = PositionController(p, V, DT)
    for i in range(100):
        pc.step(Reference(x_m=math.sin(0.1 * i), y_m=0.0, z_m=-0.7), est())
    e = est(x_m=0.2, y_m=-0.1, vx_m_s=0.1, z_m=-0.65, vz_m_s=0.05, roll_rad=0.03, yaw_rad=0.7)
    ref = Reference(x_m=0.0, y_m=0.0, z_m=-0.7, yaw_rad=0.7)
    # when engaged at the current thrust and attitude
    pc.engage(e, 7.1, 0.04, -0.02)
    out = pc.step(ref, e)
    # then the first output is that thrust and attitude, and the next one moves on smoothly
    assert (out.thrust_n, out.roll_ref_rad, out.pitch_ref_rad) == pytest.approx((7.1, 0.04, -0.02), abs=1e-9)
    nxt = pc.step(ref, e)
    assert abs(nxt.thrust_n - 7.1) < 0.05 and abs(nxt.roll_ref_rad - 0.04) < 0.01
    assert abs(nxt.pitch_ref_rad + 0.02) < 0.01


def test_engage_at_idle_thrust_starts_z_from_the_weight_feedforward() -> None:
    pc = PositionController(PAPER, V, DT)
    fresh = PositionController(PAPER, V, DT)
    for _ in range(50):
        pc.step(Reference(x_m=0.0, y_m=0.0, z_m=-5.0), est())
    e = est(z_m=0.0)
    pc.engage(e, 0.0, 0.0, 0.0)
    assert pc.step(HOVER_REF, e).thrust_n == pytest.approx(fresh.step(HOVER_REF, e).thrust_n, rel=1e-12)


def test_reset_forgets_everything() -> None:
    pc = PositionController(get_params("paper_case5"), V, DT)
    fresh = PositionController(get_params("paper_case5"), V, DT)
    for i in range(200):
        pc.step(Reference(x_m=0.5, y_m=math.cos(i), z_m=-1.0), est())
    pc.reset()
    for i in range(20):
        r = Reference(x_m=0.01 * i, y_m=0.0, z_m=-0.7)
        assert pc.step(r, est()) == fresh.step(r, est())


def test_pid_law_is_table5_with_derivative_on_measurement() -> None:
    p = get_params("paper_case5", {"position_law": "pid"})
    pc = PositionController(p, V, DT)
    out = pc.step(Reference(x_m=0.2, y_m=0.0, z_m=-0.7, vx_m_s=0.3), est(vx_m_s=0.1))
    ux = p.x.pid.kp * 0.2 - p.x.pid.kd * 0.1  # no reference-rate term, zero integral at n = 0
    assert out.pitch_ref_rad == pytest.approx(-ux, rel=1e-12)
    assert math.isnan(out.ude_x_m_s2)


_REF_FIELDS = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2", "yaw_rad"]
_EST_FIELDS = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad"]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(
    ("which", "field"), [("ref", f) for f in _REF_FIELDS] + [("est", f) for f in _EST_FIELDS]
)
def test_non_finite_input_raises_and_changes_nothing(which: str, field: str, bad: float) -> None:
    # given a controller with some history, and a fresh twin with the same history
    pc = PositionController(get_params("paper_case5"), V, DT)
    twin = PositionController(get_params("paper_case5"), V, DT)
    good_ref = Reference(x_m=0.1, y_m=0.2, z_m=-0.7)
    for c in (pc, twin):
        for _ in range(10):
            c.step(good_ref, est(x_m=0.05))
    ref = dataclasses.replace(good_ref, **{field: bad}) if which == "ref" else good_ref
    e = dataclasses.replace(est(x_m=0.05), **{field: bad}) if which == "est" else est(x_m=0.05)  # type: ignore[arg-type]
    # when one is handed a non-finite value
    with pytest.raises(ControlInputError, match=field):
        pc.step(ref, e)
    # then its next valid step is the twin's
    assert pc.step(good_ref, est()) == twin.step(good_ref, est())
