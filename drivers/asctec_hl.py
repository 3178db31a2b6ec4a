"""Sans-I/O codec for the ETH "HL interface" protocol (``ethz-asl/asctec_mav_framework``).

This is the protocol of ETH's replacement firmware for the AutoPilot's high-level processor
(HLP), the higher-rate serial path: subscribed telemetry up to 1 kHz per packet and attitude/thrust
commands that the HLP forwards to the LL over SPI at 1 kHz, on a UART that autobauds up to
921600. References (docs/asctec.md): the ETH sources
(``asctec_hl_comm/HL_interface.h``, ``asctec_hl_interface/src/comm.cpp``,
``hl_interface.cpp``, ``asctec_hl_firmware/sdk.c``).

Framing (little-endian, packed structs):

- host -> HLP: ``'a' '*' '>'`` + size u8 + packet id u8 + flag u8 + payload + CRC16 over
  (id, flag, payload). ``flag & 0x01`` asks the HLP for an ACK packet.
- HLP -> host: ``0xFF 0x09`` + size u8 + packet type u8 + payload + CRC16 over (type, payload).
- CRC16 is the AscTec CRC of :mod:`drivers.asctec_ll` (seed 0x00FF).
- Before anything else the host writes a single ``'a'`` so that the HLP's autobaud locks on.

Packets used here: IMU 0x01, STATUS 0x02, RC 0x04, CONTROL_LL 0x06, MOTORS 0x09, BAUDRATE 0x0a
(ETH uses it as an acknowledged "are you there" probe), SUBSCRIPTION 0x0f (packet periods in ms),
ACK 0x11, CONFIG 0x12 (control mode and the per-axis enable bits that the HLP copies into the
LL's ``CTRL_INPUT.ctrl``).

Axes: the ETH firmware converts the LL's NED/FRD data to ENU/FLU before sending (``sdk.c``
``sendImuData``: acc_y, acc_z, pitch and the pitch/yaw rates negated, yaw = 360 deg - yaw). The
decoders here convert back, so every value leaving this module is SI in FRD body / NED world axes,
like :mod:`drivers.asctec_ll`. CONTROL_LL carries the LL stick-equivalent values unchanged (the
firmware copies them into ``CTRL_INPUT``), so the same :class:`~drivers.asctec_ll.StickScaling`
applies.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.asctec_ll import (
    CTRL_ALL_AXES,
    FM_EMERGENCY,
    FM_SERIAL_ACTIVE,
    FM_SERIAL_ENABLED,
    G_M_S2,
    RC_CENTER,
    RC_CHANNEL_MAX,
    RC_SERIAL_ENABLE_THRESHOLD,
    STICK_MAX_CMD,
    THRUST_MAX_CMD,
    ParserStats,
    _sat16,
    crc16,
)
from drivers.crc import crc16_asctec as crc16_fast
from flightstack.core.errors import ConfigError
from flightstack.core.rotation import wrap_pi_upper

HOST_PREAMBLE = b"a*>"
DEVICE_PREAMBLE = b"\xff\x09"
AUTOBAUD_BYTE = b"a"
HOST_OVERHEAD_B = 8  # preamble 3 + size + id + flag + crc 2
DEVICE_OVERHEAD_B = 6  # preamble 2 + size + type + crc 2

HLI_PACKET_ID_IMU = 0x01
HLI_PACKET_ID_STATUS = 0x02
HLI_PACKET_ID_GPS = 0x03
HLI_PACKET_ID_RC = 0x04
HLI_PACKET_ID_CONTROL_LL = 0x06
HLI_PACKET_ID_CONTROL_HL = 0x07
HLI_PACKET_ID_MOTORS = 0x09
HLI_PACKET_ID_BAUDRATE = 0x0A
HLI_PACKET_ID_TIMESYNC = 0x0C
HLI_PACKET_ID_SUBSCRIPTION = 0x0F
HLI_PACKET_ID_ACK = 0x11
HLI_PACKET_ID_CONFIG = 0x12
HLI_PACKET_ID_MAG = 0x13

HLI_COMM_ACK = 0x01

HLI_MODE_STATE_ESTIMATION_OFF = 0x01
HLI_MODE_POSCTRL_OFF = 0x10

# HLI_STATUS.motors
MOTORS_OFF = -1
MOTORS_STOPPING = 0
MOTORS_STARTING = 1
MOTORS_RUNNING = 2

# Firmware facts (ETH asctec_hl_firmware/sdk.c)
STATUS_PERIOD_S = 0.5  # sendStatus() every 500 SDK loops of 1 ms, not subscribable
CMD_VALID_PERIOD_S = 0.1  # CMD_MAX_PERIOD: a CONTROL_LL must arrive in each 100 ms window
CMD_VALID_MIN = -2  # cmdLLValid counter bounds: 3 windows with commands needed to engage,
CMD_VALID_MAX = 3  # and 3 empty windows to fall back to "no serial command"
MOTOR_SEQUENCE_TIMEOUT_S = 1.5  # the HLP holds the start/stop stick sequence at most 1.5 s

IMU_FMT = struct.Struct("<q3h3h2hHih")  # 32 B
STATUS_FMT = struct.Struct("<qh5H2ib2Ibq")  # 46 B
RC_FMT = struct.Struct("<q8H")  # 24 B
CMD_LL_FMT = struct.Struct("<4h")  # 8 B
MOTORS_FMT = struct.Struct("<B")
SUBSCRIPTION_FMT = struct.Struct("<6H")  # 12 B, periods in ms (0 = off)
CONFIG_FMT = struct.Struct("<4H")  # 8 B
BAUDRATE_FMT = struct.Struct("<2I")  # 8 B
ACK_FMT = struct.Struct("<B")

EXPECTED_LEN_B = {
    HLI_PACKET_ID_IMU: IMU_FMT.size,
    HLI_PACKET_ID_STATUS: STATUS_FMT.size,
    HLI_PACKET_ID_RC: RC_FMT.size,
    HLI_PACKET_ID_ACK: ACK_FMT.size,
}
HOST_EXPECTED_LEN_B = {
    HLI_PACKET_ID_CONTROL_LL: CMD_LL_FMT.size,
    HLI_PACKET_ID_MOTORS: MOTORS_FMT.size,
    HLI_PACKET_ID_SUBSCRIPTION: SUBSCRIPTION_FMT.size,
    HLI_PACKET_ID_CONFIG: CONFIG_FMT.size,
    HLI_PACKET_ID_BAUDRATE: BAUDRATE_FMT.size,
}

ACC_LSB_MG = 1e-3 * G_M_S2  # HLI_IMU acc in mg
ANGVEL_LSB_DEG_S = 0.015  # HLI_IMU: "bias-free in units of 0.015 deg/s"
ANGLE_LSB_DEG = 0.01  # HLI_IMU: deg * 100
_DEG = math.pi / 180.0


def device_frame_len(packet_type: int) -> int:
    return DEVICE_OVERHEAD_B + EXPECTED_LEN_B[packet_type]


def host_frame_len(packet_id: int) -> int:
    return HOST_OVERHEAD_B + HOST_EXPECTED_LEN_B[packet_id]


# ----------------------------------------------------------------------------- decoded messages


@dataclass(frozen=True, slots=True)
class HlImu:
    """HLI_IMU converted to FRD/NED SI. ``timestamp_us`` is the HLP's own (time-synced) clock."""

    timestamp_us: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_x_rad_s: float
    rate_y_rad_s: float
    rate_z_rad_s: float
    acc_x_m_s2: float
    acc_y_m_s2: float
    acc_z_m_s2: float
    height_m: float  # pressure height, up positive
    dheight_m_s: float


@dataclass(frozen=True, slots=True)
class HlStatus:
    timestamp_us: int
    battery_voltage_v: float
    state_estimation: int
    position_control: int
    flight_mode: int  # LL flight mode bits (0x20 serial enabled, 0x40 active, 0x80 emergency)
    flight_time_s: int
    cpu_load: int
    motors: int  # -1 off, 0 stopping, 1 starting, 2 running
    rx_packets: int
    rx_packets_good: int

    @property
    def serial_enabled(self) -> bool:
        return bool(self.flight_mode & FM_SERIAL_ENABLED)

    @property
    def serial_active(self) -> bool:
        return bool(self.flight_mode & FM_SERIAL_ACTIVE)

    @property
    def emergency(self) -> bool:
        return bool(self.flight_mode & FM_EMERGENCY)

    @property
    def motors_running(self) -> bool:
        return self.motors == MOTORS_RUNNING


@dataclass(frozen=True, slots=True)
class HlRc:
    """HLI_RCDATA: channel 0 pitch, 1 roll, 2 thrust, 3 yaw, 4 serial enable, 5 flight mode; 0..4095."""

    timestamp_us: int
    channels: tuple[int, ...]

    @property
    def serial_switch_on(self) -> bool:
        return self.channels[4] > RC_SERIAL_ENABLE_THRESHOLD

    @property
    def present(self) -> bool:
        """All-zero channels are what the LL reports with no receiver signal."""
        return any(self.channels)

    def sticks_norm(self) -> tuple[float, float, float, float]:
        ch = self.channels

        def c(x: float) -> float:
            return -1.0 if x < -1.0 else 1.0 if x > 1.0 else x

        return (
            c((ch[1] - RC_CENTER) / STICK_MAX_CMD),
            c((ch[0] - RC_CENTER) / STICK_MAX_CMD),
            c((ch[3] - RC_CENTER) / STICK_MAX_CMD),
            min(1.0, max(0.0, ch[2] / RC_CHANNEL_MAX)),
        )


@dataclass(frozen=True, slots=True)
class HlAck:
    packet_id: int


@dataclass(frozen=True, slots=True)
class HlRawPacket:
    """A valid packet of a type we do not decode (GPS, MAG, TIMESYNC, ...)."""

    packet_type: int
    payload: bytes


HlMessage = HlImu | HlStatus | HlRc | HlAck | HlRawPacket


def decode_imu(payload: bytes) -> HlImu:
    ts, ax, ay, az, wr, wp, wy, ar, ap, ayaw, h, dh = IMU_FMT.unpack(payload)
    a = ANGLE_LSB_DEG * _DEG
    w = ANGVEL_LSB_DEG_S * _DEG
    # ENU/FLU on the wire -> NED/FRD: negate y and z axes, yaw = 360 - yaw_enu
    return HlImu(
        timestamp_us=ts,
        roll_rad=ar * a,
        pitch_rad=-ap * a,
        yaw_rad=wrap_pi_upper(-ayaw * a),
        rate_x_rad_s=wr * w,
        rate_y_rad_s=-wp * w,
        rate_z_rad_s=-wy * w,
        acc_x_m_s2=ax * ACC_LSB_MG,
        acc_y_m_s2=-ay * ACC_LSB_MG,
        acc_z_m_s2=-az * ACC_LSB_MG,
        height_m=h * 1e-3,
        dheight_m_s=dh * 1e-3,
    )


def decode_status(payload: bytes) -> HlStatus:
    f = STATUS_FMT.unpack(payload)
    return HlStatus(
        timestamp_us=f[0],
        battery_voltage_v=f[1] * 1e-3,
        state_estimation=f[2],
        position_control=f[3],
        flight_mode=f[4],
        flight_time_s=f[5],
        cpu_load=f[6],
        motors=f[9],
        rx_packets=f[10],
        rx_packets_good=f[11],
    )


def decode_rc(payload: bytes) -> HlRc:
    f = RC_FMT.unpack(payload)
    return HlRc(timestamp_us=f[0], channels=tuple(f[1:9]))


def decode_ack(payload: bytes) -> HlAck:
    return HlAck(packet_id=payload[0])


_DECODERS: dict[int, Callable[[bytes], HlMessage]] = {
    HLI_PACKET_ID_IMU: decode_imu,
    HLI_PACKET_ID_STATUS: decode_status,
    HLI_PACKET_ID_RC: decode_rc,
    HLI_PACKET_ID_ACK: decode_ack,
}


# ----------------------------------------------------------------------------- parsers


# The largest payload an HL packet we do not decode may declare. ETH's HL_interface.h packets are
# all well below it (the largest, HLI_GPS / HLI_EXT_POSITION, are under 64 B); a size byte above it
# is rejected without a CRC, which bounds the work a hostile stream (nested ``FF 09 FF`` preambles
# whose 255-byte "frames" each need a CRC) can cause per byte (issue 20 item 6).
MAX_UNKNOWN_PAYLOAD_B = 128

class _Framer:
    """Shared frame hunter for both directions: preamble, size, id[, flag], payload, CRC.

    Work per input byte is bounded whatever arrives: the scan keeps an index into the buffer and
    trims it once per call (no per-candidate copy of the tail), a candidate whose declared size
    cannot be right (not the struct size of a known id, or above ``MAX_UNKNOWN_PAYLOAD_B``) is
    rejected without a CRC, and the CRC runs in C (:func:`drivers.crc.crc16_asctec`).
    """

    def __init__(
        self, preamble: bytes, has_flag: bool, expected_len: dict[int, int], *, strict_known: bool
    ) -> None:
        self._buf = bytearray()
        self._pre = preamble
        self._np = len(preamble)
        self._flag = has_flag
        self._expected = expected_len
        # the device side passes wrong-length frames on (its caller counts them as bad_length)
        self._strict = strict_known
        self.stats = ParserStats()

    @property
    def buffered_b(self) -> int:
        return len(self._buf)

    def frames(self, data: bytes | bytearray | memoryview) -> list[tuple[int, int, bytes]]:
        """Complete, CRC-valid frames as (id, flag, payload); everything else counted."""
        buf = self._buf
        buf += data
        out: list[tuple[int, int, bytes]] = []
        st = self.stats
        pre = self._pre
        np_ = self._np
        hdr = np_ + (3 if self._flag else 2)  # preamble + size + id (+ flag)
        id_at = np_ + 1
        expected = self._expected
        strict = self._strict
        find = buf.find
        n = len(buf)
        pos = 0
        while True:
            i = find(pre, pos)
            if i < 0:
                # keep a possible partial preamble at the end
                keep = 0
                for k in range(np_ - 1, 0, -1):
                    if buf.endswith(pre[:k]):
                        keep = k
                        break
                st.garbage_bytes += n - keep - pos
                pos = n - keep
                break
            st.garbage_bytes += i - pos
            pos = i
            if n - i < hdr:
                break
            size = buf[i + np_]
            exp = expected.get(buf[i + id_at])
            if (exp is None and size > MAX_UNKNOWN_PAYLOAD_B) or (
                strict and exp is not None and size != exp
            ):
                st.bad_length += 1
                pos = i + 1
                continue
            total = hdr + size + 2
            if n - i < total:
                break
            end = i + hdr + size
            body = buf[i + np_ + 1 : end]  # id [flag] payload
            if crc16_fast(body) != (buf[end] | (buf[end + 1] << 8)):
                st.crc_errors += 1
                pos = i + 1
                continue
            pos = i + total
            if self._flag:
                out.append((body[0], body[1], bytes(body[2:])))
            else:
                out.append((body[0], 0, bytes(body[1:])))
        if pos:
            del buf[:pos]
        return out


class HlHostParser:
    """Parses the HLP -> host stream. Never raises on wire content; drops and counts bad frames."""

    def __init__(self) -> None:
        self._framer = _Framer(
            DEVICE_PREAMBLE, has_flag=False, expected_len=EXPECTED_LEN_B, strict_known=True
        )

    @property
    def stats(self) -> ParserStats:
        return self._framer.stats

    @property
    def buffered_b(self) -> int:
        return self._framer.buffered_b

    def feed(self, data: bytes | bytearray | memoryview) -> list[HlMessage]:
        out: list[HlMessage] = []
        st = self._framer.stats
        for ptype, _flag, payload in self._framer.frames(data):
            decoder = _DECODERS.get(ptype)
            if decoder is None:
                st.unknown += 1
                st.frames += 1
                st.count(f"type_{ptype:#04x}")
                out.append(HlRawPacket(ptype, payload))
                continue
            if len(payload) != EXPECTED_LEN_B[ptype]:
                st.bad_length += 1
                continue
            msg = decoder(payload)
            st.frames += 1
            if isinstance(msg, HlAck):
                st.acks += 1
            st.count(type(msg).__name__)
            out.append(msg)
        return out


@dataclass(frozen=True, slots=True)
class HostPacket:
    """A CRC-valid host -> HLP packet (device side)."""

    packet_id: int
    flag: int
    payload: bytes

    @property
    def wants_ack(self) -> bool:
        return bool(self.flag & HLI_COMM_ACK)


class HlDeviceParser:
    """Parses the host -> HLP stream (what the HLP receives). Length checks are the caller's:
    the firmware registers fixed-size receive buffers per packet id (see ``HOST_EXPECTED_LEN_B``)."""

    def __init__(self) -> None:
        self._framer = _Framer(
            HOST_PREAMBLE, has_flag=True, expected_len=HOST_EXPECTED_LEN_B, strict_known=False
        )

    @property
    def stats(self) -> ParserStats:
        return self._framer.stats

    def feed(self, data: bytes | bytearray | memoryview) -> list[HostPacket]:
        out: list[HostPacket] = []
        st = self._framer.stats
        for pid, flag, payload in self._framer.frames(data):
            exp = HOST_EXPECTED_LEN_B.get(pid)
            if exp is not None and len(payload) != exp:
                st.bad_length += 1
                continue
            st.frames += 1
            st.count(f"id_{pid:#04x}")
            out.append(HostPacket(pid, flag, payload))
        return out


# ----------------------------------------------------------------------------- host encoders


def encode_host_packet(packet_id: int, payload: bytes, *, ack: bool = False) -> bytes:
    if len(payload) > 255:
        raise ValueError("HL payload above 255 bytes")
    flag = HLI_COMM_ACK if ack else 0
    body = bytes((packet_id & 0xFF, flag)) + payload
    return HOST_PREAMBLE + bytes((len(payload),)) + body + struct.pack("<H", crc16(body))


def encode_control_ll(pitch: int, roll: int, yaw: int, thrust: int) -> bytes:
    """CONTROL_LL (HLI_CMD_LL x=pitch, y=roll, yaw, z=thrust), stick units, clamped."""
    p = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(pitch)))
    r = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(roll)))
    y = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(yaw)))
    t = max(0, min(THRUST_MAX_CMD, int(thrust)))
    return encode_host_packet(HLI_PACKET_ID_CONTROL_LL, CMD_LL_FMT.pack(p, r, y, t))


def encode_motors(start: bool) -> bytes:
    """MOTORS: 1 start, 0 stop; always acknowledged (ETH resends up to 5 times)."""
    return encode_host_packet(HLI_PACKET_ID_MOTORS, MOTORS_FMT.pack(1 if start else 0), ack=True)


@dataclass(frozen=True, slots=True, kw_only=True)
class Subscription:
    """HLI_SUBSCRIPTION: packet periods in ms (0 = not sent)."""

    imu_ms: int = 20
    rc_ms: int = 100
    ssdk_debug_ms: int = 0
    gps_ms: int = 0
    ekf_state_ms: int = 0
    mag_ms: int = 0

    def __post_init__(self) -> None:
        for name in ("imu_ms", "rc_ms", "ssdk_debug_ms", "gps_ms", "ekf_state_ms", "mag_ms"):
            v = getattr(self, name)
            if not 0 <= v <= 0xFFFF:
                raise ConfigError(f"{name} must be 0..65535 ms, got {v}", f"Subscription.{name}")

    def pack(self) -> bytes:
        return SUBSCRIPTION_FMT.pack(
            self.imu_ms, self.rc_ms, self.ssdk_debug_ms, self.gps_ms, self.ekf_state_ms, self.mag_ms
        )

    @classmethod
    def unpack(cls, payload: bytes) -> Subscription:
        i, r, s, g, e, m = SUBSCRIPTION_FMT.unpack(payload)
        return cls(imu_ms=i, rc_ms=r, ssdk_debug_ms=s, gps_ms=g, ekf_state_ms=e, mag_ms=m)


def encode_subscription(sub: Subscription) -> bytes:
    return encode_host_packet(HLI_PACKET_ID_SUBSCRIPTION, sub.pack(), ack=True)


@dataclass(frozen=True, slots=True, kw_only=True)
class HlConfig:
    """HLI_CONFIG. ``axis_enable`` bits are the LL ctrl bits the HLP applies to CONTROL_LL."""

    mode_state_estimation: int = HLI_MODE_STATE_ESTIMATION_OFF
    mode_position_control: int = HLI_MODE_POSCTRL_OFF
    axis_enable: int = 0
    battery_warning_mv: int = 10000

    def pack(self) -> bytes:
        return CONFIG_FMT.pack(
            self.mode_state_estimation,
            self.mode_position_control,
            self.axis_enable & 0xFFFF,
            self.battery_warning_mv,
        )

    @classmethod
    def unpack(cls, payload: bytes) -> HlConfig:
        se, pc, ax, bw = CONFIG_FMT.unpack(payload)
        return cls(mode_state_estimation=se, mode_position_control=pc, axis_enable=ax, battery_warning_mv=bw)


def encode_config(axis_enable: int = CTRL_ALL_AXES, battery_warning_mv: int = 10000) -> bytes:
    cfg = HlConfig(axis_enable=axis_enable, battery_warning_mv=battery_warning_mv)
    return encode_host_packet(HLI_PACKET_ID_CONFIG, cfg.pack(), ack=True)


def encode_baudrate_probe() -> bytes:
    """ETH's connection check: an acknowledged BAUDRATE packet the HLP otherwise ignores."""
    return encode_host_packet(HLI_PACKET_ID_BAUDRATE, BAUDRATE_FMT.pack(0, 0), ack=True)


def decode_control_ll(payload: bytes) -> tuple[int, int, int, int]:
    """(pitch, roll, yaw, thrust) from a CONTROL_LL payload (device side)."""
    p, r, y, t = CMD_LL_FMT.unpack(payload)
    return p, r, y, t


# ----------------------------------------------------------------------------- device encoders


def encode_device_packet(packet_type: int, payload: bytes) -> bytes:
    if len(payload) > 255:
        raise ValueError("HL payload above 255 bytes")
    body = bytes((packet_type & 0xFF,)) + payload
    return DEVICE_PREAMBLE + bytes((len(payload),)) + body + struct.pack("<H", crc16(body))


def pack_imu(
    *,
    timestamp_us: int,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    rate_x_rad_s: float,
    rate_y_rad_s: float,
    rate_z_rad_s: float,
    acc_x_m_s2: float,
    acc_y_m_s2: float,
    acc_z_m_s2: float,
    height_m: float = 0.0,
    dheight_m_s: float = 0.0,
) -> bytes:
    """HLI_IMU from FRD/NED SI values, converted to the firmware's ENU/FLU wire convention."""
    a = 1.0 / (ANGLE_LSB_DEG * _DEG)
    w = 1.0 / (ANGVEL_LSB_DEG_S * _DEG)
    g = 1.0 / ACC_LSB_MG
    yaw_enu = round(((-yaw_rad) % (2.0 * math.pi)) * a) % 36000
    return IMU_FMT.pack(
        int(timestamp_us),
        _sat16(acc_x_m_s2 * g),
        _sat16(-acc_y_m_s2 * g),
        _sat16(-acc_z_m_s2 * g),
        _sat16(rate_x_rad_s * w),
        _sat16(-rate_y_rad_s * w),
        _sat16(-rate_z_rad_s * w),
        _sat16(roll_rad * a),
        _sat16(-pitch_rad * a),
        yaw_enu,
        max(-(2**31), min(2**31 - 1, round(height_m * 1000.0))),
        _sat16(dheight_m_s * 1000.0),
    )


def pack_status(
    *,
    timestamp_us: int,
    battery_voltage_v: float,
    flight_mode: int,
    flight_time_s: int,
    motors: int,
    cpu_load: int = 10,
    rx_packets: int = 0,
    rx_packets_good: int = 0,
) -> bytes:
    return STATUS_FMT.pack(
        int(timestamp_us),
        max(0, min(32767, round(battery_voltage_v * 1000.0))),
        HLI_MODE_STATE_ESTIMATION_OFF,
        HLI_MODE_POSCTRL_OFF,
        flight_mode & 0xFFFF,
        max(0, min(0xFFFF, int(flight_time_s))),
        cpu_load & 0xFFFF,
        0,
        0,
        int(motors),
        rx_packets & 0xFFFFFFFF,
        rx_packets_good & 0xFFFFFFFF,
        0,
        0,
    )


def pack_rc(*, timestamp_us: int, channels: tuple[int, ...]) -> bytes:
    if len(channels) != 8:
        raise ValueError("HLI_RCDATA has 8 channels")
    return RC_FMT.pack(int(timestamp_us), *(max(0, min(RC_CHANNEL_MAX, int(c))) for c in channels))


def pack_ack(packet_id: int) -> bytes:
    return ACK_FMT.pack(packet_id & 0xFF)


# ----------------------------------------------------------------------------- link budget


@dataclass(frozen=True, slots=True)
class HlSchedule:
    """Subscription and command rate that fit the link (see :func:`plan_hl_schedule`)."""

    subscription: Subscription
    command_hz: float
    downlink_b_s: float
    uplink_b_s: float
    link_b_s: float

    @property
    def imu_hz(self) -> float:
        return 1000.0 / self.subscription.imu_ms if self.subscription.imu_ms else 0.0

    @property
    def rc_hz(self) -> float:
        return 1000.0 / self.subscription.rc_ms if self.subscription.rc_ms else 0.0

    @property
    def downlink_utilisation(self) -> float:
        return self.downlink_b_s / self.link_b_s

    @property
    def uplink_utilisation(self) -> float:
        return self.uplink_b_s / self.link_b_s


def plan_hl_schedule(
    baud: int,
    *,
    utilisation: float = 0.85,
    imu_hz: float = 200.0,
    rc_hz: float = 100.0,
    command_hz: float = 200.0,
) -> HlSchedule:
    """Scale the IMU/RC subscription and the CONTROL_LL rate down until they fit the link.

    Downlink per second: IMU 38 B x imu_hz + RC 30 B x rc_hz + STATUS 52 B x 2 (fixed by the
    firmware). Uplink: CONTROL_LL 16 B x command_hz. 8N1, 10 bits per byte. At 921600 baud
    (92160 B/s) the targets fit with room to spare (IMU 200 Hz, RC 100 Hz, commands 200 Hz: 12 %
    down, 3.5 % up); at 57600 (5760 B/s) the subscription is scaled to IMU 83 Hz, RC 43 Hz.
    The RC packet carries the serial-enable switch, so its rate bounds how fast the pilot's
    override is seen on this path.
    """
    if baud <= 0:
        raise ConfigError(f"baud must be > 0, got {baud}", "baud")
    link = baud / 10.0
    imu_b = device_frame_len(HLI_PACKET_ID_IMU)
    rc_b = device_frame_len(HLI_PACKET_ID_RC)
    st_b = device_frame_len(HLI_PACKET_ID_STATUS) / STATUS_PERIOD_S
    cmd_b = host_frame_len(HLI_PACKET_ID_CONTROL_LL)
    budget = utilisation * link - st_b
    if budget <= 0:
        raise ConfigError(f"baud {baud} too low for the HL status packet alone", "baud")
    s = min(1.0, budget / (imu_hz * imu_b + rc_hz * rc_b))
    imu_ms = max(1, math.ceil(1000.0 / (imu_hz * s)))
    rc_ms = max(1, math.ceil(1000.0 / (rc_hz * s)))
    cmd_hz = float(min(command_hz, math.floor(utilisation * link / cmd_b)))
    sub = Subscription(imu_ms=imu_ms, rc_ms=rc_ms)
    down = 1000.0 / imu_ms * imu_b + 1000.0 / rc_ms * rc_b + st_b
    return HlSchedule(
        subscription=sub, command_hz=cmd_hz, downlink_b_s=down, uplink_b_s=cmd_hz * cmd_b, link_b_s=link
    )


@dataclass(slots=True)
class CmdValidity:
    """The ETH firmware's CONTROL_LL validity counter (``sdk.c`` ``cmdLLValid``), pure.

    Every 100 ms window with at least one CONTROL_LL counts up, an empty window counts down,
    bounded to [-2, 3]; commands are forwarded to the LL while the counter is > 0. So a stream
    needs 3 windows (~200-300 ms) to engage and falls back after 3 missed windows.
    """

    value: int = CMD_VALID_MIN
    _new: bool = False
    _window_start_s: float | None = field(default=None)

    def on_command(self) -> None:
        self._new = True

    def tick(self, now_s: float) -> bool:
        if self._window_start_s is None:
            self._window_start_s = now_s
        while now_s - self._window_start_s >= CMD_VALID_PERIOD_S:
            self._window_start_s += CMD_VALID_PERIOD_S
            if self._new:
                self.value = min(CMD_VALID_MAX, self.value + 1)
            else:
                self.value = max(CMD_VALID_MIN, self.value - 1)
            self._new = False
        return self.value > 0
