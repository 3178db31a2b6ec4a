"""``position=vehicle``: the estimator on PX4's LOCAL_POSITION_NED, pre-arm by position source, and
the ``rc: required | optional`` policy (issue 15 items 2 and 5)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.px4_vehicle_estimate import VehicleEstimator
from flightstack.core.bus import Latest
from flightstack.core.errors import ConfigError
from flightstack.core.types import ImuSample, StateEstimate
from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import build_components

REPO = Path(__file__).resolve().parents[3]
CASE2 = REPO / "missions/paper/case2_hover.yaml"


def _pos(t: float, x: float, y: float, z: float, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0) -> StateEstimate:
    return StateEstimate(t, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _imu(t: float, yaw: float = 0.3) -> ImuSample:
    return ImuSample(t, 0.01, -0.02, yaw, 0.1, 0.2, 0.3, 0.0, 0.0, -9.8)


def test_vehicle_estimate_is_px4s_position_in_the_take_off_frame() -> None:
    # given PX4's EKF2 origin 1.5 m away and its height reading 0.4 m on the floor
    box: Latest[StateEstimate] = Latest()
    est = VehicleEstimator()
    est.bind(box)
    box.publish(_pos(10.0, 1.5, -2.0, 0.4))
    est.on_imu(_imu(10.0))
    est.set_on_ground(10.0, True)
    e = est.estimate(10.0)
    assert (e.x_m, e.y_m, e.z_m) == (1.5, -2.0, 0.0) and e.healthy
    # when the runtime arms (take-off point = origin) and the vehicle climbs 1 m
    est.reset_xy(10.0)
    est.set_on_ground(10.0, False)
    box.publish(_pos(12.0, 1.6, -2.0, -0.6, vx=0.5))
    est.on_imu(_imu(12.0, yaw=0.5))
    e = est.estimate(12.02)
    # then position is relative to the take-off point and floor, carried forward by its velocity,
    # and the attitude is the newest ATTITUDE sample's
    assert e.x_m == pytest.approx(0.1 + 0.5 * 0.02)
    assert e.y_m == pytest.approx(0.0)
    assert e.z_m == pytest.approx(-1.0)
    assert e.vx_m_s == 0.5 and e.yaw_rad == 0.5 and e.healthy
    # extrapolation is bounded (0.1 s), and an old position is lost
    e = est.estimate(12.3)
    assert e.x_m == pytest.approx(0.1 + 0.5 * 0.1)
    assert e.healthy is False or e.reason == "imu_stale"
    est.on_imu(_imu(12.7))
    e = est.estimate(12.7)
    assert not e.healthy and e.reason == "vehicle_position_lost"
    kinds = [k for k, _ in est.take_events()]
    assert "vehicle_frame" in kinds and "vehicle_estimate" in kinds
    assert est.take_events() == []
    s = est.stats()
    assert s["xy_resets"] == 1 and s["position_samples"] >= 2


def test_no_vehicle_position_is_unhealthy_and_flow_is_ignored() -> None:
    est = VehicleEstimator()
    est.bind(Latest())
    est.on_imu(_imu(1.0))
    est.on_flow(None)  # type: ignore[arg-type]
    e = est.estimate(1.0)
    assert not e.healthy and e.reason == "no_vehicle_position"
    assert all(math.isfinite(v) for v in (e.x_m, e.y_m, e.z_m))
    assert est.stats()["flow_ignored"] == 1


def test_build_uses_the_vehicle_estimate_and_skips_flow_prearm_for_position_vehicle() -> None:
    spec = load_mission(str(CASE2))
    c = build_components(spec, parse_backend_uri("px4:udpin://0.0.0.0:14540?position=vehicle"))
    assert isinstance(c.estimator, VehicleEstimator) and not c.uses_companion_estimate
    assert c.describe()["estimator_mode"] == "vehicle"
    c2 = build_components(spec, parse_backend_uri("px4:udpin://0.0.0.0:14540"))
    assert not isinstance(c2.estimator, VehicleEstimator) and c2.uses_companion_estimate

    class _Backend:
        local_position: Latest[StateEstimate] = Latest()

    b = _Backend()
    c.bind_backend(b)
    b.local_position.publish(_pos(0.0, 3.0, 0.0, 0.0))
    c.estimator.on_imu(_imu(0.0))
    c.estimator.set_on_ground(0.0, True)
    # the pre-arm: no flow or sonar needed with the vehicle's estimate, still needed with ours
    kw = dict(
        now_s=0.0, estimate=c.estimator.estimate(0.0), flow_age_s=math.inf, range_age_s=math.inf,
        imu_age_s=0.0, flow_quality=0, link=None, rc=None, battery_v=12.0, attitude_loop_age_s=None,
        position_loop_age_s=0.0, armed=False, on_ground=True,
    )
    failed = c.prearm(c.make_inputs(**kw))
    assert "flow_fresh" not in failed and "sonar_fresh" not in failed
    # each components set builds its own inputs (the vehicle source stands in for flow and sonar)
    failed2 = c2.prearm(c2.make_inputs(**kw))
    assert "flow_fresh" in failed2 and "sonar_fresh" in failed2


def test_rc_optional_skips_pilot_checks_warns_and_is_refused_on_asctec() -> None:
    spec = load_mission(str(CASE2))
    px4 = parse_backend_uri("px4:udpin://0.0.0.0:14540?position=vehicle")
    assert build_components(spec, px4).backend_has_rc  # default: required
    c = build_components(spec, px4, rc="optional")
    assert not c.backend_has_rc and c.rc_policy == "optional"
    assert [k for k, _ in c.startup_events] == ["rc_optional"]
    import dataclasses

    c3 = build_components(dataclasses.replace(spec, rc="optional"), px4)
    assert not c3.backend_has_rc
    with pytest.raises(ConfigError, match="refused on the asctec backend"):
        build_components(spec, parse_backend_uri("asctec:/dev/ttyUSB0"), rc="optional")


def test_rc_key_in_a_mission_and_bad_values_are_invalid_input(tmp_path: Path) -> None:
    text = CASE2.read_text()
    good = tmp_path / "ok.yaml"
    good.write_text(text + "\nrc: optional\n")
    assert load_mission(str(good)).rc == "optional"
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + "\nrc: maybe\n")
    with pytest.raises(ConfigError):
        load_mission(str(bad))
    # the CLI: a one-line error and exit 2, both for the key and for --rc
    fs = str(Path(sys.executable).with_name("flightstack"))
    r = subprocess.run([fs, "check", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = subprocess.run([fs, "run", str(good), "--rc", "sometimes"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--rc" in r.stderr
    r = subprocess.run(
        [fs, "run", str(good), "--backend", "asctec:/dev/null"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "asctec" in (r.stdout + r.stderr) and "Traceback" not in r.stderr
