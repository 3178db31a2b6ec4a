"""The PX4 backend's configuration and state, shared by its layers (split from
:mod:`drivers.px4_backend`, whose :class:`~drivers.px4_backend.Px4Backend` documents the
parameters).

The backend is one object built in layers, each one seam: this base (configuration, mailboxes,
counters, events), :class:`drivers.px4_mavsdk.Px4MavsdkCalls` (bounded MAVSDK calls, parameter
reads, refusals, shutdown), :class:`drivers.px4_setpoints.Px4Setpoints` (setpoints, thrust map,
hover estimate), :class:`drivers.px4_modes.Px4ModeControl` (arming in OFFBOARD, hand-over) and
:class:`drivers.px4_backend.Px4Backend` (connect, run, close, link stats).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync

from drivers.px4_hover import HoverThrustEstimator
from drivers.px4_params import POSITION_SOURCES, ParamFinding, Px4Mode
from drivers.px4_watchdog import VehicleLink
from flightstack.core.backend import SensorStreams
from flightstack.core.bus import Latest
from flightstack.core.errors import BackendError, ConfigError, LinkLost
from flightstack.core.types import (
    StateEstimate,
)

log = logging.getLogger("drivers.px4_backend")

FALLBACK_CHAINS: dict[str, tuple[Px4Mode, ...]] = {
    # PX4 has no position estimate: Altitude mode flies on baro with the pilot's sticks; where
    # the pilot's RC is missing PX4 refuses ALTCTL and LAND descends level (PX4's DESCEND).
    "companion": (Px4Mode.ALTCTL, Px4Mode.LAND),
    # PX4's EKF2 has a position: HOLD stays put; LAND if HOLD is refused.
    "vehicle": (Px4Mode.HOLD, Px4Mode.LAND),
}


class Px4BackendBase(SensorStreams):
    """Configuration, mailboxes, counters and events of :class:`drivers.px4_backend.Px4Backend`."""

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

        self.open_streams()  # the PX4FLOW comes through the --flow source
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

    def _require(self) -> VehicleLink:
        link = self._link
        if link is None or self._offboard is None or self._action is None:
            raise BackendError("PX4 backend is not connected")
        if not link.state.connected:
            raise LinkLost(f"PX4 link lost ({self.url}): {link.state.mode_name or 'no heartbeat'}")
        return link
