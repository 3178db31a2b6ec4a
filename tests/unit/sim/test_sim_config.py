"""Simulator configuration: shipped profiles meet issue 2's demands; bad values are refused."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from sim_backend.config import (
    SENSOR_PROFILES,
    VEHICLE_PROFILES,
    BatteryModel,
    GroundParams,
    Mismatch,
    PayloadChange,
    SensorProfile,
    SimConfig,
    Wind,
    default_sim_config,
)
from sim_backend.sim import Simulation


def test_default_sensor_profile_at_least_as_noisy_as_issue_demands():
    p = SENSOR_PROFILES["default"]
    assert p.flow_rate_hz == pytest.approx(100.0)
    assert p.flow_noise_rad_s >= 0.05
    assert p.flow_gyro_bias_sigma_rad_s >= 0.002
    assert p.sonar_noise_m >= 0.005 and 8.0 <= p.sonar_rate_hz <= 12.0
    assert 0.005 <= p.sonar_spike_prob <= 0.02
    assert p.attitude_noise_rad >= math.radians(0.1)
    assert p.rate_noise_rad_s >= 0.005
    assert p.flow_latency_s >= 0.010
    assert (p.sonar_min_m, p.sonar_max_m) == (0.3, 5.0)
    assert p.heading_source


def test_ideal_profile_is_noise_free():
    p = SENSOR_PROFILES["ideal"]
    noise = [
        f.name
        for f in dataclasses.fields(p)
        if f.name.endswith(("_noise_rad", "_noise_rad_s", "_noise_m_s2", "_noise_m", "_noise_v", "_sqrt_s"))
        or "_sigma_" in f.name
    ]
    assert len(noise) == 14
    assert all(getattr(p, n) == 0.0 for n in noise)
    assert p.sonar_spike_prob == 0.0 and p.flow_latency_s == 0.0


def test_default_mismatch_at_least_ten_percent():
    m = Mismatch()
    assert abs(m.mass_scale - 1.0) >= 0.1 - 1e-12
    assert abs(m.thrust_coeff_scale - 1.0) >= 0.1 - 1e-12
    cfg = default_sim_config()
    true = cfg.true_vehicle()
    assert true.mass_kg == pytest.approx(cfg.vehicle.mass_kg * m.mass_scale)
    assert true.thrust_coeff_n_s2 == pytest.approx(cfg.vehicle.thrust_coeff_n_s2 * m.thrust_coeff_scale)
    assert true.inertia_zz_kg_m2 == pytest.approx(cfg.vehicle.inertia_zz_kg_m2 * m.inertia_scale)


def test_vehicle_profiles():
    hb = VEHICLE_PROFILES["hummingbird"]
    assert hb.mass_kg == 0.675  # paper
    assert hb.thrust_coeff_n_s2 == 8.54858e-06 and hb.arm_length_m == 0.17  # RotorS
    assert hb.moment_coeff_nm_s2 / hb.thrust_coeff_n_s2 == pytest.approx(0.016)
    assert set(VEHICLE_PROFILES) >= {"hummingbird", "rotorpy", "boucek"}
    for name, v in VEHICLE_PROFILES.items():
        # every profile can hover with margin
        assert v.max_total_thrust_n() > 1.8 * v.mass_kg * 9.80665, name
        assert v.rotor_speed_min_rad_s < v.hover_rotor_speed_rad_s() < v.rotor_speed_max_rad_s, name
    assert hb.hover_rotor_speed_rad_s() == pytest.approx(440.0, abs=0.1)  # sqrt(0.675 g / (4 h_F))


@pytest.mark.parametrize("profile", sorted(VEHICLE_PROFILES))
def test_every_profile_flies_in_the_simulator(profile):
    sim = Simulation(default_sim_config(profile), np.random.default_rng(0))
    sim.set_armed(True)
    w = 1.1 * sim.hover_rotor_speed_rad_s()
    sim.command_motors((w,) * 4)
    sim.advance_to(1.5)
    assert sim.truth().pos_ned_m[2] < -0.05


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: dataclasses.replace(VEHICLE_PROFILES["hummingbird"], mass_kg=-1.0), "mass_kg"),
        (
            lambda: dataclasses.replace(VEHICLE_PROFILES["hummingbird"], thrust_coeff_n_s2=math.nan),
            "thrust_coeff",
        ),
        (
            lambda: dataclasses.replace(VEHICLE_PROFILES["hummingbird"], rotor_speed_min_rad_s=900.0),
            "rotor_speed_min",
        ),
        (lambda: dataclasses.replace(VEHICLE_PROFILES["hummingbird"], inertia_zz_kg_m2=0.1), "inertia"),
        (lambda: SensorProfile(flow_noise_rad_s=-0.1), "flow_noise_rad_s"),
        (lambda: SensorProfile(sonar_spike_prob=1.5), "sonar_spike_prob"),
        (lambda: SensorProfile(sonar_below_min_reading_m=0.3), "sonar_below_min_reading_m"),
        (lambda: SensorProfile(sonar_max_m=0.2), "sonar_max_m"),
        (lambda: Mismatch(mass_scale=0.0), "mass_scale"),
        (lambda: BatteryModel(cells=0), "cells"),
        (lambda: BatteryModel(initial_charge_frac=1.2), "initial_charge_frac"),
        (lambda: Wind(steady_ned_m_s=(1.0, 2.0)), "steady_ned_m_s"),  # type: ignore[arg-type]
        (lambda: Wind(gust_tau_s=0.0), "gust_tau_s"),
        (lambda: GroundParams(texture=1.5), "texture"),
        (lambda: PayloadChange(t_s=-1.0, mass_kg=0.1), "t_s"),
        (lambda: default_sim_config(plant_dt_s=0.002), "plant_dt_s"),
        (lambda: default_sim_config(attitude_fc_rate_hz=2000.0), "attitude_fc_rate_hz"),
        (lambda: default_sim_config(sensors=SensorProfile(imu_rate_hz=5000.0)), "imu_rate_hz"),
        (lambda: default_sim_config(initial_pos_ned_m=(0.0, 0.0, 1.0)), "initial_pos_ned_m"),
        (lambda: default_sim_config(payload=PayloadChange(t_s=1.0, mass_kg=-5.0)), "payload"),
        (lambda: default_sim_config("crazyflie"), "vehicle"),
        (lambda: default_sim_config(sensors="perfect"), "sensors"),
        (lambda: default_sim_config(mass_kg=1.0), "mass_kg"),
        (lambda: SimConfig(vehicle="hummingbird"), "vehicle"),  # type: ignore[arg-type]
    ],
)
def test_bad_values_raise_config_error_naming_the_field(make, field):
    with pytest.raises(ConfigError, match=field):
        make()


def test_default_sim_config_overrides():
    cfg = default_sim_config("rotorpy", "ideal", mismatch=Mismatch.none(), yaw0_rad=0.5)
    assert cfg.vehicle is VEHICLE_PROFILES["rotorpy"] and cfg.sensors is SENSOR_PROFILES["ideal"]
    assert cfg.true_vehicle() == cfg.vehicle
    assert cfg.plant_dt_s == 0.001 and 250.0 <= cfg.attitude_fc_rate_hz <= 500.0
    sim = Simulation(cfg, np.random.default_rng(0))
    assert sim.truth().yaw_rad == pytest.approx(0.5) and sim.truth().on_ground


def test_simulation_rejects_wrong_argument_types():
    with pytest.raises(TypeError):
        Simulation(default_sim_config(), 0)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        Simulation({}, np.random.default_rng(0))  # type: ignore[arg-type]
    sim = Simulation(default_sim_config(), np.random.default_rng(0))
    with pytest.raises(ValueError):
        sim.advance_to(math.nan)
    with pytest.raises(ValueError):
        sim.set_state((0.0, 0.0, math.inf))


def test_thrust_to_speed_map_inverts_eq1_within_limits():
    hb = VEHICLE_PROFILES["hummingbird"]
    w = hb.rotor_speed_for_thrust_rad_s(1.5)
    assert hb.thrust_coeff_n_s2 * w**2 == pytest.approx(1.5)
    assert hb.rotor_speed_for_thrust_rad_s(0.0) == hb.rotor_speed_min_rad_s
    assert hb.rotor_speed_for_thrust_rad_s(100.0) == hb.rotor_speed_max_rad_s
