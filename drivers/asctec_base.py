"""The AscTec backend's parameters, configuration and state, and the link status it publishes
(split from :mod:`drivers.asctec_backend`, which documents the whole and re-exports these names).

The backend is one object built in layers, each one seam: this base (parameters, mailboxes,
LinkStatus/RC publishing), :class:`drivers.asctec_authority.AsctecAuthority` (motor start/stop,
pilot authority, release, the stick command), :class:`drivers.asctec_telemetry.AsctecTelemetry`
(decoded frames into the mailboxes, plausibility), :class:`drivers.asctec_cycles.AsctecCycles`
(the LL poll/command cycle and the HL tick) and :class:`drivers.asctec_backend.AsctecBackend`
(connect, close, link stats); the serial threads are in :mod:`drivers.asctec_io`.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.asctec_io import (
    _RateMeter,
    _Reader,
    _Writer,
)
from drivers.plausibility import Rejections, TimeGuard
from flightstack.core.backend import SensorStreams
from flightstack.core.errors import ConfigError
from flightstack.core.types import (
    AttitudeThrustCommand,
    LinkStatus,
    RcSample,
)

log = logging.getLogger("drivers.asctec_backend")

G_M_S2 = 9.80665
# Paper Sec. 5: Hummingbird 675 g with sensors.
DEFAULT_MASS_KG = 0.675
# Full collective (4095) assumed to be the RotorS Hummingbird's 4 x k_f x w_max^2 = 24.0 N
# (docs/vehicle.md#hummingbird); hover = m g / 24.0 N x 4095. Refined online in flight (HoverThrustMap).
DEFAULT_FULL_THRUST_N = 24.0
DEFAULT_HOVER_THRUST_CMD = round(DEFAULT_MASS_KG * G_M_S2 / DEFAULT_FULL_THRUST_N * ll.THRUST_MAX_CMD)

MOTOR_TOGGLE_YAW_CMD = -ll.STICK_MAX_CMD  # CCNY and APSDK start with full negative yaw, thrust 0
RELEASE_BURST_CYCLES = 5  # after commanding ends, repeat ctrl = 0 this many cycles, then poll only
HL_ACK_RETRY_S = 0.2
HL_MOTORS_RETRIES = 5  # ETH hl_interface.cpp cbMotors: 5 tries of 0.5 s
LINK_HEARTBEAT_S = 0.1  # LinkStatus refreshed at least this often while status frames arrive


@dataclass(frozen=True, slots=True, kw_only=True)
class AsctecParams:
    """Backend parameters. Times in seconds, rates in Hz."""

    stick: ll.StickScaling = field(default_factory=ll.StickScaling)
    yaw_p_gain_1_s: float = 2.0  # heading error -> yaw-rate stick (the AscTec yaw stick is a rate)
    command_timeout_s: float = 0.25  # no send_attitude for this long -> release to the RC
    link_timeout_s: float = 0.5  # no valid frame for this long -> LinkLost
    connect_timeout_s: float = 3.0
    motor_sequence_timeout_s: float = 3.0
    hover_tau_s: float = 3.0
    hover_bound_frac: float = 0.35
    hover_apply_in_flight: bool = False  # see HoverThrustParams: learned in flight, applied at arm
    max_thrust_cmd: int = ll.THRUST_MAX_CMD
    ll_max_cycle_hz: float = 100.0
    ll_utilisation: float = 0.86
    hl_imu_hz: float = 200.0
    hl_rc_hz: float = 100.0
    hl_command_hz: float = 200.0
    hl_utilisation: float = 0.85

    def __post_init__(self) -> None:
        for name in (
            "yaw_p_gain_1_s",
            "command_timeout_s",
            "link_timeout_s",
            "connect_timeout_s",
            "motor_sequence_timeout_s",
            "hover_tau_s",
            "ll_max_cycle_hz",
            "hl_imu_hz",
            "hl_rc_hz",
            "hl_command_hz",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be > 0, got {v!r}", f"AsctecParams.{name}")
        if not 0 < self.max_thrust_cmd <= ll.THRUST_MAX_CMD:
            raise ConfigError("must be in 1..4095", "AsctecParams.max_thrust_cmd")


@dataclass(slots=True)
class _MotorSequence:
    """A pending arm/disarm: LL stick sequence driven by the cycle, HL MOTORS packet + status wait."""

    start: bool
    t0_s: float
    future: asyncio.Future[None]
    acked: bool = False
    last_send_s: float = -math.inf
    tries: int = 0



class AsctecBackendBase(SensorStreams):
    """A layer of :class:`drivers.asctec_backend.AsctecBackend` (see the module docstring)."""

    def __init__(
        self,
        port: str,
        *,
        clock: Any = None,
        mode: str = "ll",
        baud: int = 57600,
        hover_thrust_cmd: float = DEFAULT_HOVER_THRUST_CMD,
        mass_kg: float = DEFAULT_MASS_KG,
        params: AsctecParams | None = None,
    ) -> None:
        if mode not in ("ll", "hl"):
            raise ConfigError(f"mode must be 'll' or 'hl', got {mode!r}", "asctec mode")
        if not isinstance(baud, int) or baud <= 0:
            raise ConfigError(f"baud must be a positive integer, got {baud!r}", "asctec baud")
        self.port = port
        self.mode = mode
        self.baud = baud
        self.p = params if params is not None else AsctecParams()
        if clock is None:
            self._clock: Callable[[], float] = time.monotonic
        elif callable(clock):
            self._clock = clock
        elif callable(getattr(clock, "now_s", None)):
            self._clock = clock.now_s
        else:
            raise ConfigError("clock must be a callable or have a now_s() method", "asctec clock")
        self.thrust_map = ll.HoverThrustMap(
            ll.HoverThrustParams(
                hover_cmd=float(hover_thrust_cmd),
                mass_kg=mass_kg,
                tau_s=self.p.hover_tau_s,
                bound_frac=self.p.hover_bound_frac,
                apply_in_flight=self.p.hover_apply_in_flight,
                max_cmd=self.p.max_thrust_cmd,
            )
        )
        self.ll_schedule = ll.plan_ll_schedule(
            baud, utilisation=self.p.ll_utilisation, max_cycle_hz=self.p.ll_max_cycle_hz
        )
        self.hl_schedule = hl.plan_hl_schedule(
            baud,
            utilisation=self.p.hl_utilisation,
            imu_hz=self.p.hl_imu_hz,
            rc_hz=self.p.hl_rc_hz,
            command_hz=self.p.hl_command_hz,
        )
        self._byte_time_s = 10.0 / baud
        self._ll_imu_reply_b = ll.ACK_LEN_B + ll.frame_len(ll.PD_LLSTATUS) + ll.frame_len(ll.PD_IMUCALCDATA)

        self.open_streams()
        self.ctrl_out: ll.CtrlOut | None = None  # LL CONTROLLER_OUTPUT when polled

        self._ser: Any = None
        self._reader: _Reader | None = None
        self._writer: _Writer | None = None
        self._ll_parser = ll.LlHostParser()
        self._hl_parser = hl.HlHostParser()
        self._offset_s = 0.0  # flight clock - time.monotonic()
        self._link_error: str | None = None
        self._closed = False
        self._connected = False
        self._last_rx_s = -math.inf

        # vehicle state
        self._status_serial_enabled = False
        self._rc_switch_on: bool | None = None  # None until an RC frame was seen
        self._rc_present = True
        self._emergency = False
        self._motors_on = False
        self._flying = False
        self._have_status = False
        self._have_imu = False
        self._have_rc = False
        self._last_sticks = (0.0, 0.0, 0.0, 0.0)
        #: every RC channel of the newest RC_DATA (LL ``channels_out``) / HLI_RCDATA in 0..1
        #: (value / 4095), in channel order; () before any (the standby daemon's start switch)
        self.rc_channels_norm: tuple[float, ...] = ()
        self._last_imu_t_s: float | None = None
        self._motors_on_since_s: float | None = None

        # authority
        self._vehicle_allows = False
        self._latched = False  # pilot override or release_control: no commands until resume_control/arm
        self._latch_reason = ""
        self._cmd: AttitudeThrustCommand | None = None
        self._cmd_t_s = -math.inf
        self._commanding = False  # the last cycle sent commands with ctrl bits
        self._release_cycles = 0
        self._seq: _MotorSequence | None = None
        self._last_thrust_cmd = 0
        self._override_t_s: float | None = None
        self._link_state: tuple[Any, ...] | None = None
        self._link_pub_s = -math.inf

        # HL control plane
        self._hl_axis_confirmed: int | None = None
        self._hl_axis_wanted = 0
        self._hl_axis_sent_s = -math.inf
        self._hl_acks: dict[int, float] = {}

        # statistics
        self._m: dict[str, _RateMeter] = {
            k: _RateMeter() for k in ("poll", "command", "release", "ack", "imu", "status", "rc", "ctrl_out")
        }
        #: samples dropped by the plausibility checks (drivers/plausibility.py), in link_stats()
        self.rejections = Rejections()
        self._hl_imu_time = TimeGuard()
        self.commands_suppressed = 0
        self.commands_invalid = 0
        self.command_timeouts = 0
        self.overrides = 0
        # (time, kind, detail) of link and authority changes; the runtime copies them into the
        # flight's event log through ``on_event`` (called on the event loop)
        self.events: list[tuple[float, str, str]] = []
        self.on_event: Callable[[str, str], None] | None = None

    def _now(self) -> float:
        return self._clock()

    def _event(self, kind: str, detail: str, level: int = logging.INFO) -> None:
        self.events.append((self._now(), kind, detail))
        log.log(level, "AscTec %s: %s", kind, detail)
        if self.on_event is not None:
            self.on_event(kind, detail)

    @property
    def _parser_stats(self) -> ll.ParserStats:
        return self._ll_parser.stats if self.mode == "ll" else self._hl_parser.stats

    @property
    def hover_thrust_cmd(self) -> float:
        """The hover command the thrust map uses now, 0..4095 (``thrust_map.estimate``: the online
        estimate, applied at the next ``arm()`` unless ``hover_apply_in_flight``)."""
        return self.thrust_map.hover_cmd

    def _publish_rc(self, t_s: float) -> None:
        r, p, y, thr = self._last_sticks
        override = not (self._status_serial_enabled and self._rc_switch_on is not False)
        self.rc.publish(
            RcSample(
                t_s,
                r,
                p,
                y,
                thr,
                override=override or self._emergency,
                present=self._rc_present and not self._emergency,
            )
        )

    def _publish_link(self, now: float, *, force: bool = False, heartbeat: bool = False) -> None:
        """Publish LinkStatus on a change, or (``heartbeat``: a valid status frame just arrived)
        at least every ``LINK_HEARTBEAT_S``, so its timestamp says when the vehicle last spoke."""
        if self._emergency or (not self._rc_present and self._have_rc):
            mode = "emergency"
        elif self._commanding and self._seq is None:
            mode = "serial"
        else:
            mode = "manual"
        if not self._connected:
            detail = self._link_error or "not connected"
        elif self._latched:
            detail = self._latch_reason
        elif not self._vehicle_allows:
            detail = "serial-enable switch off" if not self._emergency else "emergency (RC link lost)"
        elif self._seq is not None:
            detail = "motor start" if self._seq.start else "motor stop"
        elif mode == "manual":
            detail = "no attitude command"
        else:
            detail = ""
        # the vehicle flies our commands only while it allows serial control AND we have not
        # released it (pilot override or release_control latch until resume_control/arm)
        accepted = self._vehicle_allows and not self._latched
        state = (self._connected, self._motors_on, accepted, mode, self._emergency, detail)
        if (
            not force
            and state == self._link_state
            and not (heartbeat and now - self._link_pub_s >= LINK_HEARTBEAT_S)
        ):
            return
        self._link_state = state
        self._link_pub_s = now
        self.link.publish(
            LinkStatus(
                now,
                connected=self._connected,
                armed=self._motors_on,
                autonomy_accepted=accepted,
                vehicle_mode=mode,
                emergency=self._emergency,
                detail=detail,
            )
        )
