"""PX4 facts shared by the PX4 backend and the simulated PX4 vehicle (pure, no I/O).

- Flight-mode encoding of ``HEARTBEAT.custom_mode``: main mode in bits 16-23, sub mode in bits
  24-31 (PX4 ``px4_custom_mode.h``; docs/px4.md).
- The PX4 parameters this stack reads or the simulated vehicle honours, with PX4's defaults
  (PX4 ``commander_params.c`` / ``mc_pos_control_params.c``; docs/px4.md#px4-v115-offboard-behaviour).
- PX4's *bytewise* parameter encoding: an INT32 parameter travels as the float whose bit
  pattern is the integer (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``).
- The pre-arm parameter policy (:func:`check_offboard_params`): what this stack refuses or warns
  about before it arms a PX4 vehicle in offboard. The policy and its reasons are in docs/px4.md.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from flightstack.core.errors import ConfigError

# ----------------------------------------------------------------------------- modes

# HEARTBEAT.base_mode flags (MAVLink MAV_MODE_FLAG)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Px4Mode(enum.Enum):
    """PX4 flight modes as (main mode, sub mode) of the custom-mode union."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO_LOITER; MAVSDK calls it HOLD
    MISSION = (4, 4)
    RETURN = (4, 5)  # AUTO_RTL
    LAND = (4, 6)  # AUTO_LAND; PX4 also reports its position-less DESCEND this way
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)
    TERMINATION = (10, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(self.main, self.sub)

    @property
    def needs_position(self) -> bool:
        """PX4 can fly this mode only with a local position estimate."""
        return self in _NEEDS_POSITION

    @property
    def needs_manual_control(self) -> bool:
        """PX4 can fly this mode only with a pilot's sticks (RC or joystick)."""
        return self in _NEEDS_MANUAL

    @classmethod
    def from_name(cls, name: str) -> Px4Mode:
        key = name.strip().upper()
        key = _ALIASES.get(key, key)
        try:
            return cls[key]
        except KeyError:
            raise ConfigError(
                f"unknown PX4 mode {name!r}; one of {', '.join(m.name for m in cls)}", where="mode"
            ) from None


_NEEDS_POSITION = frozenset({Px4Mode.POSCTL, Px4Mode.HOLD, Px4Mode.MISSION, Px4Mode.RETURN, Px4Mode.TAKEOFF})
_NEEDS_MANUAL = frozenset({Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.ACRO, Px4Mode.STABILIZED})
_ALIASES = {
    "AUTO_LOITER": "HOLD",
    "LOITER": "HOLD",
    "AUTO_LAND": "LAND",
    "AUTO_RTL": "RETURN",
    "RTL": "RETURN",
    "ALTITUDE": "ALTCTL",
    "POSITION": "POSCTL",
    "STAB": "STABILIZED",
}
_BY_VALUE = {m.value: m for m in Px4Mode}

# Modes a pilot flies with sticks: leaving OFFBOARD into one of these means "the pilot took over".
PILOT_MODES = _NEEDS_MANUAL


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode from PX4 main/sub mode (bits 16-23 / 24-31)."""
    return ((main & 0xFF) << 16) | ((sub & 0xFF) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) from HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_from_custom(custom_mode: int) -> Px4Mode | None:
    """The PX4 mode in a heartbeat, or None for a combination PX4 does not use here.

    Main modes without sub modes are matched on the main mode alone (PX4 leaves the sub byte
    at 0 for them, but a POSCTL sub mode such as ORBIT still means position control).
    """
    main, sub = decode_custom_mode(custom_mode)
    mode = _BY_VALUE.get((main, sub))
    if mode is None and main != 4:
        mode = _BY_VALUE.get((main, 0))
    return mode


def mode_name(custom_mode: int) -> str:
    mode = mode_from_custom(custom_mode)
    if mode is not None:
        return mode.name
    main, sub = decode_custom_mode(custom_mode)
    return f"UNKNOWN({main}/{sub})"


def base_mode_for(mode: Px4Mode, armed: bool) -> int:
    """HEARTBEAT.base_mode PX4 reports for ``mode`` (custom mode + the classic flag bits)."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    if mode in _NEEDS_MANUAL:
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode is not Px4Mode.MANUAL and mode is not Px4Mode.ACRO:
        flags |= MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode.main == 4 or mode is Px4Mode.OFFBOARD:
        flags |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
    if mode is Px4Mode.POSCTL:
        flags |= MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


# ----------------------------------------------------------------------------- parameters

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True, slots=True, kw_only=True)
class Px4ParamSpec:
    """One PX4 parameter: type, PX4 default and the range PX4's metadata allows."""

    name: str
    is_int: bool
    default: float
    min_value: float
    max_value: float
    doc: str

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_INT32 if self.is_int else MAV_PARAM_TYPE_REAL32


def _p(name: str, is_int: bool, default: float, lo: float, hi: float, doc: str) -> Px4ParamSpec:
    return Px4ParamSpec(name=name, is_int=is_int, default=default, min_value=lo, max_value=hi, doc=doc)


# Defaults: PX4 v1.15 commander_params.c / mc_pos_control params (docs/px4.md#px4-v115-offboard-behaviour).
PX4_PARAMS: dict[str, Px4ParamSpec] = {
    p.name: p
    for p in (
        _p("COM_OF_LOSS_T", False, 1.0, 0.0, 60.0, "offboard setpoint timeout [s]"),
        _p(
            "COM_OBL_RC_ACT",
            True,
            0,
            0,
            7,
            "offboard-loss action: 0 Position 1 Altitude 2 Manual 3 Return "
            "4 Land 5 Hold 6 Terminate 7 Disarm",
        ),
        _p("COM_RC_OVERRIDE", True, 1, 0, 3, "stick override bitmask: bit0 auto modes, bit1 offboard"),
        _p("COM_RC_STICK_OV", False, 30.0, 5.0, 80.0, "stick deflection that overrides [%]"),
        _p(
            "COM_RCL_EXCEPT",
            True,
            0,
            0,
            7,
            "RC-loss exceptions bitmask: bit0 mission, bit1 hold, bit2 offboard",
        ),
        _p(
            "COM_RC_IN_MODE",
            True,
            3,
            0,
            4,
            "manual control source: 0 RC 1 joystick 2 fallback 3 keep first 4 disabled",
        ),
        _p("COM_RC_LOSS_T", False, 0.5, 0.0, 35.0, "RC loss timeout [s]"),
        _p(
            "NAV_RCL_ACT",
            True,
            2,
            0,
            6,
            "RC-loss action: 0 disabled 1 Hold 2 Return 3 Land 5 Terminate 6 Disarm",
        ),
        _p("COM_DISARM_LAND", False, 2.0, -1.0, 20.0, "auto-disarm after landing [s]"),
        _p("COM_DISARM_PRFLT", False, 10.0, -1.0, 20.0, "auto-disarm when no take-off after arming [s]"),
        _p("COM_SPOOLUP_TIME", False, 1.0, 0.0, 5.0, "motor spool-up time after arming [s]"),
        _p("MPC_THR_HOVER", False, 0.5, 0.1, 0.8, "hover thrust [normalised 0..1]"),
        _p("MPC_LAND_SPEED", False, 0.7, 0.6, 10.0, "landing descent speed [m/s]"),
        _p("MAV_SYS_ID", True, 1, 1, 250, "MAVLink system id"),
    )
}

# What this stack reads before arming (issue 7).
OFFBOARD_CHECK_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_OVERRIDE", "COM_RCL_EXCEPT")

COM_RC_OVERRIDE_OFFBOARD_BIT = 2  # bit 1: sticks take over in offboard (PX4 <= v1.17)
COM_RCL_EXCEPT_OFFBOARD_BIT = 4  # bit 2: ignore RC loss in offboard

OBL_ACTION_NAMES = {
    0: "Position",
    1: "Altitude",
    2: "Manual",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}


def encode_param_value(spec: Px4ParamSpec, value: float) -> float:
    """The float that goes in PARAM_VALUE.param_value (bytewise for INT32, as PX4 does)."""
    if spec.is_int:
        return struct.unpack("<f", struct.pack("<i", int(round(value))))[0]
    return float(value)


def decode_param_value(param_value: float, param_type: int) -> float:
    """Inverse of :func:`encode_param_value` for PX4's bytewise encoding."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", param_value))[0])
    return float(param_value)


def validate_param(name: str, value: float) -> float:
    """Check a parameter override against PX4's metadata; ConfigError naming the parameter."""
    spec = PX4_PARAMS.get(name)
    if spec is None:
        raise ConfigError(
            f"unknown PX4 parameter {name!r}; known: {', '.join(sorted(PX4_PARAMS))}", where="params"
        )
    if not math.isfinite(value) or not spec.min_value <= value <= spec.max_value:
        raise ConfigError(
            f"{name}={value!r} outside [{spec.min_value}, {spec.max_value}]", where=f"params.{name}"
        )
    if spec.is_int and value != int(value):
        raise ConfigError(f"{name} is an integer parameter, got {value!r}", where=f"params.{name}")
    return float(value)


# ----------------------------------------------------------------------------- pre-arm policy

POSITION_SOURCES = ("companion", "vehicle")

# If the whole companion process dies, MAVSDK's 20 Hz re-send dies with it and PX4 flies the last
# setpoint for COM_OF_LOSS_T: longer than this and a vehicle hovering at 0.7 m with a few degrees
# of stale tilt drifts metres before PX4 reacts.
MAX_OF_LOSS_T_S = 2.0
# Below this, one late UDP burst or MAVSDK's 50 ms re-send jitter can trip PX4's failsafe.
MIN_OF_LOSS_T_S = 0.3


@dataclass(frozen=True, slots=True, kw_only=True)
class ParamFinding:
    name: str
    value: float | None
    verdict: str  # "ok" | "warn" | "refuse"
    reason: str


def check_offboard_params(
    values: Mapping[str, float],
    *,
    position_source: str,
    strict: bool = False,
) -> tuple[ParamFinding, ...]:
    """Judge PX4's offboard-loss and pilot-override parameters before arming.

    Parameters
    ----------
    values : mapping of parameter name to value (as decoded from PARAM_VALUE)
    position_source : "companion" (PX4 has no position estimate) or "vehicle" (PX4's EKF has one)
    strict : turn every warning into a refusal

    Returns
    -------
    One finding per parameter of :data:`OFFBOARD_CHECK_PARAMS`, in that order.
    """
    if position_source not in POSITION_SOURCES:
        raise ConfigError(f"position_source must be one of {POSITION_SOURCES}, not {position_source!r}")
    out: list[ParamFinding] = []

    def add(name: str, value: float | None, verdict: str, reason: str) -> None:
        if strict and verdict == "warn":
            verdict = "refuse"
        out.append(ParamFinding(name=name, value=value, verdict=verdict, reason=reason))

    for name in OFFBOARD_CHECK_PARAMS:
        v = values.get(name)
        if v is None or not math.isfinite(v):
            out.append(
                ParamFinding(name=name, value=None, verdict="refuse", reason="could not be read from PX4")
            )
            continue
        if name == "COM_OF_LOSS_T":
            if v <= 0.0 or v > MAX_OF_LOSS_T_S:
                add(
                    name,
                    v,
                    "refuse",
                    f"offboard-loss timeout {v:g} s outside (0, {MAX_OF_LOSS_T_S:g}] s: a dead "
                    "companion would leave PX4 flying its last setpoint that long",
                )
            elif v < MIN_OF_LOSS_T_S:
                add(
                    name,
                    v,
                    "warn",
                    f"offboard-loss timeout {v:g} s is below {MIN_OF_LOSS_T_S:g} s: link jitter "
                    "can trip PX4's failsafe",
                )
            else:
                add(name, v, "ok", "offboard-loss timeout in range")
        elif name == "COM_OBL_RC_ACT":
            a = int(v)
            label = OBL_ACTION_NAMES.get(a, f"unknown({a})")
            if a in (6, 7) or a not in OBL_ACTION_NAMES:
                add(name, v, "refuse", f"offboard-loss action {label} drops the vehicle out of the air")
            elif position_source == "companion" and a in (0, 3, 5):
                add(
                    name,
                    v,
                    "warn",
                    f"offboard-loss action {label} needs a PX4 position estimate, which PX4 "
                    "lacks with the companion estimator: it degrades to Altitude with RC, else descends",
                )
            elif position_source == "vehicle" and a == 3:
                add(name, v, "warn", "offboard-loss action Return flies to home on PX4's estimate")
            else:
                add(name, v, "ok", f"offboard-loss action {label}")
        elif name == "COM_RC_OVERRIDE":
            if int(v) & COM_RC_OVERRIDE_OFFBOARD_BIT:
                add(name, v, "ok", "stick movement overrides offboard")
            else:
                add(
                    name,
                    v,
                    "warn",
                    "bit 1 clear: sticks do not take over in offboard, the pilot must use the mode switch",
                )
        elif name == "COM_RCL_EXCEPT":
            if int(v) & COM_RCL_EXCEPT_OFFBOARD_BIT:
                add(
                    name,
                    v,
                    "warn",
                    "bit 2 set: PX4 ignores RC loss in offboard, so only this stack's "
                    "supervisor reacts when the pilot's link is gone",
                )
            else:
                add(name, v, "ok", "PX4 runs its RC-loss failsafe in offboard")
    return tuple(out)
