"""The simulated vehicle firmware (PX4-like attitude loop + mixer) flying on the simulated IMU."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_backend.config import SENSOR_PROFILES, default_sim_config
from sim_backend.vehicle_fc import FcGains, fc_params, mix

G = 9.80665


def _fly_attitude(sim, seconds, roll=0.0, pitch=0.0, yaw=0.0, thrust=None, period=0.004):
    """Command an attitude every ``period``; return truth and IMU logs."""
    thrust = sim.config.vehicle.mass_kg * G if thrust is None else thrust
    truths, imu = [], []
    t0 = sim.t_s
    n = int(round(seconds / period))
    for i in range(1, n + 1):
        sim.command_attitude(roll, pitch, yaw, thrust)
        sim.advance_to(t0 + i * period)
        truths.append(sim.truth())
        imu += sim.take_samples().imu
    return truths, imu


def test_attitude_mode_hover_holds_altitude_and_attitude(analytic_config, hovering):
    # given: default (noisy, biased) IMU, in the air at 1 m, an outer altitude loop at 50 Hz (the
    # flight stack's job: collective thrust is open loop in attitude mode)
    sim = hovering(analytic_config(sensors="default"), z_m=-1.0)
    m = sim.config.vehicle.mass_kg
    truths = []
    integ = 0.0
    # when: level attitude for 10 s
    for i in range(1, 501):
        tr = sim.truth()
        e = tr.pos_ned_m[2] + 1.0
        integ += e * 0.02
        sim.command_attitude(0.0, 0.0, 0.0, m * (G + 6.0 * e + 4.0 * tr.vel_ned_m_s[2] + 2.0 * integ))
        sim.advance_to(i * 0.02)
        sim.take_samples()
        truths.append(sim.truth())
    # then: altitude held, level (to the AHRS's own level error), steady
    z = np.array([t.pos_ned_m[2] for t in truths])
    roll = np.degrees([t.roll_rad for t in truths[50:]])
    pitch = np.degrees([t.pitch_rad for t in truths[50:]])
    assert np.sqrt(np.mean((z + 1.0) ** 2)) < 0.02 and np.max(np.abs(z + 1.0)) < 0.05
    assert np.sqrt(np.mean(roll**2)) < 0.5 and np.sqrt(np.mean(pitch**2)) < 0.5
    assert np.std(roll) < 0.1 and np.std(pitch) < 0.1


def test_attitude_mode_open_loop_thrust_has_no_runaway(analytic_config, hovering):
    # given: exact weight as thrust, no altitude loop, default sensors
    sim = hovering(analytic_config(sensors="default"), z_m=-5.0)
    # when
    truths, _ = _fly_attitude(sim, 10.0)
    # then: rotor jitter rectified by the motors' up/down asymmetry adds only a tiny net
    # vertical acceleration (< 0.5 % g), and the attitude stays level
    dz = truths[-1].pos_ned_m[2] + 5.0
    assert abs(dz) < 0.5 * 0.005 * G * 10.0**2
    assert abs(truths[-1].roll_rad) < math.radians(1.0) and abs(truths[-1].pitch_rad) < math.radians(1.0)


def test_attitude_mode_holds_yaw_setpoint(analytic_config, hovering):
    sim = hovering(analytic_config(sensors="default"), z_m=-2.0)
    truths, _ = _fly_attitude(sim, 4.0, yaw=0.8)
    assert truths[-1].yaw_rad == pytest.approx(0.8, abs=0.02)


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_ten_degree_step_tracked_within_0_3_s(analytic_config, hovering, axis):
    # given: hovering on the default sensors
    sim = hovering(analytic_config(sensors="default"), z_m=-3.0)
    _fly_attitude(sim, 0.5)
    step = math.radians(10.0)
    thrust = sim.config.vehicle.mass_kg * G / math.cos(step)
    # when
    kw = {axis: step}
    truths, _ = _fly_attitude(sim, 0.8, thrust=thrust, period=0.002, **kw)
    angle = np.array([getattr(t, f"{axis}_rad") for t in truths])
    t = np.arange(1, len(angle) + 1) * 0.002
    # then: 90 % within 0.3 s, small overshoot, settles on the setpoint
    t90 = t[np.argmax(angle >= 0.9 * step)]
    assert t90 < 0.3
    assert angle.max() < 1.10 * step
    assert np.mean(angle[-100:]) == pytest.approx(step, abs=math.radians(0.5))


def test_firmware_flies_on_the_imu_not_on_truth(analytic_config, hovering):
    # given: an AHRS with a large level error (turn-on attitude bias), no noise
    cfg = analytic_config(sensor_changes={"attitude_bias_sigma_rad": 0.05})
    sim = hovering(cfg, z_m=-5.0, seed=4)
    # when: commanded level
    truths, imu = _fly_attitude(sim, 3.0)
    # then: it levels the *measured* attitude; the true vehicle sits at minus the AHRS error
    imu_roll = np.mean([s.roll_rad for s in imu[-200:]])
    true_roll = np.mean([t.roll_rad for t in truths[-100:]])
    bias = imu_roll - true_roll
    assert abs(bias) > 0.01
    assert imu_roll == pytest.approx(0.0, abs=2e-3)
    assert true_roll == pytest.approx(-bias, abs=2e-3)


def test_firmware_keeps_flying_through_imu_link_loss(analytic_config, hovering):
    sim = hovering(analytic_config(sensors="default"), z_m=-2.0)
    sim.set_fault("imu_loss", True)
    truths, imu = _fly_attitude(sim, 3.0, pitch=0.1)
    assert imu == []
    assert truths[-1].pitch_rad == pytest.approx(0.1, abs=0.02)


def test_attitude_mode_with_default_mismatch_still_tracks_attitude():
    # given: the shipped configuration (plant heavier, weaker rotors than the firmware is told)
    from sim_backend.sim import Simulation

    cfg = default_sim_config()
    sim = Simulation(cfg, np.random.default_rng(0))
    sim.set_armed(True)
    w = sim.hover_rotor_speed_rad_s()
    sim.set_state((0.0, 0.0, -20.0), rotor_speed_rad_s=(w,) * 4)
    # when: asked for nominal hover thrust and a 5 deg roll
    truths, _ = _fly_attitude(sim, 2.0, roll=math.radians(5.0))
    # then: attitude tracked (integrators absorb the inertia error) but it sinks: the thrust
    # mismatch is the position controller's to fix
    assert truths[-1].roll_rad == pytest.approx(math.radians(5.0), abs=math.radians(0.5))
    assert truths[-1].vel_ned_m_s[2] > 0.5


def _nominal_fp():
    v = default_sim_config().vehicle
    fp = fc_params(
        FcGains(),
        inertia_kg_m2=(v.inertia_xx_kg_m2, v.inertia_yy_kg_m2, v.inertia_zz_kg_m2),
        thrust_coeff_n_s2=v.thrust_coeff_n_s2,
        moment_coeff_nm_s2=v.moment_coeff_nm_s2,
        arm_length_m=v.arm_length_m,
        rotor_speed_min_rad_s=v.rotor_speed_min_rad_s,
        rotor_speed_max_rad_s=v.rotor_speed_max_rad_s,
        mass_kg=v.mass_kg,
        rate_hz=500.0,
        g_m_s2=G,
    )
    return v, fp


def _wrench(v, w):
    f = v.thrust_coeff_n_s2 * np.asarray(w) ** 2
    m = v.moment_coeff_nm_s2 * np.asarray(w) ** 2
    return (
        f.sum(),
        v.arm_length_m * (f[3] - f[1]),
        v.arm_length_m * (f[0] - f[2]),
        m[1] + m[3] - m[0] - m[2],
    )


def test_mixer_inverts_paper_eq2_when_unsaturated():
    v, fp = _nominal_fp()
    out = np.zeros(4)
    mix(fp, 7.0, 0.05, -0.03, 0.004, True, out, 0)
    assert _wrench(v, out) == pytest.approx((7.0, 0.05, -0.03, 0.004), rel=1e-9, abs=1e-12)


def test_mixer_gives_up_yaw_before_roll_pitch():
    v, fp = _nominal_fp()
    out = np.zeros(4)
    mix(fp, 7.0, 0.2, 0.0, 0.2, True, out, 0)  # yaw torque far beyond what fits
    thrust, tx, ty, tz = _wrench(v, out)
    assert thrust == pytest.approx(7.0, rel=1e-9)
    assert tx == pytest.approx(0.2, rel=1e-9) and ty == pytest.approx(0.0, abs=1e-12)
    assert 0.0 < tz < 0.2
    assert max(out) <= v.rotor_speed_max_rad_s + 1e-9 and min(out) >= v.rotor_speed_min_rad_s - 1e-9


def test_mixer_output_within_speed_limits_when_roll_saturates():
    v, fp = _nominal_fp()
    out = np.zeros(4)
    mix(fp, 22.0, 2.0, 0.0, 0.0, True, out, 0)
    assert max(out) == pytest.approx(v.rotor_speed_max_rad_s)
    _, tx, _, _ = _wrench(v, out)
    assert tx > 0.0


def test_gains_validated():
    from flightstack.core.errors import ConfigError

    with pytest.raises(ConfigError, match="yaw_weight"):
        FcGains(yaw_weight=0.0)
    with pytest.raises(ConfigError, match="rate_p_1_s"):
        FcGains(rate_p_1_s=(1.0, -1.0, 1.0))
    assert SENSOR_PROFILES["default"].imu_rate_hz >= 250.0
