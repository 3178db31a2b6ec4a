"""The 100 Hz position loop: estimate -> land detector -> operator commands and the safety
supervisor -> mission runner -> the cascade's position step -> command (attitude-level backends)
or setpoint (the attitude loop's) -> log row; take-off confirmation, touchdown and the disarm
that follows it."""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
from typing import TYPE_CHECKING, Any

from flightstack.core.errors import BackendError, ControlInputError
from flightstack.core.types import AttitudeThrustCommand, Reference, StateEstimate
from flightstack.runtime.attitude_thread import take_realtime_events
from flightstack.runtime.timing import (
    DISARM_RETRY_S,
    DISARM_WAIT_S,
    NAN3,
    POSITION_RATE_HZ,
    TAKEOFF_CONFIRM_S,
    TOUCHDOWN_IDLE_FRAC,
    TOUCHDOWN_RAMP_FRAC_S,
)
from flightstack.safety.land_detector import LandState

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight


class PositionLoop:
    """The position loop of one :class:`Flight`."""

    def __init__(self, f: Flight) -> None:
        self.f = f
        self._control_rejects = 0
        self._prev_phase = "takeoff"  # the mission runner's phase at the last position tick
        self._takeoff_checked = False
        self._runner_done = False
        self._touchdown_at_s = math.nan
        self.disarm_pending = False
        self._takeoff_done_pending = False
        self._next_disarm_s = -math.inf

    async def position_loop(self) -> None:
        """100 Hz: estimate -> land detector -> supervisor -> mission -> position step -> log row."""
        c = self.f.c
        b = self.f.backend
        loop = asyncio.get_running_loop()
        period = 1.0 / POSITION_RATE_HZ
        t0 = self.f._t0_s
        k = 0
        self._prev_phase = "takeoff"
        freeze_windows = c.freeze_windows
        tick_hook = self.f.hooks.get("position_tick")
        take_events = getattr(c.estimator, "take_events", None)
        self.f.watchdog.was_autonomous = True
        self.f._autonomous = True
        while not self.f._done:
            deadline = t0 + k * period
            k += 1
            delay = deadline - loop.time()
            await asyncio.sleep(delay if delay > 0 else 0)
            now = loop.time()
            mt = round(now - t0, 9)  # mission time on the tick grid: no float drift in the log
            # injected loop freeze (fault 'loop_freeze'): the loop stops ticking for the window
            if freeze_windows:
                fz = next((w for w in freeze_windows if w[0] <= mt < w[1]), None)
                if fz is not None:
                    freeze = self.f.hooks.get("freeze")
                    if freeze is not None:
                        freeze(fz[1] - mt)  # test hook: a real CPU-bound stall of the event loop
                    else:
                        await asyncio.sleep(fz[1] - mt)
                    continue
            if tick_hook is not None:
                tick_hook(mt)  # tests: inject a failure inside a loop task
            est = c.estimator.estimate(now)
            if self.f._att_thread is not None:
                for kind, detail in take_realtime_events():  # SCHED_FIFO / mlock granted or refused
                    self.f.event(mt, kind, detail)
            if take_events is not None:
                for row in take_events():
                    # (t_s, name, detail) or (name, detail): logged at this tick's mission time
                    self.f.event(mt, str(row[-2]), str(row[-1]))
            truth = b.truth()  # for the log only
            self.f.sensors.land_update(now, mt, est)
            if self.disarm_pending:
                await self.disarm_tick(now, mt, est, truth)
                continue
            # ---- safety
            decision, autonomous = await self.supervise(now, mt, est)
            mode = self.f._mode
            if mode == "emergency":
                # only the operator's confirmed kill leads here: the motors stop on purpose
                await b.disarm()
                self.f._request_end("operator kill")
                break
            if mode == "disarmed":
                self.f._request_end("the vehicle disarmed itself")
                break
            blind = bool(getattr(decision, "blind", False))
            self.follow_mode(now, mt, est, mode, blind, decision)
            # ---- take-off confirmation and touchdown: the land detector decides
            if await self.takeoff_check(now, mt, mode):
                continue
            landed = self.f.land.state is LandState.LANDED and (
                self.f.land.ever_airborne or (blind and self.f.land.on_ground_confirmed(now))
            )
            if landed and mode in ("takeoff", "mission", "hold", "land"):
                self.touchdown(now, mt, mode, est)
                await self.disarm_tick(now, mt, est, truth)
                continue
            # ---- mission
            ref = self.mission_step(mt, est, blind)
            # ---- disturbances (events on their edges)
            self.disturbance_events(mt)
            # ---- control
            roll_ref, pitch_ref, ude = await self.control_step(now, mt, ref, est, autonomous, blind)
            self.f.pos_stats.tick(now, deadline, loop.time() - now)
            self.f.rows.write_log_row(mt, ref, est, truth, roll_ref, pitch_ref, ude, autonomous)
            if self.f.status:
                self.f._print_status(mt, ref, est)
        if self.f.status:
            sys.stderr.write("\n")

    async def supervise(self, now: float, mt: float, est: StateEstimate) -> tuple[Any, bool]:
        """Operator commands, then the supervisor's update; hands control over or takes it back.
        Returns the decision and whether the stack flies this tick."""
        c = self.f.c
        if self.f._land_requested:
            self.f._land_requested = False
            self.f._operator_cmds.append("OPERATOR_LAND")
        while self.f._operator_cmds:
            cmd = self.f._operator_cmds.pop(0)
            if cmd == "OPERATOR_LAND" and self.f.outcome.operator_stop is None:
                self.f.outcome.operator_stop = "land_now"
            self.f._apply_decision(mt, c.supervisor_handle(mt, cmd))
        decision = c.supervisor_update(self.f.sensors.supervisor_inputs(now, est))
        self.f._apply_decision(mt, decision)
        autonomous = bool(decision.autonomous) and self.f._autonomous_allowed()
        await self.f.watchdog.set_autonomy(autonomous, mt, est)
        return decision, autonomous

    def follow_mode(
        self, now: float, mt: float, est: StateEstimate, mode: str, blind: bool, decision: Any
    ) -> None:
        """Start a blind descent the supervisor asked for; hold, resume or land the mission runner
        as the supervisor's mode says."""
        c = self.f.c
        if blind and not self.f.blind.active:
            self.f.blind.start(now, self.f.backend.imu.get(), None, self.f.sensors.height_hint())
            self.f._phase = "blind_descent"
            self.f.event(mt, "blind_descent", f"start: {decision.reason}")
            if "blind_descent" not in self.f.outcome.safe_actions:
                self.f.outcome.safe_actions.append("blind_descent")
        if not blind:
            if mode == "hold" and not c.runner_holding:
                c.runner.hold(mt, est)
                c.runner_holding = True
            elif mode != "hold" and c.runner_holding and mode in ("mission", "takeoff"):
                c.runner.resume(mt, est)
                c.runner_holding = False
            if mode == "land" and not c.runner_landing and self._prev_phase != "land":
                c.runner.land_now(mt, est)
                c.runner_landing = True

    def mission_step(self, mt: float, est: StateEstimate, blind: bool) -> Reference:
        """The mission runner's reference for this tick; phase changes drive the supervisor."""
        c = self.f.c
        ms = c.runner.step(mt, est, self.f._thrust_n, c.hover_thrust_n)
        prev_phase = self._prev_phase
        if ms.phase != prev_phase and not blind:
            self.f.event(mt, "phase", f"{prev_phase}->{ms.phase} ({ms.segment})")
            if ms.phase in ("mission", "land", "done") and self.f._mode == "takeoff":
                # take-off done (also for a mission that goes straight from take-off to land),
                # once the land detector confirmed it: until then the mode stays take-off
                if self._takeoff_checked and not self.f.outcome.takeoff_failed:
                    self.f._apply_decision(mt, c.supervisor_handle(mt, "TAKEOFF_DONE"))
                else:
                    self._takeoff_done_pending = True
            if ms.phase in ("land", "done") and self.f._mode in ("mission", "hold"):
                self.f._apply_decision(mt, c.supervisor_handle(mt, "MISSION_DONE"))
            if ms.phase == "done":
                # the runner's touchdown rule is only a candidate: the land detector confirms
                self._runner_done = True
                self.f.event(
                    mt,
                    "touchdown_candidate",
                    "landing reference on the ground; waiting for the land detector",
                )
            self._prev_phase = ms.phase
        ref = ms.ref
        self.f._last_ref = ref
        if not blind:
            self.f._phase = ms.segment
        return ref

    async def control_step(
        self, now: float, mt: float, ref: Reference, est: StateEstimate, autonomous: bool, blind: bool
    ) -> tuple[float, float, tuple[float, float, float]]:
        """The cascade's position step (or the blind descent); attitude-level backends get the
        setpoint here, motor- and torque-level ones from the attitude loop. Returns the roll and
        pitch references and the position channels' UDE estimates for the log."""
        c = self.f.c
        roll_ref = pitch_ref = yaw_ref = math.nan
        ude = (math.nan, math.nan, math.nan)
        out = None
        if autonomous and not self.f._done and blind:
            bc = await self.f.safe.fly_blind(now)
            roll_ref, pitch_ref = bc.roll_rad, bc.pitch_rad
        elif autonomous and not self.f._done:
            d = self.f.dist
            try:
                out = self.f.cascade.position_step(
                    ref,
                    est,
                    d.at("roll_ref", mt) if d.has("roll_ref") else 0.0,
                    d.at("pitch_ref", mt) if d.has("pitch_ref") else 0.0,
                    # the landing reference is on the ground: the thrust only comes down from
                    # here (an estimate whose height is off must not lift a landed vehicle)
                    self.f._thrust_n if self._runner_done else math.inf,
                )
            except ControlInputError as exc:
                # a non-finite estimate: keep the last setpoint this tick, never propagate it;
                # the supervisor's estimate_untrusted rule takes over if it persists
                self._control_rejects += 1
                if self._control_rejects == 1 or self._control_rejects % 100 == 0:
                    self.f.event(mt, "control_input_rejected", f"{exc} (count {self._control_rejects})")
        if out is not None:
            # the step's angles with the injected offsets, as the attitude loop flies them
            roll_ref, pitch_ref, yaw_ref, _ = self.f.cascade.references
            self.f._thrust_n = out.thrust_n
            self.f.blind.observe_command(now, out.roll_ref_rad, out.pitch_ref_rad)
            ude = (out.ude_x_m_s2, out.ude_y_m_s2, out.ude_z_m_s2)
            c.estimator.on_thrust(now, out.thrust_n, c.mass_kg)
            if not self.f._att_used:  # motor level: the attitude loop flies the cascade's setpoint
                await self.f.backend.send_attitude(
                    AttitudeThrustCommand(now, roll_ref, pitch_ref, yaw_ref, out.thrust_n)
                )
        return roll_ref, pitch_ref, ude

    async def takeoff_check(self, now: float, mt: float, mode: str) -> bool:
        """Take-off confirmation: airborne (land detector) and the sonar risen within
        ``TAKEOFF_CONFIRM_S`` of the take-off, else the take-off failed. On the ground that
        ends the flight there (disarm); in the air (airborne but the sonar never rose) a blind
        descent. Returns True when this tick was spent on it."""
        if self._takeoff_checked or mode not in ("takeoff", "mission", "hold"):
            return False
        airborne = self.f.land.ever_airborne
        sonar_ok = self.f.sensors.sonar_rose or not self.f.sensors.have_sonar
        if airborne and sonar_ok:
            self._takeoff_checked = True
            self.f.event(
                mt,
                "takeoff_confirmed",
                f"airborne and sonar risen {mt - self.f._takeoff_t_s:.2f} s after take-off",
            )
            if self._takeoff_done_pending and self.f._mode == "takeoff":
                self._takeoff_done_pending = False
                self.f._apply_decision(mt, self.f.c.supervisor_handle(mt, "TAKEOFF_DONE"))
            return False
        if mt - self.f._takeoff_t_s < TAKEOFF_CONFIRM_S:
            return False
        self._takeoff_checked = True
        why = "never airborne" if not airborne else "the sonar did not rise"
        detail = (
            f"{why} {TAKEOFF_CONFIRM_S:g} s after take-off (thrust {self.f._thrust_n:.2f} N, "
            f"hover estimate {self.f.hover.value_n:.2f} N)"
        )
        self.f.outcome.takeoff_failed = f"take-off failed: {detail}"
        self.f.event(mt, "takeoff_failed", detail)
        if self.f.land.state is LandState.LANDED:
            self.f._apply_decision(mt, self.f.c.supervisor_handle(mt, "DISARM", "take-off failed"))
            self.disarm_pending = True
            self.f._request_end(f"take-off failed: {why}", aborted=False)
            self.f._done = False  # keep ticking until the disarm is confirmed
            return True
        self.f._apply_decision(mt, self.f.c.supervisor.request_blind_descent(mt, f"take-off failed: {why}"))
        return False

    def touchdown(self, now: float, mt: float, mode: str, est: StateEstimate) -> None:
        """The land detector says landed: the flight is over; disarm (with retries)."""
        c = self.f.c
        normal = mode == "land" and not self.f.blind.active
        detail = f"landed in {mode}" + ("" if normal else " (not the planned landing)")
        self.f.event(mt, "touchdown", detail)
        self._touchdown_at_s = mt
        self.f._apply_decision(mt, c.supervisor_handle(mt, "TOUCHDOWN"))
        if mode in ("takeoff", "mission", "hold") and self.f.outcome.aborted is None:
            self.f.outcome.aborted = f"landed unexpectedly in {mode}"
        if normal:
            self.f.outcome.completed = self.f.outcome.aborted is None
        self.disarm_pending = True
        self._next_disarm_s = -math.inf

    async def disarm_tick(self, now: float, mt: float, est: StateEstimate, truth: Any) -> None:
        """After touchdown: keep the last (low) setpoint flowing, try to disarm every
        ``DISARM_RETRY_S`` until the vehicle is disarmed or ``DISARM_WAIT_S`` passed."""
        if now >= self._next_disarm_s:
            self._next_disarm_s = now + DISARM_RETRY_S
            if await self.f.safe.try_disarm():
                self.disarm_pending = False
                self.f.rows.write_log_row(mt, self.f._last_ref, est, truth, math.nan, math.nan, NAN3, False)
                self.f._done = True
                return
            if math.isfinite(self._touchdown_at_s) and mt - self._touchdown_at_s > DISARM_WAIT_S:
                self.disarm_pending = False
                self.f._request_end("landed, but the vehicle did not disarm")
                return
        if not math.isfinite(self._touchdown_at_s):
            self._touchdown_at_s = mt
        # on the ground (land detector): ramp the thrust down to near idle, so a vehicle with its
        # own land detector (PX4: about 0.1 of its hover thrust) can confirm the landing
        floor = TOUCHDOWN_IDLE_FRAC * self.f.hover.value_n
        self.f._thrust_n = max(
            floor, self.f._thrust_n - TOUCHDOWN_RAMP_FRAC_S * self.f.hover.value_n / POSITION_RATE_HZ
        )
        b = self.f.backend
        sp = self.f.cascade.setpoint
        yaw = sp.yaw_rad if sp is not None else est.yaw_rad
        if self.f._att_used:
            self.f.cascade.hold(0.0, 0.0, yaw, self.f._thrust_n)
        elif self.f._autonomous:
            with contextlib.suppress(BackendError):
                await b.send_attitude(AttitudeThrustCommand(now, 0.0, 0.0, yaw, self.f._thrust_n))
        self.f.pos_stats.tick(now, now, 0.0)
        self.f.rows.write_log_row(mt, self.f._last_ref, est, truth, math.nan, math.nan, NAN3, False)

    def disturbance_events(self, mt: float) -> None:
        while self.f._fault_edges and self.f._fault_edges[0][0] <= mt:
            _, kind, name = self.f._fault_edges.pop(0)
            self.f.event(mt, kind, name)
        if mt >= self.f._payload_at_s:
            self.f._payload_at_s = math.inf
            verb = "added" if self.f._payload_kg > 0 else "dropped"
            self.f.event(mt, "payload", f"{abs(self.f._payload_kg):g} kg {verb}")
        for d in self.f._dist_items:
            on = d.active(mt)
            if on != self.f._dist_state[d.name]:
                self.f._dist_state[d.name] = on
                self.f.event(
                    mt,
                    "disturbance_on" if on else "disturbance_off",
                    f"{d.name} point={d.point} kind={d.kind}",
                )
