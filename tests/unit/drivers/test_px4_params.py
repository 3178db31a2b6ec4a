"""PX4 mode encoding, parameter encoding and the pre-arm parameter policy (drivers/px4_params.py)."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.px4_params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    OFFBOARD_CHECK_PARAMS,
    PX4_PARAMS,
    Px4Mode,
    base_mode_for,
    check_offboard_params,
    decode_custom_mode,
    decode_param_value,
    encode_custom_mode,
    encode_param_value,
    mode_from_custom,
    mode_name,
    validate_param,
)
from flightstack.core.errors import ConfigError

GOOD = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 1, "COM_RC_OVERRIDE": 3, "COM_RCL_EXCEPT": 0}


def verdicts(values: dict[str, float], source: str = "companion", strict: bool = False) -> dict[str, str]:
    return {f.name: f.verdict for f in check_offboard_params(values, position_source=source, strict=strict)}


# ----------------------------------------------------------------------------- modes


def test_offboard_custom_mode_is_main_6_in_bits_16_to_23() -> None:
    # given the encoding PX4 uses (docs/protocols.md#px4-modes)
    assert Px4Mode.OFFBOARD.custom_mode == 0x00060000
    assert Px4Mode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert Px4Mode.LAND.custom_mode == (4 << 16) | (6 << 24)
    assert Px4Mode.POSCTL.custom_mode == 3 << 16


@pytest.mark.parametrize("mode", list(Px4Mode))
def test_every_mode_round_trips_through_the_heartbeat_encoding(mode: Px4Mode) -> None:
    assert mode_from_custom(mode.custom_mode) is mode
    assert decode_custom_mode(mode.custom_mode) == mode.value
    assert mode_name(mode.custom_mode) == mode.name


def test_posctl_sub_mode_still_reads_as_position_control_but_unknown_auto_sub_mode_does_not() -> None:
    assert mode_from_custom(encode_custom_mode(3, 1)) is Px4Mode.POSCTL  # ORBIT
    assert mode_from_custom(encode_custom_mode(4, 7)) is None
    assert mode_name(encode_custom_mode(4, 7)) == "UNKNOWN(4/7)"
    assert mode_from_custom(0) is None


def test_base_mode_carries_custom_flag_and_armed_bit() -> None:
    assert base_mode_for(Px4Mode.OFFBOARD, armed=True) & 129 == 129
    assert base_mode_for(Px4Mode.POSCTL, armed=False) & 128 == 0
    assert base_mode_for(Px4Mode.ALTCTL, armed=False) & 64  # manual input enabled


def test_mode_names_and_aliases() -> None:
    assert Px4Mode.from_name("auto_loiter") is Px4Mode.HOLD
    assert Px4Mode.from_name(" altctl ") is Px4Mode.ALTCTL
    with pytest.raises(ConfigError, match="unknown PX4 mode"):
        Px4Mode.from_name("warp")


def test_mode_requirements_match_px4() -> None:
    assert Px4Mode.HOLD.needs_position and Px4Mode.POSCTL.needs_position
    assert not Px4Mode.ALTCTL.needs_position and not Px4Mode.LAND.needs_position
    assert Px4Mode.ALTCTL.needs_manual_control and not Px4Mode.OFFBOARD.needs_manual_control


# ----------------------------------------------------------------------------- parameters


# Integers whose bit pattern is a float NaN do not survive a trip through Python's (double) floats
# with their payload intact; those are far outside any PX4 integer parameter, so the property is
# stated for every integer up to the first NaN pattern and down to -2**22.
@given(st.integers(min_value=-(2**22), max_value=0x7F7FFFFF))
def test_int_parameters_travel_bytewise(v: int) -> None:
    spec = PX4_PARAMS["COM_OBL_RC_ACT"]
    wire = encode_param_value(spec, v)
    # the float on the wire has the integer's bit pattern (what PX4 sends)
    assert struct.pack("<f", wire) == struct.pack("<i", v)
    assert decode_param_value(wire, MAV_PARAM_TYPE_INT32) == v


def test_float_parameters_travel_as_floats() -> None:
    spec = PX4_PARAMS["COM_OF_LOSS_T"]
    assert spec.mav_type == MAV_PARAM_TYPE_REAL32
    assert encode_param_value(spec, 0.75) == 0.75
    assert decode_param_value(0.75, MAV_PARAM_TYPE_REAL32) == 0.75


def test_validate_param_rejects_unknown_out_of_range_and_fractional_ints() -> None:
    assert validate_param("COM_OF_LOSS_T", 0.5) == 0.5
    with pytest.raises(ConfigError, match="unknown PX4 parameter"):
        validate_param("COM_NOPE", 1.0)
    with pytest.raises(ConfigError, match="outside"):
        validate_param("COM_OBL_RC_ACT", 9)
    with pytest.raises(ConfigError, match="outside"):
        validate_param("COM_OF_LOSS_T", math.nan)
    with pytest.raises(ConfigError, match="integer"):
        validate_param("COM_OBL_RC_ACT", 1.5)


# ----------------------------------------------------------------------------- pre-arm policy


def test_good_parameters_pass_for_the_companion_source() -> None:
    assert set(verdicts(GOOD).values()) == {"ok"}
    assert (
        tuple(f.name for f in check_offboard_params(GOOD, position_source="companion"))
        == OFFBOARD_CHECK_PARAMS
    )


def test_px4_defaults_warn_but_do_not_refuse_for_the_companion_source() -> None:
    # given PX4 v1.15's defaults (Position on offboard loss, sticks override auto modes only)
    defaults = {n: PX4_PARAMS[n].default for n in OFFBOARD_CHECK_PARAMS}
    v = verdicts(defaults)
    # then: Position needs a PX4 position estimate; sticks do not override offboard
    assert v == {
        "COM_OF_LOSS_T": "ok",
        "COM_OBL_RC_ACT": "warn",
        "COM_RC_OVERRIDE": "warn",
        "COM_RCL_EXCEPT": "ok",
    }
    # and strict mode refuses them
    assert verdicts(defaults, strict=True)["COM_OBL_RC_ACT"] == "refuse"


@pytest.mark.parametrize("action", [6, 7, 8])
def test_terminate_disarm_or_unknown_loss_action_is_refused(action: int) -> None:
    assert verdicts({**GOOD, "COM_OBL_RC_ACT": action})["COM_OBL_RC_ACT"] == "refuse"
    assert verdicts({**GOOD, "COM_OBL_RC_ACT": action}, "vehicle")["COM_OBL_RC_ACT"] == "refuse"


@pytest.mark.parametrize(
    ("action", "companion", "vehicle"),
    [
        (0, "warn", "ok"),
        (1, "ok", "ok"),
        (2, "ok", "ok"),
        (3, "warn", "warn"),
        (4, "ok", "ok"),
        (5, "warn", "ok"),
    ],
)
def test_loss_action_verdict_depends_on_who_has_a_position(action: int, companion: str, vehicle: str) -> None:
    values = {**GOOD, "COM_OBL_RC_ACT": action}
    assert verdicts(values, "companion")["COM_OBL_RC_ACT"] == companion
    assert verdicts(values, "vehicle")["COM_OBL_RC_ACT"] == vehicle


@pytest.mark.parametrize(
    ("timeout_s", "verdict"),
    [(0.0, "refuse"), (0.1, "warn"), (0.3, "ok"), (2.0, "ok"), (2.5, "refuse"), (60.0, "refuse")],
)
def test_offboard_loss_timeout_range(timeout_s: float, verdict: str) -> None:
    assert verdicts({**GOOD, "COM_OF_LOSS_T": timeout_s})["COM_OF_LOSS_T"] == verdict


def test_rc_loss_ignored_in_offboard_is_a_warning() -> None:
    assert verdicts({**GOOD, "COM_RCL_EXCEPT": 4})["COM_RCL_EXCEPT"] == "warn"
    assert verdicts({**GOOD, "COM_RCL_EXCEPT": 3})["COM_RCL_EXCEPT"] == "ok"


def test_unreadable_parameters_are_refused() -> None:
    findings = check_offboard_params(
        {"COM_OF_LOSS_T": 1.0, "COM_RC_OVERRIDE": math.nan}, position_source="vehicle"
    )
    v = {f.name: f.verdict for f in findings}
    assert v == {
        "COM_OF_LOSS_T": "ok",
        "COM_OBL_RC_ACT": "refuse",
        "COM_RC_OVERRIDE": "refuse",
        "COM_RCL_EXCEPT": "refuse",
    }
    assert all("read" in f.reason for f in findings if f.verdict == "refuse")


def test_unknown_position_source_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="position_source"):
        check_offboard_params(GOOD, position_source="gps")
