"""Campaign files: validation (one-line errors, exit 2, before anything flies), sampling,
reproducibility from (hash, index), the simulator overrides, Wilson intervals."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.sweep.campaign import apply_sim_overrides, load_campaign, validate_sample
from flightstack.sweep.report import wilson

ROOT = Path(__file__).resolve().parents[3]
SMOKE = ROOT / "missions" / "campaigns" / "smoke.yaml"
ROBUST = ROOT / "missions" / "campaigns" / "robustness.yaml"
BASE = (ROOT / "missions" / "examples" / "takeoff_land.yaml").as_posix()


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(f"name: t\nmissions: [{BASE}]\n" + body)
    return p


BAD = [
    (
        "unknown distribution",
        "samples: 4\nparameters:\n  mass_frac: {gaussian: [0, 1]}\n",
        ":5: parameters.mass_frac.gaussian: unknown distribution 'gaussian'",
    ),
    (
        "negative sample count",
        "samples: -5\nparameters:\n  mass_frac: {uniform: [0, 0.1]}\n",
        ":3: samples: samples must be a positive integer",
    ),
    (
        "parameter that does not exist",
        "samples: 4\nparameters:\n  mass_fraction: {uniform: [0, 0.1]}\n",
        "unknown parameter 'mass_fraction'; did you mean 'mass_frac'?",
    ),
    (
        "simulator field that does not exist",
        "samples: 4\nparameters:\n  simconfig.vehicle.cog_offset_m: {uniform: [0, 0.01]}\n",
        "the simulator has no setting SimConfig.vehicle.cog_offset_m",
    ),
    (
        "10^9-flight grid",
        "parameters:\n"
        + "".join(
            f"  mission.seed_{i}: {{grid: [{', '.join(str(k) for k in range(10))}]}}\n" for i in range(9)
        ),
        "multiplies out to 1,000,000,000 flights",
    ),
    (
        "uniform bounds reversed",
        "samples: 4\nparameters:\n  mass_frac: {uniform: [0.1, 0.0]}\n",
        "high (0) must be above low (0.1)",
    ),
    ("samples missing", "parameters:\n  mass_frac: {uniform: [0, 0.1]}\n", "missing: samples"),
    (
        "out-of-range sample",
        "samples: 4\nparameters:\n  mass_frac: {uniform: [0.5, 0.9]}\n",
        "sim.mismatch.mass_frac",
    ),
]


@pytest.mark.parametrize(("what", "body", "expect"), BAD, ids=[b[0] for b in BAD])
def test_bad_campaign_is_one_line_exit_2_before_flying(
    tmp_path: Path, what: str, body: str, expect: str
) -> None:
    p = _write(tmp_path, body)
    out_dir = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "sweep", str(p), "--out", str(out_dir), "--quiet"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 2, (what, r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len([ln for ln in err if not ln.startswith("sweep: campaign")]) == 1, r.stderr
    assert expect in r.stderr and str(p) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (out_dir / "rows.jsonl").exists()  # nothing flew


def test_smoke_and_robustness_campaigns_are_valid_and_sized() -> None:
    smoke = load_campaign(SMOKE)
    assert 40 <= smoke.total <= 60
    robust = load_campaign(ROBUST)
    assert robust.total >= 2000
    names = set(robust.param_names)
    assert {
        "mass_frac",
        "inertia_frac",
        "thrust_constant_frac",
        "estimator",
        "position_law",
        "fault",
    } <= names
    # the literature spread: mass 0.50-0.72 kg on the 0.675 kg nominal, inertia and k_F +-40 %
    d = {x.name: x for x in robust.distributions}
    lo, hi = d["mass_frac"].args
    assert 0.675 * (1 + lo) == pytest.approx(0.50, abs=0.005) and 0.675 * (1 + hi) == pytest.approx(
        0.72, abs=0.005
    )
    assert d["inertia_frac"].args == (-0.4, 0.4) and d["thrust_constant_frac"].args == (-0.4, 0.4)
    from flightstack.mission.spec import FAULT_NAMES

    assert set(FAULT_NAMES) <= set(d["fault"].args)
    assert set(d["estimator"].args) == {"paper", "fused"} and set(d["position_law"].args) == {"ude", "pid"}
    for i in (0, 1, robust.total // 2, robust.total - 1):  # spot checks; the runner checks all
        validate_sample(robust, robust.sample(i))


def test_a_flight_is_fixed_by_the_campaign_hash_and_index(tmp_path: Path) -> None:
    a = load_campaign(SMOKE)
    b = load_campaign(SMOKE)
    assert a.sha256 == b.sha256
    for i in (0, 7, a.total - 1):
        sa, sb = a.sample(i), b.sample(i)
        assert sa == sb
    # draws differ from one another, cells of one draw share the draw (common random numbers)
    s0, s1, s4 = a.sample(0), a.sample(1), a.sample(a.cells)
    assert s0.params["mass_frac"] == s1.params["mass_frac"] and s0.seed == s1.seed
    assert s0.params["mass_frac"] != s4.params["mass_frac"] and s0.seed != s4.seed
    # any edit of the campaign (or of a base mission) is a different campaign
    edited = tmp_path / "smoke.yaml"
    edited.write_text(SMOKE.read_text().replace("base_seed: 7", "base_seed: 8"))
    text = edited.read_text().replace("../examples/", str(ROOT / "missions/examples") + "/")
    edited.write_text(text.replace("../default.yaml", str(ROOT / "missions/default.yaml")))
    c = load_campaign(edited)
    assert c.sha256 != a.sha256 and c.sample(0).params != a.sample(0).params


def test_sobol_draws_cover_the_ranges_and_choices() -> None:
    c = load_campaign(SMOKE)
    draws = [c.sample(s * c.cells) for s in range(c.samples)]
    mass = [d.params["mass_frac"] for d in draws]
    assert min(mass) >= -0.26 and max(mass) <= 0.07 and max(mass) - min(mass) > 0.2
    assert {d.params["fault"] for d in draws} == {"none", "flow_loss", "sonar_loss"}
    wind = [d.params["wind_north_m_s"] for d in draws]
    assert all(-1.5 <= w <= 1.5 for w in wind)
    noise = [d.params["sensor_noise_scale"] for d in draws]
    assert all(0.5 <= n <= 2.0 for n in noise)


def test_sample_mission_carries_the_parameters_through_the_loader() -> None:
    c = load_campaign(SMOKE)
    i = next(i for i in range(c.total) if c.sample(i).params["fault"] == "flow_loss")
    s = c.sample(i)
    spec = validate_sample(c, s)
    assert spec.sim.mismatch.mass_frac == pytest.approx(s.params["mass_frac"])
    assert spec.sim.wind_ned_m_s[0] == pytest.approx(s.params["wind_north_m_s"])
    assert spec.estimator.mode == s.params["estimator"]
    f = [x for x in spec.faults if x.name == "flow_loss"][-1]
    assert f.start_s == pytest.approx(s.params["fault_start_s"])
    assert f.end_s - f.start_s == pytest.approx(s.params["fault_duration_s"])
    assert dict(s.sim_overrides) == {
        "motor_tau_frac": s.params["motor_tau_frac"],
        "sensor_noise_scale": s.params["sensor_noise_scale"],
    }


def test_sim_overrides_replace_the_simconfig_fields() -> None:
    from sim_backend.config import default_sim_config

    cfg = default_sim_config()
    out = apply_sim_overrides(
        cfg,
        [("motor_tau_frac", 0.5), ("sensor_noise_scale", 2.0), ("flow_latency_s", 0.05), ("moment_constant_frac", -0.1),
         ("simconfig.vehicle.rotor_drag_coeff", 1e-4), ("simconfig.battery.cells", 4)],
    )  # fmt: skip
    assert out.vehicle.motor_tau_up_s == pytest.approx(1.5 * cfg.vehicle.motor_tau_up_s)
    assert out.vehicle.motor_tau_down_s == pytest.approx(1.5 * cfg.vehicle.motor_tau_down_s)
    assert out.sensors.flow_noise_rad_s == pytest.approx(2 * cfg.sensors.flow_noise_rad_s)
    assert out.sensors.sonar_noise_m == pytest.approx(2 * cfg.sensors.sonar_noise_m)
    assert out.sensors.rate_bias_sigma_rad_s == cfg.sensors.rate_bias_sigma_rad_s  # noise, not bias
    assert out.sensors.flow_latency_s == 0.05
    assert out.mismatch.moment_coeff_scale == pytest.approx(0.9)
    assert out.vehicle.rotor_drag_coeff == 1e-4 and out.battery.cells == 4
    assert dataclasses.replace(out) == out  # still a valid SimConfig
    with pytest.raises(ConfigError):
        apply_sim_overrides(cfg, [("sensor_noise_scale", -1.0)])


def test_wilson_interval() -> None:
    lo, hi = wilson(0, 100)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.037, abs=0.001)  # ~3.84/n at k = 0
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.404, abs=0.001) and hi == pytest.approx(0.596, abs=0.001)
    assert wilson(100, 100)[1] == 1.0 and math.isnan(wilson(0, 0)[0])
