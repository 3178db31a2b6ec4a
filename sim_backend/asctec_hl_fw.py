"""The ETH HL firmware's side of the emulated AscTec link (``asctec_hl_firmware/sdk.c``; docs/asctec.md).

State and rules only (codecs in :mod:`drivers.asctec_hl`, bytes through the emulator's port):
subscription periods for IMU and RC, STATUS every 0.5 s, the CONFIG axis-enable bits, CONTROL_LL
behind the firmware's validity counter (3 windows of 100 ms to engage, 3 to fall back), and the
MOTORS start/stop request flown as the LL's stick sequence for at most 1.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll


def hl_default_imu_ms() -> int:
    """ETH firmware default IMU period before any subscription (HLI_DEFAULT_PERIOD_IMU)."""
    return 20


def _next_due(next_s: float, period_s: float, now: float) -> float | None:
    """A periodic message due at ``next_s``: None if not yet, else when it is due next (one
    period on, or one period from now if it fell behind)."""
    if now < next_s:
        return None
    return max(next_s + period_s, now - period_s)


@dataclass(frozen=True, slots=True)
class HlPacketResult:
    """What one host packet did: ``ack`` to send (or None), whether it was a CONTROL_LL
    (``command``) or a CONFIG that released every axis (``released``)."""

    ack: bytes | None
    command: bool = False
    released: bool = False


class HlFirmware:
    """The HL firmware's state between the host's packets and the LL."""

    def __init__(self) -> None:
        self.sub = hl.Subscription(imu_ms=hl_default_imu_ms(), rc_ms=100)
        self.axis_enable = 0
        self.cmd_ll = (0, 0, 0, 0)
        self.validity = hl.CmdValidity()
        #: the MOTORS request being flown: -1 none, 0 stop, 1 start, 2 started
        self.motor_state = -1
        self.motor_state_t_s = 0.0
        self.next_imu_s = 0.0
        self.next_rc_s = 0.0
        self.next_status_s = 0.0
        self.rx_packets = 0
        self.rx_good = 0
        self.parser = hl.HlDeviceParser()

    def on_packet(self, p: hl.HostPacket, now: float) -> HlPacketResult:
        self.rx_packets += 1
        self.rx_good += 1
        pid = p.packet_id
        command = released = False
        if pid == hl.HLI_PACKET_ID_CONTROL_LL:
            self.cmd_ll = hl.decode_control_ll(p.payload)
            self.validity.on_command()
            command = True
        elif pid == hl.HLI_PACKET_ID_MOTORS:
            self.motor_state = 1 if p.payload[0] else 0
            self.motor_state_t_s = now
        elif pid == hl.HLI_PACKET_ID_SUBSCRIPTION:
            self.sub = hl.Subscription.unpack(p.payload)
            self.next_imu_s = self.next_rc_s = now
        elif pid == hl.HLI_PACKET_ID_CONFIG:
            cfg = hl.HlConfig.unpack(p.payload)
            released = cfg.axis_enable == 0 and bool(self.axis_enable)
            self.axis_enable = cfg.axis_enable & 0x3F
        ack = hl.encode_device_packet(hl.HLI_PACKET_ID_ACK, hl.pack_ack(pid)) if p.wants_ack else None
        return HlPacketResult(ack, command=command, released=released)

    def serial_input(self, now: float, motors_on: bool) -> tuple[ll.CtrlInput | None, bool, bool]:
        """(command the LL takes, whether it counts as 'serial active', whether the host's
        commands timed out while it had axes enabled): the motor sequence first, then CONTROL_LL
        while valid."""
        valid = self.validity.tick(now)
        timed_out = not valid and self.axis_enable != 0
        seq = ll.CtrlInput(pitch=0, roll=0, yaw=ll.STICK_MAX_CMD, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
        neutral = ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
        if self.motor_state == 1:
            if now - self.motor_state_t_s > hl.MOTOR_SEQUENCE_TIMEOUT_S:
                self.motor_state = -1
                return neutral, False, timed_out
            if motors_on:
                self.motor_state = 2
                return neutral, False, timed_out
            return seq, False, timed_out
        if self.motor_state == 0:
            if now - self.motor_state_t_s > hl.MOTOR_SEQUENCE_TIMEOUT_S or not motors_on:
                self.motor_state = -1
                return neutral, False, timed_out
            return seq, False, timed_out
        if valid and self.axis_enable:
            p, r, y, t = self.cmd_ll
            return ll.CtrlInput(pitch=p, roll=r, yaw=y, thrust=t, ctrl=self.axis_enable), True, timed_out
        return None, False, timed_out

    def imu_due(self, now: float) -> bool:
        if not self.sub.imu_ms or (nxt := _next_due(self.next_imu_s, self.sub.imu_ms * 1e-3, now)) is None:
            return False
        self.next_imu_s = nxt
        return True

    def rc_due(self, now: float) -> bool:
        if not self.sub.rc_ms or (nxt := _next_due(self.next_rc_s, self.sub.rc_ms * 1e-3, now)) is None:
            return False
        self.next_rc_s = nxt
        return True

    def status_due(self, now: float) -> bool:
        if (nxt := _next_due(self.next_status_s, hl.STATUS_PERIOD_S, now)) is None:
            return False
        self.next_status_s = nxt
        return True

    def motors_field(self, motors_on: bool) -> int:
        """STATUS ``motors``: the request being flown, else running/off."""
        if self.motor_state in (0, 1):
            return self.motor_state
        return hl.MOTORS_RUNNING if motors_on else hl.MOTORS_OFF
