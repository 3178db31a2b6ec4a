"""Cascade wiring, the benchmark helper, and the purity of flightstack.control."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

import flightstack.control as control_pkg
from flightstack.control.bench import cascade_tick_us
from flightstack.control.cascade import Cascade
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.core.types import Reference, StateEstimate

V = NOMINAL_HUMMINGBIRD
HOVER = Reference(x_m=0.0, y_m=0.0, z_m=-0.7)
EST = StateEstimate(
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


def test_hover_cascade_commands_hover_speeds() -> None:
    c = Cascade(get_params("paper"), V, 0.01, 0.002)
    c.engage(EST, V.mass_kg * V.g, 0.0, 0.0)
    c.position_step(HOVER, EST)
    out = c.attitude_step(EST)
    w_h = math.sqrt(V.mass_kg * V.g / (4 * V.thrust_coeff_n_s2))
    assert out.rotor_speed_rad_s == pytest.approx((w_h,) * 4, rel=1e-12)
    assert not out.mixer_saturated


def test_injection_points_reach_the_inner_loop() -> None:
    c = Cascade(get_params("paper"), V, 0.01, 0.002)
    c.position_step(HOVER, EST, roll_ref_offset_rad=0.0, pitch_ref_offset_rad=math.radians(8.0))
    assert c.references[1] == pytest.approx(math.radians(8.0))
    out = c.attitude_step(EST)
    assert out.attitude.tau_pitch_nm > 0.0
    w = out.rotor_speed_rad_s
    assert w[0] > w[2]  # nose-up torque: front rotor faster
    plain = Cascade(get_params("paper"), V, 0.01, 0.002)
    plain.position_step(HOVER, EST)
    w_t = plain.attitude_step(EST, tau_offset_nm=(0.1, 0.0, 0.0)).rotor_speed_rad_s
    assert w_t[3] > w_t[1]  # injected roll torque reaches the rotors


def test_reset_restores_the_initial_hand_over() -> None:
    c = Cascade(get_params("paper_case5"), V, 0.01, 0.002)
    c.position_step(Reference(x_m=3.0, y_m=0.0, z_m=-1.0), EST)
    c.reset()
    assert c.references == (0.0, 0.0, 0.0, pytest.approx(V.mass_kg * V.g))


def test_benchmark_helper_reports_a_time() -> None:
    us = cascade_tick_us(repeats=1, n=500)
    print(f"cascade_tick_us (quick, 500 ticks) = {us:.2f}")
    assert math.isfinite(us) and us > 0.0


FORBIDDEN = (
    "asyncio",
    "time",
    "logging",
    "threading",
    "socket",
    "drivers",
    "sim_backend",
    "flightstack.runtime",
)


def test_control_package_is_pure() -> None:
    # no clocks, no I/O, no runtime: the control laws take time as their discretisation only
    for path in Path(control_pkg.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert not any(n == f or n.startswith(f + ".") for f in FORBIDDEN), f"{path.name} imports {n}"


# ---------------------------------------------------------------- the API the runtime flies (issue 17)
def test_rates_that_do_not_fit_are_a_clear_error() -> None:
    from flightstack.core.errors import ConfigError

    with pytest.raises(ConfigError, match="whole multiple of the position rate"):
        Cascade(get_params("paper"), V, 0.01, 0.003)
    assert Cascade(get_params("paper"), V, 0.01, 0.002).attitude_per_position == 5


def test_tick_runs_each_loop_at_its_rate_on_one_grid() -> None:
    c = Cascade(get_params("paper"), V, 0.01, 0.002)
    c.engage(EST, V.mass_kg * V.g, 0.0, 0.0)
    pos = att = 0
    for i in range(1000):  # 1 s called at 1 kHz: attitude every other call, position every tenth
        t = c.tick(i * 0.001, HOVER, EST)
        pos += t.position is not None
        att += t.attitude is not None
        assert t.command is not None
        if i % 10 == 0:
            assert t.position is not None
    assert (pos, att) == (100, 500)


def test_tick_reproduces_the_two_steps_called_by_hand() -> None:
    """``tick`` is the same arithmetic as ``position_step`` + ``attitude_step`` at their rates."""
    from flightstack.control.cascade import vehicle_state

    a = Cascade(get_params("paper"), V, 0.01, 0.002)
    b = Cascade(get_params("paper"), V, 0.01, 0.002)
    ref = Reference(x_m=0.3, y_m=-0.2, z_m=-1.0)
    for i in range(200):
        s = vehicle_state(euler_rad=(0.01 * math.sin(i / 7), 0.02, 0.1), position_m=(0.0, 0.01 * i, -0.7))
        ta = a.tick(i * 0.002, ref, s)
        if i % 5 == 0:
            assert ta.position == b.position_step(ref, s)
        assert ta.attitude == b.attitude_step(s)


def test_euler_and_quaternion_states_fly_the_same() -> None:
    from flightstack.control.cascade import vehicle_state

    r, p, y = 0.1, -0.05, 2.5
    cr, sr, cp, sp, cy, sy = (f(0.5 * v) for v in (r, p, y) for f in (math.cos, math.sin))
    q = (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    e = vehicle_state(euler_rad=(r, p, y), rate_frd_rad_s=(0.1, 0.0, -0.2))
    qs = vehicle_state(quaternion=tuple(2.0 * v for v in q), rate_frd_rad_s=(0.1, 0.0, -0.2))  # type: ignore[arg-type]
    assert (qs.roll_rad, qs.pitch_rad, qs.yaw_rad) == pytest.approx((r, p, y), abs=1e-12)
    a = Cascade(get_params("paper"), V, 0.01, 0.002)
    b = Cascade(get_params("paper"), V, 0.01, 0.002)
    oa, ob = a.position_step(HOVER, e), b.position_step(HOVER, qs)
    assert oa.thrust_n == pytest.approx(ob.thrust_n, rel=1e-12)
    assert a.attitude_step(e).rotor_speed_rad_s == pytest.approx(
        b.attitude_step(qs).rotor_speed_rad_s, rel=1e-9
    )
    from flightstack.core.errors import ControlInputError

    with pytest.raises(ControlInputError):
        vehicle_state(quaternion=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ControlInputError):
        vehicle_state()


def test_torque_step_is_the_mixed_step_before_the_mixer() -> None:
    a = Cascade(get_params("paper"), V, 0.01, 0.002)
    b = Cascade(get_params("paper"), V, 0.01, 0.002)
    ref = Reference(x_m=0.5, y_m=0.0, z_m=-0.7)
    a.position_step(ref, EST)
    b.position_step(ref, EST)
    m = a.attitude_step(EST, (0.01, 0.0, 0.0))
    t = b.torque_step(EST, (0.01, 0.0, 0.0))
    assert t.attitude == m.attitude
    assert (t.thrust_n, t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm) == (
        m.thrust_n, m.tau_roll_nm, m.tau_pitch_nm, m.tau_yaw_nm,
    )  # fmt: skip
    assert t.tau_roll_nm == pytest.approx(t.attitude.tau_roll_nm + 0.01)


def test_an_external_allocators_report_reaches_the_anti_windup() -> None:
    """Thrust and torques out, the allocator's delivered torques back in through
    ``report_allocation``: with the '+' mixer as that external allocator it is the mixed step bit
    for bit, saturation included; without the report the channels wind up and drift away."""
    p = get_params("paper")
    mixed, ext, deaf = (Cascade(p, V, 0.01, 0.002) for _ in range(3))
    sp = (0.2, -0.1, 1.0, 0.95 * p.thrust_max_n)  # near full thrust: the mixer gives torque up
    for c in (mixed, ext, deaf):
        c.hold(*sp)
    saturated = diverged = 0
    for _ in range(300):
        m = mixed.attitude_step(EST, (0.0, 0.0, 0.01))
        t = ext.torque_step(EST, (0.0, 0.0, 0.01))
        a = ext.mixer.mix_full(t.thrust_n, t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm)
        if a.saturated:
            ext.report_allocation(a.tau_roll_nm, a.tau_pitch_nm, a.tau_yaw_nm)
        assert t.attitude == m.attitude and a.rotor_speed_rad_s == m.rotor_speed_rad_s
        saturated += m.mixer_saturated
        diverged += deaf.torque_step(EST, (0.0, 0.0, 0.01)).attitude != m.attitude
    assert saturated > 100 and diverged > 100, (saturated, diverged)


def test_engage_hands_over_bumplessly_from_any_thrust_and_attitude() -> None:
    from flightstack.control.cascade import vehicle_state

    s = vehicle_state(euler_rad=(0.08, -0.05, 0.3), position_m=(0.2, 0.1, -1.0), velocity_m_s=(0.3, 0.0, 0.1))
    ref = Reference(x_m=0.0, y_m=0.0, z_m=-1.2)
    c = Cascade(get_params("paper"), V, 0.01, 0.002)
    c.engage(s, 5.1, 0.08, -0.05, torques_nm=(0.01, -0.02, 0.0))
    out = c.position_step(ref, s)
    assert (out.thrust_n, out.roll_ref_rad, out.pitch_ref_rad) == pytest.approx((5.1, 0.08, -0.05), rel=1e-9)
    a = c.attitude_step(s)
    assert (a.attitude.tau_roll_nm, a.attitude.tau_pitch_nm) == pytest.approx((0.01, -0.02), rel=1e-9)
    # default thrust: what holds the weight at the state's attitude
    d = Cascade(get_params("paper"), V, 0.01, 0.002)
    d.engage(s)
    out = d.position_step(ref, s)
    assert out.thrust_n == pytest.approx(V.mass_kg * V.g / (math.cos(0.08) * math.cos(-0.05)), rel=1e-9)


def test_full_feedforward_reference_rates_reach_the_attitude_loop() -> None:
    import dataclasses

    p = dataclasses.replace(get_params("paper"), feedforward="full")
    c = Cascade(p, V, 0.01, 0.002)
    c.position_step(Reference(x_m=0.0, y_m=0.0, z_m=-0.7, ax_m_s2=0.0), EST)
    c.position_step(Reference(x_m=0.0, y_m=0.0, z_m=-0.7, ax_m_s2=0.5, yaw_rate_rad_s=0.2), EST)
    sp = c.setpoint
    assert sp is not None and sp.pitch_rate_rad_s < 0.0 and sp.yaw_rate_rad_s == 0.2
    plain = Cascade(p, V, 0.01, 0.002)
    plain.hold(*c.references)
    # the rate feed-forward is the attitude step with omega - r_dot,ff as the measured rate
    with_ff = c.attitude_step(EST).attitude
    shifted = dataclasses.replace(EST, rate_y_rad_s=-sp.pitch_rate_rad_s, rate_z_rad_s=-0.2)
    assert with_ff == plain.attitude_step(shifted).attitude
