"""The cross-plant harness (flightstack/bench_peer.py) on RotorPy's Multirotor (the bench extra)."""

from __future__ import annotations

import math

import numpy as np
import pytest

rotorpy = pytest.importorskip("rotorpy")

from flightstack import bench_peer as bp  # noqa: E402
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params  # noqa: E402


def test_rk4_step_agrees_with_rotorpys_own_step() -> None:
    """Our fixed-step integration of RotorPy's dynamics against its solve_ivp step, 0.2 s of a
    tilted, spinning-up vehicle in wind with moments commanded."""
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    s0 = {
        "x": np.zeros(3), "v": np.array([0.5, -0.2, 0.1]), "q": np.array([0.05, -0.03, 0.02, 1.0]) / np.linalg.norm([0.05, -0.03, 0.02, 1.0]),
        "w": np.array([0.3, -0.2, 0.1]), "wind": np.array([2.0, 0.0, 0.0]), "rotor_speeds": np.full(4, 480.0),
    }  # fmt: skip
    veh = Multirotor(quad_params, initial_state=s0, control_abstraction="cmd_ctbm")
    a, b = dict(s0), dict(s0)
    for i in range(100):
        ctl = {"cmd_thrust": 5.5 + 0.5 * math.sin(i * 0.05), "cmd_moment": np.array([0.002, -0.001, 0.0005])}
        a = veh.step(a, ctl, bp.PLANT_DT_S)
        a["wind"] = s0["wind"]
        b = bp._rk4_step(veh, b, ctl)
        b["wind"] = s0["wind"]
    assert np.max(np.abs(a["x"] - b["x"])) < 1e-4
    assert np.max(np.abs(a["q"] - b["q"])) < 1e-4


def test_frames_round_trip() -> None:
    # a pure yaw of +30 deg about RotorPy's z-up axis is -30 deg about NED's z-down axis
    h = math.radians(30.0)
    q = np.array([0.0, 0.0, math.sin(h / 2), math.cos(h / 2)])
    roll, pitch, yaw = bp._euler_ned(q)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12) and yaw == pytest.approx(-h)
    # a positive roll about RotorPy's forward x axis is a positive roll in FRD too
    q = np.array([math.sin(h / 2), 0.0, 0.0, math.cos(h / 2)])
    assert bp._euler_ned(q)[0] == pytest.approx(h)


@pytest.mark.long  # about 40 s on a loaded machine: RotorPy's dynamics in Python
def test_short_circle_paper_and_se3_fly_finite_and_paper_lags() -> None:
    case = bp.PeerCase("circle, 15 s per lap", bp.CIRCLE_15, seconds=12.0)
    se3 = bp.fly_peer_case(case, "se3")
    paper = bp.fly_peer_case(
        case, bp.scaled_for_vehicle(get_params("paper"), NOMINAL_HUMMINGBIRD, bp.peer_nominal())
    )
    assert not se3["diverged"] and not paper["diverged"]
    assert 0.005 < se3["rmse_3d_m"] < 0.05
    assert paper["rmse_3d_m"] > se3["rmse_3d_m"]  # the paper's soft gains and weak feed-forward


@pytest.mark.long  # two 20 s flights of RotorPy's dynamics in Python: minutes on a loaded machine
def test_periodic_variant_below_half_of_se3_in_the_sinusoidal_wind() -> None:
    """Issue 18's periodic-disturbance target: eq 49 at the wind's frequencies against SE3."""
    base = next(c for c in bp.PEER_CASES if c.wind == "sinusoid")
    case = bp.PeerCase(base.name, base.trajectory, wind="sinusoid", wind_m_s=base.wind_m_s,
                       wind_hz=base.wind_hz, seconds=20.0)  # fmt: skip
    se3 = bp.fly_peer_case(case, "se3")
    ((label, ctrl),) = bp.peer_controllers(case, (bp.PERIODIC_LABEL,))
    var = bp.fly_peer_case(case, ctrl)
    assert not var["diverged"]
    assert var["rmse_3d_m"] < 0.5 * se3["rmse_3d_m"], (var["rmse_3d_m"], se3["rmse_3d_m"])
