"""Failsafe actions and the declarative failsafe rule table.

Each :class:`Rule` is one row: a condition over the supervisor inputs, the action it asks for,
how long the condition must hold before the rule triggers (``set_s``), how long it must be
absent before the rule clears (``clear_s``) or whether it latches until the vehicle is disarmed
(``clear_on``), and an optional escalation (``escalate_to`` after ``escalate_after_s`` active).
This is the PX4 ``CHECK_FAILSAFE`` + ``ActionOptions`` shape with PX4 ``Hysteresis`` timing:
time is passed in as ``now_s``, nothing here reads a clock.

Timing values may be given as numbers or as a function of :class:`SupervisorParams` (see
:func:`param`), so the default table stays a table while its numbers come from the
validated parameters. :meth:`Rule.resolve` turns a row into plain floats once, at
``Supervisor`` construction, so the per-tick path does no lookups.

Conditions return ``None`` when the condition is absent and a short human-readable detail when
it is present (the detail only costs a string format on ticks where something is wrong). They
are written so that non-finite numbers count as *present* (``not (age <= limit)``): a NaN age
is a stale sensor, never a healthy one. The attitude rule is the exception: a NaN attitude is an
estimator fault (caught by ``estimator_unhealthy``), not a flip, so it must not kill the motors.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum
from operator import attrgetter
from typing import TYPE_CHECKING, Any

from flightstack.core.errors import ConfigError
from flightstack.safety.modes import AUTONOMOUS_MODES, Mode

if TYPE_CHECKING:
    from flightstack.safety.supervisor import SupervisorInputs, SupervisorParams


class Action(IntEnum):
    """What a failsafe asks for, ordered by severity: the most severe active rule wins.

    The order follows what the stack can still do for the vehicle: WARN changes nothing; HOLD
    stops the mission in place; LAND brings the vehicle down on the stack's own estimate;
    BLIND_DESCENT brings it down without any position estimate (level attitude, yaw held,
    thrust from the hover-thrust estimate shaped by the accelerometer and, while valid, the
    sonar: :mod:`flightstack.control.blind_descent`), used once the estimate cannot be trusted;
    MANUAL stops all autonomous commands and hands the vehicle to the safety pilot or to the
    vehicle's own failsafe (a stalled loop, a lost link), more severe because the stack gives up
    flying; where nobody else can fly (the in-process simulator without a scripted pilot:
    ``SupervisorParams.manual_fallback`` False) MANUAL becomes BLIND_DESCENT. EMERGENCY disarms
    (kills the motors) and is latched: only the operator's confirmed kill asks for it, because in
    the air the stack never stops the motors on its own.
    """

    NONE = 0
    WARN = 1
    HOLD = 2
    LAND = 3
    BLIND_DESCENT = 4
    MANUAL = 5
    EMERGENCY = 6


class ClearOn(Enum):
    """How an active rule clears."""

    #: when the condition has been absent for ``clear_s``
    CONDITION = "condition"
    #: only when the vehicle is disarmed (the rule latches for the rest of the flight)
    DISARM = "disarm"


#: Link-loss action per backend kind, with why (docs/safety.md, issue 7 and 8):
#: - px4_companion_estimate: the position estimate lives on the companion, so PX4 has no position
#:   and cannot HOLD/LAND on its own; without the link the stack cannot command either. The stack
#:   stops commanding and PX4 runs its offboard-loss action (COM_OBL_RC_ACT, a pilot mode).
#: - px4_vehicle_estimate: PX4 has its own position estimate; its offboard-loss Hold holds it.
#: - asctec: the RC safety pilot flies through the LL's own attitude loop (serial-enable off).
#: - sim: in-process, the "link" is a fault injection; the stack lands on its estimate.
LINK_LOSS_ACTION: dict[str, Action] = {
    "px4_companion_estimate": Action.MANUAL,
    "px4_vehicle_estimate": Action.HOLD,
    "asctec": Action.MANUAL,
    "sim": Action.LAND,
}

#: What ``Supervisor.on_crash`` does in the air, per backend kind (see docs/safety.md). After a
#: task crash the mission cannot go on: real vehicles are handed to the pilot / the vehicle's own
#: failsafe (MANUAL); the in-process simulator hands over to its scripted pilot, or, with none
#: (``manual_fallback`` False), the runtime's safe path flies a blind descent. Never a disarm in
#: the air.
CRASH_ACTION: dict[str, Action] = {
    "px4_companion_estimate": Action.MANUAL,
    "px4_vehicle_estimate": Action.MANUAL,
    "asctec": Action.MANUAL,
    "sim": Action.MANUAL,
}

#: estimator health reasons that leave the height unknown: the estimate is then not trusted for
#: position control (a frozen z flown by HOLD/LAND was a fly-away), unlike a flow-only loss,
#: where the height stays measured and x/y dead-reckon for the short HOLD -> LAND that follows
HEIGHT_REASONS: frozenset[str] = frozenset(
    {"no_height", "range_lost", "dead_zone_timeout", "imu_stale", "no_imu"}
)

BACKEND_KINDS: frozenset[str] = frozenset(LINK_LOSS_ACTION)

Condition = Callable[["SupervisorInputs", "SupervisorParams"], "str | None"]
FromParams = Callable[["SupervisorParams"], Any]


def param(name: str) -> FromParams:
    """A rule field taken from the named :class:`SupervisorParams` field at resolve time."""
    return attrgetter(name)


#: Modes in which the vehicle may be airborne under the stack or the pilot.
FLYING_MODES: frozenset[Mode] = AUTONOMOUS_MODES | {Mode.MANUAL}
#: Modes in which rules are watched at all (on the ground armed, a failsafe disarms).
WATCHED_MODES: frozenset[Mode] = FLYING_MODES | {Mode.ARMED}


@dataclass(frozen=True, slots=True, kw_only=True)
class Rule:
    """One failsafe row.

    Parameters
    ----------
    name : str
        Log name, written as ``("failsafe", name)`` and ``("failsafe_cleared", name)``.
    text : str
        Human description for docs and the live status.
    cond : Condition
        ``cond(inputs, params) -> str | None``: None when absent, else a short detail.
    action : Action or callable of params
        Action while active (before any escalation).
    set_s : float or callable of params
        Condition must hold this long [s] before the rule triggers (0: on the first tick).
    clear_s : float or callable of params
        Condition must be absent this long [s] before an unlatched rule clears.
    clear_on : ClearOn
        CONDITION (clears by hysteresis) or DISARM (latched for the flight).
    escalate_to : Action, None or callable of params
        Action after the rule has been active ``escalate_after_s`` [s]; the escalated state
        latches (a failsafe landing, once begun for a persistent fault, is finished).
    modes : frozenset[Mode]
        Modes in which the condition is evaluated; elsewhere it counts as absent.
    """

    name: str
    text: str
    cond: Condition
    action: Action | FromParams
    set_s: float | FromParams = 0.0
    clear_s: float | FromParams = 0.0
    clear_on: ClearOn = ClearOn.CONDITION
    escalate_to: Action | None | FromParams = None
    escalate_after_s: float | FromParams = 0.0
    modes: frozenset[Mode] = WATCHED_MODES

    def resolve(self, p: SupervisorParams) -> ResolvedRule:
        """Evaluate every params-dependent field once; raises ConfigError on a bad row."""

        def get(v: Any) -> Any:
            return v(p) if callable(v) and not isinstance(v, Action) else v

        action = Action(get(self.action))
        esc = get(self.escalate_to)
        esc_action = None if esc is None else Action(esc)
        set_s = float(get(self.set_s))
        clear_s = float(get(self.clear_s))
        esc_s = float(get(self.escalate_after_s))
        for field, v in (("set_s", set_s), ("clear_s", clear_s), ("escalate_after_s", esc_s)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"rule {self.name}: {field} must be finite and >= 0, got {v}")
        if esc_action is not None and esc_action <= action:
            raise ConfigError(f"rule {self.name}: escalate_to must be more severe than {action.name}")
        return ResolvedRule(
            name=self.name,
            text=self.text,
            cond=self.cond,
            action=action,
            set_s=set_s,
            clear_s=clear_s,
            latched=self.clear_on is ClearOn.DISARM,
            escalate_to=esc_action,
            escalate_after_s=esc_s,
            modes=self.modes,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class ResolvedRule:
    """A :class:`Rule` with every value a plain number (what the supervisor's tick uses)."""

    name: str
    text: str
    cond: Condition
    action: Action
    set_s: float
    clear_s: float
    latched: bool
    escalate_to: Action | None
    escalate_after_s: float
    modes: frozenset[Mode]


# ----------------------------------------------------------------------------- conditions


def estimator_unhealthy(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """Flow or sonar lost, flow quality low, or the estimate itself unhealthy, stale or non-finite.

    Applies in the air only: on the ground the sonar reads below its minimum and the flow camera
    is out of focus, which is expected (the estimator bridges the dead zone). Sensor ages are
    ages of the last sample of any value, so a below-minimum sonar reading is a live sensor.
    """
    if i.on_ground:
        return None
    est = i.estimate
    if est is None:
        return "no estimate"
    if not est.healthy:
        return f"estimate unhealthy: {est.reason}" if est.reason else "estimate unhealthy"
    if getattr(est, "integrity", ""):
        return f"estimate failed integrity: {est.integrity}"
    if not (i.now_s - est.timestamp_s <= p.estimate_timeout_s):
        return f"estimate stale ({i.now_s - est.timestamp_s:.3f} s)"
    if not (i.flow_age_s <= p.flow_timeout_s):
        return f"flow lost ({i.flow_age_s:.3f} s)"
    if not (i.range_age_s <= p.range_timeout_s):
        return f"sonar lost ({i.range_age_s:.3f} s)"
    if not (-est.z_m < p.flow_check_min_alt_m) and not (i.flow_quality >= p.min_flow_quality):
        return f"flow quality {i.flow_quality:g} < {p.min_flow_quality:g}"
    s = est.x_m + est.y_m + est.z_m + est.vx_m_s + est.vy_m_s + est.vz_m_s
    s += est.roll_rad + est.pitch_rad + est.yaw_rad
    if not math.isfinite(s):
        return "estimate not finite"
    return None


def estimate_untrusted(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """In the air, the estimate cannot be trusted for position control: it failed an integrity
    monitor (``StateEstimate.integrity``), its height is unknown (:data:`HEIGHT_REASONS`, or the
    sonar is stuck), or it is not finite. Latched for the flight: the stack never flies on it again."""
    if i.on_ground:
        return None
    est = i.estimate
    if est is None:
        return "no estimate"
    if i.sonar_stuck:
        return "height unknown: the sonar repeats one reading (stuck)"
    integrity = getattr(est, "integrity", "")
    if integrity:
        return f"integrity: {integrity}" + (f" ({est.reason})" if est.reason else "")
    if not est.healthy and est.reason in HEIGHT_REASONS:
        return f"height unknown: {est.reason}"
    s = est.x_m + est.y_m + est.z_m + est.vx_m_s + est.vy_m_s + est.vz_m_s
    if not math.isfinite(s):
        return "estimate not finite"
    return None


def speed_exceeded(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """The estimated speed is beyond what the mission flies plus a margin (``max_speed_m_s``,
    ``max_vz_m_s``): either the vehicle is being blown away or the estimate diverged; in both
    cases flying back on the estimate is not safe."""
    if i.on_ground:
        return None
    est = i.estimate
    if est is None:
        return None
    h = math.hypot(est.vx_m_s, est.vy_m_s)
    if not (h <= p.max_speed_m_s):
        return f"estimated speed {h:.2f} m/s > {p.max_speed_m_s:.2f}"
    if not (abs(est.vz_m_s) <= p.max_vz_m_s):
        return f"estimated vertical speed {est.vz_m_s:.2f} m/s beyond {p.max_vz_m_s:.2f}"
    return None


def imu_stale(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """No IMU sample for ``imu_timeout_s``: attitude and the inner loop's feedback are gone."""
    if not (i.imu_age_s <= p.imu_timeout_s):
        return f"imu stale ({i.imu_age_s:.3f} s)"
    return None


def link_lost(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """No link status, link reported down, or the last heartbeat older than ``link_timeout_s``."""
    link = i.link
    if link is None:
        return "no link status"
    if not link.connected:
        return f"link down: {link.detail}" if link.detail else "link down"
    if not (i.now_s - link.timestamp_s <= p.link_timeout_s):
        return f"heartbeat lost ({i.now_s - link.timestamp_s:.3f} s)"
    return None


def loop_stalled(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """The attitude or the position loop has not ticked within its limit (overrun or stall).

    ``attitude_loop_age_s`` is None where the stack does not run the attitude loop (the
    vehicle's own attitude loop is the inner loop: PX4, AscTec).
    """
    if not (i.position_loop_age_s <= p.position_loop_timeout_s):
        return f"position loop stalled ({i.position_loop_age_s:.3f} s)"
    age = i.attitude_loop_age_s
    if age is not None and not (age <= p.attitude_loop_timeout_s):
        return f"attitude loop stalled ({age:.3f} s)"
    return None


def outside_fence(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """The estimated position is outside the geofence box (NED; altitude = -z)."""
    est = i.estimate
    if est is None or i.on_ground:
        return None
    x, y, alt = est.x_m, est.y_m, -est.z_m
    # written as "not inside" so a NaN position counts as outside
    if not (p.fence_x_min_m <= x <= p.fence_x_max_m and p.fence_y_min_m <= y <= p.fence_y_max_m):
        return f"outside fence at x={x:.2f} y={y:.2f} m"
    if not (alt <= p.fence_alt_max_m):
        return f"above fence at {alt:.2f} m"
    return None


def attitude_exceeded(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """Roll or pitch beyond ``max_tilt_rad``: the vehicle is lost (flipping)."""
    est = i.estimate
    if est is None:
        return None
    # NaN compares False here on purpose (see the module docstring)
    if abs(est.roll_rad) > p.max_tilt_rad or abs(est.pitch_rad) > p.max_tilt_rad:
        return f"tilt roll={math.degrees(est.roll_rad):.0f} pitch={math.degrees(est.pitch_rad):.0f} deg"
    return None


def battery_low(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """Battery voltage below ``battery_low_v`` (None: the backend reports no battery)."""
    v = i.battery_v
    if v is None:
        return None
    if not (v >= p.battery_low_v):
        return f"battery {v:.2f} V < {p.battery_low_v:.2f} V"
    return None


def rc_lost(i: SupervisorInputs, p: SupervisorParams) -> str | None:
    """The pilot's RC link is lost or stale (None: the backend has no pilot input)."""
    rc = i.rc
    if rc is None:
        return None
    if not rc.present:
        return "rc lost"
    if not (i.now_s - rc.timestamp_s <= p.rc_timeout_s):
        return f"rc stale ({i.now_s - rc.timestamp_s:.3f} s)"
    return None


def _link_loss_action(p: SupervisorParams) -> Action:
    return LINK_LOSS_ACTION[p.backend_kind]


#: The default failsafe table. Severity order decides between simultaneously active rows.
DEFAULT_RULES: tuple[Rule, ...] = (
    Rule(
        name="estimator_unhealthy",
        text="flow quality low, flow or sonar lost, or estimate unhealthy: hold, land if it persists",
        cond=estimator_unhealthy,
        action=Action.HOLD,
        set_s=param("estimator_set_s"),
        clear_s=param("estimator_clear_s"),
        escalate_to=Action.LAND,
        escalate_after_s=param("estimator_land_after_s"),
        # in MANUAL the pilot flies; the gate checks the estimate before autonomy resumes
        modes=AUTONOMOUS_MODES | {Mode.ARMED},
    ),
    Rule(
        name="estimate_untrusted",
        text="estimate failed integrity, height unknown or not finite: blind descent (latched)",
        cond=estimate_untrusted,
        action=Action.BLIND_DESCENT,
        set_s=param("untrusted_set_s"),
        clear_on=ClearOn.DISARM,
        modes=AUTONOMOUS_MODES,
    ),
    Rule(
        name="speed_exceeded",
        text="estimated speed beyond the mission's limit plus a margin: blind descent (latched)",
        cond=speed_exceeded,
        action=Action.BLIND_DESCENT,
        set_s=param("speed_set_s"),
        clear_on=ClearOn.DISARM,
        modes=AUTONOMOUS_MODES,
    ),
    Rule(
        name="imu_stale",
        text="no IMU samples: leave autonomy",
        cond=imu_stale,
        action=Action.MANUAL,
        set_s=0.0,
        clear_s=param("imu_clear_s"),
    ),
    Rule(
        name="link_lost",
        text="link or heartbeat lost: per backend (docs/safety.md)",
        cond=link_lost,
        action=_link_loss_action,
        set_s=0.0,
        clear_s=param("link_clear_s"),
    ),
    Rule(
        name="loop_stalled",
        text="attitude or position loop overrun or stalled: leave autonomy",
        cond=loop_stalled,
        action=Action.MANUAL,
        set_s=0.0,
        clear_s=param("loop_clear_s"),
    ),
    Rule(
        name="geofence_breach",
        text="outside the geofence: blind descent (default; hold or land configurable)",
        cond=outside_fence,
        action=param("fence_action"),
        set_s=param("fence_set_s"),
        clear_s=param("fence_clear_s"),
        escalate_to=lambda p: Action.LAND if p.fence_action == Action.HOLD else None,
        escalate_after_s=param("fence_land_after_s"),
        # in MANUAL the pilot may fly back in; the gate checks the fence
        modes=AUTONOMOUS_MODES,
    ),
    Rule(
        name="attitude_exceeded",
        text="roll or pitch beyond limits: blind descent (level attitude; never a kill in the air)",
        cond=attitude_exceeded,
        action=Action.BLIND_DESCENT,
        set_s=param("tilt_set_s"),
        clear_on=ClearOn.DISARM,
        modes=AUTONOMOUS_MODES,
    ),
    Rule(
        name="battery_low",
        text="battery below threshold: land (latched: the voltage recovers as load drops)",
        cond=battery_low,
        action=Action.LAND,
        set_s=param("battery_set_s"),
        clear_on=ClearOn.DISARM,
    ),
    Rule(
        name="rc_lost",
        text="safety pilot's RC lost: configurable (default warn)",
        cond=rc_lost,
        action=param("rc_loss_action"),
        set_s=0.0,
        clear_s=param("rc_clear_s"),
    ),
)
