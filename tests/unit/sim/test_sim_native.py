"""The C simulator kernel (sim_backend._cplant) against the pure-Python reference it was ported
from: same script of commands, same seed, two Simulations, every state array and every sample
compared after each span. The scripts visit every branch of the kernel: motor and attitude mode
(firmware on and off its schedule, mixer saturation, yaw-rate feed-forward), ground rest, lift-off,
a soft and a hard touchdown, payload change, battery sag, gusts, steady wind, step and sinusoid
force disturbances, tilt past the point where the floor is out of view, sonar below its minimum and
above its maximum, each sensor fault, a blank floor (quality 0) and disarm.

Also: the selector's rules (env var, explicit choice, refusal of a stale or mismatched build)."""

from __future__ import annotations

import dataclasses
import math
import os
import types
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pytest

from flightstack.core.disturbances import Disturbance, DisturbanceSet
from sim_backend import native
from sim_backend.config import GroundParams, PayloadChange, Wind, default_sim_config
from sim_backend.sim import Simulation

# Without the C kernel these tests cannot run. For a user without a C compiler that is a skip (the
# stack falls back to the Python reference); on CI (CI=true, as CI services set it) or with
# FLIGHTSTACK_REQUIRE_NATIVE=1 (.ci/run sets it) it is a failure, so CI cannot pass without it.
REQUIRE_NATIVE_ENV = "FLIGHTSTACK_REQUIRE_NATIVE"


def native_required(env: Mapping[str, str] = os.environ) -> bool:
    """Whether a missing C kernel fails these tests instead of skipping them."""
    flag = env.get(REQUIRE_NATIVE_ENV, "").strip().lower()
    return env.get("CI", "").strip().lower() == "true" or flag not in ("", "0", "false", "no")


@pytest.fixture(autouse=True)
def _c_kernel_built() -> None:
    if native._import_c() is not None:
        return
    if native_required():
        pytest.fail(
            f"the C simulator kernel (sim_backend._cplant) is not built, and CI=true or "
            f"{REQUIRE_NATIVE_ENV} demands it: `make build` with a C compiler (cc) installed"
        )
    pytest.skip(
        "C kernel not built (no C compiler at install?): the C-vs-Python equivalence is not checked "
        f"here; CI=true or {REQUIRE_NATIVE_ENV}=1 makes this a failure"
    )

# Agreement demanded. The C file repeats the Python operations in the same order with the same libm
# (and no FMA contraction), so on x86-64 the two agree bit for bit; the bound leaves room for a
# platform whose libm differs in the last place, and is far below anything physical.
REL_TOL = 1e-12


def _pair(seed: int = 7, **overrides: Any) -> tuple[Simulation, Simulation]:
    cfg = default_sim_config(**overrides)
    return (
        Simulation(cfg, np.random.default_rng(seed), kernel="c"),
        Simulation(cfg, np.random.default_rng(seed), kernel="python"),
    )


def _arrays(sim: Simulation) -> dict[str, np.ndarray]:
    return {"S": sim._S, "I": sim._I, "FS": sim._FS}


def _assert_same(c: Simulation, py: Simulation, where: str) -> float:
    """Assert every state array and the samples handed out agree; return the worst relative error."""
    worst = 0.0
    for name, a in _arrays(c).items():
        b = _arrays(py)[name]
        if name == "I":
            assert np.array_equal(a, b), f"{where}: I differs at {np.nonzero(a != b)[0].tolist()}"
            continue
        assert np.array_equal(np.isnan(a), np.isnan(b)), f"{where}: {name} NaN pattern differs"
        a, b = np.nan_to_num(a, nan=0.0), np.nan_to_num(b, nan=0.0)
        diff = np.abs(a - b)
        scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
        rel = float(np.max(diff / scale))
        assert rel <= REL_TOL, f"{where}: {name}[{int(np.argmax(diff / scale))}] differs by {rel:.3g}"
        worst = max(worst, rel)
    bc, bp = c.take_samples(), py.take_samples()
    for kind in ("imu", "flow", "range", "battery"):
        sc, sp = getattr(bc, kind), getattr(bp, kind)
        assert len(sc) == len(sp), f"{where}: {len(sc)} vs {len(sp)} {kind} samples"
        for x, y in zip(sc, sp, strict=True):
            vx = np.array([float(v) for v in dataclasses.astuple(x)])
            vy = np.array([float(v) for v in dataclasses.astuple(y)])
            np.testing.assert_allclose(vx, vy, rtol=REL_TOL, atol=REL_TOL, err_msg=f"{where}: {kind}")
    return worst


Step = tuple[float, Callable[[Simulation], None] | None]


def _run(c: Simulation, py: Simulation, script: list[Step]) -> float:
    worst = 0.0
    for t_s, action in script:
        for sim in (c, py):
            if action is not None:
                action(sim)
            sim.advance_to(t_s)
        worst = max(worst, _assert_same(c, py, f"t={t_s:.3f}"))
    return worst


def _hover_w(sim: Simulation, scale: float = 1.0) -> tuple[float, float, float, float]:
    w = sim.hover_rotor_speed_rad_s() * scale
    return (w, w, w, w)


def test_motor_mode_takeoff_disturbances_faults_and_hard_landing() -> None:
    forces = DisturbanceSet(
        (
            Disturbance(name="push", point="force_x", kind="step", start_s=0.4, end_s=0.9, magnitude=0.8),
            Disturbance(
                name="wave", point="force_y", kind="sinusoid", start_s=0.2, amplitude=0.5, frequency_hz=2.0
            ),
            Disturbance(name="lift", point="force_z", kind="step", start_s=1.0, end_s=1.2, magnitude=-1.0),
        )
    )
    c, py = _pair(
        forces=forces,
        wind=Wind(steady_ned_m_s=(1.0, -0.5, 0.1), gust_sigma_m_s=0.8, gust_tau_s=0.5),
        payload=PayloadChange(t_s=0.7, mass_kg=0.05),
    )

    def spin(
        scale: float, diff: tuple[float, float, float, float] = (0, 0, 0, 0)
    ) -> Callable[[Simulation], None]:
        def act(sim: Simulation) -> None:
            w = sim.hover_rotor_speed_rad_s() * scale
            sim.command_motors(tuple(w + d for d in diff))  # type: ignore[arg-type]

        return act

    script: list[Step] = [
        (0.05, None),  # disarmed on the ground: sonar below its minimum, rotors still
        (0.10, lambda s: s.set_armed(True)),
        (0.30, spin(0.9)),  # resting: thrust below weight
        (0.60, spin(1.25)),  # lift-off
        (0.80, spin(1.05, (0.0, 30.0, 0.0, -30.0))),  # roll torque + yaw from the pair imbalance
        (1.00, lambda s: s.set_fault("flow_loss", True)),
        (1.10, lambda s: s.set_fault("sonar_loss", True)),
        (1.20, lambda s: s.set_fault("imu_loss", True)),
        (1.30, lambda s: [s.set_fault(f, False) for f in ("flow_loss", "sonar_loss", "imu_loss")]),
        (1.40, lambda s: s.set_ground(GroundParams(texture=0.0, lighting=1.0))),  # blank floor
        (1.50, lambda s: s.set_ground(GroundParams())),
        (2.50, spin(0.2)),  # fall: a hard touchdown, then rest level
        (2.80, lambda s: s.set_armed(False)),
        (3.00, None),
    ]
    worst = _run(c, py, script)
    assert c.touchdowns >= 1 and c.hard_landing, "script must reach a hard touchdown"
    assert worst <= REL_TOL


def test_attitude_mode_firmware_saturation_tilt_and_soft_landing() -> None:
    c, py = _pair(seed=11)

    def att(roll_deg: float, pitch_deg: float, yaw_deg: float, thrust_scale: float, ff: float | None = None):
        def act(sim: Simulation) -> None:
            t = sim.mass_kg * 9.80665 * thrust_scale
            sim.command_attitude(
                math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg), t, ff
            )

        return act

    script: list[Step] = [
        (0.02, lambda s: s.set_armed(True)),
        (0.30, att(0, 0, 0, 0.2)),  # below the firmware's flying threshold: integrators held at 0
        (0.90, att(0, 0, 0, 1.3)),  # take off
        (1.20, att(8, -5, 20, 1.0, 0.5)),  # tilt + yaw with feed-forward
        (1.40, att(70, 0, 0, 1.0)),  # beyond 60 deg: floor out of view, roll/pitch saturate the mixer
        (1.60, att(0, 0, -170, 3.0)),  # thrust far above the rotors' maximum, yaw the long way
        (1.80, att(0, 0, 0, 0.0)),  # thrust zero: collective shifted, no air mode
        (2.10, att(0, 0, 0, 0.9)),
        (3.50, att(0, 0, 0, 0.9)),  # descend: touchdown
        (3.60, lambda s: s.set_armed(False)),
        (3.70, None),
    ]
    worst = _run(c, py, script)
    assert c.touchdowns >= 1
    assert c.kernel == "c" and py.kernel == "python"
    assert worst <= REL_TOL


def test_high_altitude_sonar_out_of_range_and_battery_drain() -> None:
    # Start high (sonar beyond its maximum) with a nearly empty pack, so the voltage curve's
    # lower segments and the speed gain are exercised, then hover.
    from sim_backend.config import BatteryModel

    c, py = _pair(
        seed=3, battery=BatteryModel(initial_charge_frac=0.03, capacity_mah=50.0, speed_voltage_exponent=1.5)
    )
    for sim in (c, py):
        sim.set_armed(True)
        sim.set_state((0.0, 0.0, -7.0), rotor_speed_rad_s=_hover_w(sim))
        sim.command_motors(_hover_w(sim))
    worst = _run(c, py, [(0.5, None), (1.5, None), (2.5, lambda s: s.command_motors(_hover_w(s, 1.02)))])
    assert c.battery_voltage_v < 3 * 3.55
    assert worst <= REL_TOL


def test_measured_heading_wraps_across_pi_the_same_in_c_and_python() -> None:
    # Hover facing south, the measured yaw (truth + bias + noise) on both sides of +-pi, so the
    # IMU's wrap (flightstack.core.rotation.wrap_pi and its C mirror) takes its out-of-range path.
    from flightstack.core.rotation import euler_to_quat

    c, py = _pair(seed=5)
    for sim in (c, py):
        sim.set_armed(True)
        sim.set_state((0.0, 0.0, -1.0), q_ned_frd=euler_to_quat(0.0, 0.0, math.pi - 1e-6),
                      rotor_speed_rad_s=_hover_w(sim))  # fmt: skip
        sim.command_motors(_hover_w(sim))
    worst = 0.0
    yaws: list[float] = []
    for t_s in (0.25, 0.5, 0.75, 1.0):
        for sim in (c, py):
            sim.advance_to(t_s)
        yc = [x.yaw_rad for x in c.take_samples().imu]
        yp = [x.yaw_rad for x in py.take_samples().imu]
        assert yc == yp, f"t={t_s:.2f}: measured yaw differs"
        yaws += yc
        worst = max(worst, _assert_same(c, py, f"t={t_s:.2f}"))
    assert worst <= REL_TOL
    assert all(-math.pi <= y < math.pi for y in yaws)
    assert min(yaws) < -3.0 and max(yaws) > 3.0  # both sides of the wrap were measured


def test_run_steps_arguments_are_checked() -> None:
    from sim_backend import _cplant  # type: ignore[attr-defined]
    from sim_backend.layout import ND, NI, NP, NS, OUT_WIDTH
    from sim_backend.vehicle_fc import NFP, NFS

    ok = {
        "S": np.zeros(NS),
        "I": np.zeros(NI, dtype=np.int64),
        "P": np.zeros(NP),
        "FP": np.zeros(NFP),
        "FS": np.zeros(NFS),
        "D": np.zeros((0, ND)),
        "NRM": np.zeros(10),
        "OUT": np.zeros((8, OUT_WIDTH)),
    }

    def call(n: int = 1, **bad: Any) -> Any:
        a = {**ok, **bad}
        return _cplant.run_steps(n, a["S"], a["I"], a["P"], a["FP"], a["FS"], a["D"], a["NRM"], a["OUT"])

    with pytest.raises(TypeError, match="I must be a 1-D int64"):
        call(I=np.zeros(NI))
    with pytest.raises(ValueError, match="S has 3"):
        call(S=np.zeros(3))
    with pytest.raises(ValueError, match="OUT has 8 rows.*needs at least 12"):
        call(3)
    with pytest.raises(TypeError, match="writable"):
        ro = np.zeros(NS)
        ro.flags.writeable = False
        call(S=ro)
    with pytest.raises(TypeError, match="D must be a 2-D"):
        call(D=np.zeros((1, ND + 1)))
    with pytest.raises(ValueError, match="n_steps"):
        call(-1)


# ----------------------------------------------------------------------------- selector


def test_selector_env_and_explicit_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(native.KERNEL_ENV, "python")
    assert native.resolve()[0] == "python"
    assert native.resolve("c")[0] == "c"
    monkeypatch.setenv(native.KERNEL_ENV, "fortran")
    with pytest.raises(
        native.SimKernelError, match=r"FLIGHTSTACK_SIM_KERNEL: must be one of auto, c, python"
    ):
        native.resolve()
    monkeypatch.delenv(native.KERNEL_ENV)
    assert native.resolve()[0] == "c"


def test_selector_refuses_a_stale_or_mismatched_build(monkeypatch: pytest.MonkeyPatch) -> None:
    real = native._import_c()
    assert native.check_build(real, native.source_sha256()) is None
    stale = native.check_build(real, "0" * 64)
    assert stale is not None and "different _cplant.c" in stale
    monkeypatch.setattr(native, "source_sha256", lambda path=native.C_SOURCE: "0" * 64)
    with pytest.raises(native.SimKernelError, match="make build"):
        native.resolve("auto")

    layout = dict(real.layout())
    layout["S_IMU"] += 1
    fake = types.SimpleNamespace(
        SOURCE_SHA256="x", layout=lambda: layout, SCALAR_CONSTANTS=dict(real.SCALAR_CONSTANTS)
    )
    problem = native.check_build(fake, None)  # no source shipped: hash not checked, layout is
    assert problem is not None and "S_IMU" in problem


def test_selector_falls_back_to_the_reference_when_not_built(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(native, "_import_c", lambda: None)
    monkeypatch.setattr(native, "_warned_fallback", False)
    assert native.resolve("auto")[0] == "python"
    assert native.resolve("auto")[0] == "python"
    err = capsys.readouterr().err
    assert err.count("C simulator kernel not built") == 1 and "make build" in err
    with pytest.raises(native.SimKernelError, match="not built"):
        native.resolve("c")


# ----------------------------------------------------------------------------- injected faults


def _fault(name: str, on: bool, **kw: Any) -> Callable[[Simulation], None]:
    def act(sim: Simulation) -> None:
        sim.set_fault(name, on, **kw)

    return act


def test_fault_branches_sensor_and_plant_faults() -> None:
    """Every fault kind of Simulation.set_fault switched on and off in flight, in motor mode, with
    the gusts fault starting from a calm configuration (so its end takes the decay branch)."""
    c, py = _pair(seed=5)

    def hover(scale: float = 1.0) -> Callable[[Simulation], None]:
        return lambda s: s.command_motors(_hover_w(s, scale))

    script: list[Step] = [
        (0.02, lambda s: s.set_armed(True)),
        (0.90, hover(1.3)),  # climb into the sonar's range
        (1.20, hover(1.0)),
        (1.40, _fault("sonar_stuck", True)),
        (1.70, _fault("sonar_stuck", False)),
        (1.75, _fault("sonar_spike", True, value=8.0)),  # 80 % of readings are spikes
        (2.60, _fault("sonar_spike", False)),
        (2.65, _fault("flow_quality_collapse", True)),
        (2.95, _fault("flow_quality_collapse", False)),
        (3.00, _fault("imu_frozen", True)),
        (3.10, _fault("imu_frozen", False)),
        (3.15, _fault("imu_bias_jump", True, gyro_rad_s=0.02, accel_m_s2=-0.3)),
        (3.30, _fault("imu_bias_jump", False)),
        (3.35, _fault("motor_efficiency", True, value=0.6, motor=2)),
        (3.55, _fault("motor_efficiency", False)),
        (3.60, _fault("side_force", True, value=-3.0)),
        (3.80, _fault("side_force", False)),
        (3.85, _fault("gusts", True, value=1.5)),
        (4.10, _fault("gusts", False)),  # from here the last gust decays without draws
        (4.30, None),
    ]
    worst = _run(c, py, script)
    assert worst <= REL_TOL
    assert not c.on_ground
    assert np.any(c._S[31:34] != 0.0), "the gust must still be decaying at the end"


def test_fault_branches_edge_cases() -> None:
    """sonar_stuck before the first reading, a spike when the far-from-truth band covers the whole
    (shortened) sonar range, and a frozen IMU over an IMU loss."""
    from sim_backend.config import SENSOR_PROFILES

    sensors = dataclasses.replace(SENSOR_PROFILES["default"], sonar_max_m=1.5)
    c, py = _pair(seed=9, sensors=sensors)
    for sim in (c, py):
        sim.set_fault("sonar_stuck", True)
        sim.set_armed(True)
        sim.set_state((0.0, 0.0, -0.8), rotor_speed_rad_s=_hover_w(sim))
        sim.command_motors(_hover_w(sim))
    script: list[Step] = [
        (0.30, None),  # stuck from the start: reads 0 (no reading yet)
        (0.35, _fault("sonar_stuck", False)),
        (0.40, _fault("sonar_spike", True, value=10.0)),  # every reading a spike: band covers 0.3..1.5
        (1.00, _fault("sonar_spike", False)),
        (1.05, _fault("imu_loss", True)),
        (1.10, _fault("imu_frozen", True)),
        (1.15, _fault("imu_loss", False)),
        (1.30, None),
    ]
    worst = _run(c, py, script)
    assert worst <= REL_TOL


@pytest.mark.parametrize(
    ("env", "required"),
    [
        ({}, False),
        ({"CI": "true"}, True),
        ({"CI": "false"}, False),
        ({REQUIRE_NATIVE_ENV: "1"}, True),
        ({REQUIRE_NATIVE_ENV: "0"}, False),
        ({REQUIRE_NATIVE_ENV: ""}, False),
    ],
)
def test_missing_kernel_fails_on_ci_and_when_required(env: dict[str, str], required: bool) -> None:
    assert native_required(env) is required
