"""The AscTec backend's schedule: the LL poll/command cycle and the HL command tick, and the
link-loss check that runs with them (a layer of :class:`drivers.asctec_backend.AsctecBackend`;
see :mod:`drivers.asctec_base`).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.asctec_base import (
    HL_ACK_RETRY_S,
    HL_MOTORS_RETRIES,
    RELEASE_BURST_CYCLES,
    _MotorSequence,
)
from drivers.asctec_telemetry import AsctecTelemetry
from flightstack.core.errors import BackendUnreachable, CommandRejected, LinkLost

log = logging.getLogger("drivers.asctec_backend")


class AsctecCycles(AsctecTelemetry):
    """A layer of :class:`drivers.asctec_backend.AsctecBackend` (see the module docstring)."""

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
