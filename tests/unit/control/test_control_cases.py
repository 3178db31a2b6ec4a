"""Model-level closed-loop checks of the shipped parameter sets (docs/paper.md#physics-checks).

The full cascade (``Cascade``: UDE position loop 100 Hz -> UDE attitude loop 500 Hz -> mixer)
flies the nonlinear quadrotor of ``control_quad_model`` (rigid body, eqs 6-8, 20 ms rotor lag),
on the true state unless a sonar is named. Figures are estimate versus reference, as the paper
measured; each test prints what it measured (``pytest -s``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.core.disturbances import Disturbance, DisturbanceSet
from flightstack.core.types import Reference
from tests.unit.control.control_quad_model import Sonar, edge_metrics, fly, sinusoid_amplitude

PAPER_PEAKS_M = (0.566, 0.670)  # Case III(a), Sec 5.3.3: -0.566, 0.634 (x); 0.670, -0.634 m (y)
RECOVERY_S = 5.0


def _steps(point_x: str, point_y: str, magnitude: float) -> DisturbanceSet:
    return DisturbanceSet(
        (
            Disturbance(name="x", point=point_x, kind="step", start_s=10.0, end_s=40.0, magnitude=magnitude),
            Disturbance(name="y", point=point_y, kind="step", start_s=25.0, end_s=55.0, magnitude=magnitude),
        )
    )


def _sines(freq_hz: float) -> DisturbanceSet:
    a = math.radians(5.0)
    return DisturbanceSet(
        (
            Disturbance(
                name="x", point="pitch_ref", kind="sinusoid", start_s=10.0, amplitude=a, frequency_hz=freq_hz
            ),
            Disturbance(
                name="y", point="roll_ref", kind="sinusoid", start_s=10.0, amplitude=a, frequency_hz=freq_hz
            ),
        )
    )


def test_case3a_regression_peak_and_recovery_b_xy_in_degrees() -> None:
    """Regression test, not validation: Table 2's x, y ``b`` is read as 0.1 degree of tilt per
    m/s^2 because that reading gives this peak (the SI reading 1/g is unstable); it guards the
    reading. Paper (Sec 5.3.3): peaks -0.566 m (10 s), 0.634 m (40 s) in x, 0.670 m (25 s),
    -0.634 m (55 s) in y, recovery within 5 s; this model: about -0.571, +0.569, +0.571, -0.569 m,
    3.6 s (docs/paper.md, "What the paper-case tests show")."""
    # given the paper set, hover at 0.7 m, 8 deg added to the x (pitch) and y (roll) outputs
    f = fly(get_params("paper"), 80.0, disturbances=_steps("pitch_ref", "roll_ref", math.radians(8.0)))
    lo, hi = 0.75 * PAPER_PEAKS_M[0], 1.25 * PAPER_PEAKS_M[1]
    signs = {10.0: -1, 40.0: 1, 25.0: 1, 55.0: -1}  # the paper's: -0.566, 0.634, 0.670, -0.634
    for name, err, edges in (("x", f.x_m, (10.0, 40.0)), ("y", f.y_m, (25.0, 55.0))):
        for edge in edges:
            peak, rec = edge_metrics(f.t_s, err, edge, edge + 15.0)
            print(f"Case III(a) {name} edge {edge:.0f} s: peak {peak:+.3f} m, recovery {rec:.2f} s")
            # then each peak is within 25 % of the paper's range, with its sign, and recovers in 5 s
            assert lo <= abs(peak) <= hi
            assert math.copysign(1.0, peak) == signs[edge]
            assert rec <= RECOVERY_S
    assert f.saturated_frac == 0.0
    assert np.max(np.abs(f.z_m)) < 0.05


def test_case3b_attitude_torque_steps_are_rejected() -> None:
    # given 0.225 N m (40 % of the maximum) on pitch 10-40 s and roll 25-55 s
    f = fly(get_params("paper"), 80.0, disturbances=_steps("tau_pitch", "tau_roll", 0.225))
    for name, err, edges in (("x", f.x_m, (10.0, 40.0)), ("y", f.y_m, (25.0, 55.0))):
        for edge in edges:
            peak, rec = edge_metrics(f.t_s, err, edge, edge + 15.0)
            print(f"Case III(b) {name} edge {edge:.0f} s: peak {peak:+.3f} m, recovery {rec:.2f} s")
            # then stable and recovered (the paper's peaks are platform-specific: docs/paper.md#physics-checks)
            assert abs(peak) < 0.6
            assert rec <= RECOVERY_S
    assert abs(f.x_m[-100:]).max() < 0.02 and abs(f.y_m[-100:]).max() < 0.02


@pytest.fixture(scope="module")
def case5() -> dict[str, object]:
    out: dict[str, object] = {}
    for law in ("ude", "pid"):
        out[law] = fly(get_params("paper_case5", {"position_law": law}), 130.0, disturbances=_sines(0.1))
    return out


@pytest.mark.slow
def test_case5_ude_internal_model_leaves_a_tenth_of_the_pid_periodic_error(case5: dict) -> None:
    # given 5 deg at 0.1 Hz on the x and y outputs from 10 s; fit from 50 s after the onset
    amps = {}
    for law, f in case5.items():
        for axis, err in (("x", f.x_m), ("y", f.y_m)):
            amps[law, axis] = sinusoid_amplitude(f.t_s, err, 0.1, 60.0, 130.0)
            print(f"Case V {law} {axis}: periodic error amplitude {amps[law, axis]:.4f} m")
    for axis in ("x", "y"):
        # then the PID shows the large periodic error the paper reports (docs/paper.md#physics-checks: about 0.8 m)
        assert 0.5 < amps["pid", axis] < 1.1
        # and the UDE with eq 49 at most a tenth of it
        assert amps["ude", axis] <= 0.1 * amps["pid", axis]


@pytest.mark.slow
def test_case5_notch_is_narrow_a_detuned_disturbance_is_only_partly_rejected() -> None:
    # given the same flight with the disturbance 10 % off the internal model's frequency
    f_ude = fly(get_params("paper_case5"), 130.0, disturbances=_sines(0.11))
    f_pid = fly(get_params("paper_case5", {"position_law": "pid"}), 130.0, disturbances=_sines(0.11))
    ratio = sinusoid_amplitude(f_ude.t_s, f_ude.x_m, 0.11, 60.0, 130.0) / sinusoid_amplitude(
        f_pid.t_s, f_pid.x_m, 0.11, 60.0, 130.0
    )
    print(f"Case V at 0.11 Hz: UDE/PID periodic error {ratio:.3f}")
    # then a sizeable fraction remains (docs/paper.md#physics-checks: about 15 %), unlike the tuned case
    assert 0.05 < ratio < 0.3


def test_case5_ude_and_pid_are_similar_without_the_sinusoid() -> None:
    # given a 2 deg step on the x output (the paper tuned the UDE to match the PID nominally)
    d = DisturbanceSet(
        (
            Disturbance(
                name="x", point="pitch_ref", kind="step", start_s=5.0, end_s=15.0, magnitude=math.radians(2)
            ),
        )
    )
    peaks = {}
    for law in ("ude", "pid"):
        f = fly(get_params("paper_case5", {"position_law": law}), 15.0, disturbances=d)
        peaks[law] = abs(edge_metrics(f.t_s, f.x_m, 5.0, 15.0)[0])
    print(f"Case V nominal 2 deg step: peak UDE {peaks['ude']:.3f} m, PID {peaks['pid']:.3f} m")
    assert 0.75 < peaks["ude"] / peaks["pid"] < 1.33


def _z_settle_s(t: np.ndarray, z_err: np.ndarray, tol_m: float) -> float:
    outside = np.flatnonzero(np.abs(z_err) > tol_m)
    return float(t[outside[-1]]) if outside.size else 0.0


def test_paper_z_loop_is_stable_and_damped_at_a_10hz_sonar() -> None:
    # given the z estimate from a 10 Hz sonar and z_dot by its finite difference, starting 0.2 m
    # below the reference: settling measured without sonar noise, RMSE with 5 mm noise
    results = {}
    for label, b_z in (("paper 0.1 kg", None), ("0.001 x full collective", 0.024), ("SI nominal m", 0.675)):
        p = get_params("paper", None if b_z is None else {"z.b": b_z})
        clean = fly(p, 30.0, sonar=Sonar(rate_hz=10.0, noise_m=0.0), z0_m=-0.5)
        noisy = fly(p, 30.0, sonar=Sonar(rate_hz=10.0, noise_m=0.005, seed=11), z0_m=-0.5)
        late = noisy.t_s >= 15.0
        rmse = float(np.sqrt(np.mean(noisy.z_true_m[late] ** 2)))
        rmse_est = float(np.sqrt(np.mean(noisy.z_m[late] ** 2)))
        settle = _z_settle_s(clean.t_s, clean.z_true_m, 0.01)
        results[label] = (rmse, settle)
        print(
            f"z loop b_z {label}: true RMSE {rmse:.4f} m (estimate {rmse_est:.4f} m),"
            f" 1 cm settling {settle:.1f} s"
        )
    # then the shipped choice settles in a few seconds with millimetre error
    rmse, settle = results["paper 0.1 kg"]
    assert rmse < 0.005 and settle < 6.0
    # the literal fraction-of-collective reading is stable but barely damped, SI nominal is not usable
    assert results["0.001 x full collective"][1] > 2 * settle
    assert results["SI nominal m"][0] > 10 * rmse


def _circle(yaw_rad: float):
    r, period = 0.8, 15.0
    w = 2.0 * math.pi / period

    def ref(t: float) -> Reference:
        c, s = math.cos(w * t), math.sin(w * t)
        return Reference(
            x_m=r * c - r,
            y_m=r * s,
            z_m=-0.7,
            vx_m_s=-r * w * s,
            vy_m_s=r * w * c,
            ax_m_s2=-r * w * w * c,
            ay_m_s2=-r * w * w * s,
            yaw_rad=yaw_rad,
        )

    return ref


def _rmse_xy(f) -> tuple[float, float]:
    late = f.t_s >= 15.0
    return float(np.sqrt(np.mean(f.x_m[late] ** 2))), float(np.sqrt(np.mean(f.y_m[late] ** 2)))


def test_case4_circle_both_feedforwards_and_a_rotated_heading() -> None:
    # given the 1.6 m circle (15 s period) with the paper's and the physical feed-forward
    paper = _rmse_xy(fly(get_params("paper"), 45.0, reference=_circle(0.0)))
    phys = _rmse_xy(fly(get_params("paper", {"feedforward": "physical"}), 45.0, reference=_circle(0.0)))
    turned = _rmse_xy(fly(get_params("paper"), 45.0, reference=_circle(2.0)))
    print(
        f"Case IV RMSE x, y: paper ff {paper[0]:.4f} {paper[1]:.4f} m;"
        f" physical ff {phys[0]:.4f} {phys[1]:.4f} m;"
    )
    print(f"  paper ff at heading 2 rad {turned[0]:.4f} {turned[1]:.4f} m (paper measured 0.033, 0.036 m)")
    # then the paper's law leaves centimetres (b is 58x below 1/g), the physical one about a mm
    assert 0.01 < paper[0] < 0.06 and 0.01 < paper[1] < 0.06
    assert phys[0] < 0.1 * paper[0] and phys[1] < 0.1 * paper[1]
    # and the heading rotation of eq 48 makes the heading irrelevant to the tracking
    assert turned == pytest.approx(paper, rel=0.05)


def test_model_hover_is_exact_without_disturbance() -> None:
    f = fly(get_params("paper"), 10.0, vehicle=NOMINAL_HUMMINGBIRD)
    assert np.max(np.abs(f.x_m)) < 1e-9 and np.max(np.abs(f.z_m)) < 1e-6
