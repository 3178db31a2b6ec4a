"""The flight: one ``asyncio.TaskGroup`` owns every loop.

Loops (defaults): estimator at sensor rate (woken by each IMU sample), position loop 100 Hz
(estimate -> safety supervisor -> mission -> UDE position controller -> log row), attitude loop
500 Hz (UDE attitude controller -> mixer -> rotor speeds; only for motor-level backends; in
real-time mode it runs on its own thread, see ``attitude_thread.py``), a watchdog at 50 Hz that
notices a stalled loop, plus the backend's and the PX4FLOW source's own I/O tasks.

The controllers are one :class:`~flightstack.control.cascade.Cascade`: the position loop runs
its position step, whose setpoint (one immutable tuple, replaced atomically) the attitude loop
flies with its mixed or thrust-and-torques step. Where the parts live: this module is the
director (:class:`Flight`: pre-arm, arm, start, the end, operator commands, decisions);
``position_loop.py``, ``attitude_loop.py``, ``watchdog.py``, ``safe_path.py`` and ``sensors.py``
hold the loops, the safe path and the sensor feed; ``logrow.py`` builds the log rows,
``status.py`` prints the status line, ``signals.py`` handles the signals; the rates and limits
are in ``timing.py`` and :class:`FlightOutcome` in ``outcome.py`` (both re-exported here).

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
from collections.abc import Callable
from typing import Any

from flightstack.control.blind_descent import BlindDescent
from flightstack.control.cascade import Cascade
from flightstack.core.backend import VehicleBackend
from flightstack.core.disturbances import DisturbanceSet
from flightstack.core.errors import (
    BackendError,
    CommandRejected,
    LinkLost,
    PreArmCheckFailed,
)
from flightstack.core.types import CommandLevel, Reference, StateEstimate
from flightstack.runtime.attitude_loop import AttitudeLoop
from flightstack.runtime.attitude_thread import RealtimeLoopThread
from flightstack.runtime.logrow import LogRowBuilder
from flightstack.runtime.operator import key_reader
from flightstack.runtime.outcome import FlightOutcome, StopFlight, _LoopFailed
from flightstack.runtime.position_loop import PositionLoop
from flightstack.runtime.safe_path import SafePath
from flightstack.runtime.sensors import SensorFeed
from flightstack.runtime.signals import FlightSignals
from flightstack.runtime.stats import LoopStats
from flightstack.runtime.status import StatusLine
from flightstack.runtime.timing import *  # noqa: F403  (re-exported: the runtime's rates and limits)
from flightstack.runtime.timing import (
    ARM_CONFIRM_TIMEOUT_S,
    ATTITUDE_RATE_HZ,
    LINK_FRESH_S,
    MAX_FLIGHT_MARGIN_S,
    POSITION_RATE_HZ,
    PREARM_WAIT_S,
)
from flightstack.runtime.watchdog import Watchdog
from flightstack.safety.land_detector import HoverThrustEstimator, LandDetector

__all__ = ["ATTITUDE_RATE_HZ", "POSITION_RATE_HZ", "Flight", "FlightOutcome", "StopFlight", "_LoopFailed"]

log = logging.getLogger(__name__)


class Flight:
    """Wires estimator, cascade, supervisor, mission runner, backend and log for one flight.

    This class is the director: pre-arm, arm, the loops' start, the end through the safe path,
    the operator's commands, the supervisor's decisions and the event log, and the state they
    share (mode, autonomy, the end reason, mission time). Its parts, one module each, hold a
    reference to it: ``sensors`` (:class:`SensorFeed`), ``pos_loop`` (:class:`PositionLoop`),
    ``att_loop`` (:class:`AttitudeLoop`), ``watchdog`` (:class:`Watchdog`), ``safe``
    (:class:`SafePath`), ``rows`` (:class:`LogRowBuilder`), ``status_line``
    (:class:`StatusLine`) and ``signals`` (:class:`FlightSignals`).
    """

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
        self._land_requested = False
        self._operator_cmds: list[str] = []
        self._done = False
        self._thrust_n = 0.0
        self._mode = "disarmed"
        self._phase = ""
        self._att_thread: RealtimeLoopThread | None = None
        # our attitude loop runs for motor- and torque-level backends
        self._att_used = backend.command_level in (CommandLevel.MOTOR, CommandLevel.TORQUE)
        # lockstep + motor level: once the 500 Hz attitude task runs, it feeds the estimator and
        # paces the simulator itself (see AttitudeLoop.attitude_loop)
        self._estimator_inline = False
        self.dist: DisturbanceSet = components.disturbances
        # ---- what decides on the ground / in the air (never the simulator's truth)
        self.land = LandDetector()
        self.hover = HoverThrustEstimator(components.hover_thrust_n)
        self.blind = BlindDescent()
        self._takeoff_t_s = math.nan  # mission time the take-off started
        #: why the flight ends (set once; the director's safe path acts on it)
        self._end: str | None = None
        self._pos_task: asyncio.Task[None] | None = None
        self._att_task: asyncio.Task[None] | None = None
        self._att_dead = False
        self._stop_asked_wall = math.nan
        self._stop_asked_s = math.nan
        self._deadline_total_s = math.inf
        self._last_ref = Reference(0.0, 0.0, 0.0)
        self._tg: asyncio.TaskGroup
        self._backend_kind = str(getattr(components.supervisor_params, "backend_kind", "sim"))
        # ---- the parts
        self.rows = LogRowBuilder(self)
        self.status_line = StatusLine(self.att_stats, self.pos_stats)
        self.signals = FlightSignals(self)
        self.sensors = SensorFeed(self)
        self.pos_loop = PositionLoop(self)
        self.att_loop = AttitudeLoop(self)
        self.watchdog = Watchdog(self)
        self.safe = SafePath(self)
        if getattr(backend, "allocation_hook", 0) is None:
            # a torque-level backend's allocator reports what it delivered (anti-windup)
            backend.allocation_hook = self.report_allocation  # type: ignore[attr-defined]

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
        self.signals.install(loop)
        keys = key_reader(loop, self.operator) if self.status else contextlib.nullcontext(False)
        keys.__enter__()
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.backend.run())
                if self.flow_source is not None:
                    tg.create_task(self.flow_source.run())
                tg.create_task(self.sensors.estimator_loop())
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
            await self.safe.safe_path()
        except* Exception as ceg:  # a task crashed: the safe path, then report it
            crash = ceg.exceptions[0]
            self.outcome.error = crash
            self.outcome.aborted = f"task crashed: {type(crash).__name__}: {crash}"
            self.event(self._t_rel(), "error", f"task crash: {type(crash).__name__}: {crash}")
            await self.safe.safe_path()
        finally:
            keys.__exit__(None, None, None)
            if self._att_thread is not None:
                self._att_thread.stop()
            self.signals.remove(loop)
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

    def request_stop(self, reason: str = "stopped by operator") -> None:
        """End the flight through the safe path (what SIGTERM does), for a caller that owns the
        signals (``install_signals=False``)."""
        self._request_end(reason, operator="stop")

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

    def _set_mode_direct(self, mode: str, reason: str) -> None:
        if mode != self._mode:
            self.event(self._t_rel(), "mode", f"{self._mode}->{mode}: {reason}")
            self._mode = mode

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
            inputs = self.sensors.supervisor_inputs(self.now(), c.estimator.estimate(self.now()))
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
            0.0, c.supervisor_update(self.sensors.supervisor_inputs(now, c.estimator.estimate(now)))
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
                    "attitude",
                    1.0 / ATTITUDE_RATE_HZ,
                    self.att_loop.attitude_step_threadsafe,
                    self.att_stats,
                )
                self._att_thread.start()
            else:
                self._att_task = tg.create_task(self._guard(self.att_loop.attitude_loop(), "attitude loop"))
        wd = tg.create_task(self._guard(self.watchdog.watchdog_loop(), "watchdog"))
        self._pos_task = tg.create_task(self._guard(self.pos_loop.position_loop(), "position loop"))
        await asyncio.wait({self._pos_task})
        if self._pos_task.cancelled() and self._end is None:
            self._request_end("position loop cancelled")
        # the one safe path, with the backend's I/O still running
        await self.safe.finish()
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

    def _engage(self, est: StateEstimate) -> None:
        """Bumpless: controllers start from the current attitude and thrust."""
        thrust = self._thrust_n if self._thrust_n > 0 else 0.0
        self.cascade.engage(est, thrust, est.roll_rad, est.pitch_rad)
        self._engaged = True

    def report_allocation(self, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float) -> None:
        """A torque-level backend's allocator saturated and delivered these torques [N m]: the
        attitude loop's anti-windup takes the controller's share of them (without injected
        disturbance torques), as it does with the '+' mixer."""
        self.cascade.report_allocation(tau_roll_nm, tau_pitch_nm, tau_yaw_nm)

    def _apply_decision(self, mt: float, decision: Any) -> None:
        for ev, detail in decision.events:
            self.event(mt, ev, detail)
            if ev == "failsafe":
                name = detail.split()[0] if detail else detail
                if name not in self.outcome.failsafes:
                    self.outcome.failsafes.append(name)
        self._mode = decision.mode.value if hasattr(decision.mode, "value") else str(decision.mode)

    def _autonomous_allowed(self) -> bool:
        return self._mode not in ("manual", "emergency", "disarmed")

    def _print_status(self, mt: float, ref: Reference, est: StateEstimate) -> None:
        self.status_line.show(mt, self._mode, ref, est)
