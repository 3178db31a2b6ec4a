"""The safety supervisor: flight-mode state machine, failsafe rules, pilot override and the
re-engagement gate, in pure code (time is passed in; no clock, no I/O, no logging).

The runtime calls :meth:`Supervisor.update` every position-loop tick (and from a watchdog that does
not depend on the control loops, so that a stalled loop is still seen), :meth:`Supervisor.handle`
for runtime, mission and operator events, :meth:`Supervisor.prearm_check` before arming and
:meth:`Supervisor.on_crash` when a task dies. Every call returns a :class:`Decision`: the mode to
fly, whether the stack may send autonomous commands, and the new rows for the log's events file.

One tick, in order:

1. vehicle armed state (the vehicle disarming itself ends the flight: DISARMED);
2. pilot override from the RC switch (``rc.override``), from the vehicle leaving the mode that
   flies our commands (``link.autonomy_accepted`` False: PX4 left OFFBOARD, AscTec serial
   control off), or a vehicle emergency: MANUAL at once;
3. the failsafe rules (:mod:`flightstack.safety.rules`) with hysteresis on ``now_s``; the most
   severe active action wins and is applied through the transition table;
4. resuming from HOLD when its cause is gone;
5. in MANUAL, the re-engagement gate: the pilot cycled the switch back and centred the sticks,
   the estimate is healthy, the vehicle is inside the fence and within attitude and speed limits,
   no failsafe that forbids autonomy is active, all of it held for ``gate_dwell_s``; then HOLD.

Rules and transitions are documented in docs/safety.md. The state is a handful of mutable fields
owned by this object (one caller, the runtime); the outputs are frozen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from flightstack.core.errors import ConfigError
from flightstack.core.types import LinkStatus, RcSample, StateEstimate
from flightstack.safety.modes import (
    ARMED_MODES,
    AUTONOMOUS_MODES,
    INTERNAL_EVENTS,
    TRANSITIONS,
    Event,
    Mode,
)
from flightstack.safety.rules import (
    BACKEND_KINDS,
    CRASH_ACTION,
    DEFAULT_RULES,
    Action,
    ResolvedRule,
    Rule,
    estimator_unhealthy,
    outside_fence,
)

# ----------------------------------------------------------------------------- parameters


@dataclass(frozen=True, slots=True, kw_only=True)
class SupervisorParams:
    """Supervisor limits and timings. SI units; angles in radians (``_deg`` only in YAML).

    Defaults are chosen for the paper's indoor Hummingbird set-up; every one can be set per
    mission. Freshness limits are ages of the last sample of any value (a sonar reading below its
    minimum range on the ground is a live sensor).
    """

    #: which link-loss / crash mapping applies: px4_companion_estimate, px4_vehicle_estimate,
    #: asctec, sim (rules.LINK_LOSS_ACTION)
    backend_kind: str = "sim"

    # --- freshness
    estimate_timeout_s: float = 0.2
    #: PX4FLOW streams at 10 Hz over MAVLink by default (docs/protocols.md#px4flow-mavlink): 5 samples missed
    flow_timeout_s: float = 0.5
    range_timeout_s: float = 0.5
    imu_timeout_s: float = 0.1
    #: PX4's COM_RC_LOSS_T default (docs/px4.md#px4-v115-offboard-behaviour)
    rc_timeout_s: float = 0.5
    #: MAVLink heartbeats come at 1 Hz: two missed heartbeats plus jitter
    link_timeout_s: float = 2.5

    # --- estimator rule
    #: PX4FLOW quality is 0 or 112..255; >100 is the suggested floor (docs/protocols.md#px4flow-quality)
    min_flow_quality: float = 100.0
    #: below the sonar minimum range flow is out of focus and the estimator bridges the dead zone
    flow_check_min_alt_m: float = 0.3
    estimator_set_s: float = 0.5
    estimator_land_after_s: float = 1.5
    estimator_clear_s: float = 1.0
    imu_clear_s: float = 0.5
    link_clear_s: float = 2.0

    # --- control loops (25 ticks of a 500 Hz attitude loop, 10 ticks of a 100 Hz position loop)
    attitude_loop_timeout_s: float = 0.05
    position_loop_timeout_s: float = 0.1
    loop_clear_s: float = 1.0

    # --- geofence: a box in the NED world frame; altitude = -z_m
    fence_x_min_m: float = -10.0
    fence_x_max_m: float = 10.0
    fence_y_min_m: float = -10.0
    fence_y_max_m: float = 10.0
    fence_alt_max_m: float = 5.0
    #: BLIND_DESCENT (default: a breach measured on the estimate may be the estimate's fault, so
    #: flying back on it is not trusted), HOLD (then LAND after fence_land_after_s) or LAND
    fence_action: Action = Action.BLIND_DESCENT
    fence_set_s: float = 0.2
    fence_clear_s: float = 1.0
    fence_land_after_s: float = 10.0

    # --- trust in the estimate (rules estimate_untrusted, speed_exceeded: blind descent, latched)
    #: short: the estimator already waited for its own timeouts before saying so
    untrusted_set_s: float = 0.1
    #: estimated horizontal / vertical speed limits [m/s]: the mission's fastest segment plus a
    #: margin (runtime/build.py sets them from the mission)
    max_speed_m_s: float = 4.0
    max_vz_m_s: float = 2.0
    speed_set_s: float = 0.3
    #: someone else can fly when the stack hands over (MANUAL): the safety pilot or the
    #: vehicle's own failsafe. False only for the in-process simulator with no scripted pilot,
    #: where MANUAL becomes BLIND_DESCENT.
    manual_fallback: bool = True

    # --- attitude: 60 deg is past anything a position loop commands (the AscTec LL limit is 52 deg)
    max_tilt_rad: float = 1.0471975511965976
    tilt_set_s: float = 0.2

    # --- battery: 3S LiPo, 3.5 V/cell under load is the low mark, 3.7 V/cell at rest to arm
    battery_low_v: float = 10.5
    battery_set_s: float = 2.0
    prearm_battery_min_v: float = 11.1

    # --- pilot RC loss (PX4 and AscTec act on RC loss themselves; the stack warns by default)
    rc_loss_action: Action = Action.WARN
    rc_clear_s: float = 1.0

    # --- override and re-engagement gate
    #: a vehicle that does not accept autonomy (PX4 OFFBOARD, AscTec serial control) this long
    #: after the stack starts commanding is treated as an override
    engage_timeout_s: float = 2.0
    gate_dwell_s: float = 1.0
    gate_stick_centre_norm: float = 0.1
    gate_max_tilt_rad: float = 0.3490658503988659
    gate_max_speed_m_s: float = 1.0
    gate_max_vz_m_s: float = 0.5
    #: HOLD after the gate opens lasts this long before the mission resumes
    resume_hold_s: float = 1.0

    # --- arming, kill
    arm_confirm_timeout_s: float = 3.0
    #: ARM is accepted only this soon after a passed prearm_check
    prearm_valid_s: float = 1.0
    kill_confirm_window_s: float = 3.0

    # --- pre-arm
    #: 0: not checked on the ground (a PX4FLOW focused at infinity is out of focus on the ground)
    prearm_min_flow_quality: float = 0.0
    prearm_max_tilt_rad: float = 0.3490658503988659
    prearm_max_pos_std_m: float = 0.2
    prearm_max_vel_std_m_s: float = 0.2

    def __post_init__(self) -> None:
        if self.backend_kind not in BACKEND_KINDS:
            raise ConfigError(
                f"must be one of {sorted(BACKEND_KINDS)}, got {self.backend_kind!r}",
                where="SupervisorParams.backend_kind",
            )
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("backend_kind", "fence_action", "rc_loss_action", "manual_fallback"):
                continue
            where = f"SupervisorParams.{f.name}"
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"must be a finite number, got {v!r}", where=where)
            if f.name.startswith("fence_") and f.name.endswith("_m"):
                continue
            if v < 0.0:
                raise ConfigError(f"must be >= 0, got {v}", where=where)
        positive = (
            "estimate_timeout_s flow_timeout_s range_timeout_s imu_timeout_s rc_timeout_s "
            "link_timeout_s attitude_loop_timeout_s position_loop_timeout_s max_tilt_rad "
            "gate_max_tilt_rad gate_stick_centre_norm gate_max_speed_m_s gate_max_vz_m_s "
            "kill_confirm_window_s arm_confirm_timeout_s prearm_valid_s prearm_max_tilt_rad "
            "battery_low_v fence_alt_max_m engage_timeout_s max_speed_m_s max_vz_m_s"
        ).split()
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ConfigError("must be > 0", where=f"SupervisorParams.{name}")
        if not (self.fence_x_min_m < self.fence_x_max_m and self.fence_y_min_m < self.fence_y_max_m):
            raise ConfigError("fence min must be below max", where="SupervisorParams.fence_x/y_min_m")
        if self.fence_action not in (Action.HOLD, Action.LAND, Action.BLIND_DESCENT):
            raise ConfigError("must be HOLD, LAND or BLIND_DESCENT", where="SupervisorParams.fence_action")
        if not isinstance(self.manual_fallback, bool):
            raise ConfigError("must be true or false", where="SupervisorParams.manual_fallback")
        if self.rc_loss_action not in (Action.NONE, Action.WARN, Action.HOLD, Action.LAND, Action.MANUAL):
            raise ConfigError(
                "must be NONE, WARN, HOLD, LAND or MANUAL", where="SupervisorParams.rc_loss_action"
            )
        for name in ("max_tilt_rad", "gate_max_tilt_rad", "prearm_max_tilt_rad"):
            if not getattr(self, name) < math.pi / 2:
                raise ConfigError("must be below pi/2", where=f"SupervisorParams.{name}")
        if self.gate_max_tilt_rad > self.max_tilt_rad:
            raise ConfigError("must not exceed max_tilt_rad", where="SupervisorParams.gate_max_tilt_rad")
        if self.gate_stick_centre_norm >= 1.0:
            raise ConfigError("must be below 1", where="SupervisorParams.gate_stick_centre_norm")
        if self.prearm_battery_min_v < self.battery_low_v:
            raise ConfigError("must be >= battery_low_v", where="SupervisorParams.prearm_battery_min_v")
        for name in ("min_flow_quality", "prearm_min_flow_quality"):
            if getattr(self, name) > 255:
                raise ConfigError("must be <= 255 (PX4FLOW quality)", where=f"SupervisorParams.{name}")


# ----------------------------------------------------------------------------- inputs / outputs


@dataclass(frozen=True, slots=True, kw_only=True)
class SupervisorInputs:
    """Everything one supervisor tick looks at, sampled by the runtime at ``now_s``.

    Parameters
    ----------
    now_s : float
        Flight-clock time of this tick [s].
    estimate : StateEstimate or None
        The estimate the controllers fly on (NED, FRD); None before the estimator produced one.
    flow_age_s, range_age_s, imu_age_s : float
        Age [s] of the last PX4FLOW, sonar and IMU sample of any value (``now_s - timestamp_s``).
    flow_quality : float
        Last PX4FLOW quality, 0..255.
    link : LinkStatus or None
        Latest link status; ``timestamp_s`` is the last heartbeat.
    rc : RcSample or None
        Latest pilot input; None when the backend has no pilot input.
    battery_v : float or None
        Battery voltage [V]; None when the backend reports none.
    attitude_loop_age_s : float or None
        Time since the attitude loop last completed a tick [s]; None where the vehicle's own
        attitude loop is the inner loop (PX4, AscTec).
    position_loop_age_s : float
        Time since the position loop last completed a tick [s].
    armed : bool
        The vehicle reports itself armed.
    on_ground : bool
        The runtime's landed state (on the ground, not flying).
    sonar_stuck : bool
        The sonar repeats one reading exactly in the air (the runtime's check).
    """

    now_s: float
    estimate: StateEstimate | None
    flow_age_s: float
    range_age_s: float
    imu_age_s: float
    flow_quality: float
    link: LinkStatus | None
    rc: RcSample | None
    battery_v: float | None
    attitude_loop_age_s: float | None
    position_loop_age_s: float
    armed: bool
    on_ground: bool
    #: the runtime found the sonar repeating one reading exactly in the air (a stuck sonar: the
    #: height the estimator flies on is frozen)
    sonar_stuck: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class Decision:
    """What the supervisor decided.

    ``autonomous`` is True only when the stack may send autonomous commands: TAKEOFF, MISSION,
    HOLD or LAND with no pilot override. ``blind`` is True in a blind descent (mode LAND flown
    without the position estimate; latched until disarmed). ``events`` are the new
    ``(event, detail)`` rows for the log's events file since the previous call. ``failsafes``
    names the active rules; ``gate`` is the re-engagement gate's state in MANUAL ("" otherwise).
    """

    mode: Mode
    action: Action
    reason: str
    autonomous: bool
    events: tuple[tuple[str, str], ...] = ()
    override: bool = False
    failsafes: tuple[str, ...] = ()
    gate: str = ""
    blind: bool = False


_FAILSAFE_EVENT: dict[Action, Event] = {
    Action.HOLD: Event.FAILSAFE_HOLD,
    Action.LAND: Event.FAILSAFE_LAND,
    Action.BLIND_DESCENT: Event.FAILSAFE_BLIND,
    Action.MANUAL: Event.FAILSAFE_MANUAL,
    Action.EMERGENCY: Event.FAILSAFE_EMERGENCY,
}

#: Modes in which an action is already in force, so it is not re-applied. In MANUAL the pilot
#: flies; HOLD/LAND are applied when the gate hands control back (the mode then changes).
_IN_FORCE: dict[Action, frozenset[Mode]] = {
    Action.HOLD: frozenset({Mode.HOLD, Mode.LAND, Mode.MANUAL, Mode.DISARMED, Mode.EMERGENCY}),
    Action.LAND: frozenset({Mode.LAND, Mode.MANUAL, Mode.DISARMED, Mode.EMERGENCY}),
    # LAND satisfies it only once the descent is blind; MANUAL only with a manual fallback
    # (Supervisor._blind_in_force)
    Action.BLIND_DESCENT: frozenset({Mode.DISARMED, Mode.EMERGENCY}),
    Action.MANUAL: frozenset({Mode.MANUAL, Mode.DISARMED, Mode.EMERGENCY}),
    Action.EMERGENCY: frozenset({Mode.DISARMED, Mode.EMERGENCY}),
}

#: Caller mistakes the supervisor survives (a wrong type in an input): counted, fail closed.
_BAD_INPUT = (TypeError, ValueError, AttributeError, ArithmeticError, KeyError, IndexError)


class _RuleState:
    """Hysteresis state of one rule (mutable, owned by one Supervisor)."""

    __slots__ = ("true_since", "false_since", "active", "active_since", "escalated", "detail")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.true_since: float | None = None
        self.false_since: float | None = None
        self.active = False
        self.active_since = 0.0
        self.escalated = False
        self.detail = ""


# ----------------------------------------------------------------------------- supervisor


class Supervisor:
    """Pure safety supervisor (see the module docstring and docs/safety.md).

    Parameters
    ----------
    params : SupervisorParams
        Validated limits and timings.
    rules : tuple[Rule, ...]
        The failsafe table; :data:`flightstack.safety.rules.DEFAULT_RULES` by default.
    """

    def __init__(self, params: SupervisorParams, rules: tuple[Rule, ...] = DEFAULT_RULES) -> None:
        self._p = params
        self._rules: tuple[ResolvedRule, ...] = tuple(r.resolve(params) for r in rules)
        names = [r.name for r in self._rules]
        if len(set(names)) != len(names):
            raise ConfigError(f"duplicate rule names in {names}")
        self._rstate = tuple(_RuleState() for _ in self._rules)
        self._pairs = tuple(zip(self._rules, self._rstate, strict=True))
        #: transitions refused since construction, and the last one (now_s, mode, event, why)
        self.refusal_count = 0
        self.last_refusal: tuple[float, Mode, Event, str] | None = None
        #: update/handle calls whose input raised (wrong types); each fails closed
        self.input_errors = 0
        self._now = -math.inf
        self._mode = Mode.DISARMED
        self._mode_since = -math.inf
        self._reason = "initial"
        self._events: list[tuple[str, str]] = []
        self._last_inputs: SupervisorInputs | None = None
        self._bad_streak = False
        # failsafes
        self._action = Action.NONE
        self._winner: tuple[str, str] = ("", "")
        self._fs_names: tuple[str, ...] = ()
        self._forced = Action.NONE
        self._forced_why: tuple[str, str] = ("", "")
        self._crashed = False
        self._blind = False
        # pilot / vehicle override
        self._override = False
        self._rc_ov_prev = False
        self._accept_ref_s = -math.inf
        self._accept_seen = False
        # manual / gate
        self._seen_ov = False
        self._released = False
        self._gate_since: float | None = None
        self._gate_key = ""
        self._gate_status = ""
        # hold / mission
        self._hold_cause = ""
        self._mission_done = False
        self._land_latched = False
        # arming / kill
        self._prearm_ok_s: float | None = None
        self._armed_seen = False
        self._armed_entry_s = -math.inf
        self._kill_req_s: float | None = None
        self._cached: Decision | None = None

    # ------------------------------------------------------------------ public API

    @property
    def mode(self) -> Mode:
        """Current mode."""
        return self._mode

    @property
    def params(self) -> SupervisorParams:
        """The parameters in force."""
        return self._p

    def update(self, inputs: SupervisorInputs) -> Decision:
        """Run one supervisor tick on ``inputs`` (sampled at ``inputs.now_s``).

        Never raises: an input the supervisor cannot read (a wrong type) is counted in
        ``input_errors`` and fails closed (autonomy is left, on the ground the vehicle disarms).
        """
        self._events = []
        try:
            return self._update(inputs)
        except _BAD_INPUT as exc:
            return self._bad_input(exc)

    def handle(self, now_s: float, event: Event, detail: str = "") -> Decision:
        """Apply a runtime, mission or operator event at ``now_s`` [s].

        Internal events (gate, failsafes, resume) are refused here. Guards: ARM needs a passed
        :meth:`prearm_check` within ``prearm_valid_s``; TAKEOFF_START needs the vehicle to report
        armed and no override; DISARM needs the vehicle on the ground (in the air, kill is the
        operator's way); OPERATOR_KILL_CONFIRM needs OPERATOR_KILL within
        ``kill_confirm_window_s``.
        """
        self._events = []
        try:
            return self._handle(now_s, event, str(detail))
        except _BAD_INPUT as exc:
            # an unreadable event call is refused, not acted on
            self.input_errors += 1
            name = event.value if isinstance(event, Event) else repr(event)
            self._refuse_raw(name, f"unreadable call ({type(exc).__name__})")
            return self._decision()

    def prearm_check(
        self,
        inputs: SupervisorInputs,
        mission_ok: bool,
        mission_inside_fence: bool,
        backend_has_rc: bool,
        uses_companion_estimate: bool = True,
    ) -> list[str]:
        """Names of the failed pre-arm checks (empty: ready to arm). See :meth:`prearm_failures`."""
        return [
            name
            for name, _ in self.prearm_failures(
                inputs, mission_ok, mission_inside_fence, backend_has_rc, uses_companion_estimate
            )
        ]

    def prearm_failures(
        self,
        inputs: SupervisorInputs,
        mission_ok: bool,
        mission_inside_fence: bool,
        backend_has_rc: bool,
        uses_companion_estimate: bool = True,
    ) -> list[tuple[str, str]]:
        """Failed pre-arm checks as ``(name, detail)``; empty means ready to arm.

        ``backend_has_rc`` False skips the pilot checks (``rc: optional``);
        ``uses_companion_estimate`` False (PX4 ``position=vehicle``: the vehicle's own estimate is
        flown) skips the flow and sonar freshness checks, which only the companion estimator needs.
        A pass is remembered: :meth:`handle` accepts ARM only within ``prearm_valid_s`` of it.
        Never raises; unreadable inputs give ``("inputs_valid", ...)``.
        """
        try:
            failed = self._prearm(
                inputs,
                bool(mission_ok),
                bool(mission_inside_fence),
                bool(backend_has_rc),
                bool(uses_companion_estimate),
            )
        except _BAD_INPUT as exc:
            self.input_errors += 1
            failed = [("inputs_valid", f"unreadable supervisor input: {type(exc).__name__}")]
        self._prearm_ok_s = None if failed else self._now
        return failed

    def on_crash(self, now_s: float, detail: str) -> Decision:
        """A runtime task crashed: take the safe path and never resume autonomy.

        The runtime cannot fly after a crash, so no autonomous action (HOLD/LAND) is possible.
        On the ground (ARMED) the vehicle disarms; in the air the action is
        :data:`flightstack.safety.rules.CRASH_ACTION` for the backend: MANUAL (stop commanding,
        the pilot or the vehicle's own failsafe flies), or BLIND_DESCENT where nobody else can fly
        (``manual_fallback`` False: the runtime's safe path flies it). Never a disarm in the air.
        """
        self._events = []
        try:
            self._advance(now_s)
        except _BAD_INPUT:
            self.input_errors += 1
        self._crashed = True
        detail = str(detail)
        self._events.append(("crash", detail))
        reason = f"task crash: {detail}"
        mode = self._mode
        if mode is Mode.ARMED:
            self._fire(Event.FAILSAFE_MANUAL, reason)
        elif mode in AUTONOMOUS_MODES or mode is Mode.MANUAL:
            action = CRASH_ACTION[self._p.backend_kind]
            if action > self._forced:
                self._forced = action
                self._forced_why = ("task_crash", detail)
            action = self._effective_action()
            if not self._in_force(action):
                self._fire(_FAILSAFE_EVENT[action], reason)
        return self._decision()

    def request_blind_descent(self, now_s: float, detail: str) -> Decision:
        """The runtime found the estimate unusable for a reason the rules cannot see (a take-off
        the land detector calls airborne while the sonar never rose): blind descent, latched
        for the flight like every other blind descent. Ignored on the ground and when disarmed."""
        self._events = []
        try:
            self._advance(now_s)
        except _BAD_INPUT:
            self.input_errors += 1
        detail = str(detail)
        if self._mode in AUTONOMOUS_MODES or (self._mode is Mode.MANUAL and not self._p.manual_fallback):
            if Action.BLIND_DESCENT > self._forced:
                self._forced = Action.BLIND_DESCENT
                self._forced_why = ("runtime", detail)
            if not self._in_force(Action.BLIND_DESCENT):
                self._fire(Event.FAILSAFE_BLIND, detail)
            self._events.insert(0, ("failsafe", f"blind_descent_requested: {detail}"))
        return self._decision()

    # ------------------------------------------------------------------ tick

    def _advance(self, now_s: float) -> float:
        if not math.isfinite(now_s):
            raise ValueError("now_s not finite")
        # timers never run backwards: a clock step back freezes them instead
        if now_s > self._now:
            self._now = now_s
        return self._now

    def _update(self, i: SupervisorInputs) -> Decision:
        p = self._p
        now = self._advance(i.now_s)
        self._last_inputs = i

        # 1 vehicle armed state
        if i.armed:
            self._armed_seen = True
        elif self._mode in ARMED_MODES and (
            self._armed_seen or now - self._armed_entry_s >= p.arm_confirm_timeout_s
        ):
            why = "vehicle disarmed" if self._armed_seen else "vehicle did not arm"
            self._fire(Event.VEHICLE_DISARMED, why)

        # 2 pilot override
        rc = i.rc
        rc_ov = rc is not None and bool(rc.present) and bool(rc.override)
        if rc_ov != self._rc_ov_prev:
            self._rc_ov_prev = rc_ov
            if self._mode in ARMED_MODES:
                self._events.append(("pilot", "take_over" if rc_ov else "release"))
        link = i.link
        link_ok = link is not None and bool(link.connected) and now - link.timestamp_s <= p.link_timeout_s
        if not link_ok:
            # a returning link restarts the grace the vehicle has to accept our commands
            self._accept_ref_s = now
            self._accept_seen = False
        elif link is not None and link.autonomy_accepted:
            self._accept_seen = True
        why_ov = ""
        if rc_ov:
            why_ov = "pilot override"
        elif link_ok and link is not None:
            if link.emergency:
                why_ov = f"vehicle emergency {link.detail}".rstrip()
            elif not link.autonomy_accepted and self._mode in AUTONOMOUS_MODES:
                if self._accept_seen:
                    why_ov = f"vehicle left autonomy ({link.vehicle_mode or 'mode unknown'})"
                elif now - self._accept_ref_s >= p.engage_timeout_s:
                    why_ov = f"vehicle did not accept autonomy within {p.engage_timeout_s:g} s"
        self._override = bool(why_ov)
        if why_ov and self._mode in ARMED_MODES and self._mode is not Mode.MANUAL:
            self._fire(Event.PILOT_OVERRIDE, why_ov)

        # 3 failsafe rules
        self._evaluate_rules(i, now)
        action = self._effective_action()
        if action >= Action.HOLD and not self._in_force(action):
            name, detail = self._winner if self._action >= self._forced else self._forced_why
            self._fire(_FAILSAFE_EVENT[action], f"{name}: {detail}")

        # 4 resume from HOLD once its cause is gone
        if self._mode is Mode.HOLD and action < Action.HOLD and not self._override:
            if self._mission_done:
                self._fire(Event.MISSION_DONE, "resume: the mission had finished, landing")
            elif self._land_latched:
                self._fire(Event.OPERATOR_LAND, "resume: operator asked to land")
            elif self._hold_cause == "failsafe":
                self._fire(Event.FAILSAFE_CLEARED, "failsafe cleared, mission resumes")
            elif now - self._mode_since >= p.resume_hold_s:
                self._fire(Event.RESUME, f"re-engaged {p.resume_hold_s:g} s ago, mission resumes")

        # 5 manual: pilot release and the re-engagement gate
        if self._mode is Mode.MANUAL:
            if rc_ov:
                self._seen_ov = True
                self._released = False
            elif self._seen_ov and not self._released and rc is not None and rc.present:
                self._released = True
                self._fire(Event.PILOT_RELEASE, "pilot released")
            self._gate(i, now, action)
        else:
            self._gate_status = ""

        self._bad_streak = False
        return self._decision()

    def _effective_action(self) -> Action:
        action = self._action if self._action >= self._forced else self._forced
        if action is Action.MANUAL and not self._p.manual_fallback:
            # nobody else can fly: the stack brings the vehicle down itself
            return Action.BLIND_DESCENT
        if self._blind and Action.HOLD <= action < Action.BLIND_DESCENT:
            return Action.BLIND_DESCENT  # latched: never back onto the estimate this flight
        return action

    def _in_force(self, action: Action) -> bool:
        mode = self._mode
        if action is Action.BLIND_DESCENT:
            if mode in (Mode.DISARMED, Mode.EMERGENCY):
                return True
            if mode is Mode.LAND and self._blind:
                return True
            return mode is Mode.MANUAL and self._p.manual_fallback
        return mode in _IN_FORCE[action]

    def _evaluate_rules(self, i: SupervisorInputs, now: float) -> None:
        p = self._p
        mode = self._mode
        worst = Action.NONE
        winner: tuple[str, str] = ("", "")
        changed = False
        for r, st in self._pairs:
            c = r.cond(i, p) if mode in r.modes else None
            if c is not None:
                st.false_since = None
                st.detail = c
                if not st.active:
                    if st.true_since is None:
                        st.true_since = now
                    if now - st.true_since >= r.set_s:
                        st.active = True
                        st.active_since = now
                        changed = True
                        self._events.append(("failsafe", r.name))
            elif st.active:
                st.true_since = None
                if not (r.latched or st.escalated):
                    if st.false_since is None:
                        st.false_since = now
                    if now - st.false_since >= r.clear_s:
                        st.active = False
                        st.escalated = False
                        st.false_since = None
                        changed = True
                        self._events.append(("failsafe_cleared", r.name))
            else:
                st.true_since = None
            if st.active:
                a = r.action
                esc = r.escalate_to
                if esc is not None:
                    if not st.escalated and now - st.active_since >= r.escalate_after_s:
                        st.escalated = True
                        st.detail = f"persisted {r.escalate_after_s:g} s: {st.detail}"
                    if st.escalated:
                        a = esc
                if a > worst:
                    worst = a
                    winner = (r.name, st.detail)
        self._action = worst
        self._winner = winner
        if changed:
            self._fs_names = tuple(r.name for r, st in self._pairs if st.active)

    def _gate(self, i: SupervisorInputs, now: float, action: Action) -> None:
        key, detail = self._gate_block(i, action)
        if key:
            self._gate_since = None
            if key != self._gate_key:
                # logged on change only; the status keeps the first detail so it stays stable
                self._gate_key = key
                self._gate_status = f"waiting: {detail}"
                self._events.append(("gate", self._gate_status))
            return
        if self._gate_since is None:
            self._gate_since = now
        if now - self._gate_since < self._p.gate_dwell_s:
            self._gate_key = "dwell"
            self._gate_status = "dwell"
            return
        self._gate_key = "open"
        self._gate_status = "open"
        self._events.append(
            (
                "gate",
                "open: pilot released, sticks centred, estimate healthy, inside fence, attitude and "
                f"speed within limits for {self._p.gate_dwell_s:g} s",
            )
        )
        self._fire(Event.GATE_OPEN, "gate open, re-engaging")

    def _gate_block(self, i: SupervisorInputs, action: Action) -> tuple[str, str]:
        """First reason the gate stays shut as ``(key, detail)``; ``("", "")`` when all hold."""
        p = self._p
        if self._crashed:
            return "crashed", "a task crashed, the stack cannot fly"
        if self._blind:
            return "untrusted", "the estimate is not trusted this flight (blind descent)"
        if action >= Action.MANUAL:
            return "failsafe", f"failsafe {self._winner[0] or 'forced'} active"
        if not i.armed:
            return "disarmed", "vehicle disarmed"
        if i.on_ground:
            return "on_ground", "on the ground"
        rc = i.rc
        if rc is None or not rc.present:
            return "no_rc", "no pilot input"
        if rc.override:
            return "override", "pilot override on"
        if not self._released:
            return "not_released", "pilot has not cycled the override switch"
        c = p.gate_stick_centre_norm
        if not (abs(rc.roll_norm) <= c and abs(rc.pitch_norm) <= c and abs(rc.yaw_norm) <= c):
            return "sticks", "sticks not centred"
        link = i.link
        if link is None or not link.connected or not (i.now_s - link.timestamp_s <= p.link_timeout_s):
            return "link", "link down"
        if link.emergency:
            return "emergency", "vehicle emergency"
        bad = estimator_unhealthy(i, p)
        if bad is not None:
            return "estimate", bad
        est = i.estimate
        if est is None:
            return "estimate", "no estimate"
        out = outside_fence(i, p)
        if out is not None:
            return "fence", out
        if not (abs(est.roll_rad) <= p.gate_max_tilt_rad and abs(est.pitch_rad) <= p.gate_max_tilt_rad):
            return "tilt", "attitude beyond gate limit"
        if not (
            math.hypot(est.vx_m_s, est.vy_m_s) <= p.gate_max_speed_m_s
            and abs(est.vz_m_s) <= p.gate_max_vz_m_s
        ):
            return "speed", "speed beyond gate limit"
        return "", ""

    # ------------------------------------------------------------------ pre-arm

    def _prearm(
        self,
        i: SupervisorInputs,
        mission_ok: bool,
        mission_inside_fence: bool,
        backend_has_rc: bool,
        uses_companion_estimate: bool = True,
    ) -> list[tuple[str, str]]:
        p = self._p
        now = self._advance(i.now_s)
        failed: list[tuple[str, str]] = []
        if self._mode is not Mode.DISARMED:
            failed.append(("mode_disarmed", f"mode is {self._mode.value}"))
        if i.armed:
            failed.append(("vehicle_disarmed", "the vehicle already reports armed"))
        if not i.on_ground:
            failed.append(("on_ground", "the vehicle is not on the ground"))
        if not (i.imu_age_s <= p.imu_timeout_s):
            failed.append(("imu_fresh", f"last IMU sample {i.imu_age_s:.3f} s old"))
        if not uses_companion_estimate:
            pass  # the vehicle's own estimate is flown: flow and sonar are not the stack's inputs
        elif not (i.flow_age_s <= p.flow_timeout_s):
            failed.append(("flow_fresh", f"last flow sample {i.flow_age_s:.3f} s old"))
        elif not (i.flow_quality >= p.prearm_min_flow_quality):
            failed.append(("flow_quality", f"flow quality {i.flow_quality} < {p.prearm_min_flow_quality:g}"))
        # any sonar reading counts: below the minimum range is what it reads on the ground
        if uses_companion_estimate and not (i.range_age_s <= p.range_timeout_s):
            failed.append(("sonar_fresh", f"last sonar sample {i.range_age_s:.3f} s old"))
        est = i.estimate
        if est is None:
            failed.append(("estimator_converged", "no estimate"))
        else:
            std = max(est.pos_std_m)
            vstd = max(est.vel_std_m_s)
            vals = (
                est.x_m
                + est.y_m
                + est.z_m
                + est.vx_m_s
                + est.vy_m_s
                + est.vz_m_s
                + est.roll_rad
                + est.pitch_rad
            )
            if not est.healthy:
                failed.append(("estimator_converged", f"estimate unhealthy: {est.reason}"))
            elif not (now - est.timestamp_s <= p.estimate_timeout_s):
                failed.append(("estimator_converged", f"estimate {now - est.timestamp_s:.3f} s old"))
            elif not math.isfinite(vals):
                failed.append(("estimator_converged", "estimate not finite"))
            elif not (std <= p.prearm_max_pos_std_m and vstd <= p.prearm_max_vel_std_m_s):
                failed.append(
                    ("estimator_converged", f"position std {std:.3f} m, velocity std {vstd:.3f} m/s")
                )
            if not (
                abs(est.roll_rad) <= p.prearm_max_tilt_rad and abs(est.pitch_rad) <= p.prearm_max_tilt_rad
            ):
                failed.append(("attitude_level", "roll or pitch beyond the pre-arm limit"))
            if not (
                p.fence_x_min_m <= est.x_m <= p.fence_x_max_m
                and p.fence_y_min_m <= est.y_m <= p.fence_y_max_m
            ):
                failed.append(("vehicle_inside_fence", f"vehicle at x={est.x_m:.2f} y={est.y_m:.2f} m"))
        if not mission_ok:
            failed.append(("mission_valid", "mission not valid"))
        if not mission_inside_fence:
            failed.append(("mission_inside_fence", "mission leaves the geofence"))
        link = i.link
        if link is None or not link.connected or not (now - link.timestamp_s <= p.link_timeout_s):
            failed.append(("link_ok", "no fresh link to the vehicle"))
        elif link.emergency:
            failed.append(("link_ok", f"vehicle reports emergency {link.detail}".rstrip()))
        if backend_has_rc:
            rc = i.rc
            if rc is None or not rc.present or not (now - rc.timestamp_s <= p.rc_timeout_s):
                failed.append(("rc_present", "no pilot input"))
            elif rc.override:
                failed.append(("rc_override_off", "the pilot's switch asks for manual control"))
        v = i.battery_v
        if v is None or not (v >= p.prearm_battery_min_v):
            failed.append(("battery", f"battery {v} V below {p.prearm_battery_min_v:g} V"))
        age = i.attitude_loop_age_s
        if not (i.position_loop_age_s <= p.position_loop_timeout_s) or (
            age is not None and not (age <= p.attitude_loop_timeout_s)
        ):
            failed.append(("loops_running", "a control loop is not ticking"))
        return failed

    # ------------------------------------------------------------------ events

    def _handle(self, now_s: float, event: Event, detail: str) -> Decision:
        now = self._advance(now_s)
        mode = self._mode
        if not isinstance(event, Event):
            self._refuse_raw(repr(event), "unknown event")
            return self._decision()
        if event in INTERNAL_EVENTS:
            self._refuse(event, "internal event, raised only by the supervisor")
            return self._decision()
        reason = detail or event.value
        if (mode, event) not in TRANSITIONS:
            # the table first: a guard only matters for a transition that exists
            self._refuse(event, "no transition")
            return self._decision()
        if event is Event.ARM:
            if self._prearm_ok_s is None or now - self._prearm_ok_s > self._p.prearm_valid_s:
                self._refuse(event, f"no passed pre-arm check within {self._p.prearm_valid_s:g} s")
                return self._decision()
        elif event is Event.ARM_REFUSED:
            self._events.append(("arm_refused", detail))
        elif event is Event.TAKEOFF_START:
            if not self._armed_seen:
                self._refuse(event, "vehicle does not report armed")
                return self._decision()
            if self._override:
                self._refuse(event, "pilot override active")
                return self._decision()
        elif event is Event.DISARM and mode in (Mode.LAND, Mode.MANUAL, Mode.TAKEOFF):
            li = self._last_inputs
            if li is not None and li.armed and not li.on_ground:
                self._refuse(event, "airborne: use operator kill")
                return self._decision()
        elif event is Event.OPERATOR_KILL_CONFIRM:
            if self._kill_req_s is None or now - self._kill_req_s > self._p.kill_confirm_window_s:
                self._refuse(event, f"no kill request within {self._p.kill_confirm_window_s:g} s")
                return self._decision()
        if event.value.startswith("operator_"):
            self._events.append(
                ("operator", event.value[len("operator_") :] + (f": {detail}" if detail else ""))
            )
        accepted = self._fire(event, reason)
        if accepted:
            if event is Event.MISSION_DONE:
                self._mission_done = True
            elif event is Event.OPERATOR_LAND:
                self._land_latched = True
            elif event is Event.OPERATOR_KILL:
                self._kill_req_s = now
            elif event is Event.OPERATOR_KILL_CONFIRM:
                self._forced = Action.EMERGENCY
                self._forced_why = ("operator_kill", reason)
        return self._decision()

    def _fire(self, event: Event, reason: str) -> bool:
        """Apply ``event`` through the table; refuse (and record) pairs not in it."""
        old = self._mode
        new = TRANSITIONS.get((old, event))
        if new is None:
            self._refuse(event, "no transition")
            return False
        if event is Event.FAILSAFE_BLIND and new is Mode.LAND and not self._blind:
            self._blind = True
            if new is old:
                self._events.append(("mode", f"{old.value}->{new.value}: blind descent: {reason}"))
                self._reason = reason
        if new is not old:
            why = reason if event is not Event.FAILSAFE_BLIND else f"blind descent: {reason}"
            self._enter(old, new, event, why)
        return True

    def _enter(self, old: Mode, new: Mode, event: Event, reason: str) -> None:
        now = self._now
        self._events.append(("mode", f"{old.value}->{new.value}: {reason}"))
        self._mode = new
        self._mode_since = now
        self._reason = reason
        if new in AUTONOMOUS_MODES and old not in AUTONOMOUS_MODES:
            self._accept_ref_s = now
            self._accept_seen = False
        if new is Mode.DISARMED:
            self._new_flight()
        elif new is Mode.ARMED:
            self._armed_entry_s = now
            self._armed_seen = False
        elif new is Mode.MANUAL:
            self._seen_ov = self._rc_ov_prev
            self._released = False
            self._gate_since = None
            self._gate_key = ""
        elif new is Mode.HOLD:
            self._hold_cause = "gate" if event is Event.GATE_OPEN else "failsafe"
        elif new is Mode.EMERGENCY:
            self._forced = Action.EMERGENCY
            if self._forced_why == ("", ""):
                self._forced_why = (event.value, reason)

    def _new_flight(self) -> None:
        """Entering DISARMED ends a flight: latches, kill request and the pre-arm pass reset."""
        for r, st in self._pairs:
            if st.active:
                self._events.append(("failsafe_cleared", r.name))
            st.reset()
        self._action = Action.NONE
        self._winner = ("", "")
        self._fs_names = ()
        if not self._crashed:
            self._forced = Action.NONE
            self._forced_why = ("", "")
        self._mission_done = False
        self._land_latched = False
        self._blind = False
        self._kill_req_s = None
        self._prearm_ok_s = None
        self._armed_seen = False
        self._hold_cause = ""

    def _refuse(self, event: Event, why: str) -> None:
        self._refuse_raw(event.value, why, event)

    def _refuse_raw(self, name: str, why: str, event: Event | None = None) -> None:
        self.refusal_count += 1
        if event is not None:
            self.last_refusal = (self._now, self._mode, event, why)
        self._events.append(("refused", f"{self._mode.value}+{name}: {why}"))

    def _bad_input(self, exc: BaseException) -> Decision:
        self.input_errors += 1
        if not self._bad_streak:
            self._events.append(("failsafe", f"supervisor_input_invalid: {type(exc).__name__}"))
        self._bad_streak = True
        self._override = True  # unknown pilot state: never claim autonomy on unreadable input
        if self._mode in AUTONOMOUS_MODES or self._mode is Mode.ARMED:
            self._fire(Event.FAILSAFE_MANUAL, f"invalid supervisor input ({type(exc).__name__})")
        return self._decision()

    # ------------------------------------------------------------------ output

    def _decision(self) -> Decision:
        mode = self._mode
        action = self._effective_action()
        autonomous = mode in AUTONOMOUS_MODES and not self._override
        blind = self._blind and mode is Mode.LAND
        c = self._cached
        if (
            not self._events
            and c is not None
            and c.mode is mode
            and c.action is action
            and c.autonomous is autonomous
            and c.override is self._override
            and c.failsafes is self._fs_names
            and c.gate == self._gate_status
            and c.reason is self._reason
            and c.blind is blind
        ):
            return c
        d = Decision(
            mode=mode,
            action=action,
            reason=self._reason,
            autonomous=autonomous,
            events=tuple(self._events),
            override=self._override,
            failsafes=self._fs_names,
            gate=self._gate_status,
            blind=blind,
        )
        self._cached = d if not self._events else None
        return d
