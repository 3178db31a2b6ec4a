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
    out = c.attitude_step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    w_h = math.sqrt(V.mass_kg * V.g / (4 * V.thrust_coeff_n_s2))
    assert out.rotor_speed_rad_s == pytest.approx((w_h,) * 4, rel=1e-12)
    assert not out.mixer_saturated


def test_injection_points_reach_the_inner_loop() -> None:
    c = Cascade(get_params("paper"), V, 0.01, 0.002)
    c.position_step(HOVER, EST, roll_ref_offset_rad=0.0, pitch_ref_offset_rad=math.radians(8.0))
    assert c.references[1] == pytest.approx(math.radians(8.0))
    out = c.attitude_step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert out.attitude.tau_pitch_nm > 0.0
    w = out.rotor_speed_rad_s
    assert w[0] > w[2]  # nose-up torque: front rotor faster
    plain = Cascade(get_params("paper"), V, 0.01, 0.002)
    plain.position_step(HOVER, EST)
    w_t = plain.attitude_step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, tau_offset_nm=(0.1, 0.0, 0.0)).rotor_speed_rad_s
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
