"""PX4 offboard backend through MAVSDK 4.1 (``mavsdk.asyncio``): ``--backend px4:<mavsdk url>``.

The companion computer runs the estimator and the UDE position loop and streams roll/pitch/yaw
+ thrust setpoints; PX4's attitude controller is the inner loop (``CommandLevel.ATTITUDE``).
Design, PX4 rules and measured figures: docs/px4.md. In short:

- **Links.** :class:`drivers.px4_watchdog.VehicleLink` (a thread) owns the vehicle's link at the
  user's URL and forwards everything to MAVSDK on a loopback port; MAVSDK (connected with
  ``add_any_connection``/``first_autopilot``, the 4.x form of ``System().connect``) does
  discovery, ``action.arm/disarm``, ``offboard.set_attitude``/``set_attitude_rate``,
  ``offboard.start`` and the parameter reads. Telemetry is decoded by the link thread straight
  into the ``Latest`` streams (documented choice: one decode, vehicle timestamps, no FIFO
  queues, alive while the event loop is blocked). ImuSample: ATTITUDE (angles, rates) plus the
  newest HIGHRES_IMU specific force; the timestamp is the vehicle's ``time_boot_ms`` mapped onto
  the flight clock.
- **PX4's offboard rules.** ``arm()`` reads and judges the loss/override parameters
  (:func:`drivers.px4_params.check_offboard_params`), streams setpoints for
  ``offboard_prestream_s``, switches to OFFBOARD and then arms *in* OFFBOARD (PX4's HOLD/POSCTL
  cannot arm without a PX4 position, and arming in offboard needs the stream: observed quirk 1);
  every step is confirmed from the heartbeat, not just the ACK; refusals and timeouts raise
  :class:`CommandRejected` with the vehicle's own MAV_RESULT and STATUSTEXT.
- **Leaving offboard** (pilot switch, PX4 failsafe) is seen on the heartbeat by the link thread,
  which closes the setpoint gate at once (the stack stops commanding within one frame) and
  publishes ``LinkStatus.autonomy_accepted = False`` (``rc.override`` when it was a pilot mode).
- **Watchdog.** The link thread switches the vehicle out of OFFBOARD when setpoints stop or go
  stale for ``watchdog_timeout_s``, the event loop being blocked included.
- **Where control goes.** ``release_control()`` and the watchdog use the same chain:
  ``companion`` position source (PX4 has no position estimate): ALTCTL, then LAND (which PX4
  flies as a level descent without a position); ``vehicle`` source: HOLD, then LAND. Take-off,
  landing and the stack's own failsafe landings stay in offboard on the stack's estimate.
- **Thrust.** ``thrust_norm = thrust_n * hover_norm / (mass_kg g)``; ``hover_norm`` starts at
  ``hover_thrust_norm`` (default: PX4's ``MPC_THR_HOVER``) and is refined by
  :class:`HoverThrustEstimator`, which runs in every flight; the estimate is in
  ``link_stats()["hover_thrust_norm"]`` and each change of more than 0.01 is logged as a
  ``px4_hover_thrust`` event. By default the refined value is applied at the next ``arm()``:
  changing the newton-to-PX4 gain during a flight is a slow ramp disturbance to the stack's own
  integrating z loop (Case II, 30 s: z RMSE 0.010 m with the value fixed in flight, 0.020 m when
  the map follows a 20 s estimate, 0.029 m with a 1.5 s one; docs/px4.md).
  ``hover_thrust_online=True`` makes the map follow the estimate during the flight.
- **Vehicle position source.** ``local_position`` carries LOCAL_POSITION_NED as a
  :class:`StateEstimate` (PX4's EKF2 position/velocity, attitude from the newest ATTITUDE, no
  covariance: ``pos_std_m`` stays 0) for PX4 vehicles whose EKF2 fuses flow, vision or GPS.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from mavsdk import LogLevel, log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.offboard import Attitude, AttitudeRate, OffboardAsync, OffboardError
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.autopilot import Autopilot

from drivers.px4_params import (
    OFFBOARD_CHECK_PARAMS,
    POSITION_SOURCES,
    PX4_PARAMS,
    ParamFinding,
    Px4Mode,
    check_offboard_params,
)
from drivers.px4_watchdog import Gate, LinkSinks, VehicleLink, mavlink2
from flightstack.core.bus import Latest
from flightstack.core.errors import (
    BackendError,
    BackendUnreachable,
    CommandRejected,
    ConfigError,
    LinkLost,
    PreArmCheckFailed,
)
from flightstack.core.rotation import wrap_pi
from flightstack.core.types import (
    AttitudeThrustCommand,
    BatterySample,
    CommandLevel,
    FlowSample,
    ImuSample,
    LinkStatus,
    MotorCommand,
    RangeSample,
    RcSample,
    StateEstimate,
    TruthSample,
)

log = logging.getLogger(__name__)

G_M_S2 = 9.80665
RAD_TO_DEG = 180.0 / math.pi
PRESTREAM_RATE_HZ = 50.0  # setpoints before OFFBOARD (PX4 needs > 2 Hz; observed scripts used 50)
RESUME_STREAM_RATE_HZ = 100.0  # the position loop's own rate
STATE_POLL_S = 0.005  # heartbeat-confirmation polling
MAV_LANDED_STATE_IN_AIR = 2
HOVER_LOG_STEP_NORM = 0.01  # log the hover-thrust estimate when it moves by this much
MAX_SPOOLUP_WAIT_S = 5.0  # COM_SPOOLUP_TIME's own maximum
RATE_WINDOW_S = 1.0  # setpoint rate: sends in the last second
SLOW_CALL_MS = 20.0  # a set_attitude await longer than this is counted (it delays the position loop)
MAVSDK_DRAIN_S = 4.0  # close() waits this long for MAVSDK calls in flight (its retries take ~3 s)
SILENT_LINK_S = 0.2  # a vehicle streaming 250 Hz telemetry that says nothing this long is gone
STATUSTEXT_WAIT_S = 0.05  # how long a refusal waits for the vehicle's reason text
MIN_HOVER_LEARN_S = 3.0  # flight time the estimate needs before it is applied at an arming
FALLBACK_CHAINS: dict[str, tuple[Px4Mode, ...]] = {
    # PX4 has no position estimate: Altitude mode flies on baro with the pilot's sticks; where
    # the pilot's RC is missing PX4 refuses ALTCTL and LAND descends level (PX4's DESCEND).
    "companion": (Px4Mode.ALTCTL, Px4Mode.LAND),
    # PX4's EKF2 has a position: HOLD stays put; LAND if HOLD is refused.
    "vehicle": (Px4Mode.HOLD, Px4Mode.LAND),
}


def _result_name(result: int) -> str:
    enum = mavlink2.enums["MAV_RESULT"].get(result)
    return enum.name.removeprefix("MAV_RESULT_") if enum is not None else f"MAV_RESULT({result})"


def _mavsdk_log(level: LogLevel, message: str, file: str | None, line: int) -> bool:
    py_level = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO}.get(
        level, logging.WARNING
    )
    logging.getLogger("mavsdk").log(py_level, "%s", message)
    return True  # MAVSDK's own printing off: its output goes through logging


_mavsdk_log_routed = False


def _retrieve(task: asyncio.Future[Any]) -> None:
    if not task.cancelled():
        task.exception()  # consumed: an abandoned call's error is not worth a warning at exit


# ----------------------------------------------------------------------------- hover thrust


class HoverThrustEstimator:
    """Online estimate of the normalised thrust that hovers the vehicle (pure, time passed in).

    PX4 maps normalised thrust linearly to force, and the accelerometer measures that force as
    specific force along body z: ``-acc_z m = thrust_norm T_max``. With the stack's nominal mass
    the hover value is therefore ``h = m g / T_max = g thrust_norm / (-acc_z)``, independent of
    tilt and of vertical acceleration. Both signals are low-passed with ``signal_tau_s`` (to line
    the thrust command up with the motors' response), the ratio is averaged with ``tau_s``, and
    the result is kept within ``bound_frac`` of the prior. Mass or thrust mismatch therefore
    shows up as a hover value that makes the vehicle respond as if it had its nominal mass.

    Only samples taken in free flight count (the caller says ``in_air``); on the ground the
    accelerometer reads gravity whatever the command.
    """

    __slots__ = (
        "airborne_s",
        "prior_norm",
        "value",
        "tau_s",
        "signal_tau_s",
        "bound_frac",
        "samples",
        "_cmd",
        "_acc",
        "_t",
    )

    def __init__(
        self, prior_norm: float, *, tau_s: float = 5.0, signal_tau_s: float = 0.3, bound_frac: float = 0.5
    ):
        if not 0.05 <= prior_norm <= 0.95:
            raise ConfigError(
                f"hover thrust prior must be in [0.05, 0.95], got {prior_norm!r}", "hover_thrust_norm"
            )
        self.prior_norm = prior_norm
        self.value = prior_norm
        self.tau_s = tau_s
        self.signal_tau_s = signal_tau_s
        self.bound_frac = bound_frac
        self.samples = 0
        self.airborne_s = 0.0  # flight time the estimate has learned from
        self._cmd: float | None = None
        self._acc = 0.0
        self._t = 0.0

    def update(self, t_s: float, thrust_norm: float, acc_z_frd_m_s2: float, in_air: bool) -> float:
        """Feed one (command, accelerometer) pair at ``t_s``; returns the current estimate."""
        if not (in_air and math.isfinite(thrust_norm) and math.isfinite(acc_z_frd_m_s2)):
            self._cmd = None  # restart the signal filters after a gap
            return self.value
        if self._cmd is None:
            self._cmd, self._acc, self._t = thrust_norm, acc_z_frd_m_s2, t_s
            return self.value
        dt = t_s - self._t
        if not 0.0 < dt < 0.5:
            self._cmd, self._acc, self._t = thrust_norm, acc_z_frd_m_s2, t_s
            return self.value
        self._t = t_s
        a = dt / (self.signal_tau_s + dt)
        self._cmd += a * (thrust_norm - self._cmd)
        self._acc += a * (acc_z_frd_m_s2 - self._acc)
        f = -self._acc
        if f < 0.25 * G_M_S2 or self._cmd < 0.02:
            return self.value  # near free fall or idle: the ratio means nothing
        meas = G_M_S2 * self._cmd / f
        b = dt / (self.tau_s + dt)
        lo = max(0.05, self.prior_norm * (1.0 - self.bound_frac))
        hi = min(0.95, self.prior_norm * (1.0 + self.bound_frac))
        self.value = min(hi, max(lo, self.value + b * (meas - self.value)))
        self.samples += 1
        self.airborne_s += dt
        return self.value


# ----------------------------------------------------------------------------- the backend


class Px4Backend:
    """:class:`~flightstack.core.backend.VehicleBackend` for PX4 in offboard attitude mode.

    Parameters
    ----------
    url : MAVSDK connection URL of the vehicle (``udpin://0.0.0.0:14540``, ``serial:///dev/ttyACM0:921600``)
    clock : the flight clock as a callable, safe to call from any thread (real time:
        ``time.monotonic``, which is what the runtime's event loop uses)
    position_source : ``companion`` (the stack's PX4FLOW estimator flies; PX4 has no position)
        or ``vehicle`` (PX4's EKF2 has one: ``local_position`` is filled and HOLD is the fallback)
    hover_thrust_norm : prior for the normalised hover thrust; None reads ``MPC_THR_HOVER``
    mass_kg : the stack's nominal vehicle mass [kg]
    watchdog_timeout_s : setpoints stopped or stale this long -> leave OFFBOARD
    link_timeout_s : no frame from the vehicle this long -> link lost
    connect_timeout_s : how long ``connect`` waits for an autopilot heartbeat
    command_timeout_s : bound on each MAVSDK command and parameter read
    confirm_timeout_s : how long an accepted command may take to show on the heartbeat
    offboard_prestream_s : setpoint stream before ``offboard.start()`` when arming
    resume_prestream_s : the same for ``resume_control`` (short: the runtime awaits it in its
        position loop), streamed at 100 Hz
    setpoint_type : ``attitude`` (``offboard.set_attitude``) or ``attitude_rate``
        (``set_attitude_rate`` with body rates ``rate_gain_1_s * attitude error`` + yaw-rate feed-forward)
    rate_gain_1_s : attitude-error gain for ``attitude_rate`` [1/s] (PX4's MC_ROLL_P default 6.5)
    check_params : read and judge PX4's offboard-loss/override parameters before arming
    strict_params : treat every parameter warning as a refusal
    estimate_hover_thrust : run the online hover-thrust estimate
    hover_thrust_online : map with the estimate as it evolves in flight (default: apply it at the
        next ``arm()``; see the module docstring for why)
    wait_spoolup : ``arm()`` returns only after PX4's ``COM_SPOOLUP_TIME`` (streaming idle meanwhile)
    signing_key : 32-byte MAVLink 2 key; the vehicle link is then signed both ways (docs/px4.md)
    offboard_switch_channel : RC channel of the pilot's offboard switch (PX4's RC_MAP_OFFB_SW,
        default 5); after a takeover, ``rc.override`` clears when the pilot flips it back, and
        ``resume_control`` is allowed again. None: a takeover holds until the next arming
    on_event : ``on_event(kind, detail)`` for the runtime's event log (called on the event loop)
    """

    name = "px4"
    command_level = CommandLevel.ATTITUDE

    def __init__(
        self,
        url: str,
        *,
        clock: Callable[[], float] = time.monotonic,
        position_source: str = "companion",
        hover_thrust_norm: float | None = None,
        mass_kg: float,
        watchdog_timeout_s: float = 0.3,
        link_timeout_s: float = 0.5,
        connect_timeout_s: float = 10.0,
        command_timeout_s: float = 3.0,
        confirm_timeout_s: float = 1.5,
        offboard_prestream_s: float = 0.3,
        resume_prestream_s: float = 0.06,
        setpoint_type: str = "attitude",
        rate_gain_1_s: float = 6.5,
        check_params: bool = True,
        strict_params: bool = False,
        estimate_hover_thrust: bool = True,
        hover_thrust_online: bool = False,
        wait_spoolup: bool = True,
        signing_key: bytes | None = None,
        offboard_switch_channel: int | None = 5,
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        if position_source not in POSITION_SOURCES:
            raise ConfigError(
                f"position source must be one of {POSITION_SOURCES}, not {position_source!r}",
                where="--backend px4:...?position=",
            )
        if setpoint_type not in ("attitude", "attitude_rate"):
            raise ConfigError(f"setpoint_type must be attitude or attitude_rate, not {setpoint_type!r}")
        if not (math.isfinite(mass_kg) and mass_kg > 0):
            raise ConfigError(f"mass must be > 0 kg, got {mass_kg!r}", where="mass_kg")
        for field, v in (
            ("watchdog_timeout_s", watchdog_timeout_s),
            ("link_timeout_s", link_timeout_s),
            ("connect_timeout_s", connect_timeout_s),
            ("command_timeout_s", command_timeout_s),
            ("confirm_timeout_s", confirm_timeout_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be > 0 s, got {v!r}", where=field)
        for field, v in (
            ("offboard_prestream_s", offboard_prestream_s),
            ("resume_prestream_s", resume_prestream_s),
        ):
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"must be >= 0 s, got {v!r}", where=field)
        if hover_thrust_norm is not None and not 0.05 <= hover_thrust_norm <= 0.95:
            raise ConfigError(
                f"must be in [0.05, 0.95], got {hover_thrust_norm!r}", where="hover_thrust_norm"
            )
        self.url = url
        self.clock = clock
        self.position_source = position_source
        self.mass_kg = mass_kg
        self.watchdog_timeout_s = watchdog_timeout_s
        self.link_timeout_s = link_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.command_timeout_s = command_timeout_s
        self.confirm_timeout_s = confirm_timeout_s
        self.offboard_prestream_s = offboard_prestream_s
        self.resume_prestream_s = resume_prestream_s
        self.setpoint_type = setpoint_type
        self.rate_gain_1_s = rate_gain_1_s
        self.check_params = check_params
        self.strict_params = strict_params
        self.estimate_hover_thrust = estimate_hover_thrust
        self.hover_thrust_online = hover_thrust_online
        self.wait_spoolup = wait_spoolup
        self.signing_key = signing_key
        self.offboard_switch_channel = offboard_switch_channel
        self.on_event = on_event
        self.fallback_chain = FALLBACK_CHAINS[position_source]
        self._hover_prior = hover_thrust_norm
        self.hover: HoverThrustEstimator | None = (
            HoverThrustEstimator(hover_thrust_norm) if hover_thrust_norm is not None else None
        )
        self._hover_logged = math.nan
        self.hover_applied_norm: float | None = hover_thrust_norm  # what the newton map uses

        self.imu: Latest[ImuSample] = Latest()
        self.flow: Latest[FlowSample] = Latest()  # the PX4FLOW comes through the --flow source
        self.range: Latest[RangeSample] = Latest()
        self.rc: Latest[RcSample] = Latest()
        self.battery: Latest[BatterySample] = Latest()
        self.link: Latest[LinkStatus] = Latest()
        self.local_position: Latest[StateEstimate] = Latest()

        self.param_values: dict[str, float] = {}
        self.param_findings: tuple[ParamFinding, ...] = ()
        self.events: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=256)
        self._link: VehicleLink | None = None
        self._mavsdk: Mavsdk | None = None
        self._system: Any = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._sync_offboard: Any = None
        self._param: ParamAsync | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[tuple[str, str]] | None = None
        self._closed = False
        self._inflight: set[asyncio.Future[Any]] = set()
        self._last_link_stats: dict[str, float] = {}
        self._last_norm = 0.0
        self._n = {
            "setpoints_sent": 0,
            "setpoints_gated": 0,
            "setpoints_invalid": 0,
            "setpoint_errors": 0,
            "setpoint_slow_calls": 0,
        }
        self._call_max_ms = 0.0
        self._sp_times: collections.deque[float] = collections.deque(maxlen=2000)  # last sends, for the rate

    # ------------------------------------------------------------------ events
    def _on_link_event(self, kind: str, detail: str) -> None:
        """Called from the link thread: hand over to the event loop."""
        loop, q = self._loop, self._queue
        if loop is None or q is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(q.put_nowait, (kind, detail))
        except RuntimeError:  # loop closed between the check and the call
            pass

    def _event(self, kind: str, detail: str) -> None:
        self.events.append((self.clock(), kind, detail))
        lvl = (
            logging.WARNING
            if kind in ("px4_link_lost", "px4_watchdog_trip", "px4_param_refused")
            else logging.INFO
        )
        log.log(lvl, "%s: %s", kind, detail)
        if self.on_event is not None:
            self.on_event(kind, detail)

    def rc_channels_norm(self) -> tuple[float, ...]:
        """Every raw RC channel in 0..1, in channel order (NaN: unused); () before the first
        RC_CHANNELS (the standby daemon's start switch reads it)."""
        link = self._link
        return link.rc_channels_norm if link is not None else ()

    # ------------------------------------------------------------------ lifecycle
    async def connect(self) -> None:
        """Open the vehicle link, start MAVSDK on it and wait for the autopilot's heartbeat.

        Raises
        ------
        BackendUnreachable
            The link cannot be opened, or no PX4 autopilot heartbeat within ``connect_timeout_s``.
        """
        if self._link is not None:
            return
        global _mavsdk_log_routed
        if not _mavsdk_log_routed:
            log_subscribe(_mavsdk_log)
            _mavsdk_log_routed = True
        self._loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue()
        sinks = LinkSinks(self.imu, self.rc, self.battery, self.link, self.local_position)
        link = VehicleLink(
            self.url,
            sinks=sinks,
            clock=self.clock,
            watchdog_timeout_s=self.watchdog_timeout_s,
            link_timeout_s=self.link_timeout_s,
            fallback_chain=self.fallback_chain,
            on_event=self._on_link_event,
            signing_key=self.signing_key,
            offboard_switch_channel=self.offboard_switch_channel,
        )
        link.start()  # BackendUnreachable if the device cannot be opened
        self._link = link
        try:
            self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            try:
                await self._mavsdk.add_any_connection(link.mavsdk_url)
            except MavsdkConnectionError as exc:
                raise BackendUnreachable(f"MAVSDK could not open its link: {exc}") from exc
            # MAVSDK discovers on a heartbeat: wait for the vehicle's first, then replay it.
            deadline = time.monotonic() + self.connect_timeout_s
            while link.state.heartbeats == 0 and time.monotonic() < deadline:
                if link.error is not None:
                    raise BackendUnreachable(f"vehicle link failed: {link.error}")
                await asyncio.sleep(0.01)
            if link.state.heartbeats == 0:
                raise BackendUnreachable(
                    f"no autopilot heartbeat on {self.url} within {self.connect_timeout_s:g} s"
                )
            link.replay_heartbeat()
            system = await self._mavsdk.first_autopilot(timeout_s=max(0.5, deadline - time.monotonic()))
            if system is None:
                raise BackendUnreachable(
                    f"MAVSDK found no autopilot on {self.url} within {self.connect_timeout_s:g} s"
                )
            self._system = system
            autopilot = await system.autopilot_type()
            if autopilot != Autopilot.PX4:
                self._event(
                    "px4_autopilot", f"autopilot reports {autopilot}, not PX4: mode encoding assumed PX4"
                )
            self._action = ActionAsync(system)
            self._offboard = OffboardAsync(system)
            # the wrapped synchronous plugin of mavsdk 4.1.0 (pinned), for the non-blocking setpoint call
            plugin = getattr(self._offboard, "_plugin", None)
            self._sync_offboard = plugin if hasattr(plugin, "set_attitude") else None
            self._param = ParamAsync(system)
        except BaseException:
            await self._teardown()
            raise
        st = link.state
        self._event("px4_connected", f"{self.url}: {st.mode_name}, {'armed' if st.armed else 'disarmed'}")

    async def run(self) -> None:
        """The backend's own task: turns link-thread events into log events and errors.

        Raises LinkLost when the vehicle goes silent, BackendError when the link thread fails.
        """
        if self._queue is None or self._link is None:
            raise BackendError("run() before connect()")
        q = self._queue
        while True:
            kind, detail = await q.get()
            if kind == "link_lost":
                self._event("px4_link_lost", detail)
                raise LinkLost(f"PX4 link lost ({self.url}): {detail}")
            if kind == "error":
                self._event("px4_link_error", detail)
                raise BackendError(f"PX4 link thread failed: {detail}")
            if kind != "connected":  # connect() reports that itself
                self._event(f"px4_vehicle_{kind}" if kind in ("armed", "disarmed") else f"px4_{kind}", detail)

    async def close(self) -> None:
        """Idempotent and bounded: closes the gate, MAVSDK and the link thread."""
        if self._closed:
            return
        self._closed = True
        if self._link is not None:
            self._link.close_gate("backend closed")
        if self._n["setpoint_slow_calls"]:
            log.warning(
                "%d set_attitude calls took over %.0f ms (max %.1f ms): the position loop was delayed",
                self._n["setpoint_slow_calls"],
                SLOW_CALL_MS,
                self._call_max_ms,
            )
        await self._teardown()

    async def _teardown(self) -> None:
        if self._inflight:  # let MAVSDK finish what it is doing (its own timeouts bound it)
            _, pending = await asyncio.wait(set(self._inflight), timeout=MAVSDK_DRAIN_S)
            for task in pending:
                task.add_done_callback(_retrieve)
            if pending:
                log.warning("%d MAVSDK call(s) still running at close", len(pending))
        for plugin in (self._action, self._offboard, self._param):
            if plugin is not None:
                plugin.destroy()
        self._action = self._offboard = self._param = None
        self._sync_offboard = None
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            loop = asyncio.get_running_loop()
            try:
                async with asyncio.timeout(2.0):
                    await loop.run_in_executor(None, m.destroy)
            except TimeoutError:
                log.warning("MAVSDK did not shut down within 2 s")
        link, self._link = self._link, None
        if link is not None:
            link.stop()
            self._last_link_stats = link.stats()  # link_stats() after close still reports the link

    # ------------------------------------------------------------------ helpers
    def _require(self) -> VehicleLink:
        link = self._link
        if link is None or self._offboard is None or self._action is None:
            raise BackendError("PX4 backend is not connected")
        if not link.state.connected:
            raise LinkLost(f"PX4 link lost ({self.url}): {link.state.mode_name or 'no heartbeat'}")
        return link

    async def _wait_state(self, link: VehicleLink, pred: Callable[[Any], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            if pred(link.state):
                return True
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(STATE_POLL_S)

    async def _rejected(
        self, command: str, mav_cmd: int, since_s: float, mavsdk_result: str, extra: str = ""
    ) -> CommandRejected:
        """The error for a refused command: the vehicle's own MAV_RESULT and STATUSTEXT."""
        link = self._link
        raw = link.ack_since(mav_cmd, since_s) if link is not None else None
        result = _result_name(raw) if raw is not None else mavsdk_result
        texts = link.statustexts_since(since_s) if link is not None else []
        deadline = time.monotonic() + STATUSTEXT_WAIT_S
        while link is not None and raw is not None and not texts and time.monotonic() < deadline:
            await asyncio.sleep(STATE_POLL_S)  # PX4 may send its reason just after the ACK
            texts = link.statustexts_since(since_s)
        parts = [f"mavsdk {mavsdk_result}"] + ([extra] if extra else []) + texts
        return CommandRejected(command, result, "; ".join(parts))

    def _idle_attitude(self, thrust_norm: float) -> Attitude:
        imu = self.imu.get()
        yaw = imu.yaw_rad if imu is not None else 0.0
        return Attitude(0.0, 0.0, yaw * RAD_TO_DEG, thrust_norm)

    async def _prestream(
        self, att: Attitude, seconds: float | None = None, rate_hz: float = PRESTREAM_RATE_HZ
    ) -> None:
        assert self._offboard is not None
        n = max(1, int(round((self.offboard_prestream_s if seconds is None else seconds) * rate_hz)))
        for i in range(n):
            await self._offboard.set_attitude(att)
            if i + 1 < n:
                await asyncio.sleep(1.0 / rate_hz)

    async def _start_offboard(self, link: VehicleLink) -> None:
        assert self._offboard is not None
        since = time.monotonic()
        try:
            await self._mavsdk_call(self._offboard.start())
        except OffboardError as exc:
            raise await self._rejected(
                "offboard", mavlink2.MAV_CMD_DO_SET_MODE, since, exc.result.name
            ) from exc
        except TimeoutError as exc:
            raise await self._rejected("offboard", mavlink2.MAV_CMD_DO_SET_MODE, since, "TIMEOUT") from exc
        if not await self._wait_state(link, lambda s: s.mode is Px4Mode.OFFBOARD, self.confirm_timeout_s):
            raise await self._rejected(
                "offboard",
                mavlink2.MAV_CMD_DO_SET_MODE,
                since,
                "ACCEPTED",
                f"heartbeat still {link.state.mode_name} after {self.confirm_timeout_s:g} s",
            )

    async def _spool_up(self, link: VehicleLink, spoolup_s: float) -> None:
        """Stream idle until PX4's COM_SPOOLUP_TIME has passed since arming.

        PX4 ignores the setpoints for that long after arming (px4-offboard-observed.md); waiting
        here means the stack's take-off (and its mission clock) starts when PX4 flies them.
        """
        assert self._offboard is not None
        idle = self._idle_attitude(0.0)
        end = time.monotonic() + max(0.0, min(spoolup_s, MAX_SPOOLUP_WAIT_S))
        while time.monotonic() < end:
            s = link.state
            if not (s.armed and s.mode is Px4Mode.OFFBOARD):
                raise CommandRejected(
                    "arm",
                    "NOT_CONFIRMED",
                    f"vehicle {s.mode_name}, {'armed' if s.armed else 'disarmed'} during spool-up",
                )
            await self._offboard.set_attitude(idle)
            await asyncio.sleep(max(0.0, min(1.0 / PRESTREAM_RATE_HZ, end - time.monotonic())))

    async def _arm_disarm_call(self, command: str, coro: Any) -> float:
        """Run MAVSDK's arm or disarm; a refusal or timeout raises CommandRejected with the
        vehicle's own answer. Returns the time the command went out (for later refusals)."""
        since = time.monotonic()
        mav_cmd = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        try:
            await self._mavsdk_call(coro)
        except ActionError as exc:
            raise await self._rejected(command, mav_cmd, since, exc.result.name) from exc
        except TimeoutError as exc:
            raise await self._rejected(command, mav_cmd, since, "TIMEOUT") from exc
        return since

    async def _mavsdk_call(self, coro: Any) -> Any:
        """Await one blocking MAVSDK call, giving up after ``command_timeout_s``.

        MAVSDK runs each call on the event loop's default executor; a call we stop waiting for
        keeps its thread until MAVSDK's own timeout ends it, and after ``Mavsdk.destroy()`` it
        would never return (the process would then hang at exit). So the call runs as a task
        kept in ``_inflight``, and ``close()`` waits for those before destroying MAVSDK.
        """
        task = asyncio.ensure_future(coro)  # bounded by MAVSDK's own timeouts; drained in close()
        self._inflight.add(task)
        task.add_done_callback(self._inflight.discard)
        done, _ = await asyncio.wait({task}, timeout=self.command_timeout_s)
        if not done:
            task.add_done_callback(_retrieve)
            raise TimeoutError(f"MAVSDK call did not return within {self.command_timeout_s:g} s")
        return task.result()

    async def _read_param(self, name: str) -> float:
        assert self._param is not None
        spec = PX4_PARAMS[name]
        if spec.is_int:
            return float(await self._mavsdk_call(self._param.get_param_int(name)))
        return float(await self._mavsdk_call(self._param.get_param_float(name)))

    async def _read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        out: dict[str, float] = {}
        for name in names:
            try:
                out[name] = await self._read_param(name)
            except (ParamError, TimeoutError) as exc:
                result = getattr(exc, "result", None)
                self._event(
                    "px4_param_unreadable", f"{name}: {result.name if result is not None else 'TIMEOUT'}"
                )
                if result is None or result.name == "TIMEOUT":
                    break  # the vehicle does not answer: the rest would time out too, one by one
        self.param_values.update(out)
        return out

    # ------------------------------------------------------------------ VehicleBackend
    async def arm(self) -> None:
        """Check PX4's parameters, stream setpoints, enter OFFBOARD, arm: each confirmed on the heartbeat.

        Raises
        ------
        PreArmCheckFailed
            A parameter would not give the loss/override behaviour this stack assumes, or the
            hover thrust is unknown.
        CommandRejected
            OFFBOARD or arming was refused or timed out (``result`` is the vehicle's MAV_RESULT).
        LinkLost
            No link to the vehicle.
        """
        link = self._require()
        assert self._action is not None
        st = link.state
        if st.armed and st.mode is Px4Mode.OFFBOARD and link.gate is Gate.ENGAGED:
            return
        names: tuple[str, ...] = OFFBOARD_CHECK_PARAMS if self.check_params else ()
        if self._hover_prior is None:
            names = names + ("MPC_THR_HOVER",)
        if self.wait_spoolup:
            names = names + ("COM_SPOOLUP_TIME",)
        values = await self._read_params(names)
        if self.check_params:
            self.param_findings = check_offboard_params(
                values, position_source=self.position_source, strict=self.strict_params
            )
            refused = [f for f in self.param_findings if f.verdict == "refuse"]
            for f in self.param_findings:
                if f.verdict == "warn":
                    self._event("px4_param_warning", f"{f.name}={f.value:g}: {f.reason}")
            if refused:
                detail = "; ".join(f"{f.name}={f.value}: {f.reason}" for f in refused)
                self._event("px4_param_refused", detail)
                raise PreArmCheckFailed("px4_params", detail)
        if self._hover_prior is None:
            h = values.get("MPC_THR_HOVER")
            if h is None or not 0.05 <= h <= 0.95:
                raise PreArmCheckFailed("px4_hover_thrust", f"MPC_THR_HOVER unreadable or implausible ({h})")
            self._hover_prior = h
            self.hover = HoverThrustEstimator(h)
            self.hover_applied_norm = h
            self._event("px4_hover_thrust", f"prior {h:.3f} from MPC_THR_HOVER")
        est = self.hover
        if est is not None and not self.hover_thrust_online and est.airborne_s >= MIN_HOVER_LEARN_S:
            if self.hover_applied_norm is None or abs(est.value - self.hover_applied_norm) >= 1e-4:
                self._event(
                    "px4_hover_thrust",
                    f"applying {est.value:.3f} learned in flight (was {self.hover_applied_norm})",
                )
            self.hover_applied_norm = est.value
        link.prestream()
        try:
            await self._prestream(self._idle_attitude(0.0))
            if link.state.mode is not Px4Mode.OFFBOARD:
                await self._start_offboard(link)
            since = await self._arm_disarm_call("arm", self._action.arm())
            ok = await self._wait_state(
                link, lambda s: s.armed and s.mode is Px4Mode.OFFBOARD, self.confirm_timeout_s
            )
            if not ok:
                s = link.state
                raise await self._rejected(
                    "arm",
                    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                    since,
                    "ACCEPTED",
                    f"heartbeat shows {'armed' if s.armed else 'disarmed'} {s.mode_name} "
                    f"after {self.confirm_timeout_s:g} s",
                )
            if self.wait_spoolup:
                await self._spool_up(
                    link, values.get("COM_SPOOLUP_TIME", PX4_PARAMS["COM_SPOOLUP_TIME"].default)
                )
        except BaseException:
            link.close_gate("arming failed")
            raise
        link.engage(time.monotonic())
        self._event(
            "px4_engaged", f"armed in OFFBOARD, flying our setpoints ({self.position_source} position source)"
        )

    async def disarm(self) -> None:
        """Disarm (PX4 refuses in the air: CommandRejected with its TEMPORARILY_REJECTED)."""
        link = self._link
        if link is None or self._action is None:
            return
        if not link.state.connected:
            link.close_gate("link lost")
            raise LinkLost(f"PX4 link lost ({self.url}): cannot disarm")
        if not link.state.armed:
            link.close_gate("disarmed")
            return
        since = await self._arm_disarm_call("disarm", self._action.disarm())
        if not await self._wait_state(link, lambda s: not s.armed, self.confirm_timeout_s):
            raise await self._rejected(
                "disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, since, "ACCEPTED", "heartbeat still armed"
            )
        link.close_gate("disarmed")
        self._event("px4_disarmed", link.state.mode_name)

    async def send_motors(self, cmd: MotorCommand) -> None:
        raise CommandRejected(
            "send_motors", "UNSUPPORTED", "PX4 offboard takes attitude setpoints (command_level ATTITUDE)"
        )

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None:
        """One setpoint to PX4 (``offboard.set_attitude`` or ``set_attitude_rate``).

        Dropped and counted, never raised, when the gate is closed (the vehicle left offboard,
        the watchdog tripped, control was released) or the command is not finite.
        """
        link = self._link
        off = self._offboard
        if link is None or off is None or link.gate not in (Gate.PRESTREAM, Gate.ENGAGED):
            self._n["setpoints_gated"] += 1
            return
        vals = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
        if not all(math.isfinite(v) for v in vals) or (
            cmd.yaw_rate_rad_s is not None and not math.isfinite(cmd.yaw_rate_rad_s)
        ):
            self._n["setpoints_invalid"] += 1
            return
        norm = cmd.thrust_n * self._hover_norm() / (self.mass_kg * G_M_S2)
        norm = 0.0 if norm < 0.0 else 1.0 if norm > 1.0 else norm
        now_mono = time.monotonic()
        link.feed(now_mono, now_mono - (self.clock() - cmd.timestamp_s))
        t_call = time.perf_counter()
        try:
            sp: Attitude | AttitudeRate = (
                Attitude(
                    cmd.roll_rad * RAD_TO_DEG, cmd.pitch_rad * RAD_TO_DEG, cmd.yaw_rad * RAD_TO_DEG, norm
                )
                if self.setpoint_type == "attitude"
                else self._rate_setpoint(cmd, norm)
            )
            sync = self._sync_offboard
            if sync is not None:
                # MAVSDK's set_attitude only queues a frame (a few us, never blocks on the vehicle);
                # the asyncio wrapper would send it through the default executor: two thread
                # hand-offs and GIL acquisitions per setpoint, and a rare 50-100 ms wait for a
                # worker on a loaded 2-core machine, which stalls the position loop.
                if isinstance(sp, Attitude):
                    sync.set_attitude(sp)
                else:
                    sync.set_attitude_rate(sp)
            elif isinstance(sp, Attitude):
                await off.set_attitude(sp)
            else:
                await off.set_attitude_rate(sp)
        except OffboardError as exc:
            self._n["setpoint_errors"] += 1
            log.debug("set_attitude failed: %s", exc)
            return
        self._n["setpoints_sent"] += 1
        call_ms = (time.perf_counter() - t_call) * 1e3
        if call_ms > self._call_max_ms:
            self._call_max_ms = call_ms
        if call_ms > SLOW_CALL_MS:
            self._n["setpoint_slow_calls"] += 1
        self._sp_times.append(now_mono)
        self._last_norm = norm
        self._update_hover(norm)

    def _hover_norm(self) -> float:
        if self.hover_thrust_online and self.hover is not None:
            return self.hover.value
        if self.hover_applied_norm is not None:
            return self.hover_applied_norm
        return PX4_PARAMS["MPC_THR_HOVER"].default

    def _rate_setpoint(self, cmd: AttitudeThrustCommand, norm: float) -> AttitudeRate:
        imu = self.imu.get()
        if imu is None:
            return AttitudeRate(0.0, 0.0, 0.0, norm)
        k = self.rate_gain_1_s
        p = k * (cmd.roll_rad - imu.roll_rad)
        q = k * (cmd.pitch_rad - imu.pitch_rad)
        r = k * wrap_pi(cmd.yaw_rad - imu.yaw_rad) + (cmd.yaw_rate_rad_s or 0.0)
        return AttitudeRate(p * RAD_TO_DEG, q * RAD_TO_DEG, r * RAD_TO_DEG, norm)

    def _update_hover(self, norm: float) -> None:
        est = self.hover
        link = self._link
        if est is None or link is None or not self.estimate_hover_thrust:
            return
        imu = self.imu.get()
        st = link.state
        in_air = st.armed and st.landed_state == MAV_LANDED_STATE_IN_AIR and link.gate is Gate.ENGAGED
        if imu is None:
            return
        v = est.update(imu.timestamp_s, norm, imu.acc_z_m_s2, in_air)
        if not abs(v - self._hover_logged) < HOVER_LOG_STEP_NORM:
            self._hover_logged = v
            self._event("px4_hover_thrust", f"{v:.3f} (prior {est.prior_norm:.3f}, {est.samples} samples)")

    async def release_control(self) -> None:
        """Stop commanding at once and take the vehicle out of OFFBOARD down the fallback chain.

        Bounded by ``confirm_timeout_s``. Raises CommandRejected when the vehicle answers but no
        fallback mode was accepted, LinkLost when it does not answer because it went silent.
        """
        link = self._link
        if link is None:
            return
        link.close_gate("released")
        st = link.state
        if not st.connected or not st.armed or st.mode is not Px4Mode.OFFBOARD:
            return
        fut = link.request_modes(self.fallback_chain, "release_control")
        deadline = time.monotonic() + self.confirm_timeout_s
        while not fut.done():
            silent_s = time.monotonic() - link.state.rx_s
            if silent_s > SILENT_LINK_S:
                raise LinkLost(f"PX4 link lost ({self.url}): no frame for {silent_s * 1e3:.0f} ms")
            if time.monotonic() > deadline:
                raise CommandRejected("release_control", "TIMEOUT", f"vehicle still {link.state.mode_name}")
            await asyncio.sleep(STATE_POLL_S)
        try:
            mode = fut.result()
        except RuntimeError as exc:
            raise CommandRejected("release_control", "REFUSED", str(exc)) from exc
        self._event("px4_released", f"vehicle now {mode}")

    async def resume_control(self) -> None:
        """Re-enter OFFBOARD after a release, or after a pilot takeover once the pilot has flipped
        the offboard switch back (PILOT_HAS_CONTROL while they have not)."""
        link = self._require()
        st = link.state
        if link.gate is Gate.ENGAGED and st.mode is Px4Mode.OFFBOARD:
            return
        if not st.armed:
            raise CommandRejected("resume_control", "NOT_ARMED", st.mode_name)
        if link.pilot_override:
            raise CommandRejected("resume_control", "PILOT_HAS_CONTROL", st.mode_name)
        hover = self._hover_norm()
        imu = self.imu.get()
        att = (
            Attitude(imu.roll_rad * RAD_TO_DEG, imu.pitch_rad * RAD_TO_DEG, imu.yaw_rad * RAD_TO_DEG, hover)
            if imu
            else self._idle_attitude(hover)
        )
        link.prestream()
        try:
            # short and fast: the runtime awaits this inside its position loop (0.1 s stall limit)
            await self._prestream(att, self.resume_prestream_s, RESUME_STREAM_RATE_HZ)
            await self._start_offboard(link)
        except BaseException:
            link.close_gate("resume failed")
            raise
        link.engage(time.monotonic())
        self._event("px4_resumed", "OFFBOARD")

    def truth(self) -> TruthSample | None:
        return None

    def link_stats(self) -> dict[str, float]:
        """Vehicle message rates (``rx_<MSG>_hz``), setpoint rate, errors, drops, hover thrust."""
        now = time.monotonic()
        recent = sum(1 for t in self._sp_times if now - t <= RATE_WINDOW_S)
        out: dict[str, float] = {k: float(v) for k, v in self._n.items()}
        out["setpoint_hz"] = recent / RATE_WINDOW_S
        out["setpoint_call_max_ms"] = self._call_max_ms
        link_stats = self._link.stats() if self._link is not None else self._last_link_stats
        if link_stats:
            out.update(link_stats)
            out["dropped_frames"] = out.get("sp_dropped", 0.0)
        out["hover_thrust_norm"] = self.hover.value if self.hover is not None else math.nan
        out["hover_thrust_prior_norm"] = self.hover.prior_norm if self.hover is not None else math.nan
        out["hover_thrust_applied_norm"] = (
            self.hover.value
            if self.hover_thrust_online and self.hover is not None
            else self.hover_applied_norm
            if self.hover_applied_norm is not None
            else math.nan
        )
        out["thrust_norm"] = self._last_norm
        return out
