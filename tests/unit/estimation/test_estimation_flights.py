"""Synthetic flights through both estimator modes (the issue's "Must show", estimator side).

Truth comes from a known trajectory and the samples from the issue's sensor model with the
default noise profile (estim_synth.py). Figures are printed (run with ``-s`` to see them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.types import ImuSample
from flightstack.estimation import make_estimator
from tests.unit.estimation.estim_synth import (
    Events,
    Profile,
    Run,
    Truth,
    fly,
    hover_wander,
    make_samples,
    make_truth,
    rms,
)

T_TAKEOFF_S = 2.0
T_CLIMB_S = 3.0
T_HOVER_END_S = T_TAKEOFF_S + T_CLIMB_S + 60.0  # 60 s of hover at 0.7 m
T_DESCEND_S = 3.0
T_TOUCHDOWN_S = T_HOVER_END_S + T_DESCEND_S
T_GROUND_CALL_S = T_TOUCHDOWN_S + 0.3  # the runtime's landed detection, a little later
T_END_S = T_GROUND_CALL_S + 1.0
MODES = ("paper", "fused")


def _hover_traj(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return hover_wander(t, T_TAKEOFF_S, T_CLIMB_S, T_HOVER_END_S, T_DESCEND_S)


def _smooth(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def _excursion_traj(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The hover plus a ~0.2 m/s excursion across the flow dropout window (20-22 s)."""
    x, y, z, yaw = _hover_traj(t)
    return x + 0.4 * _smooth((t - 19.0) / 3.0), y - 0.3 * _smooth((t - 19.5) / 3.0), z, yaw


@pytest.fixture(scope="module")
def hover_truth() -> Truth:
    return make_truth(_hover_traj, T_END_S)


@pytest.fixture(scope="module")
def hover_runs(hover_truth: Truth) -> dict[str, tuple[Run, dict[str, int], Events]]:
    prof = Profile()
    ev = make_samples(hover_truth, prof, seed=7)
    out = {}
    for mode in MODES:
        est = make_estimator(mode)
        run = fly(est, hover_truth, ev, prof, T_TAKEOFF_S, T_GROUND_CALL_S)
        out[mode] = (run, est.stats(), ev)
    return out


def _window(run: Run, a: float, b: float) -> np.ndarray:
    return (run.t >= a) & (run.t < b)


@pytest.mark.parametrize("mode", MODES)
def test_60s_hover_at_0p7m_estimate_drift_is_bounded(mode: str, hover_runs: dict) -> None:
    # given a take-off, 60 s of closed-loop-like hover at 0.7 m and a landing, default noise
    run, stats, ev = hover_runs[mode]
    hov = _window(run, T_TAKEOFF_S + T_CLIMB_S, T_HOVER_END_S)
    e = run.err()[hov]
    ve = run.verr()[hov]
    rmse = [rms(e[:, i]) for i in range(3)]
    peak = [float(np.max(np.abs(e[:, i]))) for i in range(3)]
    final = [float(e[-1, i]) for i in range(3)]
    vrmse = [rms(ve[:, i]) for i in range(3)]
    print(
        f"\n[{mode}] 60 s hover, estimate - truth: RMSE x/y/z = {rmse[0]:.4f}/{rmse[1]:.4f}/{rmse[2]:.4f} m, "
        f"peak {peak[0]:.4f}/{peak[1]:.4f}/{peak[2]:.4f} m, drift at 60 s {final[0]:+.4f}/{final[1]:+.4f} m, "
        f"velocity RMSE {vrmse[0]:.4f}/{vrmse[1]:.4f}/{vrmse[2]:.4f} m/s, flow-gyro bias {ev.flow_bias_rad_s}"
    )
    # then the unobservable horizontal drift stays bounded, z follows the sonar closely
    assert max(peak[0], peak[1]) < 0.10
    assert max(rmse[0], rmse[1]) < 0.06
    assert rmse[2] < 0.01
    assert peak[2] < 0.03
    # and the estimate is healthy through the whole flight (after the first IMU sample)
    assert run.healthy[1:].all(), set(np.array(run.reasons)[~run.healthy])
    # the scripted spikes of the default profile were seen and rejected
    assert stats["range_out_of_range"] > 0
    assert stats["flow_accepted"] > 5000


def test_fused_z_dot_noise_at_most_half_of_paper(hover_runs: dict) -> None:
    # given the same flight through both modes
    noise = {}
    for mode in MODES:
        run = hover_runs[mode][0]
        hov = _window(run, T_TAKEOFF_S + T_CLIMB_S, T_HOVER_END_S)
        noise[mode] = rms(run.verr()[hov, 2])
    print(f"\nz_dot RMS (estimate - truth): paper {noise['paper']:.4f} m/s, fused {noise['fused']:.4f} m/s")
    # then fusing the accelerometer halves the vertical-velocity noise at least
    assert noise["fused"] <= 0.5 * noise["paper"]


@pytest.mark.parametrize("mode", MODES)
def test_take_off_and_landing_through_the_dead_zone_stay_healthy(mode: str, hover_runs: dict) -> None:
    # given the sonar reading below its 0.3 m minimum at both ends of the flight
    run, stats, _ = hover_runs[mode]
    assert stats["range_dead_zone"] > 0
    assert stats["dead_zone_entries"] >= 2
    to = _window(run, T_TAKEOFF_S, T_TAKEOFF_S + 1.5)
    la = _window(run, T_HOVER_END_S + 1.5, T_GROUND_CALL_S)
    e = run.err()
    to_peak = float(np.max(np.abs(e[to, 2])))
    la_peak = float(np.max(np.abs(e[la, 2])))
    print(f"\n[{mode}] dead zone: |z error| peak take-off {to_peak:.4f} m, landing {la_peak:.4f} m")
    # then the estimate stays healthy through take-off and landing
    assert run.healthy[to].all() and run.healthy[la].all()
    # and bridges z: fused on the accelerometer, paper on the (here exact) thrust command
    assert to_peak < (0.03 if mode == "fused" else 0.06)
    # (bounds from 12 seeds: fused <= 0.043 m, paper <= 0.095 m; this seed is typical)
    assert la_peak < (0.05 if mode == "fused" else 0.12)
    # and after the runtime's "on ground" z is exactly the floor
    end = _window(run, T_GROUND_CALL_S + 0.05, T_END_S)
    assert np.all(run.est_pos[end, 2] == 0.0)


def test_paper_dead_zone_thrust_model_mismatch_stays_healthy(hover_truth: Truth) -> None:
    # given commanded thrust 10 % below what the vehicle really produces (nominal-model mismatch)
    prof = Profile(thrust_scale=0.9)
    ev = make_samples(hover_truth, prof, seed=7)
    est = make_estimator("paper")
    run = fly(est, hover_truth, ev, prof, T_TAKEOFF_S, T_GROUND_CALL_S)
    e = run.err()
    to_peak = float(np.max(np.abs(e[_window(run, T_TAKEOFF_S, T_TAKEOFF_S + 2.0), 2])))
    la_peak = float(np.max(np.abs(e[_window(run, T_HOVER_END_S + 1.5, T_GROUND_CALL_S), 2])))
    print(f"\n[paper, thrust -10 %] |z error| peak take-off {to_peak:.4f} m, landing {la_peak:.4f} m "
          f"(the hover-thrust ratio learnt in flight corrects the landing)")
    # then health holds (the open-loop model lags at take-off, the sonar takes over at 0.3 m)
    assert run.healthy[1:].all(), set(np.array(run.reasons)[~run.healthy])
    # and the landing uses the learnt thrust ratio
    assert la_peak < 0.12


@pytest.mark.parametrize("mode", MODES)
def test_sonar_spikes_move_z_by_less_than_1cm(mode: str, hover_truth: Truth) -> None:
    # given the same flight with and without extra single-sample spikes at 0 m, 5 m and in range
    spikes = [(10.03, 0.0), (14.03, 5.0), (18.03, 0.0), (22.03, 5.0), (26.03, 1.6), (30.03, 0.45),
              (34.03, 2.5), (38.03, 0.0), (42.03, 5.0), (46.03, 1.2)]
    clean = Profile(sonar_spike_prob=0.0)
    spiky = Profile(sonar_spike_prob=0.0, sonar_spikes=spikes)
    runs = []
    stats = []
    for prof in (clean, spiky):
        ev = make_samples(hover_truth, prof, seed=11)
        est = make_estimator(mode)
        runs.append(fly(est, hover_truth, ev, prof, T_TAKEOFF_S, T_GROUND_CALL_S))
        stats.append(est.stats())
    dz = np.abs(runs[1].est_pos[:, 2] - runs[0].est_pos[:, 2])
    hov = _window(runs[0], T_TAKEOFF_S + T_CLIMB_S, T_HOVER_END_S)
    print(f"\n[{mode}] sonar spikes: max |z_spiky - z_clean| = {float(np.max(dz[hov])):.5f} m")
    # then z moves by less than 1 cm, and every spike was counted as invalid or outlier
    assert float(np.max(dz[hov])) < 0.01
    added = (stats[1]["range_out_of_range"] + stats[1]["range_outliers"]) - (
        stats[0]["range_out_of_range"] + stats[0]["range_outliers"]
    )
    assert added == len(spikes)
    assert runs[1].healthy[1:].all()


def test_fused_survives_2s_of_quality_0_without_a_jump() -> None:
    # given a 0.2 m/s excursion and flow quality 0 (flow zeroed, as the camera does) for 2 s
    tr = make_truth(_excursion_traj, T_END_S)
    prof = Profile(quality_zero_windows=[(20.0, 22.0)])
    ev = make_samples(tr, prof, seed=5)
    est = make_estimator("fused")
    run = fly(est, tr, ev, prof, T_TAKEOFF_S, T_GROUND_CALL_S)
    i_before = int(round(19.99 * 100))
    i_ret = int(np.argmax(run.t >= 22.0 + prof.flow_latency_s + 0.01))  # first tick with new flow
    e = run.err()[:, :2]
    steps = np.linalg.norm(np.diff(run.est_pos[i_ret - 10:i_ret + 100, :2], axis=0), axis=1)
    drift = float(np.linalg.norm(e[i_ret] - e[i_before]))
    change = float(np.linalg.norm(e[i_ret + 50] - e[i_ret - 1]))
    print(f"\n[fused] 2 s quality 0: dead-reckoning drift {drift:.4f} m, largest 10 ms step after return "
          f"{float(steps.max()):.4f} m, error change across the return {change:.4f} m "
          f"(stats: low quality {est.stats()['rejected_low_quality']})")
    # then the horizontal estimate does not jump when flow returns
    assert float(steps.max()) < 0.05
    assert change < 0.05
    # and the dead reckoning itself stayed close
    assert drift < 0.10
    # and health reports the dropout (after flow_timeout_s) with its reason, and recovers
    dropout = _window(run, 20.6, 22.0)
    assert not run.healthy[dropout].any()
    assert set(np.array(run.reasons)[dropout]) == {"flow_low_quality"}
    assert run.healthy[_window(run, 22.1, 30.0)].all()


def test_paper_freezes_xy_through_quality_0_and_recovers_health() -> None:
    # given the paper pipeline through the same dropout
    tr = make_truth(_excursion_traj, 30.0)
    prof = Profile(quality_zero_windows=[(20.0, 22.0)])
    ev = make_samples(tr, prof, seed=5)
    est = make_estimator("paper")
    run = fly(est, tr, ev, prof, T_TAKEOFF_S, 1e9)
    i0, i1 = int(round(20.1 * 100)), int(round(21.9 * 100))
    # then x, y stop integrating (the camera says nothing), velocity decays to zero
    assert float(np.max(np.abs(run.est_pos[i1, :2] - run.est_pos[i0, :2]))) < 0.01
    assert float(np.max(np.abs(run.est_vel[i1, :2]))) < 0.01
    assert not run.healthy[_window(run, 20.6, 22.0)].any()
    assert run.healthy[_window(run, 22.1, 29.0)].all()


def test_fused_flow_gyro_bias_tracked_against_attitude_despite_biased_imu_gyro() -> None:
    # given an IMU gyro with a 0.01 rad/s bias (5x the flow gyro's) on top of the default profile
    tr = make_truth(_hover_traj, 40.0)
    prof = Profile(flow_gyro_bias_rad_s=0.004)
    ev = make_samples(tr, prof, seed=3)
    biased = []
    for t_del, kind, s in ev.items:
        if isinstance(s, ImuSample):
            s = ImuSample(s.timestamp_s, s.roll_rad, s.pitch_rad, s.yaw_rad, s.rate_x_rad_s + 0.01,
                          s.rate_y_rad_s - 0.01, s.rate_z_rad_s, s.acc_x_m_s2, s.acc_y_m_s2, s.acc_z_m_s2)
        biased.append((t_del, kind, s))
    ev_b = Events(biased, ev.flow_bias_rad_s)
    est = make_estimator("fused")
    fly(est, tr, ev_b, prof, T_TAKEOFF_S, 1e9)
    bx, by = est.flow_gyro_bias_rad_s
    print(f"\n[fused] flow-gyro bias true {ev.flow_bias_rad_s}, estimated ({bx:.5f}, {by:.5f}) rad/s")
    # then the flow-gyro bias is learnt from the drift-free roll/pitch, not the biased IMU rates
    assert abs(bx - ev.flow_bias_rad_s[0]) < 0.001
    assert abs(by - ev.flow_bias_rad_s[1]) < 0.001


def test_paper_mode_heading_rotation_and_scaling_noise_free() -> None:
    # given a noise-free 0.3 m/s straight line at yaw 90 deg (east), no bias, no spikes
    def traj(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        up = _smooth((t - 1.0) / 2.0)
        go = np.clip(t - 5.0, 0.0, 4.0) * 0.3
        return np.zeros_like(t), go * up, -0.8 * up, np.full_like(t, math.pi / 2)

    tr = make_truth(traj, 12.0)
    prof = Profile(flow_noise_rad_s=0.0, flow_gyro_bias_rad_s=0.0, flow_gyro_noise_rad_s=0.0,
                   sonar_noise_m=0.0, sonar_spike_prob=0.0, att_noise_rad=0.0, rate_noise_rad_s=0.0,
                   acc_noise_m_s2=0.0, acc_bias_m_s2=0.0)
    ev = make_samples(tr, prof, seed=0)
    for mode in MODES:
        est = make_estimator(mode)
        run = fly(est, tr, ev, prof, 1.0, 1e9)
        i = int(round(11.5 * 100))
        # then the vehicle's forward motion at heading east shows as +y, 1.2 m
        assert run.est_pos[i, 1] == pytest.approx(1.2, abs=0.02), mode
        assert abs(run.est_pos[i, 0]) < 0.02, mode
        assert run.est_pos[i, 2] == pytest.approx(-0.8, abs=0.01), mode
