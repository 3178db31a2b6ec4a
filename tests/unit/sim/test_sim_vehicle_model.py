"""The simulator's nominal vehicle is the stack's vehicle model; its true vehicle is that model
times the mission's mismatch, built here in sim_backend only."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import build_components, sim_config
from flightstack.vehicle.file import load_vehicle
from flightstack.vehicle.model import MODELS, VehicleModel
from sim_backend.config import PLANT_TERMS, VEHICLE_PROFILES, VehicleParams, sim_vehicle

ROOT = Path(__file__).resolve().parents[3]


def test_every_profile_is_its_model_plus_plant_terms() -> None:
    assert set(VEHICLE_PROFILES) == set(MODELS)
    for name, model in MODELS.items():
        p = VEHICLE_PROFILES[name]
        assert isinstance(p, VehicleParams) and isinstance(p, VehicleModel)
        assert p.model() == model
        assert p.rotor_drag_coeff == PLANT_TERMS[name]["rotor_drag_coeff"]


def test_a_vehicle_file_flies_its_model_times_the_mismatch(tmp_path: Path) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text(
        "name: t\n"
        f"vehicle: {ROOT / 'vehicles' / 'pelican.yaml'}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 1}\n  - land\n"
        "sim: {mismatch: {mass_frac: 0.2, inertia_frac: -0.1, thrust_constant_frac: 0.05}}\n"
    )
    spec = load_mission(mission)
    pelican = load_vehicle(ROOT / "vehicles" / "pelican.yaml")
    cfg = sim_config(spec)
    # nominal: the model itself (plant terms of the hummingbird entry: no pelican profile)
    assert cfg.vehicle == sim_vehicle(pelican) and cfg.vehicle.model() == pelican
    assert cfg.vehicle.rotor_inertia_kg_m2 == PLANT_TERMS["hummingbird"]["rotor_inertia_kg_m2"]
    true = cfg.true_vehicle()
    assert true.mass_kg == pytest.approx(1.2 * pelican.mass_kg)
    assert true.inertia_xx_kg_m2 == pytest.approx(0.9 * pelican.inertia_xx_kg_m2)
    assert true.thrust_coeff_n_s2 == pytest.approx(1.05 * pelican.thrust_coeff_n_s2)
    assert true.arm_length_m == pelican.arm_length_m
    # and the stack is told the same model
    c = build_components(spec, parse_backend_uri("sim"))
    assert c.vehicle == pelican and c.mixer.vehicle == pelican
    assert (c.mass_kg, c.hover_thrust_n) == (pelican.mass_kg, pelican.hover_thrust_n)
