"""The AscTec backend's authority: motor start/stop sequences, the pilot's serial-enable switch
and emergency bit, the release latch, and the stick command (a layer of
:class:`drivers.asctec_backend.AsctecBackend`; see :mod:`drivers.asctec_base`).
"""

from __future__ import annotations

import asyncio
import logging
import math

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.asctec_base import (
    MOTOR_TOGGLE_YAW_CMD,
    RELEASE_BURST_CYCLES,
    AsctecBackendBase,
    _MotorSequence,
)
from flightstack.core.errors import CommandRejected
from flightstack.core.types import (
    AttitudeThrustCommand,
    MotorCommand,
)

log = logging.getLogger("drivers.asctec_backend")


class AsctecAuthority(AsctecBackendBase):
    """A layer of :class:`drivers.asctec_backend.AsctecBackend` (see the module docstring)."""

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
