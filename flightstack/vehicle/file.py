"""Vehicle files and a mission's ``vehicle:`` key -> :class:`VehicleModel`.

Three spellings (docs/vehicle.md):

- a named model: ``vehicle: hummingbird`` (:data:`flightstack.vehicle.model.MODELS`);
- a vehicle file: ``vehicle: vehicles/f450.yaml`` (a path ending ``.yaml`` or ``.yml``,
  relative to the mission file's folder);
- inline values: ``vehicle: {base: hummingbird, mass_kg: 0.72}``; without ``base`` every
  field is required.

A vehicle file holds the same mapping as the inline form. Every problem is one line
``FILE:LINE: KEY: problem`` (the vehicle file's own lines for a file).
"""

from __future__ import annotations

from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.mission.yamlsafe import Value, read_document
from flightstack.vehicle.model import LAYOUTS, MODELS, NUMBER_FIELDS, VehicleModel

#: keys of a vehicle mapping (inline or file)
VEHICLE_KEYS = ("name", "base", "layout", *NUMBER_FIELDS)
#: upper bounds that catch a wrong unit (rpm for rad/s, grams for kg) with a clear message
_UPPER = {
    "mass_kg": 100.0,
    "inertia_xx_kg_m2": 100.0,
    "inertia_yy_kg_m2": 100.0,
    "inertia_zz_kg_m2": 100.0,
    "arm_length_m": 5.0,
    "thrust_coeff_n_s2": 1.0,
    "moment_coeff_nm_s2": 1.0,
    "rotor_speed_min_rad_s": 20_000.0,
    "rotor_speed_max_rad_s": 20_000.0,
    "motor_tau_up_s": 5.0,
    "motor_tau_down_s": 5.0,
}
_UNITS = {
    "mass_kg": "kg",
    "arm_length_m": "m",
    "thrust_coeff_n_s2": "N/(rad/s)^2",
    "moment_coeff_nm_s2": "N m/(rad/s)^2",
    "rotor_speed_min_rad_s": "rad/s",
    "rotor_speed_max_rad_s": "rad/s",
    "motor_tau_up_s": "s",
    "motor_tau_down_s": "s",
}


def is_vehicle_file(text: str) -> bool:
    """Whether a ``vehicle:`` string names a file (ends ``.yaml``/``.yml``) rather than a model."""
    return text.endswith((".yaml", ".yml"))


def vehicle_from_mapping(v: Value) -> VehicleModel:
    """A model from an inline mapping or a vehicle file's root (see the module docstring)."""
    m = v.mapping(VEHICLE_KEYS, "vehicle values")
    base_v = m.get("base")
    base = MODELS[base_v.string(tuple(MODELS))] if base_v is not None else None
    name_v = m.get("name")
    values: dict[str, object] = {}
    for key in NUMBER_FIELDS:
        kv = m.get(key)
        if kv is None:
            if base is None:  # raises: every field is needed without a base
                m.require(key, f"the vehicle's {key} (or a base: {' | '.join(MODELS)})")
            values[key] = getattr(base, key)
            continue
        low_open = key != "rotor_speed_min_rad_s"
        values[key] = kv.number(lo=0.0, lo_open=low_open, hi=_UPPER[key], unit=_UNITS.get(key, "kg m^2"))
    lv = m.get("layout")
    values["layout"] = lv.string(LAYOUTS) if lv is not None else (base.layout if base else "+")
    if name_v is not None:
        values["name"] = name_v.string(max_len=64)
    elif base is not None:
        values["name"] = base.name
    try:
        return VehicleModel(**values)  # type: ignore[arg-type]
    except ConfigError as exc:
        # an invariant across fields (min below max, the triangle inequality): at its key's line
        key = exc.where or ""
        at = m.get(key) or v
        msg = str(exc)[len(key) + 2 :] if key and str(exc).startswith(key + ": ") else str(exc)
        raise at.error(msg if at is not v else f"{key}: {msg}") from None


def load_vehicle(path: str | Path) -> VehicleModel:
    """Read a vehicle file (one-line ``FILE:LINE: KEY: problem`` errors)."""
    return vehicle_from_mapping(read_document(path))


def vehicle_from_value(v: Value | None, mission_dir: Path | None = None) -> VehicleModel:
    """A mission's ``vehicle:`` value (None: the default, ``hummingbird``)."""
    if v is None:
        return MODELS["hummingbird"]
    if v.is_mapping:
        return vehicle_from_mapping(v)
    text = v.string(max_len=4096)
    if not is_vehicle_file(text):
        return MODELS[v.string(tuple(MODELS))]
    p = Path(text)
    if not p.is_absolute() and mission_dir is not None:
        p = mission_dir / p
    if not p.is_file():
        raise v.error(f"vehicle file {str(p)!r} not found (a path is relative to the mission file)")
    return load_vehicle(p)


__all__ = ["VEHICLE_KEYS", "is_vehicle_file", "load_vehicle", "vehicle_from_mapping", "vehicle_from_value"]
