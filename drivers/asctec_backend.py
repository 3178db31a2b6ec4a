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
import contextlib
import logging
import math
import time
from collections.abc import Callable

import serial

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll

# the layers hold the backend's seams; their names stay importable from here
from drivers.asctec_base import (
    DEFAULT_FULL_THRUST_N,
    DEFAULT_HOVER_THRUST_CMD,
    DEFAULT_MASS_KG,
    G_M_S2,
    HL_ACK_RETRY_S,
    HL_MOTORS_RETRIES,
    LINK_HEARTBEAT_S,
    MOTOR_TOGGLE_YAW_CMD,
    RELEASE_BURST_CYCLES,
    AsctecParams,
)
from drivers.asctec_cycles import AsctecCycles
from drivers.asctec_io import (
    RATE_WINDOW_S,
    SERIAL_READ_TIMEOUT_S,
    THREAD_JOIN_TIMEOUT_S,
    _Reader,
    _Writer,
)
from flightstack.core.errors import BackendUnreachable, CommandRejected
from flightstack.core.types import (
    CommandLevel,
    TruthSample,
)

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_FULL_THRUST_N",
    "DEFAULT_HOVER_THRUST_CMD",
    "DEFAULT_MASS_KG",
    "G_M_S2",
    "HL_ACK_RETRY_S",
    "HL_MOTORS_RETRIES",
    "LINK_HEARTBEAT_S",
    "MOTOR_TOGGLE_YAW_CMD",
    "RATE_WINDOW_S",
    "RELEASE_BURST_CYCLES",
    "SERIAL_READ_TIMEOUT_S",
    "THREAD_JOIN_TIMEOUT_S",
    "AsctecBackend",
    "AsctecParams",
]


class AsctecBackend(AsctecCycles):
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

    def truth(self) -> TruthSample | None:
        return None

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
