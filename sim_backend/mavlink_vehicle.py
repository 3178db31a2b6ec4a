"""The simulator as a PX4-like vehicle over MAVLink 2 (``flightstack sim-vehicle --mavlink URL``).

What it does, and why, is in docs/px4.md: the wire facts come from MAVLink common.xml, what
MAVSDK 4.1 needs and what a real PX4 v1.15 SITL did (measured there). In short:

- HEARTBEAT at 1 Hz from system 1 / component 1, autopilot PX4, quadrotor, PX4 custom-mode
  encoding; one more heartbeat right after every accepted arm or mode change (as PX4 does).
- COMMAND_ACK for ARM_DISARM, DO_SET_MODE, NAV_LAND, REQUEST_MESSAGE (answered with
  AUTOPILOT_VERSION / HOME_POSITION), REQUEST_AUTOPILOT_CAPABILITIES and SET_MESSAGE_INTERVAL;
  UNSUPPORTED for anything else. Refusals come with PX4's STATUSTEXT.
- A PX4-commander model (:class:`Px4Commander`, pure, time passed in): OFFBOARD only with a
  setpoint stream that has been live for :data:`OFFBOARD_SETTLE_S` (50 ms); arming refused without the
  mode's requirements (setpoints in OFFBOARD, a position estimate for POSCTL/HOLD, the pilot's
  RC unless ``COM_RC_IN_MODE`` = 4); ``COM_OF_LOSS_T`` offboard loss -> ``COM_OBL_RC_ACT``;
  RC loss -> ``NAV_RCL_ACT`` unless ``COM_RCL_EXCEPT`` bit 2 in offboard; stick override with
  ``COM_RC_OVERRIDE`` bit 1; spool-up, pre-flight and landed auto-disarm; and after a disarm the
  vehicle returns to the last user-selected mode, OFFBOARD included (observed quirk 1). Without a
  vehicle position estimate (the paper's setup: the companion has the PX4FLOW, PX4 has none)
  HOLD, POSCTL and RETURN cannot run: failsafes degrade to Altitude with RC, else descend.
- Telemetry at PX4-like onboard-link rates: ATTITUDE 250 Hz, HIGHRES_IMU 250 Hz,
  ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 50 Hz (only with a vehicle position estimate,
  as PX4 sends it only when valid; it is the simulator's truth standing in for PX4's EKF2),
  RC_CHANNELS 20 Hz, EXTENDED_SYS_STATE and SYS_STATUS 5 Hz, BATTERY_STATUS 2 Hz; PARAM_VALUE for
  the parameters in :data:`drivers.px4_params.PX4_PARAMS` (PARAM_REQUEST_READ/LIST, PARAM_SET;
  INT32 bytewise, as PX4).
- SET_ATTITUDE_TARGET (quaternion + normalised thrust, or body rates + thrust) is flown by the
  simulator's PX4-like attitude loop; normalised thrust maps to newtons by the vehicle's nominal
  maximum thrust (linear, like PX4's SIH). Manual, altitude, position, hold, land, descend and
  return behaviours run a small PX4-style cascade on the vehicle's own state.
- With ``flow_url`` the simulated PX4FLOW goes out as OPTICAL_FLOW_RAD and DISTANCE_SENSOR
  (system 81, component 50, like the camera's defaults) on a second link.
- A scripted RC pilot (``pilot_script``; times are seconds after the vehicle's first arming plus
  ``COM_SPOOLUP_TIME``, which is where the stack's mission clock starts), plus SIGUSR1 = "pilot
  takes over" and SIGUSR2 = "pilot flips the offboard switch back" for tests that drive a
  vehicle process from outside.

The plant is stepped in real time at the simulator's 1 kHz; the loop here ticks every 1 ms.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import argparse
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.px4_params import (
    COM_RC_OVERRIDE_OFFBOARD_BIT,
    COM_RCL_EXCEPT_OFFBOARD_BIT,
    PX4_PARAMS,
    Px4Mode,
    base_mode_for,
    decode_param_value,
    encode_param_value,
    validate_param,
)
from drivers.px4_watchdog import mavlink2, open_mavlink
from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.core.rotation import euler_to_quat, quat_to_euler, unit_quat, wrap_pi
from sim_backend.process import run_with_signals
from sim_backend.start_switch import DEFAULT_CHANNEL as DEFAULT_START_SWITCH_CHANNEL
from sim_backend.start_switch import SwitchFile, check_channel

log = logging.getLogger(__name__)

G_M_S2 = 9.80665
TICK_S = 0.001  # the loop's period; the plant itself steps at the simulator's 1 kHz
HEARTBEAT_PERIOD_S = 1.0  # PX4 and MAVSDK: 1 Hz; MAVSDK times a system out after ~3 s
SYSID = 1  # PX4 MAV_SYS_ID default
COMPID = 1  # MAV_COMP_ID_AUTOPILOT1: MAVSDK's first_autopilot() needs exactly this
FLOW_SYSID = 81  # PX4FLOW firmware defaults (protocols.md B.1)
FLOW_COMPID = 50
FLOW_SENSOR_ID = 77
OFFBOARD_SETTLE_S = 0.05  # stream age before OFFBOARD is accepted: a few of PX4's 10 ms commander cycles
LAND_DETECT_S = 0.5  # on the ground this long = landed (PX4's land detector takes ~0.3-1 s)
FLIGHT_SW_VERSION = 0x010F00FF  # "v1.15.0 release", PX4's major<<24 | minor<<16 | patch<<8 | type
# Manual-mode limits: PX4 v1.15 defaults (mc_pos_control / flight_mode_manager params).
MAN_TILT_MAX_RAD = math.radians(35.0)  # MPC_MAN_TILT_MAX
MAN_YAW_RATE_MAX_RAD_S = math.radians(150.0)  # MPC_MAN_Y_MAX
Z_VEL_MAX_UP_M_S = 3.0  # MPC_Z_VEL_MAX_UP
Z_VEL_MAX_DN_M_S = 1.5  # MPC_Z_VEL_MAX_DN
XY_VEL_MANUAL_M_S = 2.0  # chosen for indoor flight (PX4's MPC_VEL_MANUAL default is 10 m/s)
TILT_MAX_RAD = math.radians(35.0)  # MPC_TILTMAX_AIR is 45 deg; 35 keeps the sim's flow valid
XY_P = 0.95  # MPC_XY_P
XY_VEL_P = 1.8  # MPC_XY_VEL_P_ACC
XY_VEL_I = 0.4  # MPC_XY_VEL_I_ACC
Z_P = 1.0  # MPC_Z_P
Z_VEL_P = 4.0  # MPC_Z_VEL_P_ACC
Z_VEL_I = 2.0  # MPC_Z_VEL_I_ACC
STICK_DEADBAND = 0.1  # MPC_HOLD_DZ
RTL_ARRIVE_M = 0.3
TRUTH_LOG_PERIOD_S = 0.1  # test event log only
# The backend's arm() returns a few ms after the spool-up (heartbeat and polling latency): the
# pilot's clock starts this much later, so a scripted action never comes before the mission
# time it names.
PILOT_CLOCK_LAG_S = 0.03
HTE_TAU_S = 2.0  # hover-thrust estimate time constant (PX4's HTE converges in a few seconds)

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink2.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED

# Streams: name -> (message id, default rate Hz). Rates of a PX4 "onboard" link, raised to what
# the companion's estimator wants (issue 7: ATTITUDE 100-250 Hz, HIGHRES_IMU 200+ Hz).
STREAMS: dict[str, tuple[int, float]] = {
    "ATTITUDE": (mavlink2.MAVLINK_MSG_ID_ATTITUDE, 250.0),
    "HIGHRES_IMU": (mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, 250.0),
    "ATTITUDE_QUATERNION": (mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
    "LOCAL_POSITION_NED": (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
    "RC_CHANNELS": (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, 20.0),
    "EXTENDED_SYS_STATE": (mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    "SYS_STATUS": (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
    "BATTERY_STATUS": (mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS, 2.0),
}
_STREAM_BY_ID = {mid: name for name, (mid, _) in STREAMS.items()}
#: the rates a stock PX4 v1.15 SITL's onboard link sent (observed on the SITL; docs/px4.md)
SITL_STREAM_HZ: dict[str, float] = {
    "ATTITUDE": 100.0,
    "HIGHRES_IMU": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "RC_CHANNELS": 20.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "BATTERY_STATUS": 0.5,
}

# Behaviours: what the vehicle flies, which can differ from the mode its heartbeat shows (PX4
# reports POSCTL while its flight task falls back to a descend: observed quirk 2).
IDLE, OFFBOARD_B, ALTCTL_B, POSCTL_B, HOLD_B, LAND_B, DESCEND_B, RTL_B, STAB_B = (
    "idle",
    "offboard",
    "altctl",
    "posctl",
    "hold",
    "land",
    "descend",
    "rtl",
    "stabilized",
)


# ----------------------------------------------------------------------------- pilot script


@dataclass(frozen=True, slots=True)
class PilotStep:
    """One scripted pilot action, ``t_s`` seconds after the vehicle's first arming + spool-up.

    ``kind``: ``take_over`` (mode switch to POSCTL, or ALTCTL without a position estimate),
    ``release`` (switch back to OFFBOARD), ``mode`` (switch to ``mode``), ``sticks``,
    ``rc_lost``, ``rc_restored``, ``die`` (the vehicle stops dead: no more frames, as if killed).
    """

    t_s: float
    kind: str
    mode: Px4Mode | None = None
    sticks: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.5)


PILOT_KINDS = (
    "take_over",
    "release",
    "mode",
    "sticks",
    "rc_lost",
    "rc_restored",
    "die",
    "start_switch_on",
    "start_switch_off",
)


def normalize_pilot_script(script: Iterable[Any] | None) -> tuple[PilotStep, ...]:
    """Accept ``(t_s, "action")`` tuples or objects with ``t_s``/``action`` (and stick fields,
    like the mission ``pilot:`` section's actions); return them sorted as :class:`PilotStep`.

    String actions: ``take_over``, ``release``, ``mode:NAME``, ``sticks:roll,pitch,yaw,throttle``,
    ``rc_lost``, ``rc_restored``, ``die``.
    """
    steps: list[PilotStep] = []
    for item in script or ():
        if isinstance(item, PilotStep):
            steps.append(item)
            continue
        if isinstance(item, tuple | list) and len(item) == 2:
            t_s, action = float(item[0]), str(item[1])
            sticks_attr: tuple[float, float, float, float] | None = None
        else:
            t_s, action = float(item.t_s), str(item.action)
            sticks_attr = (
                float(getattr(item, "roll_norm", 0.0)),
                float(getattr(item, "pitch_norm", 0.0)),
                float(getattr(item, "yaw_norm", 0.0)),
                float(getattr(item, "throttle_norm", 0.5)),
            )
        if not math.isfinite(t_s):
            raise ConfigError(f"pilot action time must be finite, got {t_s!r}", where="pilot")
        kind, _, arg = action.partition(":")
        kind = kind.strip().lower()
        if kind == "mode":
            steps.append(PilotStep(t_s, "mode", mode=Px4Mode.from_name(arg)))
        elif kind == "sticks":
            if arg:
                parts = [float(v) for v in arg.split(",")]
                if len(parts) != 4:
                    raise ConfigError(f"sticks needs roll,pitch,yaw,throttle: {action!r}", where="pilot")
                sticks = (parts[0], parts[1], parts[2], parts[3])
            else:
                sticks = sticks_attr if sticks_attr is not None else (0.0, 0.0, 0.0, 0.5)
            steps.append(PilotStep(t_s, "sticks", sticks=_clamp_sticks(sticks)))
        elif kind in PILOT_KINDS:
            steps.append(PilotStep(t_s, kind))
        else:
            raise ConfigError(
                f"unknown pilot action {action!r}; one of {', '.join(PILOT_KINDS)}", where="pilot"
            )
    return tuple(sorted(steps, key=lambda s: s.t_s))


def _clamp_sticks(s: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    c = [min(1.0, max(-1.0, v)) if math.isfinite(v) else 0.0 for v in s[:3]]
    thr = min(1.0, max(0.0, s[3])) if math.isfinite(s[3]) else 0.5
    return (c[0], c[1], c[2], thr)


# ----------------------------------------------------------------------------- commander model


@dataclass(frozen=True, slots=True)
class Outcome:
    """A command's MAV_RESULT and the STATUSTEXT PX4 would print with it."""

    result: int
    text: str = ""


_OBL_TO_MODE = {
    0: Px4Mode.POSCTL,
    1: Px4Mode.ALTCTL,
    2: Px4Mode.STABILIZED,
    3: Px4Mode.RETURN,
    4: Px4Mode.LAND,
    5: Px4Mode.HOLD,
}
_RCL_TO_OBL = {1: 5, 2: 3, 3: 4, 5: 6, 6: 7}  # NAV_RCL_ACT -> the COM_OBL_RC_ACT code of the same action


class Px4Commander:
    """PX4 commander behaviour this simulator reproduces (pure: every method takes ``t_s``).

    ``mode`` is what the heartbeat shows, ``behaviour`` what the vehicle flies. ``events``
    collects ``(kind, detail)`` for the shell to log; ``changed`` asks it for a heartbeat now.
    """

    def __init__(self, params: Mapping[str, float], *, has_position: bool, rc_present: bool) -> None:
        self.p: dict[str, float] = {name: spec.default for name, spec in PX4_PARAMS.items()}
        for name, value in params.items():
            self.p[name] = validate_param(name, float(value))
        self.has_position = has_position
        self.rc_present = rc_present
        self.rc_ever = rc_present
        self.attitude_valid = True
        self.preflight_failure: str | None = None  # a failing PX4 health check: its STATUSTEXT
        #: PX4 v1.15 (``rcAndDataLinkCheck.cpp``: "Manual control check is in modeCheck as mode
        #: requirement"): arming needs manual control only in a mode that needs it; the SITL armed
        #: in OFFBOARD without an RC. False: always (the stricter rule the tests were built on)
        self.manual_control_by_mode = False
        #: on the ground this long before it counts as landed (0 when a land detector decides)
        self.land_detect_s = LAND_DETECT_S
        self.armed = False
        self.user_mode = Px4Mode.POSCTL  # PX4's initial user intention
        self.mode_after_disarm = Px4Mode.POSCTL
        self.failsafe: str | None = None
        self._fs_mode = Px4Mode.POSCTL
        self._fs_behaviour = IDLE
        self.armed_t_s = -math.inf
        self.took_off = False
        self._ground_since_s: float | None = None
        self._rc_lost_since_s: float | None = None
        self._sp_last_s: float | None = None
        self._sp_since_s: float | None = None
        self.changed = False
        self.events: list[tuple[str, str]] = []

    # -- what is shown / flown
    @property
    def mode(self) -> Px4Mode:
        return self._fs_mode if self.failsafe else self.user_mode

    def behaviour(self, t_s: float) -> str:
        if not self.armed or t_s < self.armed_t_s + self.p["COM_SPOOLUP_TIME"]:
            return IDLE
        if self.failsafe:
            return self._fs_behaviour
        return self._behaviour_for(self.user_mode)

    def _behaviour_for(self, mode: Px4Mode) -> str:
        if mode is Px4Mode.OFFBOARD:
            return OFFBOARD_B
        if mode is Px4Mode.ALTCTL:
            return ALTCTL_B
        if mode is Px4Mode.POSCTL:
            return POSCTL_B if self.has_position else ALTCTL_B
        if mode in (Px4Mode.HOLD, Px4Mode.MISSION, Px4Mode.TAKEOFF):
            return HOLD_B if self.has_position else DESCEND_B
        if mode is Px4Mode.LAND:
            return LAND_B if self.has_position else DESCEND_B
        if mode is Px4Mode.RETURN:
            return RTL_B if self.has_position else DESCEND_B
        return STAB_B

    # -- offboard signal
    def on_setpoint(self, t_s: float) -> None:
        if self._sp_last_s is None or t_s - self._sp_last_s > self.p["COM_OF_LOSS_T"]:
            self._sp_since_s = t_s
        self._sp_last_s = t_s

    def signal_present(self, t_s: float) -> bool:
        return self._sp_last_s is not None and t_s - self._sp_last_s <= self.p["COM_OF_LOSS_T"]

    def offboard_ready(self, t_s: float) -> bool:
        return (
            self.signal_present(t_s)
            and self._sp_since_s is not None
            and t_s - self._sp_since_s >= OFFBOARD_SETTLE_S
        )

    def manual_control_ok(self) -> bool:
        return self.rc_present or self.p["COM_RC_IN_MODE"] == 4

    def cannot_run(self, mode: Px4Mode, t_s: float) -> str | None:
        """Why PX4 could not fly ``mode`` now (None: it can)."""
        if mode is Px4Mode.TERMINATION:
            return "termination is not a selectable mode"
        if not self.attitude_valid:
            return "attitude estimate invalid"
        if mode is Px4Mode.OFFBOARD and not self.offboard_ready(t_s):
            return "no offboard signal"
        if mode.needs_position and not self.has_position:
            return "no local position estimate"
        if mode.needs_manual_control and not self.manual_control_ok():
            return "no manual control input"
        return None

    # -- commands
    def request_mode(self, t_s: float, mode: Px4Mode, source: str = "command") -> Outcome:
        """DO_SET_MODE or the pilot's mode switch.

        PX4 lets LAND through whatever the state ("always allow ... used as emergency mode",
        Commander.cpp). Unlike PX4 (which accepts any mode while disarmed and refuses the arming
        instead), OFFBOARD is refused here without a live setpoint stream even when disarmed,
        which is what PX4's offboard documentation asks of a client; see docs/px4.md.
        """
        reason = None if mode is Px4Mode.LAND else self.cannot_run(mode, t_s)
        if reason is not None and (self.armed or mode in (Px4Mode.OFFBOARD, Px4Mode.TERMINATION)):
            return Outcome(
                MAV_RESULT_TEMPORARILY_REJECTED,
                f"{mode.name} not possible: {reason}"[:50],
            )
        old = self.mode
        self.user_mode = mode
        if reason is None:
            self.mode_after_disarm = mode
        if self.failsafe:
            self.events.append(("failsafe_cleared", f"{self.failsafe} by {source} mode change"))
            self.failsafe = None
        if self.mode is not old:
            self.changed = True
            self.events.append(("mode", f"{old.name}->{self.mode.name} ({source})"))
        return Outcome(MAV_RESULT_ACCEPTED)

    def request_arm(self, t_s: float) -> Outcome:
        if self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        mode = self.mode
        if self.preflight_failure:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, self.preflight_failure[:50])
        if not self.attitude_valid:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: attitude estimate invalid")
        excepted = mode is Px4Mode.OFFBOARD and int(self.p["COM_RCL_EXCEPT"]) & COM_RCL_EXCEPT_OFFBOARD_BIT
        if self.manual_control_by_mode:
            excepted = excepted or not mode.needs_manual_control
        if not self.manual_control_ok() and not excepted:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Preflight Fail: No manual control input")
        reason = self.cannot_run(mode, t_s)
        if reason is not None:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, f"Arming denied: {mode.name}: {reason}"[:50])
        self.armed = True
        self.armed_t_s = t_s
        self.took_off = False
        self._ground_since_s = None
        self.changed = True
        self.events.append(("armed", mode.name))
        return Outcome(MAV_RESULT_ACCEPTED)

    def request_disarm(self, t_s: float, *, forced: bool, landed: bool) -> Outcome:
        if not self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        if not forced and not landed:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Disarming denied: not landed")
        self.disarm(t_s, "command" + (" (forced)" if forced else ""))
        return Outcome(MAV_RESULT_ACCEPTED)

    def disarm(self, t_s: float, reason: str) -> None:
        self.armed = False
        old = self.mode
        self.failsafe = None
        # UserModeIntention::onDisarm: back to the last user-selected mode that did not block
        # arming when it was selected, OFFBOARD included (px4-offboard-observed.md quirk 1).
        self.user_mode = self.mode_after_disarm
        self.changed = True
        self.events.append(("disarmed", reason))
        if self.mode is not old:
            self.events.append(("mode", f"{old.name}->{self.mode.name} (disarm)"))

    # -- failsafes
    def _trigger_failsafe(self, t_s: float, name: str, obl_action: int) -> None:
        if obl_action in (6, 7):
            self.events.append(("failsafe", f"{name}: {'terminate' if obl_action == 6 else 'disarm'}"))
            old = self.mode
            self.disarm(t_s, name)
            if obl_action == 6:
                self.failsafe = name
                self._fs_mode, self._fs_behaviour = Px4Mode.TERMINATION, IDLE
            if self.mode is not old:
                self.changed = True
            return
        target = _OBL_TO_MODE.get(obl_action, Px4Mode.LAND)
        mode, behaviour = self._degrade(target)
        old = self.mode
        self.failsafe = name
        self._fs_mode, self._fs_behaviour = mode, behaviour
        self.changed = True
        self.events.append(("failsafe", f"{name}: {target.name} -> flying {behaviour} as {mode.name}"))
        if self.mode is not old:
            self.events.append(("mode", f"{old.name}->{mode.name} (failsafe {name})"))

    def _degrade(self, target: Px4Mode) -> tuple[Px4Mode, str]:
        """What PX4 ends up flying for a failsafe target, given the estimates it has."""
        if target is Px4Mode.POSCTL:
            if self.has_position:
                return Px4Mode.POSCTL, POSCTL_B
            if self.manual_control_ok():
                return Px4Mode.ALTCTL, ALTCTL_B
            return Px4Mode.POSCTL, DESCEND_B  # observed quirk 2: heartbeat says POSCTL, it descends
        if target is Px4Mode.ALTCTL:
            return (Px4Mode.ALTCTL, ALTCTL_B) if self.manual_control_ok() else (Px4Mode.LAND, DESCEND_B)
        if target is Px4Mode.STABILIZED:
            return (Px4Mode.STABILIZED, STAB_B) if self.manual_control_ok() else (Px4Mode.LAND, DESCEND_B)
        if target is Px4Mode.RETURN:
            return (Px4Mode.RETURN, RTL_B) if self.has_position else (Px4Mode.LAND, DESCEND_B)
        if target is Px4Mode.HOLD:
            return (Px4Mode.HOLD, HOLD_B) if self.has_position else (Px4Mode.LAND, DESCEND_B)
        return Px4Mode.LAND, LAND_B if self.has_position else DESCEND_B

    def set_rc(self, t_s: float, present: bool) -> None:
        if present == self.rc_present:
            return
        self.rc_present = present
        if present:
            self.rc_ever = True
            self._rc_lost_since_s = None
            if self.failsafe == "rc_loss":  # RC-loss failsafe clears when RC comes back
                old = self.mode
                self.failsafe = None
                self.changed = True
                self.events.append(("failsafe_cleared", "rc_loss: RC back"))
                if self.mode is not old:
                    self.events.append(("mode", f"{old.name}->{self.mode.name} (rc back)"))
        else:
            self._rc_lost_since_s = t_s

    def update(self, t_s: float, *, on_ground: bool, sticks: tuple[float, float, float, float]) -> None:
        """Land detector, auto-disarms, offboard loss, RC loss and stick override."""
        if not self.armed:
            return
        # land detector and auto-disarm
        if not on_ground:
            if not self.took_off:
                self.took_off = True
                self.events.append(("takeoff", "detected"))
            self._ground_since_s = None
        elif self._ground_since_s is None:
            self._ground_since_s = t_s
        if on_ground and self._ground_since_s is not None:
            grounded = t_s - self._ground_since_s
            if (
                self.took_off
                and self.p["COM_DISARM_LAND"] >= 0
                and grounded >= self.land_detect_s + self.p["COM_DISARM_LAND"]
            ):
                self.disarm(t_s, "auto-disarm: landed")
                return
            prflt = self.p["COM_DISARM_PRFLT"]
            if not self.took_off and prflt > 0 and t_s - self.armed_t_s >= prflt:
                self.disarm(t_s, "auto-disarm: no takeoff")
                return
        if self.failsafe:
            return
        mode = self.mode
        # offboard loss (PX4 keeps it latched until a mode change or disarm)
        if mode is Px4Mode.OFFBOARD and not self.signal_present(t_s):
            self._trigger_failsafe(t_s, "offboard_loss", int(self.p["COM_OBL_RC_ACT"]))
            return
        # RC loss
        if self.rc_ever and not self.rc_present and self._rc_lost_since_s is not None:
            if t_s - self._rc_lost_since_s >= self.p["COM_RC_LOSS_T"] and self.p["COM_RC_IN_MODE"] != 4:
                exempt = (
                    mode is Px4Mode.OFFBOARD and int(self.p["COM_RCL_EXCEPT"]) & COM_RCL_EXCEPT_OFFBOARD_BIT
                )
                if not exempt:
                    act = int(self.p["NAV_RCL_ACT"])
                    if act != 0 or mode.needs_manual_control:
                        self._trigger_failsafe(t_s, "rc_loss", _RCL_TO_OBL.get(act, 4))
                        return
        # stick override of offboard
        if (
            mode is Px4Mode.OFFBOARD
            and self.rc_present
            and int(self.p["COM_RC_OVERRIDE"]) & COM_RC_OVERRIDE_OFFBOARD_BIT
        ):
            dev = max(abs(sticks[0]), abs(sticks[1]), abs(sticks[2]), abs(sticks[3] - 0.5) * 2.0)
            if dev > self.p["COM_RC_STICK_OV"] / 100.0:
                self.events.append(("override", f"sticks {dev:.2f}"))
                self.request_mode(
                    t_s, Px4Mode.POSCTL if self.has_position else Px4Mode.ALTCTL, "stick override"
                )


# ----------------------------------------------------------------------------- vehicle-side control


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


@dataclass(slots=True)
class _OffboardSetpoint:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_norm: float
    yaw_rate_rad_s: float | None
    rates_frd_rad_s: tuple[float, float, float] | None  # body-rate mode (type_mask bit 7)


# PX4 v1.15 MulticopterLandDetector (defaults): MPC_THR_MIN, MPC_MANTHR_MIN, LNDMC_Z_VEL_MAX,
# LNDMC_ROT_MAX, LNDMC_TRIG_TIME (each of its three stages holds for a third of it)
MPC_THR_MIN = 0.08
MPC_MANTHR_MIN = 0.08
LNDMC_Z_VEL_MAX_M_S = 0.25
LNDMC_ROT_MAX_RAD_S = math.radians(20.0)
LNDMC_TRIG_TIME_S = 1.0
LAND_THRUST_RAMP_1_S = 1.0  # PX4's auto-land lowers the thrust to MPC_THR_MIN after ground contact


class Px4LandDetector:
    """PX4 v1.15's multicopter land detector as it works with attitude setpoints (pure).

    Stages (``MulticopterLandDetector.cpp``), each a hysteresis of ``LNDMC_TRIG_TIME / 3`` on the
    way down and released at once: *ground contact* = normalised thrust setpoint at or below
    ``MPC_THR_MIN + 0.6 (hover - MPC_THR_MIN)`` and |vz| < ``LNDMC_Z_VEL_MAX``; *maybe landed* =
    ground contact and thrust at or below ``MPC_MANTHR_MIN + 0.01`` and body rates under
    ``LNDMC_ROT_MAX``; *landed* = maybe landed held. Airborne again at once when a stage's
    condition fails (PX4 releases landed on a climb or thrust well above idle). Disarmed: landed.
    """

    def __init__(self) -> None:
        self.ground_contact = False
        self.maybe_landed = False
        self.landed = True
        self._since: list[float | None] = [None, None, None]

    def _hold(self, k: int, cond: bool, t_s: float) -> bool:
        if not cond:
            self._since[k] = None
            return False
        if self._since[k] is None:
            self._since[k] = t_s
        since = self._since[k]
        return since is not None and t_s - since >= LNDMC_TRIG_TIME_S / 3.0

    def update(self, t_s: float, *, armed: bool, thrust_norm: float, hover_norm: float, vz_m_s: float,
               rate_rad_s: float) -> None:
        if not armed:
            self.ground_contact = self.maybe_landed = self.landed = True
            self._since = [t_s - LNDMC_TRIG_TIME_S] * 3
            return
        low = thrust_norm <= MPC_THR_MIN + 0.6 * (hover_norm - MPC_THR_MIN)
        self.ground_contact = self._hold(0, low and abs(vz_m_s) < LNDMC_Z_VEL_MAX_M_S, t_s)
        idle = thrust_norm <= MPC_MANTHR_MIN + 0.01 and rate_rad_s < LNDMC_ROT_MAX_RAD_S
        self.maybe_landed = self._hold(1, self.ground_contact and idle, t_s)
        self.landed = self._hold(2, self.maybe_landed, t_s)


class ModeController:
    """The vehicle's own flight behaviours other than offboard (a PX4-style cascade, plain floats).

    Position/velocity loops on the vehicle's state (the simulator's truth standing in for PX4's
    EKF2: baro height and vertical speed always, horizontal position only with a position
    estimate), tilt and thrust out to the simulator's attitude loop. The vertical velocity loop
    has an integrator, so a mass or thrust mismatch settles out as on PX4.
    """

    def __init__(self, *, mass_kg: float, max_thrust_n: float, hover_norm: float) -> None:
        self.mass_kg = mass_kg
        self.max_thrust_n = max_thrust_n
        self.hover_norm = hover_norm
        # PX4's hover-thrust estimator (MPC_USE_HTE = 1) in newtons: starts at MPC_THR_HOVER and
        # learns the true vehicle from thrust command and accelerometer while flying
        self.hover_thrust_n = hover_norm * max_thrust_n
        self.reset(0.0, 0.0, 0.0, 0.0)
        self._behaviour = ""

    def observe(self, thrust_cmd_n: float, acc_z_frd_m_s2: float, dt_s: float, in_air: bool) -> None:
        """Hover-thrust learning: the command that gives -acc_z = g hovers (HTE_TAU_S low-pass)."""
        f = -acc_z_frd_m_s2
        if not in_air or f < 0.5 * G_M_S2 or thrust_cmd_n <= 0.0 or not math.isfinite(f):
            return
        meas = thrust_cmd_n * G_M_S2 / f
        a = dt_s / (HTE_TAU_S + dt_s)
        lo, hi = (
            0.5 * self.hover_norm * self.max_thrust_n,
            min(0.9 * self.max_thrust_n, 2.0 * self.hover_norm * self.max_thrust_n),
        )
        self.hover_thrust_n = _clamp(self.hover_thrust_n + a * (meas - self.hover_thrust_n), lo, hi)

    def reset(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> None:
        self.x_sp = x_m
        self.y_sp = y_m
        self.z_sp = z_m
        self.yaw_sp = yaw_rad
        self.vz_i = 0.0
        self.vx_i = 0.0
        self.vy_i = 0.0

    def step(
        self,
        behaviour: str,
        dt_s: float,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        att: tuple[float, float, float],
        sticks: tuple[float, float, float, float],
        home: tuple[float, float],
        land_speed_m_s: float,
    ) -> tuple[float, float, float, float, float | None]:
        """(roll, pitch, yaw [rad], thrust [N], yaw-rate feed-forward [rad/s]) for ``behaviour``."""
        if behaviour != self._behaviour:
            # entering a behaviour: hold where we are (PX4's flight tasks start from the state)
            self.reset(pos[0], pos[1], pos[2], att[2])
            self._behaviour = behaviour
        s_roll, s_pitch, s_yaw, s_thr = sticks
        yaw_rate = 0.0
        if behaviour in (ALTCTL_B, POSCTL_B, STAB_B) and abs(s_yaw) > STICK_DEADBAND:
            yaw_rate = s_yaw * MAN_YAW_RATE_MAX_RAD_S
            self.yaw_sp = wrap_pi(self.yaw_sp + yaw_rate * dt_s)
        yaw = self.yaw_sp
        if behaviour == STAB_B:
            thr = s_thr
            norm = (
                thr * 2.0 * self.hover_norm
                if thr < 0.5
                else self.hover_norm + (thr - 0.5) * 2.0 * (1.0 - self.hover_norm)
            )
            return (
                s_roll * MAN_TILT_MAX_RAD,
                s_pitch * MAN_TILT_MAX_RAD,
                yaw,
                norm * self.max_thrust_n,
                yaw_rate,
            )
        # vertical: velocity setpoint from the stick (ALTCTL/POSCTL), hold, or a fixed descent
        if behaviour in (LAND_B, DESCEND_B):
            vz_sp = land_speed_m_s
            self.z_sp = pos[2]
        else:
            climb = s_thr - 0.5
            if behaviour in (ALTCTL_B, POSCTL_B) and abs(climb) > STICK_DEADBAND / 2.0:
                vz_sp = -climb * 2.0 * (Z_VEL_MAX_UP_M_S if climb > 0 else Z_VEL_MAX_DN_M_S)
                self.z_sp = pos[2]
            else:
                vz_sp = _clamp(Z_P * (self.z_sp - pos[2]), -Z_VEL_MAX_UP_M_S, Z_VEL_MAX_DN_M_S)
        ez = vz_sp - vel[2]
        self.vz_i = _clamp(self.vz_i + Z_VEL_I * ez * dt_s, -0.5 * G_M_S2, 0.5 * G_M_S2)
        az = Z_VEL_P * ez + self.vz_i
        # horizontal
        if behaviour in (ALTCTL_B, DESCEND_B):
            roll_sp = s_roll * MAN_TILT_MAX_RAD if behaviour == ALTCTL_B else 0.0
            pitch_sp = s_pitch * MAN_TILT_MAX_RAD if behaviour == ALTCTL_B else 0.0
            c = math.cos(roll_sp) * math.cos(pitch_sp)
            thrust = self.hover_thrust_n * (G_M_S2 - az) / G_M_S2 / max(c, 0.5)
            return roll_sp, pitch_sp, yaw, _clamp(thrust, 0.0, self.max_thrust_n), yaw_rate
        if behaviour == POSCTL_B and (abs(s_roll) > STICK_DEADBAND or abs(s_pitch) > STICK_DEADBAND):
            # stick = velocity in the heading frame (pitch stick back = nose up = backwards)
            cy, sy = math.cos(yaw), math.sin(yaw)
            v_fwd, v_right = -s_pitch * XY_VEL_MANUAL_M_S, s_roll * XY_VEL_MANUAL_M_S
            vx_sp, vy_sp = cy * v_fwd - sy * v_right, sy * v_fwd + cy * v_right
            self.x_sp, self.y_sp = pos[0], pos[1]
        else:
            if behaviour == RTL_B:
                self.x_sp, self.y_sp = home
            vx_sp = XY_P * (self.x_sp - pos[0])
            vy_sp = XY_P * (self.y_sp - pos[1])
            sp = math.hypot(vx_sp, vy_sp)
            if sp > XY_VEL_MANUAL_M_S:
                vx_sp, vy_sp = vx_sp * XY_VEL_MANUAL_M_S / sp, vy_sp * XY_VEL_MANUAL_M_S / sp
        ex, ey = vx_sp - vel[0], vy_sp - vel[1]
        self.vx_i = _clamp(self.vx_i + XY_VEL_I * ex * dt_s, -2.0, 2.0)
        self.vy_i = _clamp(self.vy_i + XY_VEL_I * ey * dt_s, -2.0, 2.0)
        ax = XY_VEL_P * ex + self.vx_i
        ay = XY_VEL_P * ey + self.vy_i
        return (*self._tilt(ax, ay, az, yaw), yaw_rate)

    def _tilt(self, ax: float, ay: float, az: float, yaw: float) -> tuple[float, float, float, float]:
        """Roll, pitch, yaw and thrust that produce the NED acceleration (ax, ay, az)."""
        tx, ty, tz = ax, ay, az - G_M_S2  # thrust/mass vector, NED
        # limit tilt
        h = math.hypot(tx, ty)
        up = max(-tz, 0.2 * G_M_S2)
        max_h = up * math.tan(TILT_MAX_RAD)
        if h > max_h:
            tx, ty = tx * max_h / h, ty * max_h / h
        tz = -up
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        bx, by, bz = -tx / n, -ty / n, -tz / n  # body z (down) in NED
        cy, sy = math.cos(yaw), math.sin(yaw)
        zx = cy * bx + sy * by
        zy = -sy * bx + cy * by
        roll = math.asin(_clamp(-zy, -1.0, 1.0))
        pitch = math.atan2(zx, bz)
        return roll, pitch, yaw, _clamp(self.hover_thrust_n * n / G_M_S2, 0.0, self.max_thrust_n)


# ----------------------------------------------------------------------------- the vehicle


class MavlinkVehicle:
    """The simulated PX4 vehicle: a real-time loop around :class:`Px4Commander` and the simulator.

    Parameters
    ----------
    url : pymavlink device of the main (offboard API) link, e.g. ``udpout:127.0.0.1:14540``
    flow_url : pymavlink device for the simulated PX4FLOW, or None
    seed : simulator seed (``numpy.random.default_rng(seed)``)
    vehicle, sensors : profile names for :func:`sim_backend.config.default_sim_config`
    params : PX4 parameter overrides (names of :data:`drivers.px4_params.PX4_PARAMS`)
    duration_s : stop after this many seconds (None: run until stopped)
    pilot_script : scripted RC pilot (see :func:`normalize_pilot_script`)
    position_estimate : the vehicle has its own local position estimate (EKF2 with flow/vision/
        GPS); False is the paper's setup, where only the companion has one
    rc : the safety pilot's RC link is present at start
    signing_key : 32-byte MAVLink 2 signing key: sign everything, accept only signed frames (and
        PX4's unsigned allow-list), as PX4 with signing enabled; None: no signing
    preflight_failure : make one of PX4's health checks fail: arming is refused with this text
        (e.g. ``"Preflight Fail: Accel Sensor 0 missing"``), to test refusal handling
    event_log : JSON-lines file for tests: every received setpoint, command, mode change and
        failsafe, stamped with ``time.monotonic()`` (shared by processes on one machine)
    simulation : a ready simulator object with the :class:`sim_backend.sim.Simulation` API
        (default: built from ``vehicle``/``sensors``/``seed``)
    start_switch_channel, start_switch_file : the pilot's mission start switch on this RC
        channel (6-18, low at boot), flipped by ``start_switch_on``/``start_switch_off`` pilot
        actions or the switch file (:mod:`sim_backend.start_switch`)
    """

    def __init__(
        self,
        url: str,
        flow_url: str | None = None,
        *,
        seed: int = 0,
        vehicle: str = "hummingbird",
        sensors: str = "default",
        params: Mapping[str, float] | None = None,
        duration_s: float | None = None,
        pilot_script: Iterable[Any] | None = None,
        position_estimate: bool = False,
        rc: bool = True,
        event_log: str | None = None,
        signing_key: bytes | None = None,
        preflight_failure: str | None = None,
        simulation: Any | None = None,
        clock_skew: float = 1.0,
        yaw_offset_rad: float = 0.0,
        sitl_profile: bool = False,
        start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
        start_switch_file: str | None = None,
        land_detector: bool | None = None,
        yaw_offset_local_frame: bool = False,
    ) -> None:
        if not (math.isfinite(clock_skew) and 0.9 <= clock_skew <= 1.1):
            raise ConfigError(f"clock skew must be within 0.9-1.1, got {clock_skew!r}", where="--clock-skew")
        if not math.isfinite(yaw_offset_rad):
            raise ConfigError("yaw offset must be finite", where="--yaw-offset-deg")
        #: the autopilot's clock runs at this many vehicle seconds per wall second (PX4 SITL: 0.98)
        self.clock_skew = clock_skew
        #: the vehicle's heading estimate minus the true heading (PX4 EKF2 on SIH: about 6 deg)
        self.yaw_offset_rad = yaw_offset_rad
        #: the offset rotates LOCAL_POSITION_NED too (an EKF2 on flow or vision, whose local frame
        #: follows its heading); False: only the attitude (EKF2 on GNSS, as SIH: the position is
        #: true NED while the heading is off)
        self.yaw_offset_local_frame = yaw_offset_local_frame
        #: what a stock PX4 v1.15 SITL did (px4 SITL observations in docs/px4.md): boots in HOLD,
        #: its onboard-link stream rates, no RC_CHANNELS without an RC, STATUSTEXT ending in a tab
        self.sitl_profile = sitl_profile
        #: PX4's land detector (thrust near idle, |vz| and rates small, about 1 s) instead of the
        #: plant's ground contact; default: with the SITL profile
        use_ld = sitl_profile if land_detector is None else land_detector
        self.px4_land = Px4LandDetector() if use_ld else None
        self.url = url
        self.flow_url = flow_url
        self.duration_s = duration_s
        self.pilot = normalize_pilot_script(pilot_script)
        if simulation is None:
            from sim_backend.config import default_sim_config
            from sim_backend.sim import Simulation

            config = default_sim_config(vehicle=vehicle, sensors=sensors)
            simulation = Simulation(config, np.random.default_rng(seed))
        self.sim = simulation
        veh = self.sim.config.vehicle
        self.mass_kg = float(veh.mass_kg)
        self.max_thrust_n = float(veh.max_total_thrust_n())  # nominal model: what the firmware is told
        hover_norm = round(self.mass_kg * G_M_S2 / self.max_thrust_n, 2)
        if sitl_profile:
            # SIH's quadrotor hovers at MPC_THR_HOVER 0.5 (learned 0.47-0.51 in flight): its
            # normalised thrust spans twice the weight
            hover_norm = 0.5
            self.max_thrust_n = self.mass_kg * G_M_S2 / hover_norm
        merged: dict[str, float] = {"MPC_THR_HOVER": hover_norm}  # a tuned airframe's value (nominal model)
        merged.update(params or {})
        self.cmd = Px4Commander(merged, has_position=position_estimate, rc_present=rc)
        self.cmd.preflight_failure = preflight_failure
        if self.px4_land is not None:
            self.cmd.land_detect_s = 0.0
        self._thrust_norm_cmd = 0.0  # the last thrust the vehicle flew, normalised
        self._land_thrust_n: float | None = None  # the auto-land ramp after ground contact
        if sitl_profile:
            self.cmd.user_mode = self.cmd.mode_after_disarm = Px4Mode.HOLD  # PX4 boots in HOLD
            self.cmd.manual_control_by_mode = True
        self.ctrl = ModeController(
            mass_kg=self.mass_kg, max_thrust_n=self.max_thrust_n, hover_norm=self.cmd.p["MPC_THR_HOVER"]
        )
        self.signing_key = signing_key
        self._event_log_path = event_log
        self._event_file: Any = None
        self._stop = threading.Event()
        self._pilot_requests: list[str] = []  # from signal handlers: "take_over" / "release"
        self._lock = threading.Lock()
        self._sp: _OffboardSetpoint | None = None
        self._sticks = (0.0, 0.0, 0.0, 0.5)
        self._offboard_switch = True  # the pilot's offboard switch (RC channel 5): "let the companion fly"
        self._pilot_idx = 0
        self._first_arm_s: float | None = None
        self._home = (0.0, 0.0, 0.0)
        rates = SITL_STREAM_HZ if sitl_profile else {name: hz for name, (_, hz) in STREAMS.items()}
        self._intervals: dict[str, float] = {name: 1.0 / rates[name] for name in STREAMS}
        self._next_emit: dict[str, float] = dict.fromkeys(STREAMS, 0.0)
        self._next_hb_s = 0.0
        self._imu: Any = None
        self._flow_pending: list[Any] = []
        self._range_pending: list[Any] = []
        self._last_range: Any = None
        self._battery_v = float(getattr(self.sim, "battery_voltage_v", 12.4))
        self._battery_frac: float | None = None
        self._died = False
        self._next_truth_log_s = 0.0
        self._t_s = 0.0
        self.counts: dict[str, int] = {"rx": 0, "tx": 0, "setpoints": 0, "bad": 0}
        self._conn: Any = None
        self._flow_conn: Any = None
        #: the pilot's mission start switch (sim_backend.start_switch): low at boot
        self.start_switch_channel = check_channel(start_switch_channel, lo=6, hi=18)
        self.start_switch_on = False
        self._switch_file = SwitchFile(start_switch_file) if start_switch_file else None

    # ------------------------------------------------------------------ control from outside
    def stop(self) -> None:
        """Ask the loop to end (thread-safe; also what SIGINT/SIGTERM do)."""
        self._stop.set()

    def pilot_request(self, action: str) -> None:
        """Thread/signal-safe pilot action: ``take_over`` or ``release``."""
        self._pilot_requests.append(action)

    # ------------------------------------------------------------------ main loop
    def run(self) -> int:
        """Run in real time until stopped or ``duration_s``; returns the exit code."""
        try:
            self._conn = open_mavlink(self.url, source_system=SYSID, source_component=COMPID)
            if self.flow_url:
                self._flow_conn = open_mavlink(
                    self.flow_url, source_system=FLOW_SYSID, source_component=FLOW_COMPID
                )
        except BackendUnreachable as exc:
            log.error("%s", exc)
            return 3
        if self.signing_key is not None:
            # As PX4 with a signing key (protocols.md D.3): everything out is signed; in, only
            # correctly signed frames, plus PX4's unsigned allow-list. MAVSDK 4.1 cannot sign, so
            # only a companion that signs for it (the backend's link thread) can command us.
            self._conn.setup_signing(
                self.signing_key, sign_outgoing=True, allow_unsigned_callback=_px4_unsigned_allowed
            )
        if self._event_log_path:
            self._event_file = open(self._event_log_path, "a", buffering=1 << 16)  # noqa: SIM115
        t0 = time.monotonic()
        self._event("start", url=self.url, flow=self.flow_url or "")
        try:
            next_tick = t0
            while not self._stop.is_set():
                now_mono = time.monotonic()
                t = now_mono - t0
                if self.duration_s is not None and t >= self.duration_s:
                    break
                self._tick(t)
                if self._died:
                    break
                next_tick += TICK_S
                delay = next_tick - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.05:
                    next_tick = time.monotonic()  # fell far behind (machine busy): do not burst
        finally:
            self._event("stop", died=self._died)
            for c in (self._conn, self._flow_conn):
                if c is not None:
                    try:
                        c.close()
                    except OSError:
                        pass
            if self._event_file is not None:
                self._event_file.close()
        return 0

    def _tick(self, t: float) -> None:
        dt = t - self._t_s
        self._t_s = t
        self._receive(t)
        self._run_pilot(t)
        self._poll_start_switch(t)
        truth = self.sim.truth()
        cmd = self.cmd
        cmd.update(t, on_ground=self._on_ground(t, truth), sticks=self._sticks)
        if cmd.armed and self._first_arm_s is None:
            # the pilot's clock: mission time 0 is when the backend's arm() returns, which is
            # when PX4's spool-up after the first arming ends (docs/px4.md)
            self._first_arm_s = t + cmd.p["COM_SPOOLUP_TIME"] + PILOT_CLOCK_LAG_S
        self._drain_events(t)
        self._fly(t, dt, truth)
        self.sim.advance_to(t)
        self._collect()
        self._emit(t)
        if self._event_file is not None and t >= self._next_truth_log_s:
            self._next_truth_log_s = t + TRUTH_LOG_PERIOD_S
            self._event(
                "truth",
                pos=list(truth.pos_ned_m),
                vel=list(truth.vel_ned_m_s),
                on_ground=truth.on_ground,
                mode=cmd.mode.name,
                armed=cmd.armed,
                behaviour=cmd.behaviour(t),
            )

    def _on_ground(self, t: float, truth: Any) -> bool:
        """Landed as the vehicle's own land detector says (or the plant's ground contact)."""
        ld = self.px4_land
        if ld is None:
            return bool(truth.on_ground)
        imu = self._imu
        rate = math.sqrt(imu.rate_x_rad_s ** 2 + imu.rate_y_rad_s ** 2) if imu is not None else 0.0
        ld.update(t, armed=self.cmd.armed, thrust_norm=self._thrust_norm_cmd,
                  hover_norm=self.ctrl.hover_thrust_n / self.max_thrust_n, vz_m_s=float(truth.vel_ned_m_s[2]),
                  rate_rad_s=rate)
        return ld.landed

    # ------------------------------------------------------------------ flying
    def _fly(self, t: float, dt: float, truth: Any) -> None:
        cmd = self.cmd
        self.sim.set_armed(cmd.armed)
        if not cmd.armed:
            return
        b = cmd.behaviour(t)
        imu = self._imu
        att = (truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
        if imu is not None:
            att = (imu.roll_rad, imu.pitch_rad, imu.yaw_rad)
        yaw_rate: float | None = None
        if b == IDLE or (b == OFFBOARD_B and self._sp is None):
            roll, pitch, yaw, thrust = 0.0, 0.0, att[2], 0.0
        elif b == OFFBOARD_B:
            sp = self._sp
            assert sp is not None
            if sp.rates_frd_rad_s is not None:
                # body-rate setpoints: integrate them into an attitude target (small-angle),
                # which the simulator's attitude loop then tracks with the rate as feed-forward
                p, q, r = sp.rates_frd_rad_s
                sp.roll_rad = _clamp(sp.roll_rad + p * dt, -TILT_MAX_RAD, TILT_MAX_RAD)
                sp.pitch_rad = _clamp(sp.pitch_rad + q * dt, -TILT_MAX_RAD, TILT_MAX_RAD)
                sp.yaw_rad = wrap_pi(sp.yaw_rad + r * dt)
                sp.yaw_rate_rad_s = r
            roll, pitch, yaw, thrust = (
                sp.roll_rad,
                sp.pitch_rad,
                sp.yaw_rad,
                sp.thrust_norm * self.max_thrust_n,
            )
            yaw_rate = sp.yaw_rate_rad_s
        else:
            roll, pitch, yaw, thrust, yaw_rate = self.ctrl.step(
                b,
                max(dt, 1e-4),
                truth.pos_ned_m,
                truth.vel_ned_m_s,
                att,
                self._sticks,
                (self._home[0], self._home[1]),
                cmd.p["MPC_LAND_SPEED"],
            )
            ld = self.px4_land
            if ld is not None and b in (LAND_B, DESCEND_B) and ld.ground_contact:
                # PX4's auto-land after ground contact: thrust down to MPC_THR_MIN, so that its
                # land detector sees idle thrust and can declare landed and disarm
                prev = thrust if self._land_thrust_n is None else self._land_thrust_n
                floor = MPC_THR_MIN * self.max_thrust_n
                thrust = max(floor, min(thrust, prev - LAND_THRUST_RAMP_1_S * self.max_thrust_n * dt))
                self._land_thrust_n = thrust
            else:
                self._land_thrust_n = None
        self._thrust_norm_cmd = thrust / self.max_thrust_n if self.max_thrust_n > 0 else 0.0
        self.sim.command_attitude(roll, pitch, yaw, thrust, yaw_rate_rad_s=yaw_rate)
        if imu is not None:
            self.ctrl.observe(thrust, imu.acc_z_m_s2, dt, in_air=not truth.on_ground)

    # ------------------------------------------------------------------ pilot
    def _poll_start_switch(self, t: float) -> None:
        """The switch file (tests flip the start switch through it before any arming)."""
        if self._switch_file is None:
            return
        pos = self._switch_file.poll(t)
        if pos is not None and pos != self.start_switch_on:
            self.start_switch_on = pos
            self._event("start_switch", on=pos)

    def _run_pilot(self, t: float) -> None:
        while self._pilot_requests:
            self._pilot_action(t, PilotStep(t, self._pilot_requests.pop(0)))
        if self._first_arm_s is None:
            return
        mt = t - self._first_arm_s
        while self._pilot_idx < len(self.pilot) and self.pilot[self._pilot_idx].t_s <= mt:
            self._pilot_action(t, self.pilot[self._pilot_idx])
            self._pilot_idx += 1

    def _pilot_action(self, t: float, step: PilotStep) -> None:
        cmd = self.cmd
        self._event("pilot", action=step.kind, mode=step.mode.name if step.mode else "")
        if step.kind == "take_over":
            target = Px4Mode.POSCTL if cmd.has_position else Px4Mode.ALTCTL
            self._pilot_mode(t, target)
        elif step.kind == "release":
            self._sticks = (0.0, 0.0, 0.0, 0.5)
            self._pilot_mode(t, Px4Mode.OFFBOARD)
        elif step.kind == "mode" and step.mode is not None:
            self._pilot_mode(t, step.mode)
        elif step.kind == "sticks":
            self._sticks = step.sticks
        elif step.kind == "rc_lost":
            cmd.set_rc(t, False)
        elif step.kind == "rc_restored":
            cmd.set_rc(t, True)
        elif step.kind == "die":
            self._died = True
        elif step.kind in ("start_switch_on", "start_switch_off"):
            self.start_switch_on = step.kind == "start_switch_on"

    def _pilot_mode(self, t: float, mode: Px4Mode) -> None:
        if not self.cmd.rc_present:
            return  # a pilot without a link cannot switch anything
        # the switch moves whatever PX4 then makes of it (RC_MAP_OFFB_SW on channel 5)
        self._offboard_switch = mode is Px4Mode.OFFBOARD
        out = self.cmd.request_mode(t, mode, source="rc")
        if out.result != MAV_RESULT_ACCEPTED:
            self._statustext(out.text)
            self._event("pilot_refused", mode=mode.name, text=out.text)

    # ------------------------------------------------------------------ receiving
    def _receive(self, t: float) -> None:
        conn = self._conn
        for _ in range(200):  # bounded per tick: a flood cannot starve the plant
            try:
                msg = conn.recv_msg()
            except (OSError, ValueError) as exc:
                self.counts["bad"] += 1
                log.debug("recv error: %s", exc)
                return
            if msg is None:
                return
            self.counts["rx"] += 1
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.counts["bad"] += 1
                continue
            try:
                self._handle(t, msg, mtype)
            except (ValueError, TypeError, KeyError) as exc:  # malformed content: drop and count
                self.counts["bad"] += 1
                log.debug("dropped %s: %s", mtype, exc)

    def _handle(self, t: float, msg: Any, mtype: str) -> None:
        if mtype == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return
            self._on_setpoint(t, msg)
        elif mtype == "COMMAND_LONG":
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return
            self._on_command(t, msg)
        elif mtype == "COMMAND_INT":
            self._ack(msg, MAV_RESULT_UNSUPPORTED)
        elif mtype == "PARAM_REQUEST_READ":
            self._on_param_read(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            for i, name in enumerate(PX4_PARAMS):
                self._send_param(name, i)
        elif mtype == "PARAM_SET":
            self._on_param_set(msg)
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:
                self._conn.mav.timesync_send(int(time.monotonic() * 1e9), msg.ts1)

    def _on_setpoint(self, t: float, msg: Any) -> None:
        mask = int(msg.type_mask)
        self.counts["setpoints"] += 1
        self._event("setpoint", thrust=float(msg.thrust), mask=mask, q=[float(v) for v in msg.q])
        if not math.isfinite(msg.thrust) or not all(math.isfinite(v) for v in msg.q):
            self.counts["bad"] += 1
            return  # PX4 drops non-finite setpoints (and they are not proof of life)
        self.cmd.on_setpoint(t)
        prev = self._sp
        thrust = prev.thrust_norm if (mask & 64 and prev is not None) else _clamp(float(msg.thrust), 0.0, 1.0)
        if not mask & 128:
            roll, pitch, yaw = quat_to_euler(*unit_quat(*(float(v) for v in msg.q)))
            yaw_rate = None if mask & 4 else float(msg.body_yaw_rate)
            self._sp = _OffboardSetpoint(t, roll, pitch, yaw, thrust, yaw_rate, None)
        elif not mask & 7:
            rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
            if prev is None or prev.rates_frd_rad_s is None:
                tr = self.sim.truth()
                prev = _OffboardSetpoint(t, tr.roll_rad, tr.pitch_rad, tr.yaw_rad, thrust, None, rates)
            self._sp = _OffboardSetpoint(
                t, prev.roll_rad, prev.pitch_rad, prev.yaw_rad, thrust, rates[2], rates
            )

    def _on_command(self, t: float, msg: Any) -> None:
        c = int(msg.command)
        cmd = self.cmd
        out: Outcome
        if c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            forced = _iparam(msg.param2) == 21196
            action = _iparam(msg.param1)
            if action == 1:
                out = cmd.request_arm(t)
                if out.result == MAV_RESULT_ACCEPTED:
                    tr = self.sim.truth()
                    self._home = tr.pos_ned_m  # PX4 sets home at arming
            elif action == 0:
                out = cmd.request_disarm(t, forced=forced, landed=self._landed_now())
            else:
                out = Outcome(MAV_RESULT_DENIED, "Unsupported ARM_DISARM param")
        elif c == mavlink2.MAV_CMD_DO_SET_MODE:
            mode = _mode_from_command(_iparam(msg.param1), _iparam(msg.param2), _iparam(msg.param3))
            out = (
                Outcome(MAV_RESULT_DENIED, "Unsupported mode") if mode is None else cmd.request_mode(t, mode)
            )
        elif c == mavlink2.MAV_CMD_NAV_LAND:
            out = cmd.request_mode(t, Px4Mode.LAND)
        elif c == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            mid = _iparam(msg.param1)
            if mid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                out = Outcome(MAV_RESULT_ACCEPTED)
                self._ack(msg, out.result)
                self._send_autopilot_version()
                return
            if mid == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
                self._ack(msg, MAV_RESULT_ACCEPTED)
                self._send_home()
                return
            if mid in _STREAM_BY_ID:
                self._ack(msg, MAV_RESULT_ACCEPTED)
                self._next_emit[_STREAM_BY_ID[mid]] = 0.0
                return
            out = Outcome(MAV_RESULT_UNSUPPORTED)
        elif c == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, MAV_RESULT_ACCEPTED)
            self._send_autopilot_version()
            return
        elif c == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _STREAM_BY_ID.get(_iparam(msg.param1))
            if name is None or not math.isfinite(msg.param2):
                out = Outcome(MAV_RESULT_UNSUPPORTED)
            else:
                us = float(msg.param2)
                default_hz = STREAMS[name][1]
                self._intervals[name] = (
                    math.inf if us < 0 else 1.0 / default_hz if us == 0 else max(us * 1e-6, 0.002)
                )
                out = Outcome(MAV_RESULT_ACCEPTED)
        else:
            out = Outcome(MAV_RESULT_UNSUPPORTED)
        if out.text:
            self._statustext(out.text)  # PX4 prints the reason as it refuses; it goes out before the ACK
        self._ack(msg, out.result)
        self._event(
            "command",
            command=c,
            result=out.result,
            text=out.text,
            p1=float(msg.param1),
            p2=float(msg.param2),
            p3=float(msg.param3),
        )
        self._drain_events(t)

    def _on_param_read(self, msg: Any) -> None:
        pid = _param_id(msg.param_id)
        idx = int(msg.param_index)
        names = list(PX4_PARAMS)
        if idx >= 0:
            if idx < len(names):
                self._send_param(names[idx], idx)
            return
        if pid in PX4_PARAMS:
            self._send_param(pid, names.index(pid))
        # an unknown name gets no answer, as on PX4 (the client times out)

    def _on_param_set(self, msg: Any) -> None:
        pid = _param_id(msg.param_id)
        spec = PX4_PARAMS.get(pid)
        if spec is None:
            return
        value = decode_param_value(float(msg.param_value), spec.mav_type)
        try:
            self.cmd.p[pid] = validate_param(pid, value)
        except ConfigError as exc:
            self._statustext(f"param {pid}: {exc}"[:50])
        if pid == "MPC_THR_HOVER":
            self.ctrl.hover_norm = self.cmd.p[pid]
        self._event("param_set", name=pid, value=self.cmd.p[pid])
        self._send_param(pid, list(PX4_PARAMS).index(pid))

    # ------------------------------------------------------------------ sending
    def _send(self, msg: Any) -> None:
        try:
            self._conn.mav.send(msg)
            self.counts["tx"] += 1
        except OSError as exc:  # nobody listening yet (ECONNREFUSED on loopback): try again next time
            log.debug("send failed: %s", exc)

    def _ack(self, msg: Any, result: int) -> None:
        self._send(
            mavlink2.MAVLink_command_ack_message(
                int(msg.command), result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _statustext(self, text: str) -> None:
        if text:
            if self.sitl_profile:
                text = text[:49] + "\t"  # PX4 v1.15's texts end with a tab
            self._send(
                mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_CRITICAL, text[:50].encode(), 0, 0)
            )

    def _send_param(self, name: str, index: int) -> None:
        spec = PX4_PARAMS[name]
        self._send(
            mavlink2.MAVLink_param_value_message(
                name.encode(),
                encode_param_value(spec, self.cmd.p[name]),
                spec.mav_type,
                len(PX4_PARAMS),
                index,
            )
        )

    def _send_autopilot_version(self) -> None:
        caps = (
            mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        )
        self._send(
            mavlink2.MAVLink_autopilot_version_message(
                caps, FLIGHT_SW_VERSION, 0, 0, 0, b"\x00" * 8, b"\x00" * 8, b"\x00" * 8, 0, 0, 1, b"\x00" * 18
            )
        )

    def _send_home(self) -> None:
        x, y, z = self._home
        self._send(
            mavlink2.MAVLink_home_position_message(
                0,
                0,
                0,
                float(x),
                float(y),
                float(z),
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(self._t_s * 1e6),
            )
        )

    def _heartbeat(self) -> None:
        cmd = self.cmd
        mode = cmd.mode
        if mode is Px4Mode.TERMINATION:
            status = mavlink2.MAV_STATE_EMERGENCY
        elif cmd.failsafe:
            status = mavlink2.MAV_STATE_CRITICAL
        else:
            status = mavlink2.MAV_STATE_ACTIVE if cmd.armed else mavlink2.MAV_STATE_STANDBY
        self._send(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_QUADROTOR,
                mavlink2.MAV_AUTOPILOT_PX4,
                base_mode_for(mode, cmd.armed),
                mode.custom_mode,
                status,
                3,
            )
        )

    def _drain_events(self, t: float) -> None:
        cmd = self.cmd
        if cmd.events:
            for kind, detail in cmd.events:
                self._event(kind, detail=detail, mode=cmd.mode.name, armed=cmd.armed)
                if kind in ("failsafe", "disarmed", "override"):
                    log.info("t=%.2f %s: %s", t, kind, detail)
            cmd.events.clear()
        if cmd.changed:
            cmd.changed = False
            if not self.sitl_profile:
                # right after the change, as MAVSDK's probe vehicle does; PX4 v1.15 SITL's onboard
                # link does not: the mode shows on its next 1 Hz heartbeat (up to 1 s later)
                self._heartbeat()
                self._next_hb_s = t + HEARTBEAT_PERIOD_S

    def _collect(self) -> None:
        batch = self.sim.take_samples()
        if batch.imu:
            self._imu = batch.imu[-1]
        if batch.flow:
            self._flow_pending.extend(batch.flow)
        if batch.range:
            self._range_pending.extend(batch.range)
            self._last_range = batch.range[-1]
        if batch.battery:
            b = batch.battery[-1]
            self._battery_v = float(b.voltage_v)
            self._battery_frac = b.remaining_frac

    def _emit(self, t: float) -> None:
        if t >= self._next_hb_s:
            self._next_hb_s = t + HEARTBEAT_PERIOD_S
            self._heartbeat()
        boot_ms = int(t * self.clock_skew * 1000.0) & 0xFFFFFFFF
        imu = self._imu
        for name, next_t in self._next_emit.items():
            if t < next_t:
                continue
            period = self._intervals[name]
            self._next_emit[name] = next_t + period if t - next_t < period else t + period
            if name == "ATTITUDE" and imu is not None:
                self._send(
                    mavlink2.MAVLink_attitude_message(
                        boot_ms,
                        imu.roll_rad,
                        imu.pitch_rad,
                        wrap_pi(imu.yaw_rad + self.yaw_offset_rad),
                        imu.rate_x_rad_s,
                        imu.rate_y_rad_s,
                        imu.rate_z_rad_s,
                    )
                )
            elif name == "ATTITUDE_QUATERNION" and imu is not None:
                q = euler_to_quat(imu.roll_rad, imu.pitch_rad, imu.yaw_rad)
                self._send(
                    mavlink2.MAVLink_attitude_quaternion_message(
                        boot_ms,
                        q[0],
                        q[1],
                        q[2],
                        q[3],
                        imu.rate_x_rad_s,
                        imu.rate_y_rad_s,
                        imu.rate_z_rad_s,
                        [0.0, 0.0, 0.0, 0.0],
                    )
                )
            elif name == "HIGHRES_IMU" and imu is not None:
                self._send(
                    mavlink2.MAVLink_highres_imu_message(
                        int(imu.timestamp_s * self.clock_skew * 1e6),
                        imu.acc_x_m_s2,
                        imu.acc_y_m_s2,
                        imu.acc_z_m_s2,
                        imu.rate_x_rad_s,
                        imu.rate_y_rad_s,
                        imu.rate_z_rad_s,
                        0.0,
                        0.0,
                        0.0,
                        1013.25,
                        0.0,
                        0.0,
                        25.0,
                        0x003F,
                        0,
                    )
                )
            elif name == "LOCAL_POSITION_NED" and self.cmd.has_position:
                tr = self.sim.truth()
                p, v = tr.pos_ned_m, tr.vel_ned_m_s
                if self.yaw_offset_local_frame and self.yaw_offset_rad:
                    # an EKF2 without GNSS (flow, vision) keeps its local frame on its own heading
                    c, sn = math.cos(self.yaw_offset_rad), math.sin(self.yaw_offset_rad)
                    p = (c * p[0] - sn * p[1], sn * p[0] + c * p[1], p[2])
                    v = (c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2])
                self._send(
                    mavlink2.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])
                )
            elif name == "RC_CHANNELS":
                self._send_rc(boot_ms)
            elif name == "EXTENDED_SYS_STATE":
                self._send(
                    mavlink2.MAVLink_extended_sys_state_message(
                        mavlink2.MAV_VTOL_STATE_MC, self._landed_state()
                    )
                )
            elif name == "SYS_STATUS":
                remaining = -1 if self._battery_frac is None else int(round(self._battery_frac * 100))
                sensors = 0x3F
                self._send(
                    mavlink2.MAVLink_sys_status_message(
                        sensors,
                        sensors,
                        sensors if self.cmd.attitude_valid else 0,
                        200,
                        int(self._battery_v * 1000),
                        -1,
                        remaining,
                        0,
                        0,
                        0,
                        0,
                        0,
                        0,
                    )
                )
            elif name == "BATTERY_STATUS":
                remaining = -1 if self._battery_frac is None else int(round(self._battery_frac * 100))
                volts = [min(int(self._battery_v * 1000), 65534)] + [65535] * 9
                self._send(
                    mavlink2.MAVLink_battery_status_message(
                        0,
                        mavlink2.MAV_BATTERY_FUNCTION_ALL,
                        mavlink2.MAV_BATTERY_TYPE_LIPO,
                        2500,
                        volts,
                        -1,
                        -1,
                        -1,
                        remaining,
                    )
                )
        self._emit_flow()

    def _send_rc(self, boot_ms: int) -> None:
        if not self.cmd.rc_present:
            if self.sitl_profile and not self.cmd.rc_ever:
                return  # PX4 without an RC sends no RC_CHANNELS at all
            self._send(mavlink2.MAVLink_rc_channels_message(boot_ms, 0, *([0] * 18), 0))
            return
        r, p, y, thr = self._sticks
        offb = self._offboard_switch
        ch = (
            [
                int(1500 + 500 * r),
                int(1500 + 500 * p),
                int(1000 + 1000 * thr),
                int(1500 + 500 * y),
                2000 if offb else 1000,
            ]
            + [1500] * 3
            + [0] * 10
        )
        sw = self.start_switch_channel
        ch[sw - 1] = 2000 if self.start_switch_on else 1000
        self._send(mavlink2.MAVLink_rc_channels_message(boot_ms, max(8, sw), *ch, 200))

    def _landed_now(self) -> bool:
        return self.px4_land.landed if self.px4_land is not None else bool(self.sim.truth().on_ground)

    def _landed_state(self) -> int:
        cmd = self.cmd
        if not cmd.armed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        on_ground = self._landed_now()
        if on_ground:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        b = cmd.behaviour(self._t_s)
        return (
            mavlink2.MAV_LANDED_STATE_LANDING
            if b in (LAND_B, DESCEND_B)
            else mavlink2.MAV_LANDED_STATE_IN_AIR
        )

    def _emit_flow(self) -> None:
        fc = self._flow_conn
        if fc is None:
            self._flow_pending.clear()
            self._range_pending.clear()
            return
        t = self._t_s
        for r in self._range_pending:
            cm = int(round(r.distance_m * 100.0)) if math.isfinite(r.distance_m) else 0
            self._flow_send(
                mavlink2.MAVLink_distance_sensor_message(
                    int(r.timestamp_s * 1000.0) & 0xFFFFFFFF,
                    int(r.min_distance_m * 100),
                    int(r.max_distance_m * 100),
                    max(0, min(cm, 65535)),
                    mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND,
                    0,
                    mavlink2.MAV_SENSOR_ROTATION_PITCH_270,
                    255,
                )
            )
        self._range_pending.clear()
        for f in self._flow_pending:
            rng = self._last_range
            dt_dist = int(max(0.0, f.timestamp_s - rng.timestamp_s) * 1e6) if rng is not None else 0
            self._flow_send(
                mavlink2.MAVLink_optical_flow_rad_message(
                    int(f.timestamp_s * 1e6),
                    FLOW_SENSOR_ID,
                    int(round(f.integration_time_s * 1e6)),
                    f.integrated_x_rad,
                    f.integrated_y_rad,
                    f.integrated_xgyro_rad,
                    f.integrated_ygyro_rad,
                    f.integrated_zgyro_rad,
                    2500,
                    int(f.quality),
                    dt_dist,
                    f.distance_m if f.distance_m > 0 else -1.0,
                )
            )
        self._flow_pending.clear()
        if t >= getattr(self, "_next_flow_hb_s", 0.0):
            self._next_flow_hb_s = t + HEARTBEAT_PERIOD_S
            self._flow_send(
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GENERIC,
                    mavlink2.MAV_AUTOPILOT_GENERIC,
                    0,
                    0,
                    mavlink2.MAV_STATE_ACTIVE,
                    3,
                )
            )

    def _flow_send(self, msg: Any) -> None:
        try:
            self._flow_conn.mav.send(msg)
        except OSError as exc:
            log.debug("flow send failed: %s", exc)

    # ------------------------------------------------------------------ test log
    def _event(self, kind: str, **fields: Any) -> None:
        f = self._event_file
        if f is None:
            return
        rec = {"mono_s": time.monotonic(), "t_s": self._t_s, "event": kind, **fields}
        f.write(json.dumps(rec) + "\n")
        if kind != "setpoint":
            f.flush()


UNSIGNED_ALLOWED_IDS = frozenset({0, 109, 246, 247})  # HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE, COLLISION


def _px4_unsigned_allowed(_mav: Any, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ALLOWED_IDS


def _iparam(v: float, default: int = 0) -> int:
    """A COMMAND_LONG parameter as an integer; MAVSDK sends NaN for the ones it does not use."""
    return int(round(v)) if math.isfinite(v) else default


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def _mode_from_command(base: int, main: int, sub: int) -> Px4Mode | None:
    if not base & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: PX4 then maps base-mode flags; we do not
        return None
    for m in Px4Mode:
        if m.main == main and (m.main != 4 or m.sub == sub):
            return m
    return None


# ----------------------------------------------------------------------------- entry points


def run_mavlink_vehicle(
    url: str,
    flow_url: str | None = None,
    *,
    seed: int = 0,
    vehicle: str = "hummingbird",
    sensors: str = "default",
    params: Mapping[str, float] | None = None,
    duration_s: float | None = None,
    pilot_script: Iterable[Any] | None = None,
    position_estimate: bool = False,
    rc: bool = True,
    event_log: str | None = None,
    signing_key: bytes | None = None,
    preflight_failure: str | None = None,
    clock_skew: float = 1.0,
    yaw_offset_rad: float = 0.0,
    sitl_profile: bool = False,
    start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
    start_switch_file: str | None = None,
    land_detector: bool | None = None,
    yaw_offset_local_frame: bool = False,
) -> int:
    """Run the simulated PX4 vehicle until SIGINT/SIGTERM or ``duration_s`` (blocking).

    Returns 0 on a clean stop, 3 when a link cannot be opened. Raises ConfigError for bad
    parameters or pilot scripts (the CLI turns that into exit code 2). In the main thread,
    SIGINT/SIGTERM stop it cleanly, SIGUSR1 makes the pilot take over, SIGUSR2 hands back.
    """
    veh = MavlinkVehicle(
        url,
        flow_url,
        seed=seed,
        vehicle=vehicle,
        sensors=sensors,
        params=params,
        duration_s=duration_s,
        pilot_script=pilot_script,
        position_estimate=position_estimate,
        rc=rc,
        event_log=event_log,
        signing_key=signing_key,
        preflight_failure=preflight_failure,
        clock_skew=clock_skew,
        yaw_offset_rad=yaw_offset_rad,
        sitl_profile=sitl_profile,
        start_switch_channel=start_switch_channel,
        start_switch_file=start_switch_file,
        land_detector=land_detector,
        yaw_offset_local_frame=yaw_offset_local_frame,
    )
    return run_with_signals(
        veh.run,
        {
            signal.SIGINT: veh.stop,
            signal.SIGTERM: veh.stop,
            signal.SIGUSR1: lambda: veh.pilot_request("take_over"),
            signal.SIGUSR2: lambda: veh.pilot_request("release"),
        },
    )


def _parse_params(items: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--param needs NAME=VALUE, got {item!r}", where="--param")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {name}: not a number: {value!r}", where="--param") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim_backend.mavlink_vehicle --mavlink URL [...]`` (tests and manual runs)."""
    ap = argparse.ArgumentParser(prog="python -m sim_backend.mavlink_vehicle")
    ap.add_argument("--mavlink", required=True)
    ap.add_argument("--flow", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vehicle", default="hummingbird")
    ap.add_argument("--sensors", default="default")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument(
        "--pilot",
        action="append",
        default=[],
        metavar="T_S:ACTION",
        help="pilot action at T_S seconds after first arming, e.g. 3:take_over",
    )
    ap.add_argument("--position-estimate", action="store_true")
    ap.add_argument("--no-rc", action="store_true")
    ap.add_argument("--event-log", default=None)
    ap.add_argument("--preflight-fail", default=None, metavar="TEXT", help="refuse arming with this text")
    ap.add_argument("--signing-key", default=None, metavar="HEX", help="32-byte MAVLink 2 key, hex")
    ap.add_argument("--clock-skew", type=float, default=1.0, help="autopilot clock rate vs wall time")
    ap.add_argument("--yaw-offset-deg", type=float, default=0.0, help="EKF heading error")
    ap.add_argument("--sitl-profile", action="store_true", help="behave like a stock PX4 v1.15 SITL")
    ap.add_argument("--yaw-offset-local-frame", action="store_true",
                    help="the yaw offset rotates LOCAL_POSITION_NED too (EKF2 without GNSS)")
    ld = ap.add_mutually_exclusive_group()
    ld.add_argument("--px4-land-detector", dest="land_detector", action="store_true", default=None,
                    help="PX4's land detector timing (default with --sitl-profile)")
    ld.add_argument("--plant-land-detector", dest="land_detector", action="store_false",
                    help="landed = the plant's ground contact for 0.5 s")
    ap.add_argument("--start-switch-channel", type=int, default=DEFAULT_START_SWITCH_CHANNEL)
    ap.add_argument("--start-switch-file", default=None, metavar="FILE", help="on/off: the start switch")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        pilot = [(float(p.split(":", 1)[0]), p.split(":", 1)[1]) for p in args.pilot]
        return run_mavlink_vehicle(
            args.mavlink,
            args.flow,
            seed=args.seed,
            vehicle=args.vehicle,
            sensors=args.sensors,
            params=_parse_params(args.param),
            duration_s=args.duration,
            pilot_script=pilot,
            position_estimate=args.position_estimate,
            rc=not args.no_rc,
            event_log=args.event_log,
            preflight_failure=args.preflight_fail,
            signing_key=bytes.fromhex(args.signing_key) if args.signing_key else None,
            clock_skew=args.clock_skew,
            yaw_offset_rad=math.radians(args.yaw_offset_deg),
            sitl_profile=args.sitl_profile,
            start_switch_channel=args.start_switch_channel,
            start_switch_file=args.start_switch_file,
            land_detector=args.land_detector,
            yaw_offset_local_frame=args.yaw_offset_local_frame,
        )
    except (ConfigError, ValueError, IndexError) as exc:
        sys.stderr.write(f"sim-vehicle: error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
