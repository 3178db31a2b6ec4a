"""Sensor models: noise levels, PX4FLOW conventions and quality, sonar behaviour, latency, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_backend.config import SENSOR_PROFILES, GroundParams
from sim_backend.dynamics import euler_to_quat
from sim_backend.sensors import (
    flow_match_probability,
    flow_noise_sigma_rad_s,
    flow_quality_from_blocks,
)
from sim_backend.sim import Simulation

G = 9.80665


def _collect(sim, t_end, step=0.05):
    imu, flow, rng, bat = [], [], [], []
    t = sim.t_s
    while t < t_end - 1e-9:
        t = min(t_end, t + step)
        sim.advance_to(t)
        b = sim.take_samples()
        imu += b.imu
        flow += b.flow
        rng += b.range
        bat += b.battery
    return imu, flow, rng, bat


def _diff_std(x):
    """Std of white noise riding on a slow bias: first differences remove the bias."""
    return float(np.std(np.diff(np.asarray(x))) / math.sqrt(2.0))


def test_imu_noise_matches_profile(analytic_config, hovering):
    # given: the default profile, a vehicle hovering exactly still
    sim = hovering(analytic_config(sensors="default"), z_m=-10.0)
    prof = sim.config.sensors
    # when: 20 s of IMU at 500 Hz
    imu, *_ = _collect(sim, 20.0)
    assert len(imu) == pytest.approx(20.0 * prof.imu_rate_hz, abs=1)
    # then: each channel's white noise within 10 % of configured (truth is constant here)
    for name, sigma in (
        ("roll_rad", prof.attitude_noise_rad),
        ("pitch_rad", prof.attitude_noise_rad),
        ("yaw_rad", prof.attitude_noise_rad),
        ("rate_x_rad_s", prof.rate_noise_rad_s),
        ("rate_y_rad_s", prof.rate_noise_rad_s),
        ("rate_z_rad_s", prof.rate_noise_rad_s),
        ("acc_x_m_s2", prof.accel_noise_m_s2),
        ("acc_y_m_s2", prof.accel_noise_m_s2),
        ("acc_z_m_s2", prof.accel_noise_m_s2),
    ):
        measured = _diff_std([getattr(s, name) for s in imu])
        assert measured == pytest.approx(sigma, rel=0.10), name
    # specific force: at hover the accelerometer reads -g on z (plus bias)
    assert np.mean([s.acc_z_m_s2 for s in imu]) == pytest.approx(-G, abs=5 * prof.accel_bias_sigma_m_s2)


def test_ideal_imu_reads_truth(analytic_config, hovering):
    sim = hovering(
        analytic_config(), z_m=-10.0, q_ned_frd=euler_to_quat(0.0, 0.0, 0.7), rate_frd_rad_s=(0, 0, 0.2)
    )
    imu, *_ = _collect(sim, 0.5)
    s = imu[-1]
    sim2_truth = sim.truth()
    assert s.timestamp_s == sim.t_s
    assert s.yaw_rad == pytest.approx(sim2_truth.yaw_rad, abs=1e-12)
    assert s.rate_z_rad_s == pytest.approx(0.2, abs=1e-12)
    assert (s.acc_x_m_s2, s.acc_y_m_s2, s.acc_z_m_s2) == pytest.approx((0.0, 0.0, -G), abs=1e-9)


@pytest.mark.parametrize("heading_source", [True, False])
def test_yaw_drifts_with_gyro_bias_only_without_heading_source(analytic_config, hovering, heading_source):
    # given: a strongly biased gyro, no noise
    changes = {
        "rate_bias_sigma_rad_s": 0.02,
        "heading_source": heading_source,
        "attitude_walk_rad_s_sqrt_s": 1e-4,
    }
    sim = hovering(analytic_config(sensor_changes=changes), z_m=-10.0, seed=3)
    # when
    imu, *_ = _collect(sim, 20.0)
    bias_z = np.mean([s.rate_z_rad_s for s in imu])  # truth rate is 0
    yaw_err = imu[-1].yaw_rad - sim.truth().yaw_rad
    # then
    assert abs(bias_z) > 0.005
    if heading_source:
        assert abs(yaw_err) < 0.01
    else:
        assert yaw_err == pytest.approx(bias_z * 20.0, rel=0.02)


def test_flow_noise_matches_profile_at_height_and_quality(analytic_config, hovering):
    # given: default sensors, perfect floor (quality 255), hovering still at 1.0 m
    cfg = analytic_config(sensors="default", ground=GroundParams(texture=1.0, lighting=1.0))
    sim = hovering(cfg, z_m=-1.0)
    prof = cfg.sensors
    # when
    _, flow, _, _ = _collect(sim, 30.0)
    # then: 100 Hz, quality 255, rate noise as configured for d = 1 m, q = 255
    assert len(flow) == math.floor((30.0 - prof.flow_latency_s) * prof.flow_rate_hz + 1e-6)
    assert all(f.quality == 255 for f in flow)
    assert all(f.integration_time_s == pytest.approx(0.01) for f in flow)
    sigma = flow_noise_sigma_rad_s(prof, 1.0, 255)
    assert sigma >= prof.flow_noise_rad_s >= 0.05
    for axis in ("integrated_x_rad", "integrated_y_rad"):
        rates = np.array([getattr(f, axis) / f.integration_time_s for f in flow])
        assert np.std(rates) == pytest.approx(sigma, rel=0.10), axis
        assert abs(np.mean(rates)) < 4 * sigma / math.sqrt(len(rates))
    gyro = np.array([f.integrated_xgyro_rad / f.integration_time_s for f in flow])
    assert np.std(gyro) == pytest.approx(prof.flow_gyro_noise_rad_s, rel=0.10)


def test_flow_noise_grows_with_height_and_falling_quality():
    prof = SENSOR_PROFILES["default"]
    assert flow_noise_sigma_rad_s(prof, 3.0, 255) > flow_noise_sigma_rad_s(prof, 1.0, 255)
    assert flow_noise_sigma_rad_s(prof, 1.0, 122) > flow_noise_sigma_rad_s(prof, 1.0, 255)


def test_flow_gyro_turn_on_bias_spread_matches_profile(analytic_config, hovering):
    # given: only the flow gyro's turn-on bias (no noise), many power-ups
    sigma = SENSOR_PROFILES["default"].flow_gyro_bias_sigma_rad_s
    assert sigma >= 0.002
    cfg = analytic_config(sensor_changes={"flow_gyro_bias_sigma_rad_s": sigma})
    biases = []
    for seed in range(300):
        sim = hovering(cfg, z_m=-1.0, seed=seed)
        sim.advance_to(0.011)
        f = sim.take_samples().flow[0]
        biases += [
            f.integrated_xgyro_rad / f.integration_time_s,
            f.integrated_ygyro_rad / f.integration_time_s,
        ]
    # then
    assert np.std(biases) == pytest.approx(sigma, rel=0.10)


@pytest.mark.parametrize(
    ("vel_ned", "yaw", "expect_x", "expect_y"),
    [
        ((1.0, 0.0, 0.0), 0.0, 0.0, +0.5),  # forward -> +Y flow
        ((-1.0, 0.0, 0.0), 0.0, 0.0, -0.5),  # backward -> -Y
        ((0.0, 1.0, 0.0), 0.0, -0.5, 0.0),  # rightward -> -X
        ((0.0, -1.0, 0.0), 0.0, +0.5, 0.0),  # leftward -> +X
        ((0.0, 1.0, 0.0), math.pi / 2, 0.0, +0.5),  # facing east, moving east: forward in the body
    ],
)
def test_px4flow_translation_sign_conventions(analytic_config, hovering, vel_ned, yaw, expect_x, expect_y):
    # given: ideal sensors, 2 m up, constant velocity (no drag), level
    sim = hovering(analytic_config(), z_m=-2.0, vel_ned_m_s=vel_ned, q_ned_frd=euler_to_quat(0.0, 0.0, yaw))
    # when
    _, flow, _, _ = _collect(sim, 0.5)
    f = flow[-1]
    # then: integrated_x = (w_x - v_y/d) dt, integrated_y = (w_y + v_x/d) dt with d = 2 m
    assert f.integrated_x_rad / f.integration_time_s == pytest.approx(expect_x, abs=1e-9)
    assert f.integrated_y_rad / f.integration_time_s == pytest.approx(expect_y, abs=1e-9)
    assert f.integrated_xgyro_rad == pytest.approx(0.0, abs=1e-12)


def test_px4flow_pure_rotation_flow_equals_gyro(analytic_config, hovering):
    # given: rolling and pitching slowly without translation, ideal sensors
    sim = hovering(analytic_config(), z_m=-2.0, rate_frd_rad_s=(0.3, -0.2, 0.0))
    # when: two samples (before the tilted thrust has made much sideways speed)
    _, flow, _, _ = _collect(sim, 0.02)
    # then: rotation-induced flow is the rotation itself (PX4 docs' sign check)
    assert len(flow) == 2
    for f in flow:
        assert f.integrated_x_rad == pytest.approx(f.integrated_xgyro_rad, rel=2e-3)
        assert f.integrated_y_rad == pytest.approx(f.integrated_ygyro_rad, rel=2e-3)
        assert f.integrated_xgyro_rad == pytest.approx(0.3 * f.integration_time_s, rel=1e-2)


def test_flow_distance_is_latest_sonar_reading(analytic_config, hovering):
    sim = hovering(analytic_config(), z_m=-1.5)
    _, flow, rng, _ = _collect(sim, 1.0)
    assert flow[0].distance_m == -1.0 or flow[0].timestamp_s >= rng[0].timestamp_s
    for f in flow:
        earlier = [r for r in rng if r.timestamp_s <= f.timestamp_s]
        if earlier:
            assert f.distance_m == earlier[-1].distance_m
    assert flow[-1].distance_m == pytest.approx(1.5)


@pytest.mark.parametrize(("texture", "lighting"), [(0.0, 1.0), (1.0, 0.0), (0.1, 1.0), (1.0, 0.15)])
def test_flow_quality_zero_over_poor_ground(analytic_config, hovering, texture, lighting):
    # given: moving over an untextured or dark floor
    cfg = analytic_config(sensors="default", ground=GroundParams(texture=texture, lighting=lighting))
    sim = hovering(cfg, z_m=-1.0, vel_ned_m_s=(0.5, 0.0, 0.0))
    # when
    _, flow, _, _ = _collect(sim, 5.0)
    # then: quality 0 and no flow (the firmware zeroes it), gyro still integrated
    assert flow and all(f.quality == 0 for f in flow)
    assert all(f.integrated_x_rad == 0.0 and f.integrated_y_rad == 0.0 for f in flow)
    assert any(f.integrated_xgyro_rad != 0.0 for f in flow)


def test_flow_quality_follows_texture(analytic_config, hovering):
    means = []
    for texture in (0.6, 0.8, 1.0):
        sim = hovering(analytic_config(sensors="default", ground=GroundParams(texture=texture)), z_m=-1.0)
        _, flow, _, _ = _collect(sim, 5.0)
        means.append(np.mean([f.quality for f in flow]))
    assert means[0] < means[1] < means[2] == 255.0
    # quantised like the firmware: 0 or 112..255
    assert flow_quality_from_blocks(10) == 0 and flow_quality_from_blocks(11) == 112
    assert flow_quality_from_blocks(25) == 255
    assert flow_match_probability(1.0, 1.0, 4.0, 4.0) == pytest.approx(0.5)


def test_set_ground_switches_quality_mid_flight(analytic_config, hovering):
    sim = hovering(analytic_config(ground=GroundParams(texture=1.0)), z_m=-1.0)
    _, before, _, _ = _collect(sim, 1.0)
    sim.set_ground(GroundParams(texture=0.0))
    _, after, _, _ = _collect(sim, 2.0)
    assert all(f.quality == 255 for f in before)
    assert all(f.quality == 0 for f in after[2:])


def test_sonar_noise_and_spikes_match_profile(analytic_config, hovering):
    # given: default sonar noise and spikes, sampled fast to get many readings
    prof = SENSOR_PROFILES["default"]
    assert prof.sonar_noise_m >= 0.005 and prof.sonar_rate_hz == pytest.approx(10.0)
    cfg = analytic_config(
        sensor_changes={
            "sonar_noise_m": prof.sonar_noise_m,
            "sonar_spike_prob": prof.sonar_spike_prob,
            "sonar_rate_hz": 500.0,
        }
    )
    sim = hovering(cfg, z_m=-1.2)
    # when
    _, _, rng, _ = _collect(sim, 20.0)
    err = np.array([r.distance_m for r in rng]) - 1.2
    spikes = np.abs(err) > 8 * prof.sonar_noise_m
    # then
    assert len(rng) == pytest.approx(10000, abs=1)
    assert np.std(err[~spikes]) == pytest.approx(prof.sonar_noise_m, rel=0.10)
    assert spikes.mean() == pytest.approx(prof.sonar_spike_prob, abs=0.004)
    assert all(
        prof.sonar_min_m <= r.distance_m <= prof.sonar_max_m for r, s in zip(rng, spikes, strict=True) if s
    )


def test_sonar_reads_zero_beyond_range_and_floor_below(analytic_config, hovering):
    prof = SENSOR_PROFILES["default"]
    # beyond 5 m: the reported PX4FLOW failure, 0
    far = hovering(analytic_config(sensors="default"), z_m=-6.0)
    _, flow, rng, _ = _collect(far, 5.0)
    assert len(rng) == math.floor((5.0 - prof.sonar_latency_s) * prof.sonar_rate_hz)
    assert all(r.distance_m == 0.0 for r in rng)
    assert rng[0].min_distance_m == 0.3 and rng[0].max_distance_m == 5.0
    assert flow[-1].distance_m == 0.0
    # on the ground: reads its below-minimum value, under min_distance_m (invalid)
    ground = Simulation(analytic_config(sensors="default"), np.random.default_rng(0))
    _, _, rng, _ = _collect(ground, 2.0)
    assert rng and all(r.distance_m == prof.sonar_below_min_reading_m < r.min_distance_m for r in rng)


def test_sonar_rate_is_10_hz(analytic_config, hovering):
    sim = hovering(analytic_config(sensors="default"), z_m=-1.0)
    _, _, rng, bat = _collect(sim, 10.0)
    prof = sim.config.sensors
    assert len(rng) == math.floor((10.0 - prof.sonar_latency_s) * 10.0) and len(bat) == 100
    assert np.diff([r.timestamp_s for r in rng]) == pytest.approx(np.full(len(rng) - 1, 0.1))


def test_latency_each_sample_released_after_its_latency(analytic_config, hovering):
    # given: default latencies
    cfg = analytic_config(sensors="default")
    prof = cfg.sensors
    sim = hovering(cfg, z_m=-1.0)
    lat = {
        "imu": prof.imu_latency_s,
        "flow": prof.flow_latency_s,
        "range": prof.sonar_latency_s,
        "battery": prof.battery_latency_s,
    }
    assert prof.flow_latency_s >= 0.01
    seen = {k: 0 for k in lat}
    # when: polled every plant step
    for i in range(1, 1001):
        sim.advance_to(i * 0.001)
        now = sim.t_s
        b = sim.take_samples()
        for kind in lat:
            for s in getattr(b, kind):
                seen[kind] += 1
                # then: taken exactly `latency` before it became available
                assert now - s.timestamp_s == pytest.approx(lat[kind], abs=1e-9), kind
    assert seen["imu"] >= 495 and seen["flow"] >= 97 and seen["range"] >= 9 and seen["battery"] >= 10


def test_battery_samples_report_sagging_pack(analytic_config, hovering):
    from sim_backend.config import BatteryModel

    sim = hovering(analytic_config(sensors="default", battery=BatteryModel(capacity_mah=100.0)), z_m=-100.0)
    _, _, _, bat = _collect(sim, 10.0)
    assert bat[0].voltage_v > bat[-1].voltage_v + 0.1
    assert 0.0 < bat[-1].remaining_frac < bat[0].remaining_frac <= 1.0


def test_faults(analytic_config, hovering):
    sim = hovering(analytic_config(sensors="default"), z_m=-1.0)
    _collect(sim, 0.5)
    for name in ("flow_loss", "sonar_loss", "imu_loss"):
        sim.set_fault(name, True)
    sim.advance_to(0.6)
    sim.take_samples()  # drop samples taken before the faults
    imu, flow, rng, _ = _collect(sim, 2.0)
    assert imu == []
    assert flow and all(f.quality == 0 and f.integrated_x_rad == 0.0 for f in flow)
    assert rng and all(r.distance_m == 0.0 for r in rng)
    for name in ("flow_loss", "sonar_loss", "imu_loss"):
        sim.set_fault(name, False)
    imu, flow, rng, _ = _collect(sim, 3.0)
    assert imu and all(f.quality > 0 for f in flow[3:]) and rng[-1].distance_m > 0.3
    with pytest.raises(ValueError, match="unknown fault"):
        sim.set_fault("gps_loss", True)


def test_steep_tilt_loses_the_ground(analytic_config, hovering):
    # given: 70 deg of roll (the floor is out of the camera's and the sonar's view)
    sim = hovering(analytic_config(), z_m=-1.0, q_ned_frd=euler_to_quat(math.radians(70.0), 0.0, 0.0))
    # when
    _, flow, rng, _ = _collect(sim, 0.25)
    # then
    assert flow and all(f.quality == 0 for f in flow)
    assert rng and all(r.distance_m == 0.0 for r in rng)


def test_sonar_measures_along_its_tilted_axis(analytic_config, hovering):
    sim = hovering(analytic_config(), z_m=-1.0, q_ned_frd=euler_to_quat(0.0, math.radians(20.0), 0.0))
    _, _, rng, _ = _collect(sim, 0.1)
    tr = sim.truth()
    assert rng[-1].timestamp_s == tr.timestamp_s
    expected = -tr.pos_ned_m[2] / (math.cos(tr.roll_rad) * math.cos(tr.pitch_rad))
    assert rng[-1].distance_m == pytest.approx(expected, rel=1e-9)
    assert expected > 1.05
