"""The simulated PX4 vehicle's commander: arming, pre-arm checks, land detection and failsafes (pure).

PX4 v1.15 commander behaviour as docs/px4.md describes it (PX4's ``Commander.cpp``,
``UserModeIntention``, ``MulticopterLandDetector.cpp`` and what a real v1.15 SITL did): every
method takes the time ``t_s``; nothing here reads a clock or does I/O. The real-time shell is
:class:`sim_backend.mavlink_vehicle.MavlinkVehicle`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from drivers.px4_params import (
    COM_RC_OVERRIDE_OFFBOARD_BIT,
    COM_RCL_EXCEPT_OFFBOARD_BIT,
    PX4_PARAMS,
    Px4Mode,
    validate_param,
)
from drivers.px4_watchdog import mavlink2

OFFBOARD_SETTLE_S = 0.05  # stream age before OFFBOARD is accepted: a few of PX4's 10 ms commander cycles
LAND_DETECT_S = 0.5  # on the ground this long = landed (PX4's land detector takes ~0.3-1 s)

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink2.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED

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
        # arming when it was selected, OFFBOARD included (docs/px4.md#quirk-1-back-in-offboard-after-landing).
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


# PX4 v1.15 MulticopterLandDetector (defaults): MPC_THR_MIN, MPC_MANTHR_MIN, LNDMC_Z_VEL_MAX,
# LNDMC_ROT_MAX, LNDMC_TRIG_TIME (each of its three stages holds for a third of it)
MPC_THR_MIN = 0.08
MPC_MANTHR_MIN = 0.08
LNDMC_Z_VEL_MAX_M_S = 0.25
LNDMC_ROT_MAX_RAD_S = math.radians(20.0)
LNDMC_TRIG_TIME_S = 1.0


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

