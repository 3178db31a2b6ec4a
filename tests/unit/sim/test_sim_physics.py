"""Plant physics against analytic answers (issue 2, "Must show")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.disturbances import Disturbance, DisturbanceSet
from sim_backend.config import BatteryModel, Mismatch, PayloadChange, Wind
from sim_backend.dynamics import ROTOR_SPIN, euler_to_quat, quat_to_dcm, rk4_step
from sim_backend.layout import (
    NP,
    NX,
    P_ARM,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JROT,
    P_TAU_DOWN,
    P_TAU_UP,
    X_Q,
    X_ROTOR,
    X_W,
)
from sim_backend.sim import Simulation

G = 9.80665


def _rotation(sim: Simulation) -> np.ndarray:
    return np.array(quat_to_dcm(*sim.q_ned_frd)).reshape(3, 3)


def test_free_fall_accelerates_at_g(analytic_config):
    # given: disarmed, rotors still, high above the ground
    sim = Simulation(analytic_config(), np.random.default_rng(0))
    sim.set_state((1.0, 2.0, -100.0), vel_ned_m_s=(0.5, 0.0, 0.0))
    # when
    sim.advance_to(2.0)
    # then: z = z0 + g t^2 / 2, horizontal motion uniform
    tr = sim.truth()
    assert tr.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * G * 4.0, abs=1e-9)
    assert tr.vel_ned_m_s[2] == pytest.approx(2.0 * G, abs=1e-9)
    assert tr.pos_ned_m[0] == pytest.approx(2.0, abs=1e-12)
    assert not tr.on_ground
    assert sim.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_hover_speed_gives_total_thrust_mg_and_equilibrium(analytic_config, hovering):
    # given: the default (mismatched) true plant, at its true hover speed
    cfg = analytic_config(mismatch=Mismatch())
    sim = hovering(cfg, z_m=-10.0)
    true = cfg.true_vehicle()
    w = sim.hover_rotor_speed_rad_s()
    assert w == pytest.approx(math.sqrt(true.mass_kg * G / (4.0 * true.thrust_coeff_n_s2)), rel=1e-12)
    # when
    sim.advance_to(5.0)
    # then: F = 4 h_F w^2 = m g and the vehicle has not moved
    assert sim.total_thrust_n == pytest.approx(true.mass_kg * G, rel=1e-12)
    tr = sim.truth()
    assert tr.pos_ned_m[2] == pytest.approx(-10.0, abs=1e-9)
    assert abs(tr.vel_ned_m_s[2]) < 1e-9
    assert sim.specific_force_frd_m_s2[2] == pytest.approx(-G, rel=1e-9)


def test_torque_free_body_conserves_angular_momentum_and_energy(analytic_config):
    # given: an asymmetric body spinning about a general axis, rotors stopped, free fall
    cfg = analytic_config(
        vehicle_changes={"inertia_xx_kg_m2": 0.005, "inertia_yy_kg_m2": 0.007, "inertia_zz_kg_m2": 0.011}
    )
    sim = Simulation(cfg, np.random.default_rng(0))
    w0 = np.array([2.0, 0.3, 1.0])
    sim.set_state((0.0, 0.0, -1000.0), q_ned_frd=euler_to_quat(0.3, -0.2, 1.0), rate_frd_rad_s=tuple(w0))
    inertia = np.diag([0.005, 0.007, 0.011])

    def invariants() -> tuple[np.ndarray, float]:
        w = np.array(sim.truth().rate_frd_rad_s)
        return _rotation(sim) @ (inertia @ w), 0.5 * w @ inertia @ w

    l0, e0 = invariants()
    # when: 10 s of tumbling (the rates change a lot: it is not a principal axis)
    sim.advance_to(10.0)
    l1, e1 = invariants()
    # then
    assert not np.allclose(sim.truth().rate_frd_rad_s, w0, atol=0.1)
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-8
    assert abs(e1 - e0) / e0 < 1e-8


def test_gyroscopic_rotor_term_conserves_total_angular_momentum():
    # given: spinning rotors (constant speeds, no thrust or drag torque) on a body rolling and
    # pitching: the J*Omega coupling of eqs 3-5 must keep body + rotor momentum constant
    P = np.zeros(NP)
    P[P_IXX], P[P_IYY], P[P_IZZ] = 0.007, 0.007, 0.012
    P[P_JROT] = 5e-5
    P[P_ARM] = 0.17
    P[P_TAU_UP] = P[P_TAU_DOWN] = 0.02
    P[P_G] = 0.0
    x = np.zeros(NX)
    x[X_Q : X_Q + 4] = euler_to_quat(0.1, 0.2, 0.3)
    x[X_W : X_W + 3] = (1.5, -0.8, 0.4)
    speeds = np.array([700.0, 200.0, 650.0, 300.0])  # Omega = w2 + w4 - w1 - w3 != 0
    x[X_ROTOR : X_ROTOR + 4] = speeds
    work = np.zeros((7, NX))
    inertia = np.diag([P[P_IXX], P[P_IYY], P[P_IZZ]])
    spin = np.array(ROTOR_SPIN)

    def momentum() -> np.ndarray:
        r = np.array(quat_to_dcm(*x[X_Q : X_Q + 4])).reshape(3, 3)
        h_rotors = np.array([0.0, 0.0, P[P_JROT] * float(spin @ x[X_ROTOR : X_ROTOR + 4])])
        return r @ (inertia @ x[X_W : X_W + 3] + h_rotors)

    l0 = momentum()
    # when
    for _ in range(5000):
        rk4_step(x, work, P, 1.0, speeds, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # then: conserved, and the rotor term did change the motion (drop it and it would not be)
    assert np.linalg.norm(momentum() - l0) / np.linalg.norm(l0) < 1e-9
    x_free = np.zeros(NX)
    x_free[X_Q : X_Q + 4] = euler_to_quat(0.1, 0.2, 0.3)
    x_free[X_W : X_W + 3] = (1.5, -0.8, 0.4)
    for _ in range(5000):
        rk4_step(x_free, work, P, 1.0, np.zeros(4), 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert np.max(np.abs(x_free[X_W : X_W + 3] - x[X_W : X_W + 3])) > 0.05


@pytest.mark.parametrize("direction", ["up", "down"])
def test_motor_step_reaches_63_percent_at_time_constant(analytic_config, direction):
    # given: taus on whole plant steps, vehicle on the ground (motors only)
    cfg = analytic_config(vehicle_changes={"motor_tau_up_s": 0.020, "motor_tau_down_s": 0.040})
    sim = Simulation(cfg, np.random.default_rng(0))
    sim.set_armed(True)
    lo, hi = 150.0, 400.0  # 400 rad/s does not lift the vehicle
    start, target = (lo, hi) if direction == "up" else (hi, lo)
    sim.command_motors((start,) * 4)
    sim.advance_to(1.0)
    assert sim.rotor_speed_rad_s[0] == pytest.approx(start, rel=1e-6)
    tau = 0.020 if direction == "up" else 0.040
    # when
    sim.command_motors((target,) * 4)
    sim.advance_to(1.0 + tau)
    # then: w(tau) = w0 + (1 - 1/e)(w1 - w0)
    expected = start + (1.0 - math.exp(-1.0)) * (target - start)
    for w in sim.rotor_speed_rad_s:
        assert w == pytest.approx(expected, rel=1e-6)
    sim.advance_to(1.0 + 10.0 * tau)
    assert sim.rotor_speed_rad_s[0] == pytest.approx(target, rel=1e-3)
    assert sim.on_ground


def test_motor_commands_clamped_to_speed_limits(analytic_config):
    sim = Simulation(analytic_config(), np.random.default_rng(0))
    sim.set_armed(True)
    vp = sim.config.vehicle
    sim.set_state((0.0, 0.0, -100.0))
    sim.command_motors((5000.0, -10.0, 5000.0, 0.0))
    sim.advance_to(1.0)
    w = sim.rotor_speed_rad_s
    assert w[0] == pytest.approx(vp.rotor_speed_max_rad_s, rel=1e-6)
    assert w[1] == pytest.approx(vp.rotor_speed_min_rad_s, rel=1e-6)


@pytest.mark.parametrize("rotor", [0, 1, 2, 3])
def test_each_rotor_yaw_torque_opposes_its_spin(analytic_config, hovering, rotor):
    # given: exact hover; rotors 1, 3 spin clockwise seen from above (+z FRD), 2, 4 anti-clockwise
    sim = hovering(analytic_config())
    w = sim.hover_rotor_speed_rad_s()
    cmd = [w, w, w, w]
    cmd[rotor] += 30.0
    # when: that one rotor speeds up
    sim.command_motors(tuple(cmd))
    sim.advance_to(0.1)
    p, q, r = sim.truth().rate_frd_rad_s
    # then: the body yaws against the rotor's spin (paper eq 2: tau_psi = h_M(w2^2 + w4^2 - w1^2 - w3^2))
    assert math.copysign(1.0, r) == -ROTOR_SPIN[rotor]
    assert abs(r) > 1e-3
    # and it rolls/pitches away from the faster rotor: front -> nose up, left -> right side down
    # (the other axis only through the small gyroscopic coupling)
    expected_pq = {0: (0.0, 1.0), 1: (-1.0, 0.0), 2: (0.0, -1.0), 3: (1.0, 0.0)}[rotor]
    if expected_pq[0]:
        assert math.copysign(1.0, p) == expected_pq[0] and abs(q) < 0.01 * abs(p)
    else:
        assert math.copysign(1.0, q) == expected_pq[1] and abs(p) < 0.01 * abs(q)


@pytest.mark.parametrize(("roll_deg", "pitch_deg"), [(0.0, 10.0), (15.0, 0.0), (-8.0, 5.0)])
def test_tilted_hover_accelerates_at_g_tan_angle(analytic_config, roll_deg, pitch_deg):
    # given: tilted, thrust chosen so that its vertical share carries the weight, no rates
    cfg = analytic_config()
    sim = Simulation(cfg, np.random.default_rng(0))
    sim.set_armed(True)
    roll, pitch = math.radians(roll_deg), math.radians(pitch_deg)
    tilt_cos = math.cos(roll) * math.cos(pitch)
    w = math.sqrt(cfg.vehicle.mass_kg * G / tilt_cos / (4.0 * cfg.vehicle.thrust_coeff_n_s2))
    sim.set_state((0.0, 0.0, -100.0), q_ned_frd=euler_to_quat(roll, pitch, 0.0), rotor_speed_rad_s=(w,) * 4)
    sim.command_motors((w, w, w, w))
    # when
    sim.advance_to(1.0)
    # then: horizontal acceleration g tan(tilt) along the thrust's horizontal direction, no climb
    r = _rotation(sim)
    thrust_dir = -r[:, 2]
    expected = G * thrust_dir[:2] / thrust_dir[2] * -1.0
    vel = np.array(sim.truth().vel_ned_m_s)
    assert vel[:2] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert abs(vel[2]) < 1e-9
    tilt = math.acos(tilt_cos)
    assert np.linalg.norm(vel[:2]) == pytest.approx(G * math.tan(tilt), rel=1e-9)
    if pitch_deg > 0 and roll_deg == 0:
        assert vel[0] < 0.0  # nose up: thrust tilts backwards
    if roll_deg > 0 and pitch_deg == 0:
        assert vel[1] > 0.0  # right side down: thrust tilts right


def test_rests_on_ground_lifts_off_and_lands_softly(analytic_config):
    # given: on the ground, armed at idle
    sim = Simulation(analytic_config(), np.random.default_rng(0))
    sim.set_armed(True)
    sim.advance_to(1.0)
    tr = sim.truth()
    assert tr.on_ground and tr.pos_ned_m == (0.0, 0.0, 0.0)
    assert sim.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -G), abs=1e-12)
    # when: thrust above the weight
    w_up = 1.05 * sim.hover_rotor_speed_rad_s()
    sim.command_motors((w_up,) * 4)
    sim.advance_to(1.5)
    # then: airborne
    assert not sim.on_ground and sim.truth().pos_ned_m[2] < -0.01
    # when: a gentle descent (just below hover thrust)
    w_dn = 0.985 * sim.hover_rotor_speed_rad_s()
    sim.command_motors((w_dn,) * 4)
    for i in range(1, 200):
        sim.advance_to(1.5 + 0.1 * i)
        assert sim.truth().pos_ned_m[2] <= 0.0  # never below the ground
        if sim.on_ground:
            break
    # then: down, not hard
    assert sim.on_ground and sim.touchdowns == 1
    assert 0.0 < sim.touchdown_speed_m_s < sim.config.vehicle.hard_landing_speed_m_s
    assert not sim.hard_landing and math.isnan(sim.hard_landing_touchdown_speed_m_s)


def test_fast_touchdown_is_a_latched_hard_landing(analytic_config):
    # given: dropped from 5 m, disarmed
    sim = Simulation(analytic_config(), np.random.default_rng(0))
    sim.set_state((0.0, 0.0, -5.0))
    # when
    sim.advance_to(3.0)
    # then: hit at sqrt(2 g h) (to within one plant step), reported and latched; it stays on the ground
    expected = math.sqrt(2.0 * G * 5.0)
    assert sim.hard_landing and sim.truth().hard_landing
    assert sim.hard_landing_touchdown_speed_m_s == pytest.approx(expected, abs=G * 1e-3)
    assert sim.truth().pos_ned_m[2] == 0.0 and sim.on_ground
    sim.set_armed(True)
    sim.advance_to(4.0)
    assert sim.hard_landing  # latched


def test_battery_sag_lowers_thrust_for_the_same_command(analytic_config, hovering):
    # given: a small pack that drains within seconds, constant rotor command
    cfg = analytic_config(battery=BatteryModel(capacity_mah=40.0))
    sim = hovering(cfg, z_m=-500.0)
    w = sim.rotor_speed_rad_s[0]
    sim.advance_to(1.0)
    v1, f1 = sim.battery_voltage_v, sim.total_thrust_n
    # when
    sim.advance_to(15.0)
    v2, f2 = sim.battery_voltage_v, sim.total_thrust_n
    # then: lower voltage, lower thrust, thrust ~ (V2/V1)^2 (speed ~ voltage)
    assert v2 < v1 - 0.3
    assert f2 < 0.95 * f1
    assert f2 / f1 == pytest.approx((v2 / v1) ** 2, rel=2e-3)
    assert sim.rotor_speed_rad_s[0] < w
    # and hover_rotor_speed_rad_s accounts for it
    assert sim.hover_rotor_speed_rad_s() > w


def test_disabled_battery_keeps_thrust(analytic_config, hovering):
    sim = hovering(analytic_config(), z_m=-500.0)
    f0 = sim.total_thrust_n
    sim.advance_to(20.0)
    assert sim.total_thrust_n == pytest.approx(f0, rel=1e-12)
    assert sim.battery_voltage_v == pytest.approx(12.6)


def test_payload_change_at_its_time(analytic_config, hovering):
    # given: hovering, 100 g picked up at t = 1 s
    cfg = analytic_config(payload=PayloadChange(t_s=1.0, mass_kg=0.1))
    sim = hovering(cfg, z_m=-100.0)
    m0 = cfg.vehicle.mass_kg
    sim.advance_to(1.0)
    assert abs(sim.truth().vel_ned_m_s[2]) < 1e-9 and sim.mass_kg == pytest.approx(m0)
    # when
    sim.advance_to(2.0)
    # then: it sinks at g * dm / (m + dm)
    assert sim.mass_kg == pytest.approx(m0 + 0.1)
    assert sim.truth().vel_ned_m_s[2] == pytest.approx(G * 0.1 / (m0 + 0.1) * 1.0, rel=1e-6)


def test_force_disturbance_step_from_the_epoch(analytic_config, hovering):
    # given: 0.5 N east during disturbance time [1, 2) s, epoch at sim time 0.5 s
    push = Disturbance(name="push", point="force_y", kind="step", start_s=1.0, end_s=2.0, magnitude=0.5)
    tilt = Disturbance(
        name="ref", point="pitch_ref", kind="step", start_s=0.0, magnitude=0.1
    )  # not the plant's
    cfg = analytic_config(forces=DisturbanceSet((push, tilt)))
    sim = hovering(cfg, z_m=-100.0)
    sim.set_disturbance_epoch(0.5)
    sim.advance_to(1.5)
    assert sim.truth().vel_ned_m_s[1] == 0.0 and sim.truth().rate_frd_rad_s == (0.0, 0.0, 0.0)
    # when
    sim.advance_to(3.0)
    # then: dv = F/m * 1 s, only on y
    vel = sim.truth().vel_ned_m_s
    assert vel[1] == pytest.approx(0.5 / cfg.vehicle.mass_kg, rel=1e-9)
    assert abs(vel[0]) < 1e-12 and abs(vel[2]) < 1e-9


def test_steady_wind_pushes_through_rotor_drag(analytic_config, hovering):
    # given: the RotorS rotor drag, 3 m/s wind from the south (blowing north)
    c = 8.06428e-05
    cfg = analytic_config(vehicle_changes={"rotor_drag_coeff": c}, wind=Wind(steady_ned_m_s=(3.0, 0.0, 0.0)))
    sim = hovering(cfg, z_m=-100.0)
    w = sim.hover_rotor_speed_rad_s()
    # when
    sim.advance_to(0.1)
    # then: initial acceleration c * sum(w) * v_air / m, downwind
    ax = sim.truth().vel_ned_m_s[0] / 0.1
    assert ax == pytest.approx(c * 4.0 * w * 3.0 / cfg.vehicle.mass_kg, rel=2e-2)


def test_gusts_are_seeded_and_move_the_vehicle(analytic_config, hovering):
    cfg = analytic_config(vehicle_changes={"rotor_drag_coeff": 8.06428e-05}, wind=Wind(gust_sigma_m_s=1.0))
    a, b, c = (
        hovering(cfg, z_m=-100.0, seed=1),
        hovering(cfg, z_m=-100.0, seed=1),
        hovering(cfg, z_m=-100.0, seed=2),
    )
    for s in (a, b, c):
        s.advance_to(5.0)
    assert a.truth() == b.truth()
    assert a.truth() != c.truth()
    assert np.linalg.norm(a.truth().vel_ned_m_s[:2]) > 1e-3


def test_disarm_spins_rotors_down_and_ignores_commands(analytic_config, hovering):
    sim = hovering(analytic_config(), z_m=-100.0)
    sim.set_armed(False)
    sim.command_motors((800.0,) * 4)
    tau = sim.config.vehicle.motor_tau_down_s
    w0 = sim.rotor_speed_rad_s[0]
    sim.advance_to(tau * 40)  # whole steps: 25 ms * 40 = 1 s
    assert sim.rotor_speed_rad_s[0] == pytest.approx(w0 * math.exp(-40.0), abs=1e-6)


def test_non_finite_commands_are_dropped_and_counted(analytic_config, hovering):
    sim = hovering(analytic_config())
    w = sim.rotor_speed_rad_s
    sim.command_motors((math.nan, 1.0, 1.0, 1.0))
    sim.command_motors((1.0, 2.0))  # type: ignore[arg-type]
    sim.command_attitude(0.0, math.inf, 0.0, 5.0)
    assert sim.rejected_commands == 3
    assert not sim.attitude_mode
    sim.advance_to(0.5)
    assert sim.rotor_speed_rad_s == pytest.approx(w)
