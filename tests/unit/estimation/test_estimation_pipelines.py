"""The two pipelines behind one interface (issue 17): construction, the runtime's interface, the
old import paths, and a flight through each that exercises every hook of the contract."""

from __future__ import annotations

import math

import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import (
    Estimator,
    EstimatorParams,
    FusedEstimator,
    PaperEstimator,
    PositionEstimator,
    make_estimator,
)
from flightstack.estimation.pipeline import PipelineContract

G = 9.80665
PIPELINE = {"paper": PaperEstimator, "fused": FusedEstimator}


@pytest.mark.parametrize("mode", ["paper", "fused"])
def test_estimator_and_make_estimator_build_the_pipeline_the_mode_names(mode: str) -> None:
    for est in (Estimator(EstimatorParams(mode=mode)), make_estimator(mode)):
        assert type(est) is PIPELINE[mode]
        assert isinstance(est, Estimator) and isinstance(est, PipelineContract)
        assert est.params.mode == mode


def test_a_pipeline_refuses_the_other_mode() -> None:
    with pytest.raises(ConfigError, match="implements 'paper'"):
        PaperEstimator(EstimatorParams(mode="fused"))
    with pytest.raises(ConfigError, match="implements 'fused'"):
        FusedEstimator(EstimatorParams(mode="paper"))


def test_the_shared_estimator_cannot_be_used_without_a_pipeline() -> None:
    class Half(Estimator):
        MODE = "paper"

    with pytest.raises(TypeError, match="abstract"):
        Half(EstimatorParams(mode="paper"))


def test_every_runtime_estimator_has_the_runtime_interface() -> None:
    from drivers.px4_vehicle_estimate import VehicleEstimator

    for est in (make_estimator("paper"), make_estimator("fused"), VehicleEstimator()):
        assert isinstance(est, PositionEstimator), type(est).__name__


def test_the_old_import_paths_still_work() -> None:
    from flightstack.estimation import estimator as m

    assert m.INTEGRITY_REASONS[0] == "innovation" and m.EVENT_RESET == "estimator_reset"
    assert m.REASON_FLOW_LOST == "flow_lost" and m.REASON_INTEGRITY_PREFIX == "integrity_"
    k = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    m._kf_predict(k, 0.0, 0.5, 0.0, 0.0)
    assert k[0] == 0.5
    assert m.PIPELINES == {"paper": PaperEstimator, "fused": FusedEstimator}


def _fly(est: Estimator, h_hover_m: float = 0.7) -> list[tuple[float, float]]:
    """Ground, take-off through the dead zone, a 0.2 m/s drift north at hover, landing.

    Returns (t, z) every 0.1 s. Flow is perfect (no gyro motion); the sonar reads below its
    minimum under 0.3 m.
    """
    out = []
    t = 0.0
    est.set_on_ground(t, True)
    dt = 0.01
    z = 0.0
    vz = 0.0
    for k in range(1, 1001):
        t = round(k * dt, 9)
        phase_s = t
        if phase_s == 1.0:
            est.reset_xy(t)
            est.set_on_ground(t, False)
        az = 0.0
        if 1.0 <= phase_s < 2.0:
            az = -0.7 if phase_s < 1.5 else 0.7  # climb to 0.175 m ... then on
        elif 2.0 <= phase_s < 3.0:
            az = -1.0 if phase_s < 2.5 else 1.0
        elif 8.0 <= phase_s < 9.0:
            az = 1.7 if phase_s < 8.5 else -1.7
        vz += az * dt
        z += vz * dt
        h = max(-z, 0.0)
        est.on_imu(ImuSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -G + az))
        est.on_thrust(t, 1.2 * (G - az), 1.2)
        vx = 0.2 if 4.0 <= t < 7.0 else 0.0
        iy = vx / max(h, 0.05) * dt
        est.on_flow(FlowSample(t, dt, 0.0, iy, 0.0, 0.0, 0.0, h, 255 if h > 0.1 else 0))
        if k % 10 == 0:
            est.on_range(RangeSample(t, h if h >= 0.3 else 0.2))
            out.append((t, est.estimate(t).z_m))
    est.set_on_ground(t, True)
    return out


@pytest.mark.parametrize("mode", ["paper", "fused"])
def test_each_pipeline_flies_a_take_off_drift_and_landing(mode: str) -> None:
    est = make_estimator(mode)
    zs = dict(_fly(est))
    e = est.estimate(10.0)
    # climbed 0.425 m (through the sonar's dead zone below 0.3 m) and held it
    assert zs[6.0] == pytest.approx(-0.425, abs=0.03)
    st = est.stats()
    # every shared path ran: the dead zone on the way up and down, sonar and flow fused
    assert st["dead_zone_entries"] >= 2 and st["range_accepted"] > 20 and st["flow_accepted"] > 300
    # 3 s at 0.2 m/s north, nothing east; on the ground at the end
    assert e.x_m == pytest.approx(0.6, abs=0.05)
    assert abs(e.y_m) < 1e-9 and e.z_m == 0.0 and e.healthy
    assert math.isfinite(e.pos_std_m[0])
