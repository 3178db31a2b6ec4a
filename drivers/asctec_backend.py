"""AscTec AutoPilot serial backend (pyserial), LL scientific interface or ETH HL interface.

Neither AscTec serial path carries motor or torque commands: the LL takes stick-equivalent
attitude angles, a yaw *rate* and collective thrust (``CTRL_INPUT``), the ETH HL firmware forwards
the same values to the LL (``CONTROL_LL``). So ``command_level`` is ``CommandLevel.ATTITUDE``: the
vehicle's own attitude loop is the inner loop, and the stack's UDE position loop runs on the
companion computer (see ``docs/asctec.md``).

Structure (sans-I/O core, thin shell):

- codecs: :mod:`drivers.asctec_ll`, :mod:`drivers.asctec_hl` (no I/O);
- a reader thread does blocking ``serial.read`` calls, parses, and hands decoded messages to the
  event loop with ``call_soon_threadsafe``; a writer thread does the blocking writes. The event loop
  never touches the port, so a stuck cable cannot stall the flight loops.
- ``run()`` is the schedule: LL, one poll + one ``di`` command per cycle at the rate the link
  budget allows (:func:`drivers.asctec_ll.plan_ll_schedule`); HL, a subscription sized to the
  link and CONTROL_LL at ``command_hz`` (:func:`drivers.asctec_hl.plan_hl_schedule`).

Pilot authority: the RC serial-enable switch (LL flight-mode bit 0x20, RC channel 5) and the
emergency bit (0x80) are the pilot's override. The moment either says "not allowed", the backend
sends a release (LL: ``di`` with ctrl = 0; HL: CONFIG with no axis enabled) without waiting for the
next cycle, stops commanding, reports ``vehicle_mode="manual"`` (or ``"emergency"``) and
``autonomy_accepted=False``, and latches: commands resume only after the runtime calls
``resume_control()`` (its safety gate) or ``arm()``, and the vehicle allows it again.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import serial

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.plausibility import Rejections, TimeGuard, battery_problem, imu_problem
from flightstack.core.bus import Latest
from flightstack.core.errors import BackendUnreachable, CommandRejected, ConfigError, LinkLost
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
    TruthSample,
)

log = logging.getLogger(__name__)

G_M_S2 = 9.80665
# Paper Sec. 5: Hummingbird 675 g with sensors.
DEFAULT_MASS_KG = 0.675
# Full collective (4095) assumed to be the RotorS Hummingbird's 4 x k_f x w_max^2 = 24.0 N
# (hummingbird-params.md); hover = m g / 24.0 N x 4095. Refined online in flight (HoverThrustMap).
DEFAULT_FULL_THRUST_N = 24.0
DEFAULT_HOVER_THRUST_CMD = round(DEFAULT_MASS_KG * G_M_S2 / DEFAULT_FULL_THRUST_N * ll.THRUST_MAX_CMD)

MOTOR_TOGGLE_YAW_CMD = -ll.STICK_MAX_CMD  # CCNY and APSDK start with full negative yaw, thrust 0
RELEASE_BURST_CYCLES = 5  # after commanding ends, repeat ctrl = 0 this many cycles, then poll only
HL_ACK_RETRY_S = 0.2
HL_MOTORS_RETRIES = 5  # ETH hl_interface.cpp cbMotors: 5 tries of 0.5 s
RATE_WINDOW_S = 2.0
LINK_HEARTBEAT_S = 0.1  # LinkStatus refreshed at least this often while status frames arrive
SERIAL_READ_TIMEOUT_S = 0.02
THREAD_JOIN_TIMEOUT_S = 1.0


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


class _RateMeter:
    """Events per second over the last ``RATE_WINDOW_S`` (for link_stats, not hot paths)."""

    __slots__ = ("_t", "total")

    def __init__(self) -> None:
        self._t: collections.deque[float] = collections.deque()
        self.total = 0

    def tick(self, t_s: float) -> None:
        self._t.append(t_s)
        self.total += 1
        cut = t_s - RATE_WINDOW_S
        while self._t and self._t[0] < cut:
            self._t.popleft()

    def rate_hz(self, now_s: float) -> float:
        cut = now_s - RATE_WINDOW_S
        while self._t and self._t[0] < cut:
            self._t.popleft()
        n = len(self._t)
        if n < 2:
            return 0.0
        span = max(now_s - self._t[0], self._t[-1] - self._t[0])
        return (n - 1) / span if span > 0 else 0.0


class _Writer(threading.Thread):
    """Blocking writes off the event loop. ``send`` queues control-plane bytes (all delivered, in
    order); ``send_latest`` sets the periodic cycle bytes, replacing any not yet written (a stale
    command is worth nothing; replacements are counted)."""

    def __init__(self, ser: Any, on_error: Callable[[str], None]) -> None:
        super().__init__(name="asctec-writer", daemon=True)
        self._ser = ser
        self._on_error = on_error
        self._cv = threading.Condition()
        self._fifo: collections.deque[bytes] = collections.deque()
        self._latest: bytes | None = None
        self._halt = False
        self.replaced = 0
        self.bytes_written = 0

    def send(self, data: bytes) -> None:
        with self._cv:
            self._fifo.append(data)
            self._cv.notify()

    def send_latest(self, data: bytes) -> None:
        with self._cv:
            if self._latest is not None:
                self.replaced += 1
            self._latest = data
            self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._halt = True
            self._cv.notify()

    def run(self) -> None:
        while True:
            with self._cv:
                while not (self._halt or self._fifo or self._latest is not None):
                    self._cv.wait()
                if self._halt and not self._fifo:
                    return
                chunks = list(self._fifo)
                self._fifo.clear()
                if self._latest is not None:
                    chunks.append(self._latest)
                    self._latest = None
            try:
                data = b"".join(chunks)
                self._ser.write(data)
                self.bytes_written += len(data)
            except (serial.SerialException, OSError, ValueError, TypeError) as exc:
                # TypeError/ValueError: pyserial raises these when the port was closed under us
                self._on_error(f"serial write failed: {exc}")
                return


class _Reader(threading.Thread):
    """Blocking reads off the event loop; parses and hands messages over with call_soon_threadsafe."""

    def __init__(
        self,
        ser: Any,
        parse: Callable[[bytes], list[Any]],
        loop: asyncio.AbstractEventLoop,
        on_messages: Callable[[list[Any], float, int], None],
        on_error: Callable[[str], None],
    ) -> None:
        super().__init__(name="asctec-reader", daemon=True)
        self._ser = ser
        self._parse = parse
        self._loop = loop
        self._on_messages = on_messages
        self._on_error = on_error
        self._halt = threading.Event()
        self.bytes_read = 0

    def stop(self) -> None:
        self._halt.set()

    def _post(self, fn: Callable[..., None], *args: Any) -> bool:
        try:
            self._loop.call_soon_threadsafe(fn, *args)
            return True
        except RuntimeError:  # the loop closed: nobody to tell
            return False

    def run(self) -> None:
        ser = self._ser
        while not self._halt.is_set():
            try:
                n = ser.in_waiting
                data = ser.read(n if n > 0 else 1)
            except (serial.SerialException, OSError, TypeError, ValueError, AttributeError) as exc:
                if not self._halt.is_set():
                    self._post(self._on_error, f"serial read failed: {exc}")
                return
            if not data:
                continue
            t = time.monotonic()
            self.bytes_read += len(data)
            msgs = self._parse(data)
            if msgs and not self._post(self._on_messages, msgs, t, len(data)):
                return


@dataclass(slots=True)
class _MotorSequence:
    """A pending arm/disarm: LL stick sequence driven by the cycle, HL MOTORS packet + status wait."""

    start: bool
    t0_s: float
    future: asyncio.Future[None]
    acked: bool = False
    last_send_s: float = -math.inf
    tries: int = 0


class AsctecBackend:
    """VehicleBackend for the AscTec AutoPilot over a serial port (LL or ETH HL interface).

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyUSB0``) or a pty path (the emulator's).
    clock : callable returning float seconds, optional
        The flight clock, read only from the event-loop thread; sample timestamps taken in the
        reader thread are mapped onto it through a monotonic offset. Defaults to
        ``time.monotonic`` (the default event loop's clock). An object with a ``now_s()`` method
        is accepted too.
    mode : "ll" | "hl"
        LL scientific interface (polled, ~34 Hz at 57600) or ETH HL interface (subscribed,
        hundreds of Hz at 921600).
    baud : int
        Link baud rate (8N1); also sets the schedule.
    hover_thrust_cmd : float
        0..4095 command that holds hover (initial value, refined online).
    mass_kg : float
        Vehicle mass used for thrust N -> command (``cmd = hover * T / (m g)``).
    """

    name = "asctec"
    command_level = CommandLevel.ATTITUDE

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

        self.imu: Latest[ImuSample] = Latest()
        self.flow: Latest[FlowSample] = Latest()
        self.range: Latest[RangeSample] = Latest()
        self.rc: Latest[RcSample] = Latest()
        self.battery: Latest[BatterySample] = Latest()
        self.link: Latest[LinkStatus] = Latest()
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

    # ------------------------------------------------------------------ helpers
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

    # ------------------------------------------------------------------ lifecycle
    async def connect(self) -> None:
        """Open the port, start the I/O threads and wait for the vehicle to answer.

        Raises BackendUnreachable when the port cannot be opened or nothing valid arrives within
        ``connect_timeout_s``.
        """
        if self._ser is not None:
            return
        loop = asyncio.get_running_loop()
        try:
            self._ser = await asyncio.to_thread(
                serial.Serial, self.port, baudrate=self.baud, timeout=SERIAL_READ_TIMEOUT_S, write_timeout=1.0
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BackendUnreachable(f"cannot open AscTec port {self.port}: {exc}") from None
        with contextlib.suppress(serial.SerialException, OSError):
            self._ser.reset_input_buffer()
        self._offset_s = self._now() - time.monotonic()
        parse = self._ll_parser.feed if self.mode == "ll" else self._hl_parser.feed
        self._reader = _Reader(self._ser, parse, loop, self._on_messages, self._on_link_error)
        self._writer = _Writer(self._ser, self._on_link_error_threadsafe(loop))
        self._reader.start()
        self._writer.start()
        try:
            if self.mode == "ll":
                await self._connect_ll()
            else:
                await self._connect_hl()
        except BackendUnreachable:
            await self.close()
            raise
        self._connected = True
        self._publish_link(self._now(), force=True)
        self._event("asctec_connected", f"{self.mode.upper()} on {self.port} at {self.baud} baud")

    def _on_link_error_threadsafe(self, loop: asyncio.AbstractEventLoop) -> Callable[[str], None]:
        def report(msg: str) -> None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._on_link_error, msg)

        return report

    async def _connect_ll(self) -> None:
        assert self._writer is not None
        deadline = self._now() + self.p.connect_timeout_s
        mask = ll.POLL_LL_STATUS | ll.POLL_IMU_CALCDATA | ll.POLL_RC_DATA
        while not (self._have_status and self._have_imu and self._have_rc):
            if self._link_error is not None:
                raise BackendUnreachable(f"AscTec LL on {self.port}: {self._link_error}")
            if self._now() > deadline:
                raise BackendUnreachable(
                    f"no valid answer from the AscTec LL on {self.port} at {self.baud} baud within "
                    f"{self.p.connect_timeout_s:g} s (check cable, baud rate and that the LL is powered)"
                )
            self._writer.send_latest(ll.encode_poll(mask))
            await asyncio.sleep(0.1)

    async def _hl_request(self, packet: bytes, packet_id: int, what: str, deadline_s: float) -> None:
        assert self._writer is not None
        sent_at = self._now()
        self._hl_acks.pop(packet_id, None)
        while True:
            if self._link_error is not None:
                raise BackendUnreachable(f"AscTec HL on {self.port}: {self._link_error}")
            self._writer.send(packet)
            t_try = self._now()
            while self._now() - t_try < HL_ACK_RETRY_S:
                if self._hl_acks.get(packet_id, -math.inf) >= sent_at:
                    return
                await asyncio.sleep(0.01)
            if self._now() > deadline_s:
                raise BackendUnreachable(
                    f"AscTec HL on {self.port} at {self.baud} baud did not acknowledge {what} within "
                    f"{self.p.connect_timeout_s:g} s (is the ETH HL firmware flashed?)"
                )

    async def _connect_hl(self) -> None:
        assert self._writer is not None
        deadline = self._now() + self.p.connect_timeout_s
        self._writer.send(hl.AUTOBAUD_BYTE)
        await self._hl_request(
            hl.encode_baudrate_probe(), hl.HLI_PACKET_ID_BAUDRATE, "the connection probe", deadline
        )
        await self._hl_request(
            hl.encode_subscription(self.hl_schedule.subscription),
            hl.HLI_PACKET_ID_SUBSCRIPTION,
            "the subscription",
            deadline,
        )
        await self._hl_request(
            hl.encode_config(axis_enable=0), hl.HLI_PACKET_ID_CONFIG, "the config", deadline
        )
        self._hl_axis_confirmed = 0
        # STATUS comes every 0.5 s whatever the subscription
        while not (self._have_status and self._have_imu):
            if self._link_error is not None:
                raise BackendUnreachable(f"AscTec HL on {self.port}: {self._link_error}")
            if self._now() > deadline + hl.STATUS_PERIOD_S * 2:
                raise BackendUnreachable(f"AscTec HL on {self.port}: no IMU/STATUS packets after subscribing")
            await asyncio.sleep(0.01)

    async def run(self) -> None:
        """The poll/command schedule; returns when closed, raises LinkLost when the link dies."""
        if self._ser is None:
            raise BackendUnreachable("AsctecBackend.run() before connect()")
        try:
            if self.mode == "ll":
                await self._run_periodic(self.ll_schedule.cycle_hz, self._ll_cycle)
            else:
                await self._run_periodic(self.hl_schedule.command_hz, self._hl_tick)
        except LinkLost:
            self._connected = False
            self._publish_link(self._now(), force=True)
            self._fail_sequence(LinkLost("AscTec link lost"))
            raise

    async def _run_periodic(self, rate_hz: float, tick: Callable[[int, float], None]) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / rate_hz
        t_next = loop.time()
        k = 0
        while not self._closed:
            now = self._now()
            self._check_link(now)
            tick(k, now)
            k += 1
            t_next += period
            delay = t_next - loop.time()
            if delay < -period:  # fell behind (loop stalled): restart the grid, never burst
                t_next = loop.time()
                delay = 0.0
            await asyncio.sleep(delay if delay > 0 else 0)

    def _check_link(self, now: float) -> None:
        if self._link_error is not None:
            raise LinkLost(f"AscTec link on {self.port} lost: {self._link_error}")
        age = now - self._last_rx_s
        if age > self.p.link_timeout_s:
            raise LinkLost(f"AscTec link on {self.port} lost: no valid frame for {age:.2f} s")

    def _on_link_error(self, msg: str) -> None:
        if self._link_error is None and not self._closed:
            self._link_error = msg
            self._event("asctec_link_error", msg, logging.WARNING)

    async def close(self) -> None:
        """Release control, stop the threads, close the port. Idempotent and bounded."""
        if self._closed:
            return
        self._closed = True
        w, r, ser = self._writer, self._reader, self._ser
        if w is not None and self._link_error is None and (self._commanding or self._seq is not None):
            w.send(self._release_bytes())
        self._fail_sequence(CommandRejected("arm/disarm", "backend closed"))

        def shutdown() -> None:
            if w is not None:
                w.stop()
                w.join(THREAD_JOIN_TIMEOUT_S)
            if r is not None:
                r.stop()
                if ser is not None:
                    with contextlib.suppress(Exception):
                        ser.cancel_read()
                r.join(THREAD_JOIN_TIMEOUT_S)
            if ser is not None:
                with contextlib.suppress(Exception):
                    ser.close()

        await asyncio.to_thread(shutdown)
        # the last published LinkStatus stays what the vehicle reported (a probe reads it after
        # closing); only a lost link is published as disconnected
        self._connected = False

    # ------------------------------------------------------------------ commands
    async def arm(self) -> None:
        """Start the motors the AscTec way and wait until the vehicle reports them running.

        LL: thrust 0 + full yaw stick through the serial interface until LL_STATUS.motors_on, then
        a neutral command. HL: the MOTORS packet (acknowledged); the HL firmware runs the same
        stick sequence. Raises CommandRejected when the serial interface is disabled or the motors
        do not start within ``motor_sequence_timeout_s``.
        """
        self._latched = False
        self._latch_reason = ""
        if self.thrust_map.apply():
            learned = f"command {self.thrust_map.hover_cmd:.0f} learned in the last flight"
            self._event("asctec_hover_thrust", learned)
        await self._motor_sequence(start=True)

    async def disarm(self) -> None:
        """Stop the motors (same stick sequence / MOTORS stop). The runtime lands first."""
        await self._motor_sequence(start=False)

    async def _motor_sequence(self, *, start: bool) -> None:
        what = "arm" if start else "disarm"
        if self._ser is None or not self._connected:
            raise CommandRejected(what, "not connected")
        if self._motors_on == start and self._seq is None:
            return
        if not (self._status_serial_enabled and self._rc_switch_on is not False):
            raise CommandRejected(what, "serial interface disabled", "the RC serial-enable switch is off")
        if self._emergency:
            raise CommandRejected(what, "vehicle in emergency mode", "RC link lost")
        if self._seq is not None:
            raise CommandRejected(what, "a motor start/stop is already in progress")
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        self._seq = _MotorSequence(start=start, t0_s=self._now(), future=fut)
        self._cmd = None
        await fut

    def _fail_sequence(self, exc: Exception) -> None:
        seq = self._seq
        if seq is not None:
            self._seq = None
            if not seq.future.done():
                seq.future.set_exception(exc)

    def _advance_sequence(self, now: float) -> ll.CtrlInput | None:
        """Drive the pending motor sequence one cycle; LL returns the stick command to send."""
        seq = self._seq
        if seq is None:
            return None
        what = "arm" if seq.start else "disarm"
        if now - seq.t0_s > self.p.motor_sequence_timeout_s:
            self._seq = None
            if not seq.future.done():
                seq.future.set_exception(
                    CommandRejected(
                        what,
                        "motors did not " + ("start" if seq.start else "stop"),
                        f"no change within {self.p.motor_sequence_timeout_s:g} s",
                    )
                )
            return ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
        if not self._vehicle_allows:
            self._seq = None
            if not seq.future.done():
                seq.future.set_exception(
                    CommandRejected(what, "pilot override during motor start/stop", self._latch_reason)
                )
            return None
        if self._motors_on == seq.start:
            # done: one neutral stick command now (APSDK: the yaw stick must come back before the
            # next toggle); afterwards attitude commands (yaw clamped to +-1700) or the release
            # to the RC's centred sticks keep it away from full deflection
            self._seq = None
            if not seq.future.done():
                seq.future.set_result(None)
            return ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
        return ll.CtrlInput(
            pitch=0, roll=0, yaw=MOTOR_TOGGLE_YAW_CMD, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST
        )

    async def send_motors(self, cmd: MotorCommand) -> None:
        raise CommandRejected(
            "send_motors", "unsupported", "the AscTec serial interfaces carry attitude/thrust commands only"
        )

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None:
        """Latest attitude + thrust setpoint; sent on the next cycle while the pilot allows it.

        Dropped (and counted) while latched by a pilot override or release_control, and when not
        finite (the vehicle is then released to the RC rather than flown on garbage).
        """
        self.send_attitude_nowait(cmd)

    def send_attitude_nowait(self, cmd: AttitudeThrustCommand) -> None:
        if self._latched:
            self.commands_suppressed += 1
            return
        vals = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
        if not all(math.isfinite(v) for v in vals) or (
            cmd.yaw_rate_rad_s is not None and not math.isfinite(cmd.yaw_rate_rad_s)
        ):
            self.commands_invalid += 1
            self._cmd = None
            return
        self._cmd = cmd
        self._cmd_t_s = self._now()

    async def release_control(self) -> None:
        """Stop autonomous commanding at once (ctrl bits dropped) and hand over to the RC pilot."""
        self._latch("released by the stack", self._now())

    async def resume_control(self) -> None:
        """The safety gate allows autonomy again: commands flow once the pilot's switch allows."""
        self._latched = False
        self._latch_reason = ""
        self._publish_link(self._now())

    def truth(self) -> TruthSample | None:
        return None

    # ------------------------------------------------------------------ authority
    def _latch(self, reason: str, now: float) -> None:
        was = self._latched
        self._latched = True
        self._latch_reason = reason
        self._cmd = None
        if self._commanding or not was:
            self._send_release_now()
        self._commanding = False
        self._publish_link(now)

    def _send_release_now(self) -> None:
        w = self._writer
        if w is None or self._link_error is not None:
            return
        w.send(self._release_bytes())
        self._m["release"].tick(self._now())
        if self.mode == "ll":
            self._release_cycles = RELEASE_BURST_CYCLES
        else:
            self._hl_axis_wanted = 0
            self._hl_axis_sent_s = self._now()

    def _release_bytes(self) -> bytes:
        if self.mode == "ll":
            return ll.encode_ctrl_input(ll.RELEASE_ALL)
        return hl.encode_config(axis_enable=0)

    def _update_authority(self, now: float) -> None:
        serial_on = self._status_serial_enabled and self._rc_switch_on is not False
        allows = serial_on and not self._emergency and self._rc_present
        if self._vehicle_allows and not allows:
            self.overrides += 1
            self._override_t_s = now
            reason = (
                "emergency (RC link lost)"
                if self._emergency or not self._rc_present
                else "pilot override: serial-enable switch off"
            )
            self._event("asctec_override", f"{reason}; commands stopped", logging.WARNING)
            self._latch(reason, now)
        self._vehicle_allows = allows

    def _commanding_allowed(self, now: float) -> bool:
        if self._latched or not self._vehicle_allows or self._cmd is None:
            return False
        if now - self._cmd_t_s > self.p.command_timeout_s:
            if self._commanding:
                self.command_timeouts += 1
                self._event(
                    "asctec_command_timeout",
                    f"no attitude command for {now - self._cmd_t_s:.2f} s, released to the RC",
                    logging.WARNING,
                )
            return False
        return True

    def _stick_command(self, cmd: AttitudeThrustCommand) -> tuple[int, int, int, int]:
        imu = self.imu.get()
        yaw_meas = imu.yaw_rad if imu is not None else cmd.yaw_rad
        s = self.p.stick
        rate = ll.yaw_rate_command(
            cmd.yaw_rad, yaw_meas, cmd.yaw_rate_rad_s, self.p.yaw_p_gain_1_s, s.max_yaw_rate_rad_s
        )
        pitch, roll, yaw = s.attitude_to_sticks(cmd.roll_rad, cmd.pitch_rad, rate)
        thrust = self.thrust_map.thrust_to_cmd(cmd.thrust_n)
        return pitch, roll, yaw, thrust

    # ------------------------------------------------------------------ LL cycle
    def _ll_cycle(self, k: int, now: float) -> None:
        w = self._writer
        assert w is not None
        out = bytearray()
        seq_cmd = self._advance_sequence(now)
        if seq_cmd is not None:
            out += ll.encode_ctrl_input(seq_cmd)
            self._last_thrust_cmd = 0
            self._commanding = True
            self._release_cycles = RELEASE_BURST_CYCLES
        elif self._commanding_allowed(now):
            assert self._cmd is not None
            pitch, roll, yaw, thrust = self._stick_command(self._cmd)
            out += ll.encode_ctrl_input(
                ll.CtrlInput(pitch=pitch, roll=roll, yaw=yaw, thrust=thrust, ctrl=ll.CTRL_ALL_AXES)
            )
            self._last_thrust_cmd = thrust
            self._m["command"].tick(now)
            self._commanding = True
            self._release_cycles = RELEASE_BURST_CYCLES
        else:
            if self._commanding:
                self._commanding = False
            if self._release_cycles > 0:
                self._release_cycles -= 1
                out += ll.encode_ctrl_input(ll.RELEASE_ALL)
                self._m["release"].tick(now)
            self._last_thrust_cmd = 0
        out += ll.encode_poll(self.ll_schedule.mask(k))
        self._m["poll"].tick(now)
        w.send_latest(bytes(out))
        self._publish_link(now)

    # ------------------------------------------------------------------ HL tick
    def _hl_tick(self, k: int, now: float) -> None:
        w = self._writer
        assert w is not None
        seq = self._seq
        if seq is not None:
            self._hl_sequence(seq, now)
            return
        allowed = self._commanding_allowed(now)
        want_axis = ll.CTRL_ALL_AXES if allowed else 0
        if want_axis != self._hl_axis_wanted or (
            self._hl_axis_confirmed != want_axis and now - self._hl_axis_sent_s > HL_ACK_RETRY_S
        ):
            self._hl_axis_wanted = want_axis
            self._hl_axis_sent_s = now
            self._hl_acks.pop(hl.HLI_PACKET_ID_CONFIG, None)
            w.send(hl.encode_config(axis_enable=want_axis))
            if want_axis == 0:
                self._m["release"].tick(now)
        if allowed:
            assert self._cmd is not None
            pitch, roll, yaw, thrust = self._stick_command(self._cmd)
            w.send_latest(hl.encode_control_ll(pitch, roll, yaw, thrust))
            self._last_thrust_cmd = thrust
            self._m["command"].tick(now)
            self._commanding = True
        else:
            self._commanding = False
            self._last_thrust_cmd = 0
        self._publish_link(now)

    def _hl_sequence(self, seq: _MotorSequence, now: float) -> None:
        assert self._writer is not None
        what = "arm" if seq.start else "disarm"
        if not self._vehicle_allows:
            self._fail_sequence(
                CommandRejected(what, "pilot override during motor start/stop", self._latch_reason)
            )
            return
        if not seq.acked:
            if self._hl_acks.get(hl.HLI_PACKET_ID_MOTORS, -math.inf) >= seq.t0_s:
                seq.acked = True
            elif now - seq.last_send_s > HL_ACK_RETRY_S:
                if seq.tries >= HL_MOTORS_RETRIES:
                    self._fail_sequence(CommandRejected(what, "MOTORS packet not acknowledged"))
                    return
                seq.tries += 1
                seq.last_send_s = now
                self._writer.send(hl.encode_motors(seq.start))
        if self._motors_on == seq.start:
            self._seq = None
            if not seq.future.done():
                seq.future.set_result(None)
            return
        if now - seq.t0_s > self.p.motor_sequence_timeout_s:
            self._fail_sequence(
                CommandRejected(
                    what,
                    "motors did not " + ("start" if seq.start else "stop"),
                    f"no change within {self.p.motor_sequence_timeout_s:g} s",
                )
            )

    # ------------------------------------------------------------------ incoming
    def _on_messages(self, msgs: list[Any], t_rx_mono: float, nbytes: int) -> None:
        if self._closed:
            return
        t_rx = t_rx_mono + self._offset_s
        self._last_rx_s = t_rx
        if self.mode == "ll":
            for m in msgs:
                self._on_ll(m, t_rx)
        else:
            for m in msgs:
                self._on_hl(m, t_rx)

    def _implausible(self, what: str, detail: str, t_s: float) -> None:
        """Drop one implausible sample or frame: counted, reported at most once a second."""
        line = self.rejections.note(what, detail, t_s)
        if line is not None:
            self._event("asctec_implausible", line, logging.WARNING)

    def _publish_imu(self, m: ll.ImuCalcData | hl.HlImu, t_s: float) -> None:
        bad = imu_problem(
            m.roll_rad,
            m.pitch_rad,
            m.yaw_rad,
            m.rate_x_rad_s,
            m.rate_y_rad_s,
            m.rate_z_rad_s,
            m.acc_x_m_s2,
            m.acc_y_m_s2,
            m.acc_z_m_s2,
        )
        if bad is not None:
            self._implausible(bad[0], f"IMU {bad[1]}", t_s)
            return
        if isinstance(m, hl.HlImu):
            why = self._hl_imu_time.check(m.timestamp_us / 1e6, t_s)
            if why is not None:
                self._implausible("time", f"HLI_IMU {why}", t_s)
                return
        self.imu.publish(
            ImuSample(
                t_s,
                m.roll_rad,
                m.pitch_rad,
                m.yaw_rad,
                m.rate_x_rad_s,
                m.rate_y_rad_s,
                m.rate_z_rad_s,
                m.acc_x_m_s2,
                m.acc_y_m_s2,
                m.acc_z_m_s2,
            )
        )
        self._m["imu"].tick(t_s)
        self._have_imu = True
        prev = self._last_imu_t_s
        self._last_imu_t_s = t_s
        if prev is not None and self._commanding and self._seq is None:
            airborne = self._flying if self.mode == "ll" else self._hl_airborne(t_s)
            self.thrust_map.update(self._last_thrust_cmd, m.acc_z_m_s2, t_s - prev, airborne=airborne)

    def _hl_airborne(self, t_s: float) -> bool:
        # The HL status has no "flying" flag: take motors running and commanded for over 1 s; the
        # thrust map's near-hover window rejects the ground phase of a takeoff.
        return self._motors_on_since_s is not None and t_s - self._motors_on_since_s > 1.0

    def _on_ll(self, m: ll.LlMessage, t_rx: float) -> None:
        if isinstance(m, ll.ImuCalcData):
            # the LL fills the struct when the poll arrives and answers in bit order: the di ack,
            # LL_STATUS, then IMU_CALCDATA, so the sample is that many bytes older than its last byte
            self._publish_imu(m, t_rx - self._ll_imu_reply_b * self._byte_time_s)
        elif isinstance(m, ll.LlStatus):
            why = battery_problem(m.battery_voltage_1_v)
            if why is not None:  # the whole frame: its mode bits are no more trustworthy
                self._implausible("battery", f"LL_STATUS {why}", t_rx)
                return
            self._m["status"].tick(t_rx)
            self._have_status = True
            self._set_motors(m.motors_on, t_rx)
            self._flying = m.flying
            self._emergency = m.emergency
            changed = m.serial_enabled != self._status_serial_enabled
            self._status_serial_enabled = m.serial_enabled
            self.battery.publish(BatterySample(t_rx, m.battery_voltage_1_v))
            self._update_authority(t_rx)
            if changed and self._have_rc:
                self._publish_rc(t_rx)
            self._publish_link(t_rx, heartbeat=True)
        elif isinstance(m, ll.RcData):
            self._m["rc"].tick(t_rx)
            self._have_rc = True
            self._rc_switch_on = m.serial_switch_on
            self._rc_present = m.lock
            self._last_sticks = m.sticks_norm()
            self.rc_channels_norm = tuple(min(1.0, max(0.0, c / ll.RC_CHANNEL_MAX)) for c in m.channels_out)
            self._update_authority(t_rx)
            self._publish_rc(t_rx)
        elif isinstance(m, ll.Ack):
            self._m["ack"].tick(t_rx)
        elif isinstance(m, ll.CtrlOut):
            self._m["ctrl_out"].tick(t_rx)
            self.ctrl_out = m

    def _on_hl(self, m: hl.HlMessage, t_rx: float) -> None:
        if isinstance(m, hl.HlImu):
            self._publish_imu(m, t_rx - hl.device_frame_len(hl.HLI_PACKET_ID_IMU) * self._byte_time_s)
        elif isinstance(m, hl.HlRc):
            self._m["rc"].tick(t_rx)
            self._have_rc = True
            self._rc_switch_on = m.serial_switch_on
            self._rc_present = m.present
            self._last_sticks = m.sticks_norm()
            self.rc_channels_norm = tuple(min(1.0, max(0.0, c / ll.RC_CHANNEL_MAX)) for c in m.channels)
            self._update_authority(t_rx)
            self._publish_rc(t_rx)
            self._publish_link(t_rx, heartbeat=True)  # STATUS is only 2 Hz on this path
        elif isinstance(m, hl.HlStatus):
            why = battery_problem(m.battery_voltage_v)
            if why is not None:
                self._implausible("battery", f"HLI_STATUS {why}", t_rx)
                return
            self._m["status"].tick(t_rx)
            self._have_status = True
            self._set_motors(m.motors_running, t_rx)
            self._emergency = m.emergency
            changed = m.serial_enabled != self._status_serial_enabled
            self._status_serial_enabled = m.serial_enabled
            self.battery.publish(BatterySample(t_rx, m.battery_voltage_v))
            self._update_authority(t_rx)
            if changed and self._have_rc:
                self._publish_rc(t_rx)
            self._publish_link(t_rx, heartbeat=True)
        elif isinstance(m, hl.HlAck):
            self._m["ack"].tick(t_rx)
            self._hl_acks[m.packet_id] = t_rx
            if m.packet_id == hl.HLI_PACKET_ID_CONFIG:
                self._hl_axis_confirmed = self._hl_axis_wanted

    def _set_motors(self, on: bool, t_s: float) -> None:
        if on and not self._motors_on:
            self._motors_on_since_s = t_s
        elif not on:
            self._motors_on_since_s = None
        self._motors_on = on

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

    # ------------------------------------------------------------------ stats
    def link_stats(self) -> dict[str, float]:
        """Achieved rates (``*_hz``, over the last 2 s), parser errors and link counters.

        ``poll_hz``: LL polls sent; ``command_hz``: commands with ctrl bits sent (LL ``di``, HL
        CONTROL_LL); ``ack_hz``: acknowledgements received; ``imu_hz``/``status_hz``/``rc_hz``:
        telemetry received. ``crc_errors``, ``dropped_frames`` (CRC, length or stop-string
        failures), ``garbage_bytes``, ``tx_replaced`` (cycle bytes superseded before the port took
        them) are totals since connect.
        """
        now = self._now()
        st = self._parser_stats
        out: dict[str, float] = {name + "_hz": m.rate_hz(now) for name, m in self._m.items()}
        if self.mode == "hl":
            out.pop("poll_hz")
            out.pop("ctrl_out_hz")
        out.update(
            {
                "crc_errors": float(st.crc_errors),
                "dropped_frames": float(st.dropped_frames),
                "bad_length": float(st.bad_length),
                "bad_stop": float(st.bad_stop),
                "garbage_bytes": float(st.garbage_bytes),
                "frames": float(st.frames),
                "unknown_frames": float(st.unknown),
                "rx_bytes": float(self._reader.bytes_read if self._reader else 0),
                "tx_bytes": float(self._writer.bytes_written if self._writer else 0),
                "tx_replaced": float(self._writer.replaced if self._writer else 0),
                "commands_sent": float(self._m["command"].total),
                "commands_suppressed": float(self.commands_suppressed),
                "commands_invalid": float(self.commands_invalid),
                "command_timeouts": float(self.command_timeouts),
                "overrides": float(self.overrides),
                **self.rejections.stats(),
                "hover_thrust_cmd": self.thrust_map.hover_cmd,
                "hover_thrust_cmd_estimate": self.thrust_map.estimate,
                "baud": float(self.baud),
                "planned_cycle_hz": (
                    self.ll_schedule.cycle_hz if self.mode == "ll" else self.hl_schedule.command_hz
                ),
                "planned_downlink_utilisation": (
                    self.ll_schedule.downlink_utilisation
                    if self.mode == "ll"
                    else self.hl_schedule.downlink_utilisation
                ),
            }
        )
        return out
