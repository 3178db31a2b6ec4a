"""Estimator unit behaviour: parameters, sample rejection and counters, health, resets, layering."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import Estimator, EstimatorParams, make_estimator

G = 9.80665
MODES = ("paper", "fused")


def _imu(t: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, acc_z: float = -G,
         rate_x: float = 0.0) -> ImuSample:
    return ImuSample(t, roll, pitch, yaw, rate_x, 0.0, 0.0, 0.0, 0.0, acc_z)


def _imu_still(t: float, roll: float, pitch: float) -> ImuSample:
    """A vehicle tilted but not accelerating: specific force = R^T (0, 0, -g)."""
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    return ImuSample(t, roll, pitch, 0.0, 0.0, 0.0, 0.0, G * sp, -G * sr * cp, -G * cr * cp)


def _flow(t: float, q: int = 255, dt: float = 0.01, ix: float = 0.0, iy: float = 0.0, gx: float = 0.0,
          gy: float = 0.0, d: float = 0.7) -> FlowSample:
    return FlowSample(t, dt, ix, iy, gx, gy, 0.0, d, q)


class Hover:
    """Drives an estimator through a take-off to a still hover at ``h_m`` with ideal samples."""

    def __init__(self, est: Estimator, h_m: float = 0.7) -> None:
        self.est = est
        self.h = h_m
        self.t = 0.0
        self.k = 0

    def step(self, *, flow: bool = True, q: int = 255, sonar: bool = True, imu: bool = True,
             sonar_m: float | None = None, vx_m_s: float = 0.0) -> None:
        """Advance 5 ms (IMU 200 Hz, flow every 2nd step, sonar every 20th)."""
        self.t = round(self.t + 0.005, 9)
        self.k += 1
        if imu:
            self.est.on_imu(_imu(self.t))
        if flow and self.k % 2 == 0:
            self.est.on_flow(_flow(self.t, q=q, iy=vx_m_s / self.h * 0.01 if q else 0.0))
        if sonar and self.k % 20 == 0:
            self.est.on_range(RangeSample(self.t, self.h if sonar_m is None else sonar_m))

    def run(self, seconds: float, **kw: object) -> None:
        for _ in range(int(round(seconds / 0.005))):
            self.step(**kw)  # type: ignore[arg-type]

    def airborne(self) -> Hover:
        """Start in the air at the hover height (as if the take-off just ended)."""
        self.est.on_imu(_imu(self.t))
        self.est.set_on_ground(self.t, False)
        # climb through the dead zone quickly in the estimate: feed the hover sonar at once
        self.run(1.0)
        return self


# ----------------------------------------------------------------------------- params


def test_params_defaults_are_valid_and_resolve_gyro_bias_reference_per_mode() -> None:
    assert EstimatorParams(mode="paper").flow_gyro_bias_ref == "highpass"
    assert EstimatorParams(mode="fused").flow_gyro_bias_ref == "attitude"
    assert EstimatorParams(mode="fused", flow_gyro_bias_ref="imu_rate").flow_gyro_bias_ref == "imu_rate"
    p = EstimatorParams()
    assert (p.range_min_m, p.range_max_m) == (0.3, 5.0)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"mode": "kalman"}, "estimator.mode"),
        ({"min_flow_quality": 300}, "estimator.min_flow_quality"),
        ({"min_flow_quality": 1.5}, "estimator.min_flow_quality"),
        ({"flow_timeout_s": -1.0}, "estimator.flow_timeout_s"),
        ({"range_noise_m": math.nan}, "estimator.range_noise_m"),
        ({"range_min_m": 2.0, "range_max_m": 1.0}, "estimator.range_max_m"),
        ({"flow_noise_worst_rad_s": 0.01}, "estimator.flow_noise_worst_rad_s"),
        ({"flow_gyro_source": "magic"}, "estimator.flow_gyro_source"),
        ({"flow_gyro_bias_ref": "gps"}, "estimator.flow_gyro_bias_ref"),
        ({"range_reset_count": 0}, "estimator.range_reset_count"),
        ({"history_len": 2}, "estimator.history_len"),
        ({"max_tilt_rad": 2.0}, "estimator.max_tilt_rad"),
        ({"initially_on_ground": 1}, "estimator.initially_on_ground"),
    ],
)
def test_invalid_params_raise_config_error_naming_the_field(kw: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        EstimatorParams(**kw)


def test_make_estimator_rejects_unknown_overrides() -> None:
    with pytest.raises(ConfigError, match="flow_tmeout_s"):
        make_estimator("fused", flow_tmeout_s=1.0)
    assert make_estimator("paper", min_flow_quality=50).params.min_flow_quality == 50


# ----------------------------------------------------------------------------- rejection counters


@pytest.mark.parametrize("mode", MODES)
def test_non_finite_samples_are_rejected_counted_and_do_not_poison_the_state(mode: str) -> None:
    # given a healthy hover
    est = make_estimator(mode)
    h = Hover(est).airborne()
    before = est.stats()["rejected_nonfinite"]
    # when NaN and inf arrive from every sensor
    est.on_imu(_imu(h.t + 0.001, roll=math.nan))
    est.on_imu(ImuSample(h.t + 0.002, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.inf, 0.0, -G))
    est.on_flow(_flow(h.t, ix=math.nan))
    est.on_flow(FlowSample(h.t, math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 255))
    est.on_range(RangeSample(h.t, math.nan))
    est.on_range(RangeSample(math.nan, 0.7))
    h.run(0.5)
    # then each is counted and the estimate stays finite and healthy
    assert est.stats()["rejected_nonfinite"] == before + 6
    e = est.estimate(h.t)
    assert all(math.isfinite(v) for v in (e.x_m, e.y_m, e.z_m, e.vx_m_s, e.vy_m_s, e.vz_m_s))
    assert e.healthy
    assert e.z_m == pytest.approx(-0.7, abs=0.01)


@pytest.mark.parametrize("mode", MODES)
def test_stale_duplicate_and_out_of_order_samples_are_rejected_and_counted(mode: str) -> None:
    est = make_estimator(mode)
    h = Hover(est).airborne()
    s0 = est.stats()
    t = h.t
    est.on_imu(_imu(t))  # same time as the last IMU sample
    est.on_imu(_imu(t - 0.01))  # older
    est.on_flow(_flow(t - 0.5))  # 0.5 s old: beyond flow_stale_s
    est.on_flow(_flow(t - 0.01))  # older than the last flow processed
    est.on_range(RangeSample(t - 1.0, 0.7))  # beyond range_stale_s
    s1 = est.stats()
    assert s1["stale_imu"] - s0["stale_imu"] == 2
    assert s1["stale_flow"] - s0["stale_flow"] == 2
    assert s1["stale_range"] - s0["stale_range"] == 1
    assert s1["rejected_stale"] - s0["rejected_stale"] == 5


def test_flow_and_range_before_any_imu_are_rejected_not_fused() -> None:
    est = make_estimator("fused")
    est.on_flow(_flow(0.01))
    est.on_range(RangeSample(0.01, 0.7))
    assert est.stats()["rejected_no_attitude"] == 2
    e = est.estimate(0.02)
    assert not e.healthy and e.reason == "no_imu"


@pytest.mark.parametrize("mode", MODES)
def test_low_quality_bad_interval_excess_rate_and_tilt_are_rejected_and_counted(mode: str) -> None:
    est = make_estimator(mode, min_flow_quality=100)
    h = Hover(est).airborne()
    x0 = est.estimate(h.t).x_m
    s0 = est.stats()
    t = h.t + 0.001
    est.on_imu(_imu(t))
    est.on_flow(_flow(t + 0.0001, q=99, iy=0.05))  # low quality (would be 3.5 m/s)
    est.on_flow(_flow(t + 0.0002, q=255, dt=0.0))  # no integration interval
    est.on_flow(_flow(t + 0.0003, q=255, iy=0.03))  # 3 rad/s > SENS_FLOW_MAXR 2.5
    est.on_imu(_imu(t + 0.005, roll=math.radians(60)))
    est.on_imu(_imu(t + 0.025, roll=math.radians(60)))
    est.on_flow(_flow(t + 0.02, q=255, iy=0.001))  # 60 deg tilt over the whole interval
    est.on_range(RangeSample(t + 0.02, 0.7))
    s1 = est.stats()
    assert s1["rejected_low_quality"] - s0["rejected_low_quality"] == 1
    assert s1["rejected_flow_interval"] - s0["rejected_flow_interval"] == 1
    assert s1["rejected_flow_rate"] - s0["rejected_flow_rate"] == 1
    assert s1["rejected_tilt"] - s0["rejected_tilt"] == 2
    assert s1["flow_accepted"] == s0["flow_accepted"]
    assert est.estimate(t + 0.025).x_m == pytest.approx(x0, abs=1e-3)


def test_bad_thrust_is_counted_and_ignored() -> None:
    est = make_estimator("paper")
    est.on_thrust(0.0, math.nan, 0.675)
    est.on_thrust(0.0, 5.0, 0.0)
    est.on_thrust(0.0, -1.0, 0.675)
    assert est.stats()["thrust_rejected"] == 3


def test_stats_has_the_documented_counters() -> None:
    keys = set(make_estimator("fused").stats())
    assert {"rejected_low_quality", "rejected_stale", "rejected_nonfinite", "range_outliers",
            "range_out_of_range", "flow_accepted", "range_accepted", "imu_accepted"} <= keys


# ----------------------------------------------------------------------------- health


@pytest.mark.parametrize("mode", MODES)
def test_on_ground_is_healthy_without_flow_or_sonar_and_z_is_the_floor(mode: str) -> None:
    # given a vehicle on the ground whose camera sees nothing and whose sonar reads below minimum
    est = make_estimator(mode)
    h = Hover(est)
    est.set_on_ground(0.0, True)
    h.run(3.0, q=0, sonar_m=0.05)
    e = est.estimate(h.t)
    # then it is healthy, z = 0 exactly, at rest
    assert e.healthy, e.reason
    assert (e.z_m, e.vz_m_s, e.vx_m_s, e.vy_m_s) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("mode", MODES)
def test_health_reasons_for_each_lost_sensor(mode: str) -> None:
    est = make_estimator(mode, flow_timeout_s=0.5, range_timeout_s=0.5, imu_timeout_s=0.1)
    h = Hover(est).airborne()
    assert est.estimate(h.t).healthy
    # flow quality drops to zero
    h.run(0.3, q=0)
    assert est.estimate(h.t).healthy  # within flow_timeout_s
    h.run(0.4, q=0)
    e = est.estimate(h.t)
    assert (e.healthy, e.reason) == (False, "flow_low_quality")
    # flow comes back
    h.run(0.1)
    assert est.estimate(h.t).healthy
    # flow stops altogether
    h.run(0.7, flow=False)
    assert est.estimate(h.t).reason == "flow_lost"
    h.run(0.1)
    # the sonar stops
    h.run(0.7, sonar=False)
    e = est.estimate(h.t)
    assert (e.healthy, e.reason) == (False, "range_lost")
    h.run(0.2)
    assert est.estimate(h.t).healthy
    # the IMU stops
    assert est.estimate(h.t + 0.2).reason == "imu_stale"


@pytest.mark.parametrize("mode", MODES)
def test_sonar_reading_zero_at_altitude_is_not_taken_for_the_dead_zone(mode: str) -> None:
    # given a hover at 0.7 m whose sonar fails to 0 (PX4-Flow issue #30 / #113)
    est = make_estimator(mode)
    h = Hover(est).airborne()
    h.run(1.0, sonar_m=0.0)
    e = est.estimate(h.t)
    # then z holds and the loss is reported, not bridged as a take-off
    assert e.z_m == pytest.approx(-0.7, abs=0.02)
    assert (e.healthy, e.reason) == (False, "range_lost")
    assert est.stats()["range_out_of_range"] >= 9


@pytest.mark.parametrize("mode", MODES)
def test_dead_zone_bridging_is_bounded_in_time(mode: str) -> None:
    # given a take-off after which the vehicle never climbs out of the sonar's dead zone
    est = make_estimator(mode, dead_zone_max_s=2.0)
    h = Hover(est, h_m=0.15)
    est.on_imu(_imu(0.0))
    est.set_on_ground(0.0, True)
    h.run(0.5, q=0, sonar_m=0.1)
    est.set_on_ground(h.t, False)
    h.run(1.5, q=0, sonar_m=0.1)
    assert est.estimate(h.t).healthy, est.estimate(h.t).reason
    h.run(1.0, q=0, sonar_m=0.1)
    e = est.estimate(h.t)
    assert (e.healthy, e.reason) == (False, "dead_zone_timeout")


@pytest.mark.parametrize("mode", MODES)
def test_starting_in_the_air_waits_for_a_height(mode: str) -> None:
    est = make_estimator(mode, initially_on_ground=False)
    h = Hover(est)
    h.run(0.05, sonar=False)
    e = est.estimate(h.t)
    assert (e.healthy, e.reason) == (False, "no_height")
    h.run(0.3)
    e = est.estimate(h.t)
    assert e.healthy, e.reason
    assert e.z_m == pytest.approx(-0.7, abs=0.01)


def test_fused_position_confidence_grows_while_flow_is_lost() -> None:
    est = make_estimator("fused")
    h = Hover(est).airborne()
    h.run(2.0)
    s_ok = est.estimate(h.t).pos_std_m
    v_ok = est.estimate(h.t).vel_std_m_s
    h.run(2.0, q=0)
    s_lost = est.estimate(h.t).pos_std_m
    v_lost = est.estimate(h.t).vel_std_m_s
    assert s_lost[0] > s_ok[0] and s_lost[1] > s_ok[1]
    assert v_lost[0] > 3 * v_ok[0]
    assert 0.0 < s_ok[2] < 0.02  # z held by the sonar


def test_paper_position_confidence_grows_while_flow_is_lost() -> None:
    est = make_estimator("paper")
    h = Hover(est).airborne()
    s_ok = est.estimate(h.t).pos_std_m
    h.run(1.0, q=0)
    s_lost = est.estimate(h.t).pos_std_m
    assert s_lost[0] > s_ok[0] + 0.2


# ----------------------------------------------------------------------------- resets, conventions


@pytest.mark.parametrize("mode", MODES)
def test_reset_xy_rezeros_position_and_keeps_velocity(mode: str) -> None:
    est = make_estimator(mode)
    h = Hover(est).airborne()
    h.run(2.0, vx_m_s=0.5)
    e = est.estimate(h.t)
    assert e.x_m > 0.7
    est.reset_xy(h.t)
    e2 = est.estimate(h.t)
    assert (e2.x_m, e2.y_m) == (0.0, 0.0)
    assert e2.pos_std_m[0] == 0.0
    assert e2.vx_m_s == pytest.approx(e.vx_m_s)
    h.run(1.0, vx_m_s=0.5)
    assert est.estimate(h.t).x_m == pytest.approx(0.5, abs=0.05)
    assert est.stats()["xy_resets"] == 1


@pytest.mark.parametrize("mode", MODES)
def test_pure_rotation_gives_no_translation(mode: str) -> None:
    # given flow that equals the camera gyro (the PX4 sign check for pure rotation), the vehicle
    # rolling at +0.2 rad/s and pitching at -0.15 rad/s in place (paper without its high-pass
    # bias removal, which by design takes a sustained rotation for an offset)
    est = make_estimator(mode, flow_gyro_bias_ref="none" if mode == "paper" else None)
    h = Hover(est).airborne()
    x0 = est.estimate(h.t)
    t0 = h.t
    for _ in range(100):
        h.t = round(h.t + 0.01, 9)
        est.on_imu(_imu_still(h.t, 0.2 * (h.t - t0), -0.15 * (h.t - t0)))
        est.on_flow(_flow(h.t, ix=0.002, iy=-0.0015, gx=0.002, gy=-0.0015))
    e = est.estimate(h.t)
    assert abs(e.x_m - x0.x_m) < 5e-3 and abs(e.y_m - x0.y_m) < 5e-3


@pytest.mark.parametrize("mode", MODES)
def test_flow_sign_conventions_forward_is_plus_y_flow_right_is_minus_x(mode: str) -> None:
    # given +0.01 rad of integrated_y per 10 ms at 0.7 m (vehicle forward) then -x (vehicle right)
    for ix, iy, axis in ((0.0, 0.01, 0), (-0.01, 0.0, 1)):
        est = make_estimator(mode)
        h = Hover(est).airborne()
        p0 = est.estimate(h.t)
        for _ in range(100):
            h.t = round(h.t + 0.01, 9)
            est.on_imu(_imu(h.t))
            est.on_flow(_flow(h.t, ix=ix, iy=iy))
            if round(h.t * 100) % 10 == 0:
                est.on_range(RangeSample(h.t, 0.7))
        e = est.estimate(h.t)
        moved = (e.x_m - p0.x_m, e.y_m - p0.y_m)
        vel = (e.vx_m_s, e.vy_m_s)
        # 1 rad/s * 0.7 m: 0.7 m/s along +x (forward) or +y (right) at heading 0, for 1 s (the
        # fused filter lags the velocity step a little: its IMU says no acceleration)
        assert vel[axis] == pytest.approx(0.7, abs=0.03), (mode, vel)
        assert 0.6 < moved[axis] < 0.72, (mode, moved)
        assert abs(moved[1 - axis]) < 0.02 and abs(vel[1 - axis]) < 0.02


def test_flow_gyro_source_imu_compensates_with_the_vehicle_rates() -> None:
    # given a camera without gyro (integrated gyro all zero) rolling at 0.5 rad/s in place
    est = make_estimator("fused", flow_gyro_source="imu")
    h = Hover(est).airborne()
    x0 = est.estimate(h.t)
    for _ in range(50):
        h.t = round(h.t + 0.005, 9)
        est.on_imu(_imu(h.t, rate_x=0.5))
        if round(h.t * 1000) % 10 == 0:
            est.on_flow(_flow(h.t, ix=0.005))
    e = est.estimate(h.t)
    assert abs(e.y_m - x0.y_m) < 0.01 and abs(e.vy_m_s) < 0.05


def test_range_from_flow_uses_the_flow_messages_distance() -> None:
    # given a link that carries the distance only inside the flow messages (no RangeSamples)
    est = make_estimator("paper", range_from_flow=True)
    t = 0.0
    est.on_imu(_imu(t))
    est.set_on_ground(t, False)
    for _ in range(100):
        t = round(t + 0.01, 9)
        est.on_imu(_imu(t))
        est.on_flow(_flow(t, d=0.9))
    e = est.estimate(t)
    assert e.healthy, e.reason
    assert e.z_m == pytest.approx(-0.9, abs=1e-6)
    assert est.stats()["range_accepted"] > 50


def test_estimate_is_side_effect_free() -> None:
    est = make_estimator("fused")
    h = Hover(est).airborne()
    a = est.estimate(h.t + 0.003)
    s = est.stats()
    b = est.estimate(h.t + 0.003)
    assert a == b and s == est.stats()


# ----------------------------------------------------------------------------- layering

FORBIDDEN = ("asyncio", "time", "logging.config", "drivers", "sim_backend", "flightstack.runtime")


def test_estimation_package_is_pure() -> None:
    pkg = Path(__file__).resolve().parents[3] / "flightstack" / "estimation"
    files = sorted(pkg.glob("*.py"))
    assert files
    for f in files:
        tree = ast.parse(f.read_text(), filename=str(f))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not any(name == m or name.startswith(m + ".") for m in FORBIDDEN), (f.name, name)


@pytest.mark.parametrize("mode", MODES)
def test_flow_gyro_bias_is_learnt_on_the_ground_in_a_second(mode: str) -> None:
    # given a camera gyro biased by (+0.004, -0.003) rad/s, vehicle at rest on the ground
    est = make_estimator(mode)
    est.set_on_ground(0.0, True)
    t = 0.0
    for _ in range(100):
        t = round(t + 0.01, 9)
        est.on_imu(_imu(t))
        est.on_flow(_flow(t, q=0, gx=0.004 * 0.01, gy=-0.003 * 0.01))
    # then its bias is known before take-off (both modes: paper as the camera's offset removal)
    assert est.flow_gyro_bias_rad_s == pytest.approx((0.004, -0.003), abs=1e-6)
    # and after take-off a hover with that gyro shows no velocity
    est.set_on_ground(t, False)
    for k in range(300):
        t = round(t + 0.01, 9)
        est.on_imu(_imu(t))
        est.on_flow(_flow(t, ix=0.004 * 0.01, iy=-0.003 * 0.01, gx=0.004 * 0.01, gy=-0.003 * 0.01))
        if k % 10 == 0:
            est.on_range(RangeSample(t, 0.7 if k > 100 else 0.25))
    e = est.estimate(t)
    assert abs(e.vx_m_s) < 0.005 and abs(e.vy_m_s) < 0.005


def test_kalman_algebra_matches_the_matrix_form() -> None:
    # the per-axis filter is written out in scalars for speed; check it against F P F' + Q and
    # the textbook update on random positive-definite covariances
    import numpy as np

    from flightstack.estimation.estimator import _kf_predict, _kf_update_p, _kf_update_v

    rng = np.random.default_rng(0)
    for _ in range(50):
        a_ = rng.normal(size=(3, 3))
        p_mat = a_ @ a_.T + 0.1 * np.eye(3)
        x = rng.normal(size=3)
        k = [*x, p_mat[0, 0], p_mat[0, 1], p_mat[0, 2], p_mat[1, 1], p_mat[1, 2], p_mat[2, 2]]
        h, acc, qa, qb = 0.004, float(rng.normal()), 0.01, 1e-4
        _kf_predict(k, acc, h, qa, qb)
        f = np.array([[1, h, -h * h / 2], [0, 1, -h], [0, 0, 1]])
        q = np.array([[qa * h**3 / 3, qa * h**2 / 2, 0], [qa * h**2 / 2, qa * h, 0], [0, 0, qb * h]])
        p2 = f @ p_mat @ f.T + q
        x2 = f @ x + np.array([h * h / 2, h, 0]) * acc
        assert np.allclose(k[:3], x2)
        assert np.allclose([k[3], k[4], k[5], k[6], k[7], k[8]],
                           [p2[0, 0], p2[0, 1], p2[0, 2], p2[1, 1], p2[1, 2], p2[2, 2]])
        for idx, fn in ((1, _kf_update_v), (0, _kf_update_p)):
            kk = list(k)
            hv = np.zeros(3)
            hv[idx] = 1.0
            r, nu = 0.02, float(rng.normal())
            s = float(hv @ p2 @ hv) + r
            fn(kk, nu, s)
            gain = p2 @ hv / s
            p3 = (np.eye(3) - np.outer(gain, hv)) @ p2
            assert np.allclose(kk[:3], x2 + gain * nu)
            assert np.allclose([kk[3], kk[4], kk[5], kk[6], kk[7], kk[8]],
                               [p3[0, 0], p3[0, 1], p3[0, 2], p3[1, 1], p3[1, 2], p3[2, 2]])
