"""Shared set-ups for the simulator tests: configurations with analytic answers and a hovering
vehicle. Factories are fixtures so that no test module imports another."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from sim_backend.config import (
    SENSOR_PROFILES,
    VEHICLE_PROFILES,
    BatteryModel,
    Mismatch,
    SimConfig,
    default_sim_config,
)
from sim_backend.sim import Simulation

G = 9.80665


def _analytic_config(**overrides: Any) -> SimConfig:
    """Hummingbird without aerodynamic drag, mismatch or battery sag, ideal sensors: a plant whose
    motion has closed-form answers. ``vehicle_changes`` edits the vehicle, ``sensor_changes`` the
    sensor profile."""
    vehicle_changes = overrides.pop("vehicle_changes", {})
    sensor_changes = overrides.pop("sensor_changes", {})
    sensors = overrides.pop("sensors", "ideal")
    no_drag = {"rotor_drag_coeff": 0.0, "body_drag_xy_n_s2_m2": 0.0, "body_drag_z_n_s2_m2": 0.0}
    vehicle = dataclasses.replace(VEHICLE_PROFILES["hummingbird"], **{**no_drag, **vehicle_changes})
    kwargs: dict[str, Any] = {"mismatch": Mismatch.none(), "battery": BatteryModel(enabled=False)}
    kwargs.update(overrides)
    profile = dataclasses.replace(SENSOR_PROFILES[sensors], **sensor_changes)
    return default_sim_config(vehicle, profile, **kwargs)


@pytest.fixture
def analytic_config() -> Callable[..., SimConfig]:
    return _analytic_config


def _hovering(config: SimConfig, z_m: float = -10.0, seed: int = 0, **state: Any) -> Simulation:
    """Armed, in the air at ``z_m``, rotors at (and commanded to) the true hover speed."""
    sim = Simulation(config, np.random.default_rng(seed))
    sim.set_armed(True)
    w = sim.hover_rotor_speed_rad_s()
    sim.set_state((0.0, 0.0, z_m), rotor_speed_rad_s=(w, w, w, w), **state)
    sim.command_motors((w, w, w, w))
    return sim


@pytest.fixture
def hovering() -> Callable[..., Simulation]:
    return _hovering
