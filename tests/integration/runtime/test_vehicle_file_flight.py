"""Another airframe is one vehicle file: the Pelican file flies a hover on the lockstep
simulator with the Hummingbird parameter set re-expressed for it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

ROOT = Path(__file__).resolve().parents[3]


def test_the_pelican_vehicle_file_flies_a_hover(tmp_path: Path) -> None:
    mission = tmp_path / "pelican_hover.yaml"
    mission.write_text(
        "name: pelican_hover\n"
        f"vehicle: {ROOT / 'vehicles' / 'pelican.yaml'}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 3}\n  - land\n"
        "expect:\n  no_failsafe: true\n  rmse_m: {x: 0.10, y: 0.10, z: 0.08}\n"
    )
    log = tmp_path / "p.csv"
    res = fly_mission(
        load_mission(mission), mission_path=str(mission), uri=parse_backend_uri("sim"),
        flow_url=None, log_path=log, seed=0, realtime=False,
    )  # fmt: skip
    assert res.exit_code == 0, res.message
    meta = json.loads((tmp_path / "p.csv.meta.json").read_text())
    nominal = meta["parameters"]["vehicle_nominal"]
    assert (nominal["name"], nominal["mass_kg"], nominal["arm_length_m"]) == ("pelican", 1.04, 0.21)
    # the hover (mission rows) holds 0.7 m on the true vehicle, which is 1.1 x 1.04 kg
    with open(log, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["mode"] == "mission"]
    z = [float(r["z_true_m"]) for r in rows[len(rows) // 2 :]]
    assert rows and max(abs(v + 0.7) for v in z) < 0.1
    assert math.isclose(meta["sim_mismatch"]["mass_frac"], 0.1, abs_tol=1e-9)
