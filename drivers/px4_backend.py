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
import logging
import math
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.autopilot import Autopilot

# the mixins hold the backend's seams; their names stay importable from here
from drivers.px4_base import FALLBACK_CHAINS
from drivers.px4_hover import G_M_S2, HoverThrustEstimator
from drivers.px4_mavsdk import (
    MAVSDK_DRAIN_S,
    STATE_POLL_S,
    STATUSTEXT_WAIT_S,
    route_mavsdk_log,
)
from drivers.px4_modes import (
    MAX_SPOOLUP_WAIT_S,
    MIN_HOVER_LEARN_S,
    PRESTREAM_RATE_HZ,
    RESUME_STREAM_RATE_HZ,
    SILENT_LINK_S,
    Px4ModeControl,
)
from drivers.px4_setpoints import (
    HOVER_LOG_STEP_NORM,
    MAV_LANDED_STATE_IN_AIR,
    RAD_TO_DEG,
    SLOW_CALL_MS,
)
from drivers.px4_watchdog import LinkSinks, VehicleLink
from flightstack.core.errors import (
    BackendError,
    BackendUnreachable,
    LinkLost,
)
from flightstack.core.types import (
    CommandLevel,
    TruthSample,
)

log = logging.getLogger(__name__)

__all__ = [
    "FALLBACK_CHAINS",
    "G_M_S2",
    "HOVER_LOG_STEP_NORM",
    "MAVSDK_DRAIN_S",
    "MAV_LANDED_STATE_IN_AIR",
    "MAX_SPOOLUP_WAIT_S",
    "MIN_HOVER_LEARN_S",
    "PRESTREAM_RATE_HZ",
    "RAD_TO_DEG",
    "RATE_WINDOW_S",
    "RESUME_STREAM_RATE_HZ",
    "SILENT_LINK_S",
    "SLOW_CALL_MS",
    "STATE_POLL_S",
    "STATUSTEXT_WAIT_S",
    "HoverThrustEstimator",
    "Px4Backend",
]

RATE_WINDOW_S = 1.0  # setpoint rate: sends in the last second


# ----------------------------------------------------------------------------- the backend


class Px4Backend(Px4ModeControl):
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

    # ------------------------------------------------------------------ events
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
        route_mavsdk_log()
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

    # ------------------------------------------------------------------ helpers
    # ------------------------------------------------------------------ VehicleBackend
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
