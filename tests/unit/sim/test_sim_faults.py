"""Injected faults in the simulator (Simulation.set_fault): each does what docs/simulator.md says,
measured on the samples the stack would receive or on the plant's motion."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from sim_backend.config import SimConfig
from sim_backend.sensors import FLOW_DEGRADE_MAX_QUALITY, SONAR_SPIKE_MIN_OFFSET_M
from sim_backend.sim import FAULT_DEFAULTS, FAULTS, Simulation

G = 9.80665


def test_unknown_fault_and_bad_magnitudes_are_refused(analytic_config: Callable[..., SimConfig]) -> None:
    sim = Simulation(analytic_config(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown fault 'wobble'"):
        sim.set_fault("wobble", True)
    with pytest.raises(ValueError, match="motor must be 1..4"):
        sim.set_fault("motor_efficiency", True, motor=5)
    with pytest.raises(ValueError, match="thrust fraction"):
        sim.set_fault("motor_efficiency", True, value=1.5)
    with pytest.raises(ValueError, match="spikes per second"):
        sim.set_fault("sonar_spike", True, value=0.0)
    with pytest.raises(ValueError, match="finite"):
        sim.set_fault("side_force", True, value=math.nan)
    for name in FAULTS:
        sim.set_fault(name, True)
        assert sim.fault_on(name)
        sim.set_fault(name, False)
        assert not sim.fault_on(name)


def test_sonar_stuck_repeats_the_last_reading(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(sensors="default"), z_m=-1.5, seed=1)
    sim.advance_to(1.0)
    before = [r.distance_m for r in sim.take_samples().range]
    sim.set_fault("sonar_stuck", True)
    sim.advance_to(2.0)
    stuck = [r.distance_m for r in sim.take_samples().range]
    assert len(before) >= 9 and len(stuck) >= 9 and len(set(stuck)) == 1  # the first was taken just before
    sim.set_fault("sonar_stuck", False)
    sim.advance_to(3.0)
    after = [r.distance_m for r in sim.take_samples().range]
    assert len(set(after)) > 5  # noisy again


def test_sonar_spike_burst_reads_far_from_truth_at_its_rate(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    cfg = analytic_config(sensor_changes={"sonar_noise_m": 0.006})
    sim = hovering(cfg, z_m=-1.5, seed=2)
    sim.set_fault("sonar_spike", True, value=4.0)
    sim.advance_to(30.0)
    readings = np.array([r.distance_m for r in sim.take_samples().range])
    spikes = readings[np.abs(readings - 1.5) > 0.1]
    rate = len(spikes) / 30.0
    assert 3.0 < rate < 5.0  # 4 per second (a 10 Hz sonar: 40 % of readings)
    assert np.all(np.abs(spikes - 1.5) >= SONAR_SPIKE_MIN_OFFSET_M - 0.05)  # truth drifts slightly
    assert np.all((spikes >= cfg.sensors.sonar_min_m) & (spikes <= cfg.sensors.sonar_max_m))
    assert FAULT_DEFAULTS["sonar_spike"]["value"] == 3.0


def test_flow_quality_collapse_caps_quality_and_adds_noise(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    cfg = analytic_config(sensors="default")
    sim = hovering(cfg, z_m=-1.0, seed=3)
    sim.advance_to(2.0)
    healthy = sim.take_samples().flow
    sim.set_fault("flow_quality_collapse", True)
    sim.advance_to(4.0)
    bad = sim.take_samples().flow
    q_ok = [f.quality for f in healthy]
    bad = bad[3:]  # samples taken before the fault, still in the 20 ms latency
    q_bad = [f.quality for f in bad]
    assert min(q_ok) > 150
    assert max(q_bad) <= FLOW_DEGRADE_MAX_QUALITY and np.mean(q_bad) > 20
    rate = lambda fs: np.std([f.integrated_x_rad / f.integration_time_s for f in fs if f.quality > 0])  # noqa: E731
    assert rate(bad) > 4.0 * rate(healthy)


def test_imu_frozen_repeats_one_sample_with_fresh_timestamps(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(sensors="default"), z_m=-2.0, seed=4)
    sim.advance_to(0.5)
    last = sim.take_samples().imu[-1]
    sim.set_fault("imu_frozen", True)
    sim.advance_to(1.0)
    frozen = sim.take_samples().imu
    assert len(frozen) >= 240
    ts = [s.timestamp_s for s in frozen]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    # the sample taken at 0.5 s (delivered after its 2 ms latency) is the one repeated
    values = {(s.roll_rad, s.rate_x_rad_s, s.acc_z_m_s2) for s in frozen}
    assert len(values) == 1 and (last.roll_rad, last.rate_x_rad_s, last.acc_z_m_s2) not in values
    sim.set_fault("imu_frozen", False)
    sim.advance_to(1.2)
    live = sim.take_samples().imu
    assert len({s.rate_x_rad_s for s in live}) > 50


def test_imu_bias_jump_steps_gyro_and_accelerometer(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(), z_m=-5.0, seed=5)  # ideal sensors: readings are truth
    sim.advance_to(0.2)
    before = sim.take_samples().imu[-1]
    sim.set_fault("imu_bias_jump", True, gyro_rad_s=0.04)  # accel not named: 0
    sim.advance_to(0.21)
    after = sim.take_samples().imu[-1]
    assert after.rate_x_rad_s - before.rate_x_rad_s == pytest.approx(0.04, abs=1e-6)
    assert after.rate_z_rad_s - before.rate_z_rad_s == pytest.approx(0.04, abs=1e-6)
    assert after.acc_z_m_s2 == pytest.approx(before.acc_z_m_s2, abs=1e-6)
    sim.set_fault("imu_bias_jump", False)
    sim.set_fault("imu_bias_jump", True)  # neither named: both defaults
    sim.advance_to(0.22)
    both = sim.take_samples().imu[-1]
    d = FAULT_DEFAULTS["imu_bias_jump"]
    assert both.rate_y_rad_s - before.rate_y_rad_s == pytest.approx(d["gyro_rad_s"], abs=1e-4)
    assert both.acc_x_m_s2 - before.acc_x_m_s2 == pytest.approx(d["accel_m_s2"], abs=1e-4)


def test_motor_efficiency_weakens_one_rotor(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(), z_m=-10.0, seed=6)
    w = sim.hover_rotor_speed_rad_s()
    sim.set_fault("motor_efficiency", True, value=0.64, motor=3)
    sim.advance_to(0.3)  # > 10 spin-down time constants
    rotors = sim.rotor_speed_rad_s
    assert rotors[2] == pytest.approx(0.8 * w, rel=1e-4)  # thrust 0.64 = speed 0.8
    assert rotors[0] == pytest.approx(w, rel=1e-6)
    tr = sim.truth()
    assert tr.pitch_rad > 0.05  # rotor 3 is the rear one: the tail drops, the nose pitches up
    sim.set_fault("motor_efficiency", False)
    sim.set_state((0.0, 0.0, -10.0), rotor_speed_rad_s=(w, w, w, w))
    sim.advance_to(0.6)
    assert sim.rotor_speed_rad_s[2] == pytest.approx(w, rel=1e-6)


def test_side_force_pushes_east(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(), z_m=-10.0, seed=7)
    sim.set_fault("side_force", True, value=1.5)
    sim.advance_to(1.0)
    tr = sim.truth()
    a = 1.5 / sim.mass_kg
    assert tr.vel_ned_m_s[1] == pytest.approx(a * 1.0, rel=1e-3)
    assert abs(tr.vel_ned_m_s[0]) < 1e-9 and abs(tr.vel_ned_m_s[2]) < 1e-6


def test_gusts_fault_blows_then_decays(
    analytic_config: Callable[..., SimConfig], hovering: Callable[..., Simulation]
) -> None:
    sim = hovering(analytic_config(), z_m=-10.0, seed=8)  # calm configuration
    sim.set_fault("gusts", True, value=2.0)
    gust = []
    for k in range(1, 201):
        sim.advance_to(k * 0.1)
        gust.append(np.array(sim._S[31:34]))
    g = np.array(gust)
    assert 1.0 < float(np.std(g[50:])) < 3.0  # sigma 2 m/s per axis (20 s of a 2 s process)
    sim.set_fault("gusts", False)
    g0 = np.abs(np.array(sim._S[31:34])).max()
    sim.advance_to(30.0)  # 5 correlation times later
    assert np.abs(np.array(sim._S[31:34])).max() < 0.02 * g0 + 1e-9
