"""The mission's ``vehicle:`` key and vehicle files: a named model, a file or inline values give
the model; every bad value is one ``FILE:LINE: KEY: problem`` line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.mission.schema import load_mission
from flightstack.vehicle.file import load_vehicle
from flightstack.vehicle.model import HUMMINGBIRD, MODELS, ROTORPY, VehicleModel

ROOT = Path(__file__).resolve().parents[3]
PELICAN = ROOT / "vehicles" / "pelican.yaml"
LINE_RE = re.compile(r"^(?P<file>[^\n]+?):(?P<line>\d+): (?P<key>[^:\n]+): (?P<problem>[^\n]+)$")
BODY = "name: t\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 1}\n  - land\n"


def _mission(tmp_path: Path, vehicle_yaml: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(BODY + vehicle_yaml)
    return p


def _error(path: Path, loader=load_mission) -> re.Match[str]:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError) as info:
        loader(path)
    text = str(info.value)
    m = LINE_RE.match(text)
    assert m is not None, f"not one FILE:LINE: KEY: problem line: {text!r}"
    return m


def test_no_key_and_a_name_give_the_named_models(tmp_path: Path) -> None:
    assert load_mission(_mission(tmp_path, "")).vehicle_model is HUMMINGBIRD
    spec = load_mission(_mission(tmp_path, "vehicle: rotorpy\n"))
    assert (spec.vehicle, spec.vehicle_model) == ("rotorpy", ROTORPY)


def test_the_example_file_is_the_pelican_in_si(tmp_path: Path) -> None:
    v = load_vehicle(PELICAN)
    assert (v.name, v.layout, v.mass_kg, v.arm_length_m) == ("pelican", "+", 1.04, 0.21)
    assert (v.inertia_xx_kg_m2, v.inertia_zz_kg_m2) == (0.01, 0.02)
    assert v.moment_coeff_nm_s2 / v.thrust_coeff_n_s2 == pytest.approx(0.016)
    assert v.motor_tau_up_s < v.motor_tau_down_s
    # a mission finds it relative to its own folder
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "p.yaml").write_text(PELICAN.read_text())
    spec = load_mission(_mission(tmp_path, "vehicle: vehicles/p.yaml\n"))
    assert spec.vehicle_model == v and spec.vehicle == "pelican"


def test_inline_values_over_a_base(tmp_path: Path) -> None:
    spec = load_mission(_mission(tmp_path, "vehicle:\n  base: hummingbird\n  name: heavy\n  mass_kg: 0.8\n"))
    v = spec.vehicle_model
    assert isinstance(v, VehicleModel) and spec.vehicle == "heavy"
    assert v.mass_kg == 0.8
    assert v.values() | {"mass_kg": 0.675, "name": "hummingbird"} == HUMMINGBIRD.values()


@pytest.mark.parametrize(
    ("vehicle_yaml", "line", "key", "problem"),
    [
        ("vehicle: crazyflie\n", 6, "vehicle", r"'crazyflie' is not one of hummingbird, rotorpy, boucek"),
        ("vehicle: nowhere.yaml\n", 6, "vehicle", r"vehicle file .*nowhere.yaml' not found"),
        ("vehicle: {base: hummingbird, mass_g: 700}\n", 6, "vehicle.mass_g", r"unknown key; did you mean"),
        ("vehicle: {base: hummingbird, mass_kg: -1}\n", 6, "vehicle.mass_kg", r"must be > 0 kg"),
        ("vehicle: {base: hummingbird, mass_kg: .nan}\n", 6, "vehicle.mass_kg", r"finite"),
        ("vehicle: {base: hummingbird, rotor_speed_max_rad_s: 8600 rpm}\n", 6,
         "vehicle.rotor_speed_max_rad_s", r"expected a number"),
        ("vehicle: {base: hummingbird, rotor_speed_max_rad_s: 90000}\n", 6,
         "vehicle.rotor_speed_max_rad_s", r"must be <= 20000 rad/s"),
        ("vehicle: {base: hummingbird, rotor_speed_min_rad_s: 900}\n", 6,
         "vehicle.rotor_speed_min_rad_s", r"must be below rotor_speed_max_rad_s"),
        ("vehicle: {base: hummingbird, inertia_zz_kg_m2: 0.5}\n", 6,
         "vehicle.inertia_zz_kg_m2", r"triangle inequality"),
        ("vehicle: {base: hummingbird, layout: x}\n", 6, "vehicle.layout", r"'x' is not one of \+"),
        ("vehicle: {base: pelican}\n", 6, "vehicle.base", r"not one of hummingbird"),
        ("vehicle: {name: bare, mass_kg: 1}\n", 6, "vehicle.inertia_xx_kg_m2", r"missing"),
        ("vehicle: [hummingbird]\n", 6, "vehicle", r"expected a string"),
    ],
)  # fmt: skip
def test_bad_vehicle_values_are_one_line(
    tmp_path: Path, vehicle_yaml: str, line: int, key: str, problem: str
) -> None:
    path = _mission(tmp_path, vehicle_yaml)
    m = _error(path)
    assert (m["file"], int(m["line"]), m["key"]) == (str(path), line, key)
    assert re.search(problem, m["problem"]), m["problem"]


def test_a_bad_vehicle_file_names_its_own_line(tmp_path: Path) -> None:
    bad = tmp_path / "v.yaml"
    bad.write_text(PELICAN.read_text().replace("arm_length_m: 0.21", "arm_length_m: 0"))
    line = next(i for i, t in enumerate(bad.read_text().splitlines(), 1) if t.startswith("arm_length_m"))
    m = _error(_mission(tmp_path, f"vehicle: {bad}\n"))
    assert (m["file"], int(m["line"]), m["key"]) == (str(bad), line, "arm_length_m")
    assert "must be > 0 m" in m["problem"]


def test_named_models_are_one_table() -> None:
    from flightstack.control.params import NOMINAL_HUMMINGBIRD, NominalVehicle
    from flightstack.mission.spec import VEHICLES

    assert NOMINAL_HUMMINGBIRD is HUMMINGBIRD and NominalVehicle is VehicleModel
    assert VEHICLES == tuple(MODELS) == ("hummingbird", "rotorpy", "boucek")
