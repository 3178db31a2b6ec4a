"""Px4Backend construction: the VehicleBackend shape and parameter validation (no I/O)."""

from __future__ import annotations

import math

import pytest

from drivers.px4_backend import FALLBACK_CHAINS, Px4Backend
from drivers.px4_params import Px4Mode
from flightstack.core.backend import VehicleBackend
from flightstack.core.errors import ConfigError
from flightstack.core.types import CommandLevel

URL = "udpin://127.0.0.1:14540"


def test_it_is_a_vehicle_backend_at_attitude_level() -> None:
    b = Px4Backend(URL, mass_kg=0.675)
    assert isinstance(b, VehicleBackend)
    assert b.command_level is CommandLevel.ATTITUDE
    assert b.truth() is None
    assert b.local_position.get() is None


def test_fallback_chain_follows_the_position_source() -> None:
    # without a PX4 position (the companion estimator): altitude mode, then a level descent
    assert Px4Backend(URL, mass_kg=0.675).fallback_chain == (Px4Mode.ALTCTL, Px4Mode.LAND)
    assert Px4Backend(URL, mass_kg=0.675, position_source="vehicle").fallback_chain == (
        Px4Mode.HOLD,
        Px4Mode.LAND,
    )
    assert set(FALLBACK_CHAINS) == {"companion", "vehicle"}


@pytest.mark.parametrize(
    ("kw", "where"),
    [
        ({"position_source": "gps"}, "position"),
        ({"setpoint_type": "rates"}, "setpoint_type"),
        ({"mass_kg": 0.0}, "mass_kg"),
        ({"mass_kg": math.nan}, "mass_kg"),
        ({"watchdog_timeout_s": 0.0}, "watchdog_timeout_s"),
        ({"link_timeout_s": -1.0}, "link_timeout_s"),
        ({"confirm_timeout_s": math.inf}, "confirm_timeout_s"),
        ({"offboard_prestream_s": -0.1}, "offboard_prestream_s"),
        ({"hover_thrust_norm": 0.99}, "hover_thrust_norm"),
    ],
)
def test_bad_parameters_are_config_errors_naming_the_field(kw: dict[str, object], where: str) -> None:
    args: dict[str, object] = {"mass_kg": 0.675, **kw}
    with pytest.raises(ConfigError) as ei:
        Px4Backend(URL, **args)  # type: ignore[arg-type]
    assert where in str(ei.value)


def test_link_stats_before_connect_are_finite_counters() -> None:
    stats = Px4Backend(URL, mass_kg=0.675, hover_thrust_norm=0.3).link_stats()
    assert stats["setpoints_sent"] == 0.0 and stats["setpoint_hz"] == 0.0
    assert stats["hover_thrust_norm"] == 0.3 and stats["hover_thrust_applied_norm"] == 0.3
