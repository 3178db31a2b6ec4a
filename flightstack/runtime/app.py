"""The flight: one ``asyncio.TaskGroup`` owns every loop.

Loops (defaults): estimator at sensor rate (woken by each IMU sample), position loop 100 Hz
(estimate -> safety supervisor -> mission -> UDE position controller -> log row), attitude loop
500 Hz (UDE attitude controller -> mixer -> rotor speeds; only for motor-level backends; in
real-time mode it runs on its own thread, see ``attitude_thread.py``), a watchdog at 50 Hz that
notices a stalled loop, plus the backend's and the PX4FLOW source's own I/O tasks.

Latest-value mailboxes connect the loops, never queues. ``dt`` for the controllers is fixed
at their rates (they are discretised once); sample ages are measured against the sample
timestamps and feed the supervisor's staleness rules.

Failure handling: any task that raises cancels the group; the ``finally`` runs the safe path
(release control to the pilot / vehicle failsafe; disarm on the ground) under its own timeout
and closes the log, so every row up to the failure is on disk. SIGINT/SIGTERM: the first asks
the supervisor to land now, the second stops the flight through the same safe path.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from flightstack.core.backend import VehicleBackend
from flightstack.core.disturbances import DisturbanceSet
from flightstack.core.errors import (
    BackendError,
    CommandRejected,
    ControlInputError,
    LinkLost,
    PreArmCheckFailed,
)
from flightstack.core.types import (
    AttitudeThrustCommand,
    CommandLevel,
    MotorCommand,
    Reference,
    StateEstimate,
)
from flightstack.log.columns import EXTRA_COLUMNS, REQUIRED_COLUMNS, TRUTH_COLUMNS
from flightstack.runtime.attitude_thread import RealtimeLoopThread
from flightstack.runtime.operator import key_reader
from flightstack.runtime.stats import LoopStats

log = logging.getLogger(__name__)

_NONE3: tuple[None, None, None] = (None, None, None)
_NONE9 = (None,) * 9

G_M_S2 = 9.80665
ATTITUDE_RATE_HZ = 500.0
POSITION_RATE_HZ = 100.0
WATCHDOG_RATE_HZ = 50.0
PREARM_WAIT_S = 3.0  # how long we wait for fresh sensors before refusing to arm
ARM_CONFIRM_TIMEOUT_S = 3.0  # the vehicle must report armed within this
SAFE_STOP_TIMEOUT_S = 2.0  # bound on the safe path's backend calls
MAX_FLIGHT_MARGIN_S = 120.0  # a mission that overruns its nominal duration by this is aborted
STATUS_PERIOD_S = 0.5


class StopFlight(Exception):
    """Raised inside the TaskGroup to end the flight (normal end or stop request)."""


@dataclass
class FlightOutcome:
    completed: bool = False
    failsafes: list[str] = field(default_factory=list)
    error: BaseException | None = None
    refused: str | None = None  # pre-arm / arm refusal reason
    link_lost: bool = False
    aborted: str | None = None  # signal / crash / timeout
    stats: dict[str, dict[str, float]] = field(default_factory=dict)
    end_mode: str = "disarmed"
    #: "take-off failed: <reason>" when the vehicle never left the ground (disarmed on it)
    takeoff_failed: str | None = None
    #: the operator ended the flight: "land_now" (SIGINT / key) or "stop" (second signal / SIGTERM)
    operator_stop: str | None = None
    #: the safe path and last-resort actions taken, in order (e.g. "blind_descent", "hand_over")
    safe_actions: list[str] = field(default_factory=list)
    #: the flight ended with the vehicle on the ground (land detector) and disarmed
    landed_disarmed: bool = False


class _Mailbox:
    """Position-loop -> attitude-loop hand-over: one immutable tuple, replaced atomically."""

    __slots__ = ("value",)

    def __init__(self) -> None:
        self.value: tuple[float, float, float, float, float] | None = None  # t, roll, pitch, yaw, thrust


class Flight:
    """Wires estimator, controllers, supervisor, mission runner, backend and log for one flight."""

    def __init__(
        self,
        *,
        backend: VehicleBackend,
        components: Any,
        log_writer: Any,
        flow_source: Any | None = None,
        realtime: bool = False,
        status: bool = False,
        max_duration_s: float | None = None,
        events_out: list[tuple[float, str, str]] | None = None,
        test_hooks: dict[str, Callable[..., Any]] | None = None,
    ) -> None:
        self.backend = backend
        self.c = components
        self.logw = log_writer
        self.flow_source = flow_source
        self.realtime = realtime
        self.status = status
        self.max_duration_s = max_duration_s
        self.events: list[tuple[float, str, str]] = events_out if events_out is not None else []
        self.hooks = test_hooks or {}
        self.outcome = FlightOutcome()
        self.att_stats = LoopStats("attitude", 1.0 / ATTITUDE_RATE_HZ)
        self.pos_stats = LoopStats("position", 1.0 / POSITION_RATE_HZ)
        self.est_stats = LoopStats("estimator", 0.0)
        self._mailbox = _Mailbox()
        self._autonomous = False
        self._engaged = False
        self._t0_s = math.nan
        self._stop_requests = 0
        self._land_requested = False
        self._control_rejects = 0
        self._operator_cmds: list[str] = []
        self._kill_signals = 0
        self._was_autonomous = False
        self._done = False
        self._last_tau = (math.nan, math.nan, math.nan)
        self._last_att_ude = (math.nan, math.nan, math.nan)
        self._thrust_n = 0.0
        self._mode = "disarmed"
        self._phase = ""
        self._att_thread: RealtimeLoopThread | None = None
        self._log_truth = "x_true_m" in log_writer.columns
        expected = len(REQUIRED_COLUMNS) + (len(TRUTH_COLUMNS) if self._log_truth else 0) + len(EXTRA_COLUMNS)
        if (
            tuple(log_writer.columns[: len(REQUIRED_COLUMNS)]) != REQUIRED_COLUMNS
            or len(log_writer.columns) != expected
        ):
            raise RuntimeError("flight log columns do not match the runtime's row layout")
        self._att_used = backend.command_level is CommandLevel.MOTOR
        # lockstep + motor level: once the 500 Hz attitude task runs, it feeds the estimator and
        # paces the simulator itself (see _attitude_loop)
        self._estimator_inline = False
        self._imu_seq = 0
        self._flow_seq = 0
        self._range_seq = 0
        self._last_status_wall = 0.0
        self.dist: DisturbanceSet = components.disturbances

    # ------------------------------------------------------------------ helpers
    def now(self) -> float:
        return asyncio.get_running_loop().time()

    def mission_time(self, now_s: float) -> float:
        return now_s - self._t0_s if not math.isnan(self._t0_s) else 0.0

    def event(self, t_s: float, name: str, detail: str) -> None:
        self.events.append((t_s, name, detail))
        self.logw.event(t_s, name, detail)
        if name in ("mode", "failsafe", "pilot", "error"):
            log.info("%.2f %s %s", t_s, name, detail)

    # ------------------------------------------------------------------ main
    def _take_backend_events(self) -> None:
        """Copy the backend's own events (PX4: connection, arming, mode changes, parameter checks,
        watchdog trips, link loss) into the flight's event log: first those it recorded while
        connecting, then each as it happens. A backend offers this with an ``on_event``
        attribute (called on the event loop); the others have none."""
        if not hasattr(self.backend, "on_event") or self.backend.on_event is not None:
            return
        t = self._t_rel()
        for _t, kind, detail in list(getattr(self.backend, "events", ())):
            self.event(t, kind, detail)
        self.backend.on_event = lambda kind, detail: self.event(self._t_rel(), kind, detail)

    async def run(self) -> FlightOutcome:
        loop = asyncio.get_running_loop()
        self._take_backend_events()
        installed: list[signal.Signals] = []
        handlers: list[tuple[signal.Signals, Callable[[], None]]] = [
            (signal.SIGINT, self._on_signal),
            (signal.SIGTERM, self._on_stop_signal),
            (signal.SIGUSR1, lambda: self.operator("OPERATOR_HAND_OVER")),
            (signal.SIGUSR2, self._on_kill_signal),
        ]
        # POSIX event loops only (the stack targets Linux companion computers); a loop run off
        # the main thread cannot take signal handlers (RuntimeError/ValueError): skip them then
        for sig, handler in handlers if sys.platform != "win32" else []:
            with contextlib.suppress(RuntimeError, ValueError):
                loop.add_signal_handler(sig, handler)
                installed.append(sig)
        keys = key_reader(loop, self.operator) if self.status else contextlib.nullcontext(False)
        keys.__enter__()
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.backend.run())
                if self.flow_source is not None:
                    tg.create_task(self.flow_source.run())
                tg.create_task(self._estimator_loop())
                tg.create_task(self._director(tg))
        except* StopFlight:
            pass
        except* (BackendError, PreArmCheckFailed) as beg:
            exc = beg.exceptions[0]
            self.outcome.error = exc
            if isinstance(exc, LinkLost):
                self.outcome.link_lost = True
            elif isinstance(exc, CommandRejected | PreArmCheckFailed):
                self.outcome.refused = str(exc)
            self.event(self._t_rel(), "error", f"{type(exc).__name__}: {exc}")
            await self._safe_path()
        except* Exception as ceg:  # a task crashed: the safe path, then report it
            crash = ceg.exceptions[0]
            self.outcome.error = crash
            self.outcome.aborted = f"task crashed: {type(crash).__name__}: {crash}"
            self.event(self._t_rel(), "error", f"task crash: {type(crash).__name__}: {crash}")
            await self._safe_path()
        finally:
            keys.__exit__(None, None, None)
            if self._att_thread is not None:
                self._att_thread.stop()
            for sig in installed:
                loop.remove_signal_handler(sig)
            self.outcome.stats = {
                "attitude": self.att_stats.summary(),
                "position": self.pos_stats.summary(),
                "estimator": self.est_stats.summary(),
            }
            self.outcome.end_mode = self._mode
        return self.outcome

    def _t_rel(self) -> float:
        try:
            return self.mission_time(self.now())
        except RuntimeError:
            return math.nan

    def operator(self, command: str) -> None:
        """Queue an operator command (key or signal) for the next position-loop tick."""
        self._operator_cmds.append(command)

    def _on_kill_signal(self) -> None:
        # SIGUSR2 once asks to kill, a second time (within the supervisor's window) confirms
        self._kill_signals += 1
        self.operator("OPERATOR_KILL" if self._kill_signals % 2 == 1 else "OPERATOR_KILL_CONFIRM")

    def _on_stop_signal(self) -> None:
        self.outcome.aborted = "stopped by signal"
        self._done = True

    def _on_signal(self) -> None:
        self._stop_requests += 1
        if self._stop_requests == 1 and self._autonomous and not self._done:
            self._land_requested = True
            log.warning("SIGINT: landing now (send it again to stop at once through the safe path)")
        else:
            self.outcome.aborted = "stopped by signal"
            self._done = True

    async def _safe_path(self) -> None:
        """Release control to the pilot / vehicle failsafe; disarm when on the ground. Bounded."""
        self._autonomous = False
        if self._att_thread is not None:
            self._att_thread.stop()
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                await asyncio.shield(self.backend.release_control())
                truth = self.backend.truth()
                if truth is None or truth.on_ground:
                    await asyncio.shield(self.backend.disarm())
        except (TimeoutError, BackendError, OSError) as exc:
            log.warning("safe path incomplete: %s", exc)
        self._set_mode_direct("manual" if self._mode not in ("disarmed",) else "disarmed", "safe path")

    def _set_mode_direct(self, mode: str, reason: str) -> None:
        if mode != self._mode:
            self.event(self._t_rel(), "mode", f"{self._mode}->{mode}: {reason}")
            self._mode = mode

    # ------------------------------------------------------------------ estimator
    async def _estimator_loop(self) -> None:
        """Feeds every new IMU sample (and any new flow/range) to the estimator.

        With a motor-level backend in lockstep the attitude loop already wakes at the IMU rate,
        so it calls :meth:`_estimator_feed` itself and this task only idles: one wake-up per
        sample instead of two.
        """
        imu_box = self.backend.imu
        while not self._estimator_inline:
            await imu_box.wait_newer(self._imu_seq)
            self._estimator_feed()
        await asyncio.Event().wait()

    def _estimator_feed(self) -> None:
        b = self.backend
        imu_box = b.imu
        if imu_box.seq == self._imu_seq:
            return
        imu = imu_box.get()
        self._imu_seq = imu_box.seq
        if imu is None:
            return
        est = self.c.estimator
        flow_src = self.flow_source if self.flow_source is not None else b
        t = imu.timestamp_s
        if True:
            est.on_imu(imu)
            if flow_src.flow.seq != self._flow_seq:
                self._flow_seq = flow_src.flow.seq
                f = flow_src.flow.get()
                if f is not None:
                    est.on_flow(f)
            if flow_src.range.seq != self._range_seq:
                self._range_seq = flow_src.range.seq
                r = flow_src.range.get()
                if r is not None:
                    est.on_range(r)
            self.est_stats.tick(t, t, 0.0, 0.0)

    # ------------------------------------------------------------------ director
    async def _director(self, tg: asyncio.TaskGroup) -> None:
        """Pre-arm, arm, start the loops, wait for the end."""
        c = self.c
        b = self.backend
        loop = asyncio.get_running_loop()
        # wait for fresh sensors, then the pre-arm checks
        t_start = self.now()
        failures: list[str] = []
        while True:
            await asyncio.sleep(0.05)
            c.estimator.set_on_ground(self.now(), True)
            inputs = self._supervisor_inputs(self.now(), c.estimator.estimate(self.now()))
            failures = c.prearm(inputs)
            if not failures:
                break
            if self.now() - t_start > PREARM_WAIT_S:
                self.outcome.refused = f"pre-arm check failed: {failures[0]}"
                self.event(0.0, "prearm", "refused: " + ", ".join(failures))
                raise PreArmCheckFailed(failures[0])
        self.event(0.0, "prearm", "ok")
        await b.arm()
        # arming is confirmed from the vehicle's own status (heartbeat / LL status), not the ACK
        try:
            async with asyncio.timeout(ARM_CONFIRM_TIMEOUT_S):
                while True:
                    link = b.link.get()
                    if link is not None and link.armed:
                        break
                    await b.link.wait_newer(b.link.seq)
        except TimeoutError:
            self.outcome.refused = "vehicle did not report armed"
            self.event(0.0, "prearm", "refused: vehicle did not report armed")
            raise PreArmCheckFailed("arm_confirm", "vehicle did not report armed") from None
        now = self.now()
        self._t0_s = now
        if hasattr(b, "start_mission_clock"):
            b.start_mission_clock(now)
        c.estimator.reset_xy(now)
        c.estimator.set_on_ground(now, False)
        self._apply_decision(0.0, c.supervisor_handle(0.0, "ARM"))
        self._apply_decision(
            0.0, c.supervisor_update(self._supervisor_inputs(now, c.estimator.estimate(now)))
        )
        self._apply_decision(0.0, c.supervisor_handle(0.0, "TAKEOFF_START"))
        self._dist_state = {d.name: False for d in self.dist.items}
        self._engage(c.estimator.estimate(now))
        if b.command_level is CommandLevel.MOTOR:
            if self.realtime:
                self._att_thread = RealtimeLoopThread(
                    "attitude", 1.0 / ATTITUDE_RATE_HZ, self._attitude_step_threadsafe, self.att_stats
                )
                self._att_thread.start()
            else:
                tg.create_task(self._attitude_loop())
        tg.create_task(self._watchdog_loop())
        await self._position_loop()
        # normal end: disarm on the ground
        with contextlib.suppress(BackendError):
            truth = b.truth()
            if self._mode in ("disarmed", "land") or truth is None or truth.on_ground:
                await b.disarm()
        del loop
        raise StopFlight()

    def _engage(self, est: StateEstimate) -> None:
        """Bumpless: controllers start from the current attitude and thrust."""
        thrust = self._thrust_n if self._thrust_n > 0 else 0.0
        self.c.position.engage(est, thrust, est.roll_rad, est.pitch_rad)
        if self.c.attitude is not None:
            self.c.attitude.engage()
        self._engaged = True

    # ------------------------------------------------------------------ attitude loop
    async def _attitude_loop(self) -> None:
        period = 1.0 / ATTITUDE_RATE_HZ
        loop = asyncio.get_running_loop()
        self._estimator_inline = True
        if hasattr(self.backend, "lockstep_pacing"):
            self.backend.lockstep_pacing = False
        clock = getattr(loop, "lockstep_clock", None)
        send_nowait = getattr(self.backend, "send_motors_nowait", None)
        if clock is not None and send_nowait is not None:
            await self._attitude_lockstep(clock, period, send_nowait)
            return
        t0 = loop.time()
        k = 0
        while not self._done:
            k += 1
            deadline = t0 + k * period
            delay = deadline - loop.time()
            await asyncio.sleep(delay if delay > 0 else 0)
            start = loop.time()
            await self._attitude_step(start)
            self.att_stats.tick(start, deadline, 0.0)

    async def _attitude_lockstep(
        self, clock: Any, period: float, send_nowait: Callable[[MotorCommand], None]
    ) -> None:
        """Lockstep: the attitude loop rides the virtual clock as a periodic callback (a timer
        interrupt): each 2 ms deadline is hit exactly, without an event-loop round trip. This
        task owns it: it lives as long as the loop should, and re-raises its failures."""
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[None] = loop.create_future()
        feed = self._estimator_feed
        compute = self._attitude_compute
        stats = self.att_stats

        def tick(t: float) -> None:
            try:
                feed()
                cmd = compute(t)
                if cmd is not None:
                    send_nowait(cmd)
                stats.tick(t, t)
            except BaseException as exc:  # handed to the owning task, which stops the flight
                clock.remove_periodic(handle)
                if not failed.done():
                    failed.set_exception(exc)

        handle = clock.add_periodic(period, loop.time(), tick)
        try:
            await failed
        finally:
            clock.remove_periodic(handle)

    def _attitude_compute(self, now_s: float) -> MotorCommand | None:
        if not self._autonomous:
            return None
        box = self._mailbox.value
        imu = self.backend.imu.get()
        if box is None or imu is None:
            return None
        _, roll_r, pitch_r, yaw_r, thrust = box
        out = self.c.attitude.step(
            roll_r,
            pitch_r,
            yaw_r,
            imu.roll_rad,
            imu.pitch_rad,
            imu.yaw_rad,
            imu.rate_x_rad_s,
            imu.rate_y_rad_s,
            imu.rate_z_rad_s,
        )
        tr, tp, ty = out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm
        mt = now_s - self._t0_s
        d = self.dist
        if d.has("tau_roll"):
            tr += d.at("tau_roll", mt)
        if d.has("tau_pitch"):
            tp += d.at("tau_pitch", mt)
        if d.has("tau_yaw"):
            ty += d.at("tau_yaw", mt)
        self._last_tau = (tr, tp, ty)
        self._last_att_ude = (out.ude_roll_rad_s2, out.ude_pitch_rad_s2, out.ude_yaw_rad_s2)
        m = self.c.mixer.mix_full(thrust, tr, tp, ty)
        if m.saturated:
            # anti-windup on what the rotors really deliver (the controller's share, without the
            # injected disturbance torques)
            self.c.attitude.report_achieved(
                m.tau_roll_nm - (tr - out.tau_roll_nm),
                m.tau_pitch_nm - (tp - out.tau_pitch_nm),
                m.tau_yaw_nm - (ty - out.tau_yaw_nm),
            )
        return MotorCommand(now_s, m.rotor_speed_rad_s)

    async def _attitude_step(self, now_s: float) -> None:
        if self._estimator_inline:
            self._estimator_feed()
        cmd = self._attitude_compute(now_s)
        if cmd is not None:
            await self.backend.send_motors(cmd)

    def _attitude_step_threadsafe(self, now_s: float) -> None:
        cmd = self._attitude_compute(now_s)
        if cmd is not None:
            self.backend.send_motors_nowait(cmd)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ watchdog
    async def _watchdog_loop(self) -> None:
        """Independent of the position loop: runs the supervisor too, so a stalled position
        loop (or attitude thread) is noticed and autonomy dropped within the rule's deadline."""
        period = 1.0 / WATCHDOG_RATE_HZ
        c = self.c
        while not self._done:
            await asyncio.sleep(period)
            now = self.now()
            if self._att_thread is not None and self._att_thread.error is not None:
                raise RuntimeError(f"attitude thread failed: {self._att_thread.error!r}")
            if now - self.pos_stats.last_tick_s <= 1.5 / POSITION_RATE_HZ:
                continue  # the position loop is alive and runs the supervisor itself
            mt = self.mission_time(now)
            est = c.estimator.estimate(now)
            decision = c.supervisor_update(self._supervisor_inputs(now, est))
            self._apply_decision(mt, decision)
            await self._set_autonomy(bool(decision.autonomous) and self._autonomous_allowed(), mt, est)

    async def _set_autonomy(self, autonomous: bool, mt: float, est: StateEstimate) -> None:
        """Hand control to the pilot at once, or take it back bumplessly (after the gate)."""
        if autonomous == self._was_autonomous:
            self._autonomous = autonomous
            return
        c = self.c
        b = self.backend
        self._was_autonomous = autonomous
        self._autonomous = autonomous
        if not autonomous:
            await b.release_control()
            # the pilot flies: pause the mission clock (the reference is not flown)
            c.runner.hold(mt, est, manual=True)
            c.runner_holding = True
        else:
            if hasattr(b, "resume_control"):
                await b.resume_control()
            self._engage(est)
            # re-plan from where the pilot left the vehicle (no jump), then hold/resume as the
            # supervisor's mode says
            c.runner.resume(mt, est)
            c.runner_holding = False

    # ------------------------------------------------------------------ position loop
    def _supervisor_inputs(self, now_s: float, est: StateEstimate, truth: Any = None) -> Any:
        b = self.backend
        fs = self.flow_source if self.flow_source is not None else b
        flow = fs.flow.get()
        rng = fs.range.get()
        imu = b.imu.get()
        bat = b.battery.get()
        if truth is None:
            truth = b.truth()
        return self.c.make_inputs(
            now_s=self.mission_time(now_s) if not math.isnan(self._t0_s) else 0.0,
            estimate=est,
            flow_age_s=(now_s - flow.timestamp_s) if flow else math.inf,
            range_age_s=(now_s - rng.timestamp_s) if rng else math.inf,
            imu_age_s=(now_s - imu.timestamp_s) if imu else math.inf,
            flow_quality=flow.quality if flow else 0,
            link=b.link.get(),
            rc=b.rc.get(),
            battery_v=bat.voltage_v if bat else math.nan,
            attitude_loop_age_s=((now_s - self.att_stats.last_tick_s) if self.att_stats.ticks else 0.0)
            if b.command_level is CommandLevel.MOTOR
            else None,
            position_loop_age_s=(now_s - self.pos_stats.last_tick_s) if self.pos_stats.ticks else 0.0,
            armed=self._mode != "disarmed",
            on_ground=truth.on_ground if truth is not None else self._mode in ("disarmed", "armed"),
        )

    def _apply_decision(self, mt: float, decision: Any) -> None:
        for ev, detail in decision.events:
            self.event(mt, ev, detail)
            if ev == "failsafe":
                name = detail.split()[0] if detail else detail
                if name not in self.outcome.failsafes:
                    self.outcome.failsafes.append(name)
        self._mode = decision.mode.value if hasattr(decision.mode, "value") else str(decision.mode)

    async def _position_loop(self) -> None:
        c = self.c
        b = self.backend
        loop = asyncio.get_running_loop()
        period = 1.0 / POSITION_RATE_HZ
        t0 = self._t0_s
        k = 0
        level_motor = b.command_level is CommandLevel.MOTOR
        prev_phase = "takeoff"
        deadline_total = c.runner.duration_s() + MAX_FLIGHT_MARGIN_S
        if self.max_duration_s is not None:
            deadline_total = min(deadline_total, self.max_duration_s)
        freeze_windows = c.freeze_windows
        tick_hook = self.hooks.get("position_tick")
        self._was_autonomous = True
        self._autonomous = True
        while not self._done:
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
                    freeze = self.hooks.get("freeze")
                    if freeze is not None:
                        freeze(fz[1] - mt)  # test hook: a real CPU-bound stall of the event loop
                    else:
                        await asyncio.sleep(fz[1] - mt)
                    continue
            if tick_hook is not None:
                tick_hook(mt)  # tests: inject a failure inside a loop task
            est = c.estimator.estimate(now)
            truth = b.truth()
            # ---- safety
            if self._land_requested:
                self._land_requested = False
                self._operator_cmds.append("OPERATOR_LAND")
            while self._operator_cmds:
                cmd = self._operator_cmds.pop(0)
                self._apply_decision(mt, c.supervisor_handle(mt, cmd))
            decision = c.supervisor_update(self._supervisor_inputs(now, est, truth))
            self._apply_decision(mt, decision)
            autonomous = bool(decision.autonomous) and self._autonomous_allowed()
            await self._set_autonomy(autonomous, mt, est)
            mode = self._mode
            if mode == "emergency":
                await b.disarm()
                self._done = True
            if mode == "hold" and not c.runner_holding:
                c.runner.hold(mt, est)
                c.runner_holding = True
            elif mode != "hold" and c.runner_holding and mode in ("mission", "takeoff"):
                c.runner.resume(mt, est)
                c.runner_holding = False
            if mode == "land" and not c.runner_landing and prev_phase != "land":
                c.runner.land_now(mt, est)
                c.runner_landing = True
            # ---- mission
            hover = c.hover_thrust_n
            ms = c.runner.step(mt, est, self._thrust_n, hover)
            if ms.phase != prev_phase:
                self.event(mt, "phase", f"{prev_phase}->{ms.phase} ({ms.segment})")
                if ms.phase == "mission" and prev_phase == "takeoff":
                    self._apply_decision(mt, c.supervisor_handle(mt, "TAKEOFF_DONE"))
                elif ms.phase == "land" and self._mode == "mission":
                    self._apply_decision(mt, c.supervisor_handle(mt, "MISSION_DONE"))
                elif ms.phase == "done":
                    self._apply_decision(mt, c.supervisor_handle(mt, "TOUCHDOWN"))
                    await b.disarm()
                    if self._mode != "disarmed":
                        self._apply_decision(mt, c.supervisor_handle(mt, "DISARM"))
                    c.estimator.set_on_ground(now, True)
                    self.outcome.completed = True
                    self._done = True
                prev_phase = ms.phase
            ref = ms.ref
            self._phase = ms.segment
            # ---- disturbances (events on their edges)
            self._disturbance_events(mt)
            # ---- control
            roll_ref = pitch_ref = yaw_ref = math.nan
            ude = (math.nan, math.nan, math.nan)
            out = None
            if autonomous and not self._done:
                try:
                    out = c.position.step(ref, est)
                except ControlInputError as exc:
                    # a non-finite estimate: keep the last setpoint this tick, never propagate it;
                    # the supervisor's estimator rules decide what to do if it persists
                    self._control_rejects += 1
                    if self._control_rejects == 1 or self._control_rejects % 100 == 0:
                        self.event(mt, "control_input_rejected", f"{exc} (count {self._control_rejects})")
            if out is not None:
                roll_ref = out.roll_ref_rad + (
                    self.dist.at("roll_ref", mt) if self.dist.has("roll_ref") else 0.0
                )
                pitch_ref = out.pitch_ref_rad + (
                    self.dist.at("pitch_ref", mt) if self.dist.has("pitch_ref") else 0.0
                )
                yaw_ref = out.yaw_ref_rad
                self._thrust_n = out.thrust_n
                ude = (out.ude_x_m_s2, out.ude_y_m_s2, out.ude_z_m_s2)
                c.estimator.on_thrust(now, out.thrust_n, c.mass_kg)
                if level_motor:
                    self._mailbox.value = (now, roll_ref, pitch_ref, yaw_ref, out.thrust_n)
                else:
                    await b.send_attitude(
                        AttitudeThrustCommand(now, roll_ref, pitch_ref, yaw_ref, out.thrust_n)
                    )
            self.pos_stats.tick(now, deadline, loop.time() - now)
            self._log_row(mt, ref, est, truth, roll_ref, pitch_ref, ude, autonomous)
            if self.status:
                self._print_status(mt, ref, est)
            if mt > deadline_total and not self._done:
                self.outcome.aborted = f"flight exceeded its time limit ({deadline_total:.0f} s)"
                self.event(mt, "error", self.outcome.aborted)
                self._done = True
        if self.status:
            sys.stderr.write("\n")

    def _autonomous_allowed(self) -> bool:
        return self._mode not in ("manual", "emergency", "disarmed")

    def _disturbance_events(self, mt: float) -> None:
        for d in self.dist.items:
            on = d.active(mt)
            if on != self._dist_state[d.name]:
                self._dist_state[d.name] = on
                self.event(
                    mt,
                    "disturbance_on" if on else "disturbance_off",
                    f"{d.name} point={d.point} kind={d.kind}",
                )

    def _log_row(
        self,
        mt: float,
        ref: Reference,
        est: StateEstimate,
        truth: Any,
        roll_ref: float,
        pitch_ref: float,
        ude: tuple[float, float, float],
        autonomous: bool,
    ) -> None:
        """One CSV row, built directly in the log's column order (this runs at 100 Hz).

        Commands and UDE estimates the stack did not produce this tick (not autonomous, or an
        attitude-level backend without our attitude loop) are empty cells, not NaN."""
        motor = autonomous and self._att_used
        tau: tuple[float | None, ...] = self._last_tau if motor else _NONE3
        aude: tuple[float | None, ...] = self._last_att_ude if motor else _NONE3
        ude_out: tuple[float | None, ...] = ude if autonomous else _NONE3
        rr = roll_ref if autonomous else None
        pr = pitch_ref if autonomous else None
        d = self.dist
        bat = self.backend.battery.get()
        row: list[Any] = [
            mt, self._mode, ref.x_m, ref.y_m, ref.z_m, ref.yaw_rad,
            est.x_m, est.y_m, est.z_m, est.vx_m_s, est.vy_m_s, est.vz_m_s,
            est.roll_rad, est.pitch_rad, est.yaw_rad, rr, pr,
            self._thrust_n if autonomous else None, tau[0], tau[1], tau[2],
            ude_out[0], ude_out[1], ude_out[2], aude[0], aude[1], aude[2],
            est.flow_quality, est.range_m if est.range_m == est.range_m else None,
        ]  # fmt: skip
        if self._log_truth:
            if truth is not None:
                p, v = truth.pos_ned_m, truth.vel_ned_m_s
                row += (p[0], p[1], p[2], v[0], v[1], v[2], truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
            else:
                row += _NONE9
        row += (
            ref.vx_m_s, ref.vy_m_s, ref.vz_m_s, ref.ax_m_s2, ref.ay_m_s2, ref.az_m_s2,
            self._phase, 1 if est.healthy else 0,
            est.rate_x_rad_s, est.rate_y_rad_s, est.rate_z_rad_s,
            d.at("roll_ref", mt), d.at("pitch_ref", mt), d.at("tau_roll", mt), d.at("tau_pitch", mt),
            d.at("tau_yaw", mt), self._force_at("force_x", mt), self._force_at("force_y", mt),
            self._force_at("force_z", mt),
            self.att_stats.rate_hz() if self._att_used else None, self.pos_stats.rate_hz(),
            bat.voltage_v if bat else None,
        )  # fmt: skip
        self.logw.write_row(row)
        self.logw.maybe_flush(time.monotonic())

    def _force_at(self, point: str, mt: float) -> float:
        forces = self.c.force_disturbances
        return forces.at(point, mt) if forces.has(point) else 0.0

    def _print_status(self, mt: float, ref: Reference, est: StateEstimate) -> None:
        wall = time.monotonic()
        if wall - self._last_status_wall < STATUS_PERIOD_S:
            return
        self._last_status_wall = wall
        ex = ref.x_m - est.x_m
        ey = ref.y_m - est.y_m
        ez = ref.z_m - est.z_m
        sys.stderr.write(
            f"\r t={mt:6.1f}s {self._mode:<9} pos=({est.x_m:+.2f},{est.y_m:+.2f},{est.z_m:+.2f}) m "
            f"err={math.sqrt(ex * ex + ey * ey + ez * ez):.3f} m att={self.att_stats.rate_hz():4.0f}Hz "
            f"pos={self.pos_stats.rate_hz():4.0f}Hz q={est.flow_quality:3d}  "
        )
        sys.stderr.flush()
