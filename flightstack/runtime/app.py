"""The flight: one ``asyncio.TaskGroup`` owns every loop.

Loops (defaults): estimator at sensor rate (woken by each IMU sample), position loop 100 Hz
(estimate -> safety supervisor -> mission -> UDE position controller -> log row), attitude loop
500 Hz (UDE attitude controller -> mixer -> rotor speeds; only for motor-level backends; in
real-time mode it runs on its own thread, see ``attitude_thread.py``), a watchdog at 50 Hz that
notices a stalled loop, plus the backend's and the PX4FLOW source's own I/O tasks.

Latest-value mailboxes connect the loops, never queues. ``dt`` for the controllers is fixed
at their rates (they are discretised once); sample ages are measured against the sample
timestamps and feed the supervisor's staleness rules.

Ending a flight (docs/safety.md, "Safe path"): every end (normal landing, operator stop, time
limit, a stalled or crashed loop, a link error) goes through one safe path chosen by the
vehicle's state as the land detector (``flightstack/safety/land_detector.py``) sees it, never by
the simulator's truth: on the ground, disarm; in the air, never disarm, stop the motors or
command zero thrust: hand over (PX4: leave offboard to PX4's own failsafe; AscTec: hand serial
control back to the pilot; the simulator: its scripted pilot) or, where nobody else can fly, fly
a blind descent (``flightstack/control/blind_descent.py``) down to the land detector's
``landed`` and then disarm. Every path is bounded in time and logged. The loops catch their own
failures, so the backend's I/O stays alive for the safe path; the watchdog owns the time limit,
the stop signals and position-loop stalls, so none of them depends on the loop that may be
frozen. SIGINT: the first lands now, the second stops through the safe path; SIGTERM stops.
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

from flightstack.control.blind_descent import BlindDescent
from flightstack.control.cascade import Cascade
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
    ThrustTorqueCommand,
)
from flightstack.log.columns import EXTRA_COLUMNS, REQUIRED_COLUMNS, TRUTH_COLUMNS
from flightstack.runtime.attitude_thread import RealtimeLoopThread, take_realtime_events
from flightstack.runtime.operator import key_reader
from flightstack.runtime.stats import LoopStats
from flightstack.safety.land_detector import HoverThrustEstimator, LandDetector, LandState

log = logging.getLogger(__name__)

_NONE3: tuple[None, None, None] = (None, None, None)
_NONE9 = (None,) * 9
_NAN3 = (math.nan, math.nan, math.nan)

G_M_S2 = 9.80665
ATTITUDE_RATE_HZ = 500.0
POSITION_RATE_HZ = 100.0
WATCHDOG_RATE_HZ = 50.0
PREARM_WAIT_S = 3.0  # how long we wait for fresh sensors before refusing to arm
ARM_CONFIRM_TIMEOUT_S = 3.0  # the vehicle must report armed within this
SAFE_STOP_TIMEOUT_S = 2.0  # bound on the safe path's backend calls (hand-over, disarm)
#: bound on a safe-path blind descent (from the fence ceiling at 0.3 m/s plus margin)
SAFE_DESCENT_TIMEOUT_S = 30.0
#: bound on watching the vehicle's own link-loss landing after the link to it was lost
LINK_LOSS_WATCH_S = 30.0
MAX_FLIGHT_MARGIN_S = 120.0  # a mission that overruns its nominal duration by this is aborted
STATUS_PERIOD_S = 0.5
#: a position loop silent this long ends the flight through the safe path (the watchdog)
POSITION_STALL_END_S = 1.0
#: a stop (signal, time limit) the position loop has not acted on within this is enforced by the
#: watchdog, which then cancels the loop
STOP_ENFORCE_S = 0.2
#: take-off confirmation: the land detector must report airborne and the sonar must rise within
#: this of the start of the take-off
TAKEOFF_CONFIRM_S = 5.0
#: after touchdown: how long to wait for the vehicle's own land detector, and to retry a refused
#: disarm (PX4 refuses a disarm until its land detector says landed)
DISARM_RETRY_S = 0.5
DISARM_WAIT_S = 15.0
#: while waiting to disarm on the ground: thrust ramped down at this fraction of hover per second
#: to this fraction of hover (never before the land detector says landed)
TOUCHDOWN_RAMP_FRAC_S = 1.0
#: a link status younger than this is the vehicle's word on its armed state [s]
LINK_FRESH_S = 2.5
#: the hover-thrust estimator learns from this long after the land detector said airborne [s]
HOVER_LEARN_AFTER_S = 0.3
#: one sonar reading held exactly this long in the air marks the sonar stuck [s] (5 periods of
#: a 10 Hz sonar)
SONAR_STUCK_S = 0.5
#: ... while the tracked vertical motion since the reading last changed exceeds this [m] (several
#: 1 cm quantisation steps)
SONAR_STUCK_MOVE_M = 0.08
#: identical consecutive IMU samples that mark the IMU as frozen
IMU_FROZEN_REPEATS = 5
#: the blind descent integrates only IMU samples at most this old [s]
BLIND_IMU_FRESH_S = 0.05
#: an IMU sample older than this (5 attitude periods) is no feedback: the attitude loop stops
#: correcting (torque-free rotor speeds at the commanded thrust) until samples return
IMU_HOLD_AGE_S = 0.01
#: ... or this many of the IMU's own sample periods, for a slower IMU stream (PX4 over DDS: 100 Hz)
IMU_HOLD_PERIODS = 2.5
TOUCHDOWN_IDLE_FRAC = 0.1


class StopFlight(Exception):
    """Raised inside the TaskGroup to end the flight (normal end or stop request)."""


class _LoopFailed(Exception):
    """A loop task failed; carries the original exception (the director runs the safe path)."""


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
        install_signals: bool = True,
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
        #: False: the caller owns the process's signals (the standby daemon) and forwards them
        #: through :meth:`operator` / :meth:`request_stop`; the flight installs no handler
        self.install_signals = install_signals
        self.outcome = FlightOutcome()
        self.att_stats = LoopStats("attitude", 1.0 / ATTITUDE_RATE_HZ)
        self.pos_stats = LoopStats("position", 1.0 / POSITION_RATE_HZ)
        self.est_stats = LoopStats("estimator", 0.0)
        #: the cascade the loops fly: position loop -> setpoint (one immutable tuple, replaced
        #: atomically: the position-loop -> attitude-loop hand-over) -> attitude loop -> mixer or
        #: the vehicle's allocator
        self.cascade = Cascade.of(components.position, components.attitude, components.mixer)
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
        # our attitude loop runs for motor- and torque-level backends
        self._att_used = backend.command_level in (CommandLevel.MOTOR, CommandLevel.TORQUE)
        self._torque_level = backend.command_level is CommandLevel.TORQUE
        # lockstep + motor level: once the 500 Hz attitude task runs, it feeds the estimator and
        # paces the simulator itself (see _attitude_loop)
        self._estimator_inline = False
        self._imu_seq = 0
        self._flow_seq = 0
        self._range_seq = 0
        self._last_status_wall = 0.0
        self.dist: DisturbanceSet = components.disturbances
        self._tau_dist = any(self.dist.has(k) for k in ("tau_roll", "tau_pitch", "tau_yaw"))
        # ---- what decides on the ground / in the air (never the simulator's truth)
        self.land = LandDetector()
        self.hover = HoverThrustEstimator(components.hover_thrust_n)
        self.blind = BlindDescent()
        self._land_state = LandState.LANDED
        self._takeoff_t_s = math.nan  # mission time the take-off started
        self._takeoff_checked = False
        #: why the flight ends (set once; the director's safe path acts on it)
        self._end: str | None = None
        self._pos_task: asyncio.Task[None] | None = None
        self._att_task: asyncio.Task[None] | None = None
        self._att_dead = False
        self._stop_asked_wall = math.nan
        self._stop_asked_s = math.nan
        self._deadline_total_s = math.inf
        self._last_ref = Reference(0.0, 0.0, 0.0)
        self._runner_done = False
        self._touchdown_at_s = math.nan
        self._fresh_range = False
        self._manual_fallback = bool(getattr(components.supervisor_params, "manual_fallback", True))
        if getattr(backend, "allocation_hook", 0) is None:
            # a torque-level backend's allocator reports what it delivered (anti-windup)
            backend.allocation_hook = self.report_allocation  # type: ignore[attr-defined]
        self._disarm_refusals = 0
        self._imu_key: tuple[float, ...] = ()
        self._rng_t = -math.inf
        self._rng_d = math.nan
        self._rng_same_since = -math.inf
        self._rng_moved_m = 0.0
        self._land_t = math.nan
        self._sonar_stuck = False
        self._imu_changed_s = -math.inf
        self._imu_repeats = 0
        self._imu_dt_s = 0.002  # mean IMU sample spacing, learnt (the hold age scales with it)
        self._att_restarts = 0
        self._have_sonar = False
        self._sonar_rose = False
        self._disarm_pending = False
        self._takeoff_done_pending = False
        self._next_disarm_s = -math.inf
        self._tg: asyncio.TaskGroup
        self._backend_kind = str(getattr(components.supervisor_params, "backend_kind", "sim"))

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
        for sig, handler in handlers if sys.platform != "win32" and self.install_signals else []:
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

    def request_stop(self, reason: str = "stopped by operator") -> None:
        """End the flight through the safe path (what SIGTERM does), for a caller that owns the
        signals (``install_signals=False``)."""
        self._request_end(reason, operator="stop")

    def _on_stop_signal(self) -> None:
        self._request_end("stopped by signal", operator="stop")

    def _on_signal(self) -> None:
        self._stop_requests += 1
        if self._stop_requests == 1 and self._autonomous and not self._done and self._end is None:
            self._land_requested = True
            self.outcome.operator_stop = "land_now"
            log.warning("SIGINT: landing now (send it again to stop at once through the safe path)")
        else:
            self._request_end("stopped by signal", operator="stop")

    def _request_end(self, reason: str, *, operator: str | None = None, aborted: bool = True) -> None:
        """Ask the flight to end through the safe path (first reason wins). The position loop acts
        on it at its next tick; the watchdog enforces it if the loop does not."""
        if operator is not None:
            self.outcome.operator_stop = operator
        if self._end is None:
            self._end = reason
            if aborted and self.outcome.aborted is None:
                self.outcome.aborted = reason
            try:
                self._stop_asked_s = self.now()
            except RuntimeError:
                self._stop_asked_s = math.nan
        self._done = True

    async def _safe_path(self) -> None:
        """After the task group ended (the backend's own I/O task failed, or the director did):
        the backend may no longer be serviced, so only bounded one-shot calls are made. On the
        ground (land detector) disarm; in the air hand over (never a disarm in the air)."""
        self._autonomous = False
        if self._att_thread is not None:
            self._att_thread.stop()
        on_ground = self._mode in ("disarmed", "armed") or self.land.state is LandState.LANDED
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                if on_ground:
                    await asyncio.shield(self.backend.disarm())
                    self.outcome.safe_actions.append("disarm_on_ground")
                else:
                    await asyncio.shield(self.backend.release_control())
                    self.outcome.safe_actions.append("hand_over")
                    self.event(
                        self._t_rel(),
                        "safe_path",
                        "in the air: control handed to the pilot / vehicle failsafe",
                    )
        except (TimeoutError, BackendError, OSError) as exc:
            log.warning("safe path incomplete: %s", exc)
            self.event(self._t_rel(), "safe_path", f"incomplete: {type(exc).__name__}: {exc}")
        if on_ground:
            self._set_mode_direct("disarmed", "safe path: on the ground")
        else:
            self._set_mode_direct("manual", "safe path: in the air, handed over")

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
        # a real IMU never repeats a sample exactly: repeats are a frozen sensor, and its age is
        # counted from the last sample that changed (the supervisor's imu_stale, the attitude
        # loop's hold and the blind descent all use it)
        key = (
            imu.rate_x_rad_s,
            imu.rate_y_rad_s,
            imu.rate_z_rad_s,
            imu.acc_x_m_s2,
            imu.acc_y_m_s2,
            imu.acc_z_m_s2,
        )
        if key != self._imu_key:
            self._imu_key = key
            gap = imu.timestamp_s - self._imu_changed_s
            if 0.0 < gap < 0.1:
                self._imu_dt_s += 0.05 * (gap - self._imu_dt_s)
            self._imu_changed_s = imu.timestamp_s
            self._imu_repeats = 0
        else:
            self._imu_repeats += 1
            if self._imu_repeats == IMU_FROZEN_REPEATS:
                self.event(
                    self._t_rel(),
                    "imu_frozen",
                    f"{IMU_FROZEN_REPEATS} identical IMU samples: treated as stale",
                )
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
        # every injected disturbance logs its edges: torque/angle points and force points alike
        self._dist_items = tuple(self.dist.items) + tuple(c.force_disturbances.items)
        self._dist_state = {d.name: False for d in self._dist_items}
        pc = getattr(getattr(c.spec, "sim", None), "payload_change", None)
        self._payload_at_s = float(pc.t_s) if pc is not None else math.inf
        self._payload_kg = float(pc.mass_kg) if pc is not None else 0.0
        # injected faults (simulator backends) log their edges too: (time, event, name)
        edges = []
        for f in getattr(c.spec, "faults", ()):
            edges.append((float(f.start_s), "fault_on", f.name))
            if math.isfinite(f.end_s):
                edges.append((float(f.end_s), "fault_off", f.name))
        self._fault_edges = sorted(edges)
        self._engage(c.estimator.estimate(now))
        self.land.reset_landed(now)
        self._takeoff_t_s = 0.0
        self._tg = tg
        deadline_total = c.runner.duration_s() + MAX_FLIGHT_MARGIN_S
        if self.max_duration_s is not None:
            deadline_total = min(deadline_total, self.max_duration_s)
        self._deadline_total_s = deadline_total
        if self._att_used:
            if self.realtime:
                self._att_thread = RealtimeLoopThread(
                    "attitude", 1.0 / ATTITUDE_RATE_HZ, self._attitude_step_threadsafe, self.att_stats
                )
                self._att_thread.start()
            else:
                self._att_task = tg.create_task(self._guard(self._attitude_loop(), "attitude loop"))
        wd = tg.create_task(self._guard(self._watchdog_loop(), "watchdog"))
        self._pos_task = tg.create_task(self._guard(self._position_loop(), "position loop"))
        await asyncio.wait({self._pos_task})
        if self._pos_task.cancelled() and self._end is None:
            self._request_end("position loop cancelled")
        # the one safe path, with the backend's I/O still running
        await self._finish()
        self._done = True
        wd.cancel()
        del loop
        raise StopFlight()

    async def _guard(self, coro: Any, name: str) -> None:
        """Run a loop; its failure ends the flight through the safe path instead of tearing the
        task group down (the backend's I/O must stay alive for the safe path)."""
        try:
            await coro
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self._loop_failure(name, exc)

    def _loop_failure(self, name: str, exc: BaseException) -> None:
        mt = self._t_rel()
        if name == "attitude loop":
            self._att_dead = True
        if self.outcome.error is None:
            self.outcome.error = exc
        if isinstance(exc, LinkLost):
            self.outcome.link_lost = True
            self.event(mt, "error", f"{type(exc).__name__}: {exc} (in the {name})")
            self._request_end(f"link lost: {exc}", aborted=False)
            return
        if isinstance(exc, BackendError):
            self.event(mt, "error", f"{type(exc).__name__}: {exc} (in the {name})")
            self._request_end(f"{name}: backend error: {exc}")
            return
        self.outcome.aborted = self.outcome.aborted or f"task crashed: {type(exc).__name__}: {exc}"
        self.event(mt, "error", f"task crash: {name}: {type(exc).__name__}: {exc}")
        try:
            self._apply_decision(mt, self.c.supervisor.on_crash(mt, f"{name}: {type(exc).__name__}"))
        except Exception:  # noqa: BLE001 - the safe path must run whatever the supervisor does
            log.exception("supervisor on_crash failed")
        self._request_end(f"task crashed: {name}: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------------ the safe path
    def _vehicle_reports_armed(self, now_s: float) -> bool:
        """The supervisor's ``armed`` input: the vehicle's own report while the link is fresh (a
        vehicle that disarmed itself, e.g. PX4 after landing in a pilot mode, ends the flight);
        with no fresh link, the runtime's own mode (a lost link is not a disarm)."""
        link = self.backend.link.get()
        fresh = link is not None and link.connected and now_s - link.timestamp_s <= LINK_FRESH_S
        if fresh and link is not None:
            return bool(link.armed)
        return self._mode != "disarmed"

    def _vehicle_armed(self) -> bool:
        link = self.backend.link.get()
        return bool(link is not None and link.armed)

    async def _finish(self) -> None:
        """The safe path by state, inside the task group. Bounded; every branch is logged.

        - already disarmed (normal touchdown, the vehicle disarmed itself): nothing;
        - operator kill confirmed (mode emergency): disarm, on purpose;
        - the link to the vehicle is lost: nothing can be commanded; on the simulator the
          vehicle's own link-loss failsafe lands it, and the log keeps running until it disarms;
        - on the ground (land detector ``landed``): disarm;
        - in the air with someone else to fly (hardware: the pilot / the vehicle's own failsafe;
          the simulator with a scripted pilot): hand over, never disarm;
        - in the air with nobody else (simulator without a pilot): blind descent to ``landed``,
          then disarm.
        """
        reason = self._end or "flight ended"
        self._done = True
        if self.outcome.landed_disarmed or (self._mode == "disarmed" and not self._vehicle_armed()):
            return
        if self._mode == "emergency":
            with contextlib.suppress(BackendError, TimeoutError):
                async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                    await self.backend.disarm()
            self.outcome.safe_actions.append("operator_kill")
            return
        if self.outcome.link_lost:
            await self._watch_vehicle_landing(reason)
            return
        if self.land.state is LandState.LANDED:
            if await self._disarm_on_ground(reason):
                return
            await self._hand_over(f"{reason}; disarm not confirmed")
            return
        if self._backend_kind != "sim" or self._manual_fallback:
            await self._hand_over(reason)
            return
        await self._safe_blind_descent(reason)

    async def _disarm_on_ground(self, reason: str) -> bool:
        """Disarm a landed vehicle: wait for the vehicle's own land detector where it has one,
        retry a refusal (PX4: "Disarming denied: not landed") until it disarms, the vehicle
        disarms itself, or ``DISARM_WAIT_S``."""
        mt = self._t_rel()
        self.event(mt, "safe_path", f"on the ground ({reason}): disarm")
        deadline = self.now() + DISARM_WAIT_S
        refusals = 0
        while True:
            if await self._try_disarm():
                self.outcome.safe_actions.append("disarm_on_ground")
                self._safe_row()
                return True
            refusals += 1
            if self.now() > deadline:
                self.event(self._t_rel(), "safe_path", f"disarm not confirmed after {DISARM_WAIT_S:g} s")
                return False
            await asyncio.sleep(DISARM_RETRY_S)

    async def _try_disarm(self) -> bool:
        """One bounded disarm attempt; True once the vehicle is disarmed (by us or by itself)."""
        b = self.backend
        link = b.link.get()
        if link is not None and not link.armed:
            self._disarmed_done()
            return True
        vstate = link.landed_state if link is not None else ""
        if vstate not in ("", "on_ground"):
            return False  # the vehicle's own land detector has not confirmed yet: wait
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                await b.disarm()
        except CommandRejected as exc:
            self._disarm_refusals += 1
            if self._disarm_refusals == 1 or self._disarm_refusals % 10 == 0:
                self.event(
                    self._t_rel(), "disarm_refused", f"{exc} (attempt {self._disarm_refusals}, retrying)"
                )
            return False
        except (TimeoutError, BackendError, OSError) as exc:
            self.event(self._t_rel(), "disarm_refused", f"{type(exc).__name__}: {exc}")
            return False
        self._disarmed_done()
        return True

    def _disarmed_done(self) -> None:
        mt = self._t_rel()
        if self._mode != "disarmed":
            now = self.now()
            self._apply_decision(
                mt, self.c.supervisor_update(self._supervisor_inputs(now, self.c.estimator.estimate(now)))
            )
        if self._mode != "disarmed":
            self._apply_decision(mt, self.c.supervisor_handle(mt, "DISARM"))
            self._set_mode_direct("disarmed", "disarmed on the ground")
        self.c.estimator.set_on_ground(self.now(), True)
        self.outcome.landed_disarmed = True
        self._autonomous = False

    async def _hand_over(self, reason: str) -> None:
        mt = self._t_rel()
        self._autonomous = False
        if self._att_thread is not None:
            self._att_thread.stop()
        who = "the vehicle's own failsafe / the pilot" if self._backend_kind != "sim" else "the pilot"
        self.event(mt, "safe_path", f"in the air ({reason}): never disarm; control handed to {who}")
        self.outcome.safe_actions.append("hand_over")
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                await asyncio.shield(self.backend.release_control())
        except (TimeoutError, BackendError, OSError) as exc:
            self.event(self._t_rel(), "safe_path", f"hand-over incomplete: {type(exc).__name__}: {exc}")
        self._set_mode_direct("manual", f"safe path: {reason}")
        self._safe_row()

    def _safe_row(self) -> None:
        """A log row for the state the safe path left (so the log ends with it)."""
        try:
            now = self.now()
        except RuntimeError:
            return
        if math.isnan(self._t0_s):
            return
        mt = round(now - self._t0_s, 9)
        if self.pos_stats.ticks and mt <= round(self.pos_stats.last_tick_s - self._t0_s, 9):
            mt = round(self.pos_stats.last_tick_s - self._t0_s + 1.0 / POSITION_RATE_HZ, 9)
        est = self.c.estimator.estimate(now)
        self._log_row(mt, self._last_ref, est, self.backend.truth(), math.nan, math.nan, _NAN3, False)

    async def _watch_vehicle_landing(self, reason: str) -> None:
        """The link is lost: the stack cannot command. On the simulator keep the log running
        (bounded) while the vehicle's own link-loss failsafe lands and disarms it."""
        self._autonomous = False
        self._set_mode_direct("manual", f"{reason}: the vehicle's own failsafe flies")
        self.outcome.safe_actions.append("vehicle_failsafe")
        if self._backend_kind != "sim":
            return
        loop = asyncio.get_running_loop()
        t_end = loop.time() + LINK_LOSS_WATCH_S
        period = 1.0 / POSITION_RATE_HZ
        while loop.time() < t_end:
            await asyncio.sleep(period)
            now = loop.time()
            mt = round(now - self._t0_s, 9)
            if not self._estimator_inline or self._att_dead or self._att_task is None:
                self._estimator_feed()
            est = self.c.estimator.estimate(now)
            self._land_update(now, mt, est)
            self._log_row(mt, self._last_ref, est, self.backend.truth(), math.nan, math.nan, _NAN3, False)
            if not self._vehicle_armed():
                self.event(mt, "safe_path", "the vehicle landed and disarmed itself")
                self._set_mode_direct("disarmed", "vehicle disarmed itself")
                self._safe_row()
                return
        self.event(self._t_rel(), "safe_path", f"vehicle still armed after {LINK_LOSS_WATCH_S:g} s")

    async def _safe_blind_descent(self, reason: str) -> None:
        """In the air with nobody else to fly: the blind descent, then disarm. Bounded."""
        loop = asyncio.get_running_loop()
        b = self.backend
        mt = self._t_rel()
        self.event(mt, "safe_path", f"in the air ({reason}), nobody else to fly: blind descent")
        if "blind_descent" not in self.outcome.safe_actions:
            self.outcome.safe_actions.append("blind_descent")
        if self._mode != "land":
            self._set_mode_direct("land", f"safe path: blind descent ({reason})")
        if not self.blind.active:
            self.blind.start(loop.time(), b.imu.get(), None, self._height_hint())
        self._phase = "blind_descent"
        self._autonomous = True
        if self._att_used and not self.realtime and (self._att_task is None or self._att_task.done()):
            if self._att_dead and self._att_restarts >= 1:
                await self._hand_over(f"{reason}; the attitude loop cannot run")
                return
            self._att_restarts += 1
            self._att_dead = False
            self._att_task = self._tg.create_task(self._guard(self._attitude_loop(), "attitude loop"))
        period = 1.0 / POSITION_RATE_HZ
        t_start = loop.time()
        k = 0
        while True:
            k += 1
            delay = t_start + k * period - loop.time()
            await asyncio.sleep(delay if delay > 0 else 0)
            now = loop.time()
            mt = round(now - self._t0_s, 9)
            if not self._estimator_inline or self._att_dead:
                self._estimator_feed()
            est = self.c.estimator.estimate(now)
            self._land_update(now, mt, est)
            if self.land.state is LandState.LANDED and (
                self.land.ever_airborne or self.land.on_ground_confirmed(now)
            ):
                self.event(mt, "safe_path", "blind descent landed")
                if await self._disarm_on_ground("blind descent landed"):
                    self._log_row(mt, self._last_ref, est, b.truth(), math.nan, math.nan, _NAN3, False)
                    return
                await self._hand_over("blind descent landed; disarm not confirmed")
                return
            if self._att_dead and self._att_used:
                await self._hand_over(f"{reason}; the attitude loop failed during the descent")
                return
            try:
                await self._fly_blind(now)
            except BackendError as exc:
                self.event(mt, "error", f"safe path: {type(exc).__name__}: {exc}")
                return
            self._log_row(mt, self._last_ref, est, b.truth(), 0.0, 0.0, _NAN3, True)
            if now - t_start > SAFE_DESCENT_TIMEOUT_S:
                await self._hand_over(f"blind descent not landed within {SAFE_DESCENT_TIMEOUT_S:g} s")
                return

    async def _fly_blind(self, now: float) -> Any:
        """One blind-descent command: level, yaw held, thrust shaped (never zero)."""
        b = self.backend
        fs = self.flow_source if self.flow_source is not None else b
        rng = fs.range.get()
        imu = b.imu.get()
        imu_fresh = imu is not None and now - self._imu_changed_s <= BLIND_IMU_FRESH_S
        cmd = self.blind.step(now, imu, rng, self._fresh_range, self.hover.value_n, imu_fresh)
        self._thrust_n = cmd.thrust_n
        self.c.estimator.on_thrust(now, cmd.thrust_n, self.c.mass_kg)
        if self._att_used:
            self.cascade.hold(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
        else:
            await b.send_attitude(
                AttitudeThrustCommand(now, cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
            )
        return cmd

    def _height_hint(self) -> float | None:
        """Best guess of the height above the floor for bounding a blind descent: the sonar while
        it reads in range, else the fence ceiling (the estimate is not trusted here)."""
        fs = self.flow_source if self.flow_source is not None else self.backend
        rng = fs.range.get()
        if rng is not None and self._fresh_range and rng.min_distance_m < rng.distance_m < rng.max_distance_m:
            return rng.distance_m
        return float(self.c.supervisor_params.fence_alt_max_m)

    def _land_update(self, now: float, mt: float, est: StateEstimate) -> None:
        """Feed the land detector and the hover-thrust estimator; log land-state changes."""
        b = self.backend
        fs = self.flow_source if self.flow_source is not None else b
        imu = b.imu.get()
        rng = fs.range.get()
        fresh = rng is not None and now - rng.timestamp_s <= 0.5
        self._fresh_range = fresh
        if rng is not None:
            self._have_sonar = True
            if fresh and rng.distance_m > rng.min_distance_m + self.land.p.sonar_rise_m:
                self._sonar_rose = True
            if rng.timestamp_s > self._rng_t:
                # a sonar is stuck when it holds one reading while the vehicle moves: the
                # accelerometer-tracked vertical speed (the blind descent's filter) integrated
                # since the reading last changed exceeds SONAR_STUCK_MOVE_M, for at least
                # SONAR_STUCK_S. A steady hover with a quantised sonar holds its reading too,
                # and a PX4FLOW repeats the last reading in every flow message: neither moves.
                self._rng_t = rng.timestamp_s
                if rng.distance_m != self._rng_d:
                    self._rng_d = rng.distance_m
                    self._rng_same_since = rng.timestamp_s
                    self._rng_moved_m = 0.0
                held = rng.timestamp_s - self._rng_same_since
                stuck = (
                    held >= SONAR_STUCK_S
                    and abs(self._rng_moved_m) > SONAR_STUCK_MOVE_M
                    and rng.distance_m > rng.min_distance_m + 0.05
                    and self.land.state is not LandState.LANDED
                )
                if stuck and not self._sonar_stuck:
                    self.event(
                        mt,
                        "sonar_stuck",
                        f"one reading of {rng.distance_m:.3f} m for {held:.2f} s while the vehicle "
                        f"moved {self._rng_moved_m:+.2f} m",
                    )
                self._sonar_stuck = stuck
        dt_land = min(max(now - self._land_t, 0.0), 0.05) if math.isfinite(self._land_t) else 0.0
        self._land_t = now
        self._rng_moved_m += self.blind.vz_m_s * dt_land
        trusted = est.healthy and not getattr(est, "integrity", "") and not self.blind.active
        commanding = self._autonomous and self._mode not in ("disarmed", "manual", "armed")
        thrust = self._thrust_n if commanding and self._thrust_n > 0.0 else math.nan
        link = b.link.get()
        st = self.land.update(
            now,
            imu=imu if now - self._imu_changed_s <= BLIND_IMU_FRESH_S else None,
            thrust_n=thrust,
            hover_thrust_n=self.hover.value_n,
            vz_m_s=est.vz_m_s if trusted else None,
            z_m=est.z_m if trusted else None,
            rng=rng,
            range_fresh=fresh,
            vehicle_landed=link.landed_state if link is not None else "",
        )
        if st.state is not self._land_state:
            self.event(mt, "land_detector", f"{self._land_state.value}->{st.state.value}: {st.detail}")
            if st.airborne and self.hover.samples == 0 and math.isfinite(thrust):
                self.hover.seed(thrust)  # the lift-off thrust: close to the hover thrust
            self._land_state = st.state
        imu_fresh = now - self._imu_changed_s <= BLIND_IMU_FRESH_S
        if imu is not None:
            # learn the hover thrust airborne, clear of the ground (not in the sonar's dead zone:
            # in ground contact the floor carries part of the weight) and only on fresh samples
            # (a stale accelerometer would feed the thrust back to itself)
            in_dead_zone = (
                self._mode == "land"
                and fresh
                and rng is not None
                and rng.distance_m <= rng.min_distance_m + 0.05
            )
            since = self.land.airborne_since_s
            settled = since is not None and now - since >= HOVER_LEARN_AFTER_S
            if st.airborne and settled and math.isfinite(thrust) and imu_fresh and not in_dead_zone:
                self.hover.update(now, thrust, imu)
            if not self.blind.active:
                self.blind.observe(imu)
                self.blind.track(now, imu, rng, fresh, imu_fresh)

    def _engage(self, est: StateEstimate) -> None:
        """Bumpless: controllers start from the current attitude and thrust."""
        thrust = self._thrust_n if self._thrust_n > 0 else 0.0
        self.cascade.engage(est, thrust, est.roll_rad, est.pitch_rad)
        self._engaged = True

    # ------------------------------------------------------------------ attitude loop
    async def _attitude_loop(self) -> None:
        period = 1.0 / ATTITUDE_RATE_HZ
        loop = asyncio.get_running_loop()
        self._estimator_inline = True
        if hasattr(self.backend, "lockstep_pacing"):
            self.backend.lockstep_pacing = False
        clock = getattr(loop, "lockstep_clock", None)
        send_nowait = getattr(
            self.backend, "send_thrust_torque_nowait" if self._torque_level else "send_motors_nowait", None
        )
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

    async def _attitude_lockstep(self, clock: Any, period: float, send_nowait: Callable[[Any], None]) -> None:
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

    def _attitude_compute(self, now_s: float) -> MotorCommand | ThrustTorqueCommand | None:
        if not self._autonomous:
            return None
        cas = self.cascade
        sp = cas.setpoint  # one snapshot: the position loop replaces it, maybe from another thread
        imu = self.backend.imu.get()
        if sp is None or imu is None:
            return None
        if now_s - self._imu_changed_s > max(IMU_HOLD_AGE_S, IMU_HOLD_PERIODS * self._imu_dt_s):
            # no attitude feedback: a controller fed a frozen attitude winds up and flips the
            # vehicle; equal torque-free rotor speeds at the commanded thrust keep it as it is
            self._last_tau = (0.0, 0.0, 0.0)
            if self._torque_level:
                return ThrustTorqueCommand(now_s, sp.thrust_n, 0.0, 0.0, 0.0)
            return MotorCommand(now_s, cas.mixer.mix_full(sp.thrust_n, 0.0, 0.0, 0.0).rotor_speed_rad_s)
        off = None
        if self._tau_dist:
            mt = now_s - self._t0_s
            d = self.dist
            off = (
                d.at("tau_roll", mt) if d.has("tau_roll") else 0.0,
                d.at("tau_pitch", mt) if d.has("tau_pitch") else 0.0,
                d.at("tau_yaw", mt) if d.has("tau_yaw") else 0.0,
            )
        if self._torque_level:
            # the vehicle's allocator turns these into rotor commands; what it achieved comes
            # back through :meth:`report_allocation` (anti-windup), as the mixer's does here
            t = cas.torque_step(imu, off, sp)
            a = t.attitude
            self._last_tau = (t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm)
            self._last_att_ude = (a.ude_roll_rad_s2, a.ude_pitch_rad_s2, a.ude_yaw_rad_s2)
            return ThrustTorqueCommand(now_s, t.thrust_n, t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm)
        # the mixer's delivered torques go back to the anti-windup inside the cascade
        m = cas.attitude_step(imu, off, sp)
        a = m.attitude
        self._last_tau = (m.tau_roll_nm, m.tau_pitch_nm, m.tau_yaw_nm)
        self._last_att_ude = (a.ude_roll_rad_s2, a.ude_pitch_rad_s2, a.ude_yaw_rad_s2)
        return MotorCommand(now_s, m.rotor_speed_rad_s)

    def report_allocation(self, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float) -> None:
        """A torque-level backend's allocator saturated and delivered these torques [N m]: the
        attitude loop's anti-windup takes the controller's share of them (without injected
        disturbance torques), as it does with the '+' mixer."""
        self.cascade.report_allocation(tau_roll_nm, tau_pitch_nm, tau_yaw_nm)

    async def _attitude_step(self, now_s: float) -> None:
        if self._estimator_inline:
            self._estimator_feed()
        cmd = self._attitude_compute(now_s)
        if cmd is None:
            return
        if isinstance(cmd, ThrustTorqueCommand):
            await self.backend.send_thrust_torque(cmd)  # type: ignore[attr-defined]
        else:
            await self.backend.send_motors(cmd)

    def _attitude_step_threadsafe(self, now_s: float) -> None:
        cmd = self._attitude_compute(now_s)
        if cmd is None:
            return
        if isinstance(cmd, ThrustTorqueCommand):
            self.backend.send_thrust_torque_nowait(cmd)  # type: ignore[attr-defined]
        else:
            self.backend.send_motors_nowait(cmd)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ watchdog
    async def _watchdog_loop(self) -> None:
        """Independent of the position loop. It owns what must work when that loop is frozen:

        - the flight's time limit (``--max-duration`` or the mission's duration plus a margin);
        - stop requests (signals, the time limit): a loop that has not acted on one within
          ``STOP_ENFORCE_S`` is cancelled, and the director runs the safe path;
        - stalls: a position loop silent for ``POSITION_STALL_END_S`` ends the flight through the
          safe path; a shorter silence runs the supervisor here, so its ``loop_stalled`` rule
          still drops autonomy within the rule's deadline.
        """
        period = 1.0 / WATCHDOG_RATE_HZ
        c = self.c
        while True:
            await asyncio.sleep(period)
            now = self.now()
            mt = self.mission_time(now)
            if self._att_thread is not None and self._att_thread.error is not None:
                raise RuntimeError(f"attitude thread failed: {self._att_thread.error!r}")
            pos = self._pos_task
            if pos is None or pos.done():
                if self._done:
                    return
                continue
            last = self.pos_stats.last_tick_s if self.pos_stats.ticks else self._t0_s
            age = now - last
            if mt > self._deadline_total_s and self._end is None:
                msg = f"flight exceeded its time limit ({self._deadline_total_s:.0f} s)"
                self.event(mt, "error", msg)
                self._request_end(msg)
            if self._end is not None:
                asked = self._stop_asked_s if math.isfinite(self._stop_asked_s) else now
                if now - asked > STOP_ENFORCE_S and age > STOP_ENFORCE_S:
                    self.event(
                        mt, "watchdog", f"position loop did not stop within {STOP_ENFORCE_S:g} s: cancelled"
                    )
                    pos.cancel()
                continue
            if age > POSITION_STALL_END_S:
                msg = f"position loop stalled ({age:.2f} s silent)"
                self.event(mt, "error", f"{msg}: ending the flight through the safe path")
                self._request_end(msg)
                pos.cancel()
                continue
            if age <= 1.5 / POSITION_RATE_HZ or self._disarm_pending:
                # the position loop is alive and runs the supervisor itself; or it is waiting on
                # a disarm after touchdown, when a hand-over (the supervisor, now disarmed, says
                # not autonomous) would put PX4 into a land mode that refuses the disarm
                continue
            est = c.estimator.estimate(now)
            decision = c.supervisor_update(self._supervisor_inputs(now, est))
            self._apply_decision(mt, decision)
            autonomous = bool(decision.autonomous) and self._autonomous_allowed()
            await self._set_autonomy(autonomous, mt, est)
            if autonomous and getattr(decision, "blind", False):
                # the position loop is stalled and nobody else can fly: the last setpoint is
                # stale, so the watchdog flies the blind descent until the loop returns or the
                # flight ends
                self._land_update(now, mt, est)
                if not self.blind.active:
                    self.blind.start(now, self.backend.imu.get(), None, self._height_hint())
                    self._phase = "blind_descent"
                    self.event(mt, "blind_descent", f"start (watchdog): {decision.reason}")
                    if "blind_descent" not in self.outcome.safe_actions:
                        self.outcome.safe_actions.append("blind_descent")
                with contextlib.suppress(BackendError):
                    await self._fly_blind(now)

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
    def _supervisor_inputs(self, now_s: float, est: StateEstimate) -> Any:
        b = self.backend
        fs = self.flow_source if self.flow_source is not None else b
        flow = fs.flow.get()
        rng = fs.range.get()
        imu = b.imu.get()
        bat = b.battery.get()
        return self.c.make_inputs(
            now_s=self.mission_time(now_s) if not math.isnan(self._t0_s) else 0.0,
            estimate=est,
            flow_age_s=(now_s - flow.timestamp_s) if flow else math.inf,
            range_age_s=(now_s - rng.timestamp_s) if rng else math.inf,
            # from the last sample that changed: a frozen IMU repeating itself is a stale one
            imu_age_s=(now_s - self._imu_changed_s) if imu else math.inf,
            flow_quality=flow.quality if flow else 0,
            link=b.link.get(),
            rc=b.rc.get(),
            battery_v=bat.voltage_v if bat else math.nan,
            attitude_loop_age_s=((now_s - self.att_stats.last_tick_s) if self.att_stats.ticks else 0.0)
            if self._att_used
            else None,
            position_loop_age_s=(now_s - self.pos_stats.last_tick_s) if self.pos_stats.ticks else 0.0,
            armed=self._vehicle_reports_armed(now_s),
            # the land detector's state: the simulator's truth never decides anything
            on_ground=self.land.state is LandState.LANDED,
            sonar_stuck=self._sonar_stuck,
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
        level_motor = self._att_used
        prev_phase = "takeoff"
        freeze_windows = c.freeze_windows
        tick_hook = self.hooks.get("position_tick")
        take_events = getattr(c.estimator, "take_events", None)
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
            if self._att_thread is not None:
                for kind, detail in take_realtime_events():  # SCHED_FIFO / mlock granted or refused
                    self.event(mt, kind, detail)
            if take_events is not None:
                for row in take_events():
                    # (t_s, name, detail) or (name, detail): logged at this tick's mission time
                    self.event(mt, str(row[-2]), str(row[-1]))
            truth = b.truth()  # for the log only
            self._land_update(now, mt, est)
            if self._disarm_pending:
                await self._disarm_tick(now, mt, est, truth)
                continue
            # ---- safety
            if self._land_requested:
                self._land_requested = False
                self._operator_cmds.append("OPERATOR_LAND")
            while self._operator_cmds:
                cmd = self._operator_cmds.pop(0)
                if cmd == "OPERATOR_LAND" and self.outcome.operator_stop is None:
                    self.outcome.operator_stop = "land_now"
                self._apply_decision(mt, c.supervisor_handle(mt, cmd))
            decision = c.supervisor_update(self._supervisor_inputs(now, est))
            self._apply_decision(mt, decision)
            autonomous = bool(decision.autonomous) and self._autonomous_allowed()
            await self._set_autonomy(autonomous, mt, est)
            mode = self._mode
            if mode == "emergency":
                # only the operator's confirmed kill leads here: the motors stop on purpose
                await b.disarm()
                self._request_end("operator kill")
                break
            if mode == "disarmed":
                self._request_end("the vehicle disarmed itself")
                break
            blind = bool(getattr(decision, "blind", False))
            if blind and not self.blind.active:
                self.blind.start(now, b.imu.get(), None, self._height_hint())
                self._phase = "blind_descent"
                self.event(mt, "blind_descent", f"start: {decision.reason}")
                if "blind_descent" not in self.outcome.safe_actions:
                    self.outcome.safe_actions.append("blind_descent")
            if not blind:
                if mode == "hold" and not c.runner_holding:
                    c.runner.hold(mt, est)
                    c.runner_holding = True
                elif mode != "hold" and c.runner_holding and mode in ("mission", "takeoff"):
                    c.runner.resume(mt, est)
                    c.runner_holding = False
                if mode == "land" and not c.runner_landing and prev_phase != "land":
                    c.runner.land_now(mt, est)
                    c.runner_landing = True
            # ---- take-off confirmation and touchdown: the land detector decides
            if await self._takeoff_check(now, mt, mode):
                continue
            landed = self.land.state is LandState.LANDED and (
                self.land.ever_airborne or (blind and self.land.on_ground_confirmed(now))
            )
            if landed and mode in ("takeoff", "mission", "hold", "land"):
                self._touchdown(now, mt, mode, est)
                await self._disarm_tick(now, mt, est, truth)
                continue
            # ---- mission
            ms = c.runner.step(mt, est, self._thrust_n, c.hover_thrust_n)
            if ms.phase != prev_phase and not blind:
                self.event(mt, "phase", f"{prev_phase}->{ms.phase} ({ms.segment})")
                if ms.phase in ("mission", "land", "done") and self._mode == "takeoff":
                    # take-off done (also for a mission that goes straight from take-off to land),
                    # once the land detector confirmed it: until then the mode stays take-off
                    if self._takeoff_checked and not self.outcome.takeoff_failed:
                        self._apply_decision(mt, c.supervisor_handle(mt, "TAKEOFF_DONE"))
                    else:
                        self._takeoff_done_pending = True
                if ms.phase in ("land", "done") and self._mode in ("mission", "hold"):
                    self._apply_decision(mt, c.supervisor_handle(mt, "MISSION_DONE"))
                if ms.phase == "done":
                    # the runner's touchdown rule is only a candidate: the land detector confirms
                    self._runner_done = True
                    self.event(
                        mt,
                        "touchdown_candidate",
                        "landing reference on the ground; waiting for the land detector",
                    )
                prev_phase = ms.phase
            ref = ms.ref
            self._last_ref = ref
            if not blind:
                self._phase = ms.segment
            # ---- disturbances (events on their edges)
            self._disturbance_events(mt)
            # ---- control
            roll_ref = pitch_ref = yaw_ref = math.nan
            ude = (math.nan, math.nan, math.nan)
            out = None
            if autonomous and not self._done and blind:
                bc = await self._fly_blind(now)
                roll_ref, pitch_ref = bc.roll_rad, bc.pitch_rad
            elif autonomous and not self._done:
                d = self.dist
                try:
                    out = self.cascade.position_step(
                        ref,
                        est,
                        d.at("roll_ref", mt) if d.has("roll_ref") else 0.0,
                        d.at("pitch_ref", mt) if d.has("pitch_ref") else 0.0,
                        # the landing reference is on the ground: the thrust only comes down from
                        # here (an estimate whose height is off must not lift a landed vehicle)
                        self._thrust_n if self._runner_done else math.inf,
                    )
                except ControlInputError as exc:
                    # a non-finite estimate: keep the last setpoint this tick, never propagate it;
                    # the supervisor's estimate_untrusted rule takes over if it persists
                    self._control_rejects += 1
                    if self._control_rejects == 1 or self._control_rejects % 100 == 0:
                        self.event(mt, "control_input_rejected", f"{exc} (count {self._control_rejects})")
            if out is not None:
                # the step's angles with the injected offsets, as the attitude loop flies them
                roll_ref, pitch_ref, yaw_ref, _ = self.cascade.references
                self._thrust_n = out.thrust_n
                self.blind.observe_command(now, out.roll_ref_rad, out.pitch_ref_rad)
                ude = (out.ude_x_m_s2, out.ude_y_m_s2, out.ude_z_m_s2)
                c.estimator.on_thrust(now, out.thrust_n, c.mass_kg)
                if not level_motor:  # motor level: the attitude loop flies the cascade's setpoint
                    await b.send_attitude(
                        AttitudeThrustCommand(now, roll_ref, pitch_ref, yaw_ref, out.thrust_n)
                    )
            self.pos_stats.tick(now, deadline, loop.time() - now)
            self._log_row(mt, ref, est, truth, roll_ref, pitch_ref, ude, autonomous)
            if self.status:
                self._print_status(mt, ref, est)
        if self.status:
            sys.stderr.write("\n")

    async def _takeoff_check(self, now: float, mt: float, mode: str) -> bool:
        """Take-off confirmation: airborne (land detector) and the sonar risen within
        ``TAKEOFF_CONFIRM_S`` of the take-off, else the take-off failed. On the ground that
        ends the flight there (disarm); in the air (airborne but the sonar never rose) a blind
        descent. Returns True when this tick was spent on it."""
        if self._takeoff_checked or mode not in ("takeoff", "mission", "hold"):
            return False
        airborne = self.land.ever_airborne
        sonar_ok = self._sonar_rose or not self._have_sonar
        if airborne and sonar_ok:
            self._takeoff_checked = True
            self.event(
                mt,
                "takeoff_confirmed",
                f"airborne and sonar risen {mt - self._takeoff_t_s:.2f} s after take-off",
            )
            if self._takeoff_done_pending and self._mode == "takeoff":
                self._takeoff_done_pending = False
                self._apply_decision(mt, self.c.supervisor_handle(mt, "TAKEOFF_DONE"))
            return False
        if mt - self._takeoff_t_s < TAKEOFF_CONFIRM_S:
            return False
        self._takeoff_checked = True
        why = "never airborne" if not airborne else "the sonar did not rise"
        detail = (
            f"{why} {TAKEOFF_CONFIRM_S:g} s after take-off (thrust {self._thrust_n:.2f} N, "
            f"hover estimate {self.hover.value_n:.2f} N)"
        )
        self.outcome.takeoff_failed = f"take-off failed: {detail}"
        self.event(mt, "takeoff_failed", detail)
        if self.land.state is LandState.LANDED:
            self._apply_decision(mt, self.c.supervisor_handle(mt, "DISARM", "take-off failed"))
            self._disarm_pending = True
            self._request_end(f"take-off failed: {why}", aborted=False)
            self._done = False  # keep ticking until the disarm is confirmed
            return True
        self._apply_decision(mt, self.c.supervisor.request_blind_descent(mt, f"take-off failed: {why}"))
        return False

    def _touchdown(self, now: float, mt: float, mode: str, est: StateEstimate) -> None:
        """The land detector says landed: the flight is over; disarm (with retries)."""
        c = self.c
        normal = mode == "land" and not self.blind.active
        detail = f"landed in {mode}" + ("" if normal else " (not the planned landing)")
        self.event(mt, "touchdown", detail)
        self._touchdown_at_s = mt
        self._apply_decision(mt, c.supervisor_handle(mt, "TOUCHDOWN"))
        if mode in ("takeoff", "mission", "hold") and self.outcome.aborted is None:
            self.outcome.aborted = f"landed unexpectedly in {mode}"
        if normal:
            self.outcome.completed = self.outcome.aborted is None
        self._disarm_pending = True
        self._next_disarm_s = -math.inf

    async def _disarm_tick(self, now: float, mt: float, est: StateEstimate, truth: Any) -> None:
        """After touchdown: keep the last (low) setpoint flowing, try to disarm every
        ``DISARM_RETRY_S`` until the vehicle is disarmed or ``DISARM_WAIT_S`` passed."""
        if now >= self._next_disarm_s:
            self._next_disarm_s = now + DISARM_RETRY_S
            if await self._try_disarm():
                self._disarm_pending = False
                self._log_row(mt, self._last_ref, est, truth, math.nan, math.nan, _NAN3, False)
                self._done = True
                return
            if math.isfinite(self._touchdown_at_s) and mt - self._touchdown_at_s > DISARM_WAIT_S:
                self._disarm_pending = False
                self._request_end("landed, but the vehicle did not disarm")
                return
        if not math.isfinite(self._touchdown_at_s):
            self._touchdown_at_s = mt
        # on the ground (land detector): ramp the thrust down to near idle, so a vehicle with its
        # own land detector (PX4: about 0.1 of its hover thrust) can confirm the landing
        floor = TOUCHDOWN_IDLE_FRAC * self.hover.value_n
        self._thrust_n = max(
            floor, self._thrust_n - TOUCHDOWN_RAMP_FRAC_S * self.hover.value_n / POSITION_RATE_HZ
        )
        b = self.backend
        sp = self.cascade.setpoint
        yaw = sp.yaw_rad if sp is not None else est.yaw_rad
        if self._att_used:
            self.cascade.hold(0.0, 0.0, yaw, self._thrust_n)
        elif self._autonomous:
            with contextlib.suppress(BackendError):
                await b.send_attitude(AttitudeThrustCommand(now, 0.0, 0.0, yaw, self._thrust_n))
        self.pos_stats.tick(now, now, 0.0)
        self._log_row(mt, self._last_ref, est, truth, math.nan, math.nan, _NAN3, False)

    def _autonomous_allowed(self) -> bool:
        return self._mode not in ("manual", "emergency", "disarmed")

    def _disturbance_events(self, mt: float) -> None:
        while self._fault_edges and self._fault_edges[0][0] <= mt:
            _, kind, name = self._fault_edges.pop(0)
            self.event(mt, kind, name)
        if mt >= self._payload_at_s:
            self._payload_at_s = math.inf
            verb = "added" if self._payload_kg > 0 else "dropped"
            self.event(mt, "payload", f"{abs(self._payload_kg):g} kg {verb}")
        for d in self._dist_items:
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
