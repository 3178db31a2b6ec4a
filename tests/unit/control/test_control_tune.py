"""flightstack tune's parts that do not fly: the space, the search, the writer, eq 42, the
tracking PID and the tuned set's registration (issue 18 items 3 and 4)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flightstack.control.params import (
    PARAM_SETS,
    UdeAxisParams,
    get_params,
    params_from_values,
    tracking_pid,
)
from flightstack.tune import flights, freq, space
from flightstack.tune.optimize import tune
from flightstack.tune.writer import write_set


def test_tracking_pid_is_the_ude_channel_with_the_reference_rate() -> None:
    u = UdeAxisParams(lambda_per_s=2.0, k_per_s=3.0, T_s=0.2, b=0.5)
    p = tracking_pid(u)
    assert (p.kp, p.ki, p.kd) == pytest.approx(u.pid_equivalent())
    assert p.ref_rate_weight == 1.0
    # the paper's PID (Case V) keeps derivative on measurement
    assert get_params("paper_case5").x.pid.ref_rate_weight == 0.0


def test_values_map_onto_a_set_with_tracking_pids_everywhere() -> None:
    vals = space.values_of(space.start_vector())
    p = params_from_values(vals)
    assert p.feedforward == "full"
    assert p.x.ude.lambda_per_s == p.y.ude.lambda_per_s == vals["x.lambda_per_s"]
    assert p.x.ude.b == pytest.approx(1.0 / 9.80665)
    for a in ("x", "y", "z", "roll", "pitch", "yaw"):
        assert p.axis(a).pid == tracking_pid(p.axis(a).ude)


def test_values_are_clipped_into_the_bounds() -> None:
    u = [100.0] * len(space.SPACE)
    vals = space.values_of(u)
    for d in space.SPACE:
        assert vals[d.keys[0]] == pytest.approx(d.hi, rel=1e-5)


def test_search_finds_a_known_minimum_within_its_budget() -> None:
    """The optimiser on a model cost (a bowl in log coordinates, minimum away from the start):
    it must improve on the start by a large factor and stay within the budget."""
    target = {d.keys[0]: d.start * 1.6 for d in space.SPACE}
    calls = []

    def model(values: dict, seed: int) -> dict:
        calls.append(seed)
        c = sum(math.log(values[k] / v) ** 2 for k, v in target.items())
        return {"cost": c, "terms": {"bowl": c}}

    res = tune(budget=150, seed=7, evaluate_fn=model)
    assert len(calls) <= 150 and set(calls) == {7}
    start = res["history"][0]["cost"]
    assert res["best"]["cost"] < 0.05 * start
    assert res["best"]["cost"] == min(h["cost"] for h in res["history"])


def test_writer_round_trips_and_keeps_other_sets(tmp_path: Path) -> None:
    path = tmp_path / "tuned_sets.py"
    write_set("a_set", {"x.T_s": 0.3, "feedforward": "full"}, {"seed": 1, "cost": 2.5}, path)
    write_set("b_set", {"x.T_s": 0.4}, {"seed": 2}, path)
    ns: dict = {}
    exec(path.read_text(), ns)
    assert ns["TUNED_SETS"]["a_set"]["values"] == {"x.T_s": 0.3, "feedforward": "full"}
    assert ns["TUNED_SETS"]["b_set"]["provenance"] == {"seed": 2}


def test_shipped_tuned_set_is_registered_with_its_provenance() -> None:
    from flightstack.control.tuned_sets import TUNED_SETS

    entry = TUNED_SETS["tuned_hummingbird"]
    prov = entry["provenance"]
    assert prov["command"].startswith("flightstack tune")
    assert isinstance(prov["seed"], int) and math.isfinite(prov["cost"])
    p = PARAM_SETS["tuned_hummingbird"]
    assert p == get_params("tuned_hummingbird")
    assert p.feedforward == "full"
    assert p.x.pid.ref_rate_weight == 1.0


def test_eq42_first_order_filter_matches_the_pid_form() -> None:
    u = UdeAxisParams(lambda_per_s=2.0, k_per_s=3.0, T_s=0.2, b=0.5)
    w = np.array([0.01, 1.0, 30.0, 500.0])
    ed, nc = freq.responses(u, w)
    s = 1j * w
    lam, k, t = 2.0, 3.0, 0.2
    e_ref = (1.0 / (t * s + 1.0) - 1.0) / ((s + lam) * (s + k))
    c_ref = (lam + k + 1 / t) * s + lam * k + (lam + k) / t + lam * k / (t * s)
    assert ed == pytest.approx(np.abs(e_ref), rel=1e-9)
    assert nc == pytest.approx(0.5 * np.abs(c_ref), rel=1e-9)
    # integral action: |E/D| falls as T w/(lambda k) towards w = 0 (no steady error)
    assert ed[0] == pytest.approx(t * 0.01 / (lam * k), rel=1e-3)
    # on a plant whose input gain is the channel's b, the general form is eq 42 itself
    ed_plant, _ = freq.responses(u, w, b_plant=0.5)
    assert ed_plant == pytest.approx(ed, rel=1e-9)
    # a b far below the plant's (the paper's x, y) leaves a much softer loop on the real plant
    ed_soft, _ = freq.responses(u, w, b_plant=0.5 * 58.0)
    assert ed_soft[1] > 10.0 * ed[1]


def test_eq42_plot_is_written(tmp_path: Path) -> None:
    out = freq.plot(
        {"paper": get_params("paper"), "start": params_from_values(space.values_of(space.start_vector()))},
        str(tmp_path / "eq42.png"),
    )
    assert Path(out).stat().st_size > 10_000


def test_cost_terms_combine_and_failures_dominate() -> None:
    ok = [
        {"flight": "eight_1.8m_s", "worst_rmse_m": 0.04, "saturated_frac": 0.0},
        {"flight": "payload_drop", "drop_peak_m": 0.1, "noise": 1.0, "saturated_frac": 0.0},
        {"flight": "spread_heavy_wind", "worst_rmse_m": 0.05, "saturated_frac": 0.01},
        {"flight": "spread_light", "worst_rmse_m": 0.06, "saturated_frac": 0.0},
    ]
    c = flights.combine(ok)
    assert c["terms"]["spread_rmse_m"] == 0.06 and c["terms"]["saturated_frac"] == 0.01
    expect = (
        0.04 / 0.05 + 0.1 / 0.15 + 0.06 / 0.10 + flights.NOISE_WEIGHT * 1.0 + flights.SATURATION_WEIGHT * 0.01
    )
    assert c["cost"] == pytest.approx(expect)
    bad = [dict(r) for r in ok]
    bad[0]["failed"] = True
    assert flights.combine(bad)["cost"] == pytest.approx(expect + flights.FAILURE_COST)


def test_tune_cli_refuses_bad_input_with_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    from flightstack.cli import main

    for args in (["--name", "paper"], ["--plot", str(tmp_path / "no" / "x.png")]):
        assert main(["tune", *args]) == 2, args  # refused before any flight
    r = subprocess.run([sys.executable, "-m", "flightstack.cli", "tune", "--budget", "0"], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "--budget" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_mission_naming_the_tuned_set_flies_its_feedforward_unless_it_names_one(tmp_path: Path) -> None:
    from flightstack.mission.schema import load_mission
    from flightstack.runtime.backends import parse_backend_uri
    from flightstack.runtime.build import Components

    got = {}
    for key, ctrl in (("set's own", "{params: tuned_hummingbird}"),
                      ("named", "{params: tuned_hummingbird, feedforward: paper}"),
                      ("paper", "{params: paper}")):  # fmt: skip
        path = tmp_path / "m.yaml"
        path.write_text(
            f"name: m\ncontroller: {ctrl}\nsegments:\n  - takeoff: {{altitude_m: 0.7}}\n  - land: {{}}\n"
        )
        got[key] = Components(load_mission(path), parse_backend_uri("sim")).params.feedforward
    assert got == {"set's own": "full", "named": "paper", "paper": "paper"}


def test_bench_peer_section_is_replaced_in_place_and_survives_make_bench(tmp_path: Path) -> None:
    from flightstack.bench_peer import PEER_BEGIN, PEER_END, with_kept_section, write_section

    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\nbody\n")
    write_section(str(doc), f"{PEER_BEGIN}\nold table\n{PEER_END}\n")
    write_section(str(doc), f"{PEER_BEGIN}\nnew table\n{PEER_END}\n")
    text = doc.read_text()
    assert text.count(PEER_BEGIN) == 1 and "new table" in text and "old table" not in text
    assert text.startswith("# Benchmarks\n\nbody\n")
    rerun = with_kept_section(str(doc), "# Benchmarks (re-run)\n")
    assert rerun.startswith("# Benchmarks (re-run)\n") and "new table" in rerun


def test_candidate_missions_carry_the_ground_hold_through_the_tuned_set() -> None:
    """A mission's overrides are per axis: the fixed ground hold reaches a candidate's flights
    only through a set that has it, and a value no set has is refused, not silently dropped."""
    from flightstack.control.params import PARAM_SETS
    from flightstack.core.errors import ConfigError

    assert flights._base_set({"feedforward": "physical"}) == "paper"
    vals = space.values_of(space.start_vector())
    if "tuned_hummingbird" in PARAM_SETS:
        assert flights._base_set(vals) == "tuned_hummingbird"
        assert "params: tuned_hummingbird" in flights.cost_flights(vals)[0].yaml
    with pytest.raises(ConfigError):
        flights._base_set({**vals, "ground_hold_depth_m": 0.5})
