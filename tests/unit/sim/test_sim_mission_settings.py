"""The mission's fault magnitudes and sim settings (issue 14 item 10, issue 20 items 7 and 8): how
`faults:` and `sim:` are validated (one line, FILE:LINE: key: ...) and what the simulator is
then built with, including the effective mismatch written to LOG.meta.json."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.mission.schema import load_mission
from flightstack.mission.spec import FAULT_NAMES, FaultSpec
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import open_backend, sim_config
from sim_backend.backend import FAULT_NAMES as BACKEND_FAULTS
from sim_backend.config import Mismatch

ROOT = Path(__file__).resolve().parents[3]
BASE = """name: t
segments:
  - takeoff: {altitude_m: 0.5}
  - hover: {duration_s: 1}
  - land: {}
"""


def _mission(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(BASE + extra)
    return p


def _error(tmp_path: Path, extra: str) -> str:
    p = _mission(tmp_path, extra)
    with pytest.raises(ConfigError) as e:
        load_mission(p)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_every_mission_fault_is_a_simulator_fault() -> None:
    assert set(FAULT_NAMES) == set(BACKEND_FAULTS)


def test_fault_magnitudes_are_read_and_reach_the_simulator(tmp_path: Path) -> None:
    p = _mission(
        tmp_path,
        """faults:
  - {name: motor_efficiency, start_s: 1, end_s: 2, value: 0.65, motor: 3}
  - {name: side_force, start_s: 1.5, value: -4}
  - {name: imu_bias_jump, start_s: 1, gyro_rad_s: 0.02}
  - {name: sonar_spike, start_s: 0.5, end_s: 1, value: 5}
  - {name: gusts, start_s: 0.5, value: 2.5}
  - {name: sonar_stuck, start_s: 0.5}
""",
    )
    spec = load_mission(p)
    f = {x.name: x for x in spec.faults}
    assert (f["motor_efficiency"].value, f["motor_efficiency"].motor) == (0.65, 3)
    assert f["side_force"].value == -4.0 and f["imu_bias_jump"].accel_m_s2 is None
    backend = open_backend(spec, parse_backend_uri("sim"), seed=0, realtime=False)
    windows = {w.name: w for w in backend._faults}
    assert windows["motor_efficiency"].params() == {
        "value": 0.65,
        "motor": 3,
        "gyro_rad_s": None,
        "accel_m_s2": None,
    }
    assert windows["gusts"].value == 2.5 and windows["sonar_stuck"].value is None


@pytest.mark.parametrize(
    ("extra", "where", "problem"),
    [
        ("{name: sonar_stuck, start_s: 1, value: 2}", "faults[0].value", "sonar_stuck takes no value"),
        ("{name: side_force, start_s: 1, motor: 2}", "faults[0].motor", "it takes value"),
        ("{name: motor_efficiency, start_s: 1, value: 0.3}", "faults[0].value", ">= 0.5"),
        ("{name: motor_efficiency, start_s: 1, motor: 5}", "faults[0].motor", "<= 4"),
        ("{name: motor_efficiency, start_s: 1, motor: 1.5}", "faults[0].motor", "integer"),
        ("{name: side_force, start_s: 1, value: 0}", "faults[0].value", "0 N is no fault"),
        ("{name: side_force, start_s: 1, value: 11}", "faults[0].value", "<= 10 N"),
        ("{name: gusts, start_s: 1, value: -1}", "faults[0].value", ">= 0 m/s"),
        ("{name: sonar_spike, start_s: 1, value: .nan}", "faults[0].value", "finite"),
        ("{name: imu_bias_jump, start_s: 1, gyro_rad_s: 1}", "faults[0].gyro_rad_s", "<= 0.5 rad/s"),
        ("{name: imu_bias_jump, start_s: 1, accel_m_s2: yes}", "faults[0].accel_m_s2", "expected a number"),
        ("{name: flood, start_s: 1}", "faults[0].name", "flood"),
    ],
)
def test_bad_fault_magnitudes_are_one_line_errors(
    tmp_path: Path, extra: str, where: str, problem: str
) -> None:
    msg = _error(tmp_path, f"faults:\n  - {extra}\n")
    assert f"m.yaml:7: {where}: " in msg and problem in msg, msg


def test_fault_spec_built_in_code_is_checked_too() -> None:
    FaultSpec(name="gusts", start_s=0.0, value=1.0)
    with pytest.raises(ConfigError, match="sonar_loss takes no value"):
        FaultSpec(name="sonar_loss", start_s=0.0, value=1.0)
    with pytest.raises(ConfigError, match=r"FaultSpec.motor: must be an integer"):
        FaultSpec(name="motor_efficiency", start_s=0.0, motor=2.0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"must be in \[0.5, 1\]"):
        FaultSpec(name="motor_efficiency", start_s=0.0, value=0.2)


def test_a_mismatch_block_zeroes_the_fields_it_does_not_name(tmp_path: Path) -> None:
    default = Mismatch()
    spec = load_mission(_mission(tmp_path, ""))
    m = sim_config(spec).mismatch
    assert (m.mass_scale, m.inertia_scale, m.thrust_coeff_scale) == (
        default.mass_scale,
        default.inertia_scale,
        default.thrust_coeff_scale,
    )
    assert default.mass_scale != 1.0 and default.thrust_coeff_scale != 1.0  # the default has one

    spec = load_mission(_mission(tmp_path, "sim: {mismatch: {mass_frac: 0.2}}\n"))
    m = sim_config(spec).mismatch
    assert (m.mass_scale, m.inertia_scale, m.thrust_coeff_scale) == (1.2, 1.0, 1.0)

    spec = load_mission(_mission(tmp_path, "sim: {mismatch: {}}\n"))
    m = sim_config(spec).mismatch
    assert (m.mass_scale, m.inertia_scale, m.thrust_coeff_scale) == (1.0, 1.0, 1.0)


def test_gust_tau_is_validated_and_reaches_the_wind_model(tmp_path: Path) -> None:
    spec = load_mission(_mission(tmp_path, "sim: {gust_sigma_m_s: 0.5, gust_tau_s: 4.5}\n"))
    w = sim_config(spec).wind
    assert (w.gust_sigma_m_s, w.gust_tau_s) == (0.5, 4.5)
    spec = load_mission(_mission(tmp_path, "sim: {gust_tau_s: 0.5}\n"))
    assert sim_config(spec).wind.gust_tau_s == 0.5
    msg = _error(tmp_path, "sim: {gust_tau_s: 0}\n")
    assert "m.yaml:6: sim.gust_tau_s: must be >= 0.05 s" in msg, msg
    msg = _error(tmp_path, "sim: {gust_tau_s: 61}\n")
    assert "must be <= 60 s" in msg, msg


def test_effective_mismatch_is_in_the_log_meta(tmp_path: Path) -> None:
    p = _mission(tmp_path, "sim: {mismatch: {thrust_constant_frac: -0.05}}\n")
    log = tmp_path / "f.csv"
    out = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "run", str(p), "--log", str(log)],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode in (0, 1), out.stdout + out.stderr
    meta = json.loads(log.with_name(log.name + ".meta.json").read_text())
    mm = meta["sim_mismatch"]
    assert mm["mass_frac"] == 0.0 and mm["inertia_frac"] == 0.0
    assert mm["thrust_constant_frac"] == pytest.approx(-0.05)
