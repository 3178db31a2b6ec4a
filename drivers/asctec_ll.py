"""Sans-I/O codec for the AscTec AutoPilot low-level processor's serial "scientific interface".

References: the AscTec Hummingbird/AutoPilot manual p.15-17 and 24-26, CCNY ``asctec_drivers``,
ETH ``asctec_mav_framework`` (docs/asctec.md). Nothing here does I/O or reads a clock: bytes go
in, decoded values come out, and commands are encoded into bytes (the h11 pattern).
The async shell is :mod:`drivers.asctec_backend`; the emulator :mod:`sim_backend.asctec_vehicle`
uses the device-side half.

Wire format (little-endian, natural alignment of the LPC2146 ARM7):

- host -> LL poll: ``">*>p"`` + uint16 packet mask. The LL answers with one framed packet per
  requested struct and then waits for the next poll (no free-running stream).
- LL -> host packet: ``">*>"`` + uint16 payload length + uint8 descriptor + payload + uint16
  CRC16 over the payload only + ``"<#<"`` (11 bytes overhead).
- host -> LL attitude/thrust command: ``">*>di"`` + the 12-byte ``CTRL_INPUT`` struct
  (six int16: pitch, roll, yaw, thrust, ctrl, chksum = sum + 0xAAAA, 16-bit wrap).
- LL -> host acknowledgement of a command: ``">a"`` + uint8 descriptor + ``"a<"``.

CRC16: the AutoPilot manual's byte update, seeded 0x00FF, no final XOR. It is the reflected
CRC-CCITT (0x8408) of MAVLink's X.25 with a different seed; check value for ``b"123456789"`` is
0x9DB8. We compute it with a 256-entry table (identical results, ~8x faster in CPython).

Units: every decoded value is SI (rad, rad/s, m/s^2, V, m) in FRD body / NED world axes. The LL
reports attitude with yaw 0..360 deg clockwise from above and pitch nose-up positive (ETH
``sdk.c``: "LL firmware 2012 is NED now"), which is NED/FRD already. The stick-equivalent command
signs (``StickScaling.*_sign``) follow ETH's ``hl_interface.cpp`` ("spin directions positive
according to the right-hand rule" in FLU axes, passed unchanged to the LL): positive pitch command
= nose down, positive roll = right side down, positive yaw = counter-clockwise from above. They
are parameters because no source verifies them on hardware: check them on the bench, props off.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from flightstack.core.rotation import wrap_pi, wrap_pi_upper

G_M_S2 = 9.80665

# ----------------------------------------------------------------------------- CRC16


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _make_crc_table()
CRC_SEED = 0x00FF  # AutoPilot manual: unsigned short crc = 0xff


def crc16(data: bytes | bytearray | memoryview, crc: int = CRC_SEED) -> int:
    """AscTec CRC16 of ``data`` starting from ``crc`` (chainable: pass a previous result)."""
    table = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


# ----------------------------------------------------------------------------- constants

START = b">*>"
STOP = b"<#<"
FRAME_OVERHEAD_B = 11  # start 3 + length 2 + descriptor 1 + crc 2 + stop 3
ACK_LEN_B = 5
POLL_LEN_B = 6
CTRL_INPUT_CMD_LEN_B = 17  # ">*>di" + 12

# Packet descriptors (AutoPilot manual p.16; CCNY telemetry.h)
PD_IMURAWDATA = 0x01
PD_LLSTATUS = 0x02
PD_IMUCALCDATA = 0x03
PD_HLSTATUS = 0x04
PD_DEBUGDATA = 0x05
PD_CTRLOUT = 0x11
PD_FLIGHTPARAMS = 0x12
PD_CTRLCOMMANDS = 0x13
PD_CTRLINTERNAL = 0x14
PD_RCDATA = 0x15
PD_CTRLSTATUS = 0x16
PD_CTRLINPUT = 0x17
PD_GPSDATA = 0x23
PD_GPSDATAADVANCED = 0x29

# Poll request bits (manual p.16-17; CCNY REQUEST_BITMASK)
POLL_LL_STATUS = 0x0001
POLL_IMU_RAWDATA = 0x0002
POLL_IMU_CALCDATA = 0x0004
POLL_RC_DATA = 0x0008
POLL_CTRL_OUT = 0x0010
POLL_GPS_DATA = 0x0080
POLL_CURRENT_WAY = 0x0100
POLL_GPS_DATA_ADVANCED = 0x0200
POLL_CAM_DATA = 0x0800

# Order in which the LL answers a multi-bit poll (bit order); each bit's descriptor.
POLL_BIT_TO_PD: tuple[tuple[int, int], ...] = (
    (POLL_LL_STATUS, PD_LLSTATUS),
    (POLL_IMU_RAWDATA, PD_IMURAWDATA),
    (POLL_IMU_CALCDATA, PD_IMUCALCDATA),
    (POLL_RC_DATA, PD_RCDATA),
    (POLL_CTRL_OUT, PD_CTRLOUT),
)

# CTRL_INPUT.ctrl bits: per-axis takeover; axes without their bit stay on the RC sticks.
CTRL_PITCH = 0x01
CTRL_ROLL = 0x02
CTRL_YAW = 0x04
CTRL_THRUST = 0x08
CTRL_ALL_AXES = CTRL_PITCH | CTRL_ROLL | CTRL_YAW | CTRL_THRUST
CTRL_CHECKSUM_SEED = 0xAAAA

# LL_STATUS.flightMode bits (APSDK sdkio.c; AscTec wiki variable list)
FM_ATTITUDE_CONTROL = 0x01
FM_HEIGHT_CONTROL = 0x02
FM_POSITION_CONTROL = 0x04
FM_SERIAL_ENABLED = 0x20  # RC channel 5 switch allows serial commands
FM_SERIAL_ACTIVE = 0x40  # serial commands are being applied
FM_EMERGENCY = 0x80  # RC link lost: serial disabled, LL emergency behaviour

STICK_MAX_CMD = 2047
THRUST_MAX_CMD = 4095
RC_CHANNEL_MAX = 4095
RC_CENTER = 2048  # stick centre on RC channels 0..4095 (AscTec HL SDK sdk.h; docs/asctec.md)
RC_SERIAL_ENABLE_THRESHOLD = 2048  # HL SDK: channel[4] > 2048 enables the serial interface

# Struct layouts (sizes derived with gcc natural alignment, docs/protocols.md#asctec-ll-structs)
LL_STATUS_FMT = struct.Struct("<hhhhbbbbhh")  # 16 B
IMU_CALCDATA_FMT = struct.Struct("<6i6h14i")  # 92 B
RC_DATA_FMT = struct.Struct("<8H8HBx")  # 34 B
CTRL_OUT_FMT = struct.Struct("<iiii")  # 16 B
CTRL_INPUT_FMT = struct.Struct("<hhhhhh")  # 12 B
POLL_FMT = struct.Struct("<H")

EXPECTED_LEN_B = {
    PD_LLSTATUS: LL_STATUS_FMT.size,
    PD_IMUCALCDATA: IMU_CALCDATA_FMT.size,
    PD_RCDATA: RC_DATA_FMT.size,
    PD_CTRLOUT: CTRL_OUT_FMT.size,
}
MAX_PAYLOAD_B = 128  # larger than every struct we poll; bounds how long a bogus length can stall us

# Scale factors
ANGLE_LSB_DEG = 1e-3  # IMU_CALCDATA angles: 1000 = 1 deg
# IMU_CALCDATA angvel: "raw 16 bit, bias free". CCNY uses 1/64.8, UPenn 0.0154, ETH/APSDK 0.015
# deg/s per LSB; the two that agree give ~0.0154 (docs/protocols.md#asctec-ll-structs).
ANGVEL_LSB_DEG_S = 0.0154
ACC_LSB_G = 1e-4  # -10000..+10000 = -1 g..+1 g

_DEG = math.pi / 180.0


def _i16(v: int) -> int:
    """Two's-complement wrap of an int to int16."""
    v &= 0xFFFF
    return v - 0x10000 if v & 0x8000 else v


# ----------------------------------------------------------------------------- decoded messages


@dataclass(frozen=True, slots=True)
class LlStatus:
    """LL_STATUS in SI. ``flight_mode`` keeps the raw bits; the properties decode them."""

    battery_voltage_1_v: float
    battery_voltage_2_v: float
    status: int
    cpu_load_hz: int  # controller cycles per second (~1000)
    compass_enabled: bool
    chksum_error: bool
    flying: bool
    motors_on: bool
    flight_mode: int
    up_time_s: int

    @property
    def serial_enabled(self) -> bool:
        return bool(self.flight_mode & FM_SERIAL_ENABLED)

    @property
    def serial_active(self) -> bool:
        return bool(self.flight_mode & FM_SERIAL_ACTIVE)

    @property
    def emergency(self) -> bool:
        return bool(self.flight_mode & FM_EMERGENCY)


@dataclass(frozen=True, slots=True)
class ImuCalcData:
    """IMU_CALCDATA in SI: attitude (NED yaw, wrapped to (-pi, pi]), FRD rates and specific force."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_x_rad_s: float
    rate_y_rad_s: float
    rate_z_rad_s: float
    acc_x_m_s2: float  # calibrated accelerometer, FRD specific force (level at rest: acc_z = -g)
    acc_y_m_s2: float
    acc_z_m_s2: float
    height_m: float  # fused height (up positive) after data fusion
    dheight_m_s: float
    mag_heading_rad: float


@dataclass(frozen=True, slots=True)
class RcData:
    """RC_DATA: ``channels_out`` are bias-free 0..4095; ``lock`` is True while RC reception is valid."""

    channels_in: tuple[int, ...]
    channels_out: tuple[int, ...]
    lock: bool

    @property
    def serial_switch_on(self) -> bool:
        """RC channel 5 (index 4) above mid: the pilot allows serial commands."""
        return self.channels_out[4] > RC_SERIAL_ENABLE_THRESHOLD

    def sticks_norm(self) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw in [-1, 1], throttle in [0, 1]) from channels_out (0 pitch, 1 roll,
        2 thrust, 3 yaw; HL SDK channel map)."""
        ch = self.channels_out
        return (
            _clip((ch[1] - RC_CENTER) / STICK_MAX_CMD, -1.0, 1.0),
            _clip((ch[0] - RC_CENTER) / STICK_MAX_CMD, -1.0, 1.0),
            _clip((ch[3] - RC_CENTER) / STICK_MAX_CMD, -1.0, 1.0),
            _clip(ch[2] / RC_CHANNEL_MAX, 0.0, 1.0),
        )


@dataclass(frozen=True, slots=True)
class CtrlOut:
    """CONTROLLER_OUTPUT: attitude controller outputs, normalised: nick/roll/yaw in [-1, 1]
    (wire 0..200 = -100..+100 %), thrust in [0, 1] (wire 0..200 = 0..100 %)."""

    nick_norm: float
    roll_norm: float
    yaw_norm: float
    thrust_norm: float


@dataclass(frozen=True, slots=True)
class Ack:
    """``>a`` + descriptor + ``a<``: the LL acknowledged a command."""

    descriptor: int


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A well-formed frame with a descriptor we do not decode (kept for logs and probes)."""

    descriptor: int
    payload: bytes


LlMessage = LlStatus | ImuCalcData | RcData | CtrlOut | Ack | RawFrame


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


# ----------------------------------------------------------------------------- payload decoders


def decode_ll_status(payload: bytes) -> LlStatus:
    v1, v2, status, cpu, compass, chk, flying, motors, fm, up = LL_STATUS_FMT.unpack(payload)
    return LlStatus(
        battery_voltage_1_v=v1 * 1e-3,
        battery_voltage_2_v=v2 * 1e-3,
        status=status,
        cpu_load_hz=cpu,
        compass_enabled=bool(compass),
        chksum_error=bool(chk),
        flying=bool(flying),
        motors_on=bool(motors),
        flight_mode=fm & 0xFFFF,
        up_time_s=up,
    )


def decode_imu_calcdata(payload: bytes) -> ImuCalcData:
    f = IMU_CALCDATA_FMT.unpack(payload)
    a = ANGLE_LSB_DEG * _DEG
    w = ANGVEL_LSB_DEG_S * _DEG
    g = ACC_LSB_G * G_M_S2
    return ImuCalcData(
        roll_rad=f[1] * a,
        pitch_rad=f[0] * a,
        yaw_rad=wrap_pi_upper(f[2] * a),
        rate_x_rad_s=f[4] * w,
        rate_y_rad_s=f[3] * w,
        rate_z_rad_s=f[5] * w,
        acc_x_m_s2=f[6] * g,
        acc_y_m_s2=f[7] * g,
        acc_z_m_s2=f[8] * g,
        height_m=f[22] * 1e-3,
        dheight_m_s=f[23] * 1e-3,
        mag_heading_rad=wrap_pi_upper(f[18] * a),
    )


def decode_rc_data(payload: bytes) -> RcData:
    f = RC_DATA_FMT.unpack(payload)
    return RcData(channels_in=tuple(f[0:8]), channels_out=tuple(f[8:16]), lock=bool(f[16]))


def decode_ctrl_out(payload: bytes) -> CtrlOut:
    n, r, y, t = CTRL_OUT_FMT.unpack(payload)
    return CtrlOut(
        nick_norm=(n - 100) / 100.0,
        roll_norm=(r - 100) / 100.0,
        yaw_norm=(y - 100) / 100.0,
        thrust_norm=t / 200.0,
    )


_DECODERS: dict[int, Callable[[bytes], LlMessage]] = {
    PD_LLSTATUS: decode_ll_status,
    PD_IMUCALCDATA: decode_imu_calcdata,
    PD_RCDATA: decode_rc_data,
    PD_CTRLOUT: decode_ctrl_out,
}


# ----------------------------------------------------------------------------- parser statistics


@dataclass(slots=True)
class ParserStats:
    """Counters a parser keeps; nothing on the wire raises, everything bad is counted here."""

    frames: int = 0  # valid frames decoded (incl. acks and raw frames)
    acks: int = 0
    crc_errors: int = 0
    bad_length: int = 0  # declared length above the limit, or not the struct's size
    bad_stop: int = 0  # stop string not where the length says
    bad_checksum: int = 0  # CTRL_INPUT checksum mismatch (device side)
    garbage_bytes: int = 0  # bytes skipped while hunting for a start string
    unknown: int = 0  # well-formed frames with a descriptor we do not decode
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def dropped_frames(self) -> int:
        return self.crc_errors + self.bad_length + self.bad_stop + self.bad_checksum

    def count(self, name: str) -> None:
        self.by_type[name] = self.by_type.get(name, 0) + 1


# ----------------------------------------------------------------------------- host-side parser


class LlHostParser:
    """Parses the LL -> host byte stream: framed telemetry and ``>a..a<`` acknowledgements.

    ``feed`` never raises on wire content: split frames wait for more bytes, garbage is skipped,
    frames with a bad length, misplaced stop string or CRC mismatch are dropped and counted
    (``stats``). After a rejected frame the scan restarts one byte later, so a real frame that
    started inside a false one is not lost.
    """

    def __init__(self, max_payload_b: int = MAX_PAYLOAD_B) -> None:
        self._buf = bytearray()
        self._max_payload_b = max_payload_b
        self.stats = ParserStats()

    @property
    def buffered_b(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[LlMessage]:
        buf = self._buf
        buf += data
        out: list[LlMessage] = []
        st = self.stats
        while True:
            i = buf.find(b">")
            if i < 0:
                st.garbage_bytes += len(buf)
                buf.clear()
                break
            if i:
                st.garbage_bytes += i
                del buf[:i]
            n = len(buf)
            if n < 2:
                break
            second = buf[1]
            if second == 0x2A:  # '*': telemetry frame
                if n < 3:
                    break
                if buf[2] != 0x3E:
                    st.garbage_bytes += 1
                    del buf[:1]
                    continue
                if n < 6:
                    break
                length = buf[3] | (buf[4] << 8)
                if length > self._max_payload_b:
                    st.bad_length += 1
                    del buf[:1]
                    continue
                total = FRAME_OVERHEAD_B + length
                if n < total:
                    break
                if buf[8 + length : total] != STOP:
                    st.bad_stop += 1
                    del buf[:1]
                    continue
                payload = bytes(buf[6 : 6 + length])
                crc_rx = buf[6 + length] | (buf[7 + length] << 8)
                if crc16(payload) != crc_rx:
                    st.crc_errors += 1
                    del buf[:1]
                    continue
                pd = buf[5]
                del buf[:total]
                msg = self._decode(pd, payload)
                if msg is not None:
                    out.append(msg)
            elif second == 0x61:  # 'a': acknowledgement ">a" pd "a<"
                if n < ACK_LEN_B:
                    break
                if buf[3] != 0x61 or buf[4] != 0x3C:
                    st.garbage_bytes += 1
                    del buf[:1]
                    continue
                out.append(Ack(descriptor=buf[2]))
                st.acks += 1
                st.frames += 1
                st.count("ack")
                del buf[:ACK_LEN_B]
            else:
                st.garbage_bytes += 1
                del buf[:1]
        return out

    def _decode(self, pd: int, payload: bytes) -> LlMessage | None:
        st = self.stats
        decoder = _DECODERS.get(pd)
        if decoder is None:
            st.unknown += 1
            st.frames += 1
            st.count(f"pd_{pd:#04x}")
            return RawFrame(descriptor=pd, payload=payload)
        if len(payload) != EXPECTED_LEN_B[pd]:
            st.bad_length += 1
            return None
        st.frames += 1
        msg = decoder(payload)
        st.count(type(msg).__name__)
        return msg


# ----------------------------------------------------------------------------- host-side encoders


def encode_poll(mask: int) -> bytes:
    """``>*>p`` + uint16 LE mask (CCNY's ``sprintf("%c")`` only worked below 0x100)."""
    if not 0 <= mask <= 0xFFFF:
        raise ValueError(f"poll mask {mask:#x} outside uint16")
    return b">*>p" + POLL_FMT.pack(mask)


@dataclass(frozen=True, slots=True)
class CtrlInput:
    """CTRL_INPUT in wire units: pitch/roll/yaw -2047..2047 (0 neutral), thrust 0..4095, ctrl bits."""

    pitch: int
    roll: int
    yaw: int
    thrust: int
    ctrl: int

    @property
    def checksum(self) -> int:
        """``pitch + roll + yaw + thrust + ctrl + 0xAAAA`` with 16-bit wrap, as int16."""
        return _i16(self.pitch + self.roll + self.yaw + self.thrust + self.ctrl + CTRL_CHECKSUM_SEED)


RELEASE_ALL = CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=0)


def encode_ctrl_input(cmd: CtrlInput) -> bytes:
    """``>*>di`` + CTRL_INPUT (12 bytes). Values are clamped to their int16 wire ranges."""
    pitch = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(cmd.pitch)))
    roll = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(cmd.roll)))
    yaw = max(-STICK_MAX_CMD, min(STICK_MAX_CMD, int(cmd.yaw)))
    thrust = max(0, min(THRUST_MAX_CMD, int(cmd.thrust)))
    ctrl = int(cmd.ctrl) & 0x7FFF
    chk = _i16(pitch + roll + yaw + thrust + ctrl + CTRL_CHECKSUM_SEED)
    return b">*>di" + CTRL_INPUT_FMT.pack(pitch, roll, yaw, thrust, ctrl, chk)


# ----------------------------------------------------------------------------- SI <-> stick units


@dataclass(frozen=True, slots=True, kw_only=True)
class StickScaling:
    """Stick-equivalent command scaling (LL parameters readable in the AscTec PC software).

    ``cmd = angle_deg * 1000 / k_stick`` (default 25: 2047 = 51.2 deg) and
    ``cmd_yaw = yaw_rate_deg_s * 1000 / k_stick_yaw`` (default 120: 2047 = 245.6 deg/s); ETH
    ``hl_interface.cpp`` (``k_stick``, ``k_stick_yaw``). Yaw is clamped to +-1700 in flight so that
    no bad command can reach the full deflection that toggles the motors (ETH).
    Signs map FRD to the stick convention (see module docstring; verify on the bench).
    """

    k_stick: float = 25.0
    k_stick_yaw: float = 120.0
    max_tilt_cmd: int = STICK_MAX_CMD
    max_yaw_cmd: int = 1700
    pitch_sign: int = -1
    roll_sign: int = 1
    yaw_sign: int = -1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k_stick) and self.k_stick > 0):
            raise ConfigError(f"k_stick must be > 0, got {self.k_stick}", "StickScaling.k_stick")
        if not (math.isfinite(self.k_stick_yaw) and self.k_stick_yaw > 0):
            raise ConfigError(f"k_stick_yaw must be > 0, got {self.k_stick_yaw}", "StickScaling.k_stick_yaw")
        if not 0 < self.max_tilt_cmd <= STICK_MAX_CMD:
            raise ConfigError(
                f"max_tilt_cmd must be in 1..2047, got {self.max_tilt_cmd}", "StickScaling.max_tilt_cmd"
            )
        if not 0 < self.max_yaw_cmd <= STICK_MAX_CMD:
            raise ConfigError(
                f"max_yaw_cmd must be in 1..2047, got {self.max_yaw_cmd}", "StickScaling.max_yaw_cmd"
            )
        for name in ("pitch_sign", "roll_sign", "yaw_sign"):
            if getattr(self, name) not in (-1, 1):
                raise ConfigError(f"{name} must be +1 or -1", f"StickScaling.{name}")

    @property
    def tilt_cmd_per_rad(self) -> float:
        return 1000.0 / (self.k_stick * _DEG)

    @property
    def yaw_cmd_per_rad_s(self) -> float:
        return 1000.0 / (self.k_stick_yaw * _DEG)

    @property
    def max_tilt_rad(self) -> float:
        return self.max_tilt_cmd / self.tilt_cmd_per_rad

    @property
    def max_yaw_rate_rad_s(self) -> float:
        return self.max_yaw_cmd / self.yaw_cmd_per_rad_s

    def attitude_to_sticks(
        self, roll_rad: float, pitch_rad: float, yaw_rate_rad_s: float
    ) -> tuple[int, int, int]:
        """FRD roll/pitch angles and yaw rate -> (pitch_cmd, roll_cmd, yaw_cmd), clamped and rounded."""
        kt = self.tilt_cmd_per_rad
        mt = self.max_tilt_cmd
        my = self.max_yaw_cmd
        p = round(self.pitch_sign * pitch_rad * kt)
        r = round(self.roll_sign * roll_rad * kt)
        y = round(self.yaw_sign * yaw_rate_rad_s * self.yaw_cmd_per_rad_s)
        return (max(-mt, min(mt, p)), max(-mt, min(mt, r)), max(-my, min(my, y)))

    def sticks_to_attitude(self, pitch_cmd: int, roll_cmd: int, yaw_cmd: int) -> tuple[float, float, float]:
        """Inverse of :meth:`attitude_to_sticks`: (roll_rad, pitch_rad, yaw_rate_rad_s), FRD."""
        kt = self.tilt_cmd_per_rad
        return (
            self.roll_sign * roll_cmd / kt,
            self.pitch_sign * pitch_cmd / kt,
            self.yaw_sign * yaw_cmd / self.yaw_cmd_per_rad_s,
        )


def yaw_rate_command(
    yaw_sp_rad: float,
    yaw_rad: float,
    yaw_rate_ff_rad_s: float | None,
    k_yaw_1_s: float,
    max_rate_rad_s: float,
) -> float:
    """The AscTec yaw stick commands a rate: turn a heading setpoint into one.

    ``rate = ff + k_yaw * wrap(yaw_sp - yaw)``, clamped to +-``max_rate_rad_s`` (NED yaw, rad/s).
    """
    ff = yaw_rate_ff_rad_s if yaw_rate_ff_rad_s is not None else 0.0
    rate = ff + k_yaw_1_s * wrap_pi(yaw_sp_rad - yaw_rad)
    return max(-max_rate_rad_s, min(max_rate_rad_s, rate))


# ----------------------------------------------------------------------------- thrust mapping


@dataclass(frozen=True, slots=True, kw_only=True)
class HoverThrustParams:
    """Thrust N -> 0..4095 through the command that holds hover, refined online.

    The model is ``cmd = hover_cmd * thrust_n / (mass_kg * g)``. In flight the IMU's body-z
    specific force measures the thrust actually produced (``thrust ~= -acc_z * mass``), so the
    hover command is re-estimated as ``cmd * g / -acc_z`` and low-passed with ``tau_s``, only when
    airborne and near hover (``cmd`` within ``window_frac`` of the current estimate), and kept
    within ``bound_frac`` of the initial value so that a bad accelerometer cannot run it away.

    When the estimate is applied to the map matters. A position controller with integral action
    (the UDE z loop) has already absorbed the map's error; changing the map under it in flight is
    a thrust disturbance it must chase again. Measured on the Case II hover over the emulator (LL,
    57600, map 18 % low): z RMSE 0.0126 m without refinement, 0.030 m applying it in flight with
    tau 15 s, 0.057 m with tau 3 s. So by default (``apply_in_flight=False``) the estimate is
    learned in flight and applied at the next arm (:meth:`HoverThrustMap.apply`); set
    ``apply_in_flight`` for a controller without integral action on thrust.
    """

    hover_cmd: float
    mass_kg: float
    tau_s: float = 3.0
    window_frac: float = 0.3
    bound_frac: float = 0.35
    max_cmd: int = THRUST_MAX_CMD
    apply_in_flight: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hover_cmd) and 0 < self.hover_cmd < THRUST_MAX_CMD):
            raise ConfigError(f"hover_cmd must be in (0, 4095), got {self.hover_cmd}", "hover_thrust_cmd")
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ConfigError(f"mass_kg must be > 0, got {self.mass_kg}", "mass_kg")
        if not self.tau_s > 0:
            raise ConfigError(f"tau_s must be > 0, got {self.tau_s}", "HoverThrustParams.tau_s")
        if not 0 < self.window_frac < 1:
            raise ConfigError("window_frac must be in (0, 1)", "HoverThrustParams.window_frac")
        if not 0 <= self.bound_frac < 1:
            raise ConfigError("bound_frac must be in [0, 1)", "HoverThrustParams.bound_frac")
        if not 0 < self.max_cmd <= THRUST_MAX_CMD:
            raise ConfigError("max_cmd must be in 1..4095", "HoverThrustParams.max_cmd")


class HoverThrustMap:
    """Stateful thrust map (one owner: the backend). Pure: time comes in as ``dt_s``.

    ``hover_cmd`` is what the map uses; ``estimate`` is the online estimate (equal to
    ``hover_cmd`` while ``apply_in_flight``, else carried over by :meth:`apply`).
    """

    __slots__ = ("p", "hover_cmd", "estimate", "updates", "_lo", "_hi", "_weight_n")

    def __init__(self, params: HoverThrustParams) -> None:
        self.p = params
        self.hover_cmd = float(params.hover_cmd)
        self.estimate = float(params.hover_cmd)
        self.updates = 0
        self._lo = params.hover_cmd * (1.0 - params.bound_frac)
        self._hi = min(float(THRUST_MAX_CMD), params.hover_cmd * (1.0 + params.bound_frac))
        self._weight_n = params.mass_kg * G_M_S2

    def thrust_to_cmd(self, thrust_n: float) -> int:
        """Collective thrust (N, >= 0) -> 0..max_cmd. Non-finite thrust maps to 0."""
        if not math.isfinite(thrust_n) or thrust_n <= 0.0:
            return 0
        c = round(self.hover_cmd * thrust_n / self._weight_n)
        return min(self.p.max_cmd, c)

    def cmd_to_thrust_n(self, cmd: int) -> float:
        return cmd * self._weight_n / self.hover_cmd

    def apply(self) -> bool:
        """Use the learned estimate from now on (call between flights). True if it changed."""
        changed = self.estimate != self.hover_cmd
        self.hover_cmd = self.estimate
        return changed

    def update(self, cmd: int, acc_z_m_s2: float, dt_s: float, *, airborne: bool) -> bool:
        """Refine the hover estimate from one IMU sample taken while ``cmd`` was applied.

        Returns True when the sample was used.
        """
        if not airborne or not (0.0 < dt_s < 1.0) or not math.isfinite(acc_z_m_s2):
            return False
        f = -acc_z_m_s2
        if not 0.5 * G_M_S2 < f < 1.5 * G_M_S2:
            return False
        w = self.p.window_frac
        if not (1.0 - w) * self.estimate <= cmd <= (1.0 + w) * self.estimate:
            return False
        inst = cmd * G_M_S2 / f
        alpha = dt_s / (self.p.tau_s + dt_s)
        h = self.estimate + alpha * (inst - self.estimate)
        self.estimate = self._lo if h < self._lo else self._hi if h > self._hi else h
        if self.p.apply_in_flight:
            self.hover_cmd = self.estimate
        self.updates += 1
        return True


# ----------------------------------------------------------------------------- device side (emulator)


def encode_frame(pd: int, payload: bytes) -> bytes:
    """LL -> host framed packet: ``>*>`` len pd payload crc ``<#<``."""
    if len(payload) > 0xFFFF:
        raise ValueError("payload too long")
    return START + struct.pack("<HB", len(payload), pd) + payload + struct.pack("<H", crc16(payload)) + STOP


def encode_ack(pd: int) -> bytes:
    return b">a" + bytes((pd & 0xFF,)) + b"a<"


def pack_ll_status(
    *,
    battery_voltage_v: float,
    cpu_load_hz: int = 1000,
    compass_enabled: bool = True,
    chksum_error: bool = False,
    flying: bool,
    motors_on: bool,
    flight_mode: int,
    up_time_s: int,
    status: int = 0,
) -> bytes:
    mv = max(0, min(32767, round(battery_voltage_v * 1000.0)))
    fm = _i16(flight_mode)
    up = max(0, min(32767, int(up_time_s)))
    return LL_STATUS_FMT.pack(
        mv,
        mv,
        status,
        cpu_load_hz,
        int(compass_enabled),
        int(chksum_error),
        int(flying),
        int(motors_on),
        fm,
        up,
    )


def _sat32(v: float) -> int:
    return max(-(2**31), min(2**31 - 1, round(v)))


def _sat16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


def pack_imu_calcdata(
    *,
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
    """IMU_CALCDATA from SI values (FRD/NED). Fields we do not simulate are filled consistently."""
    a = 1.0 / (ANGLE_LSB_DEG * _DEG)
    w = 1.0 / (ANGVEL_LSB_DEG_S * _DEG)
    g = 1.0 / (ACC_LSB_G * G_M_S2)
    yaw_m = round((yaw_rad % (2.0 * math.pi)) * a) % 360000
    ax, ay, az = _sat16(acc_x_m_s2 * g), _sat16(acc_y_m_s2 * g), _sat16(acc_z_m_s2 * g)
    acc_abs = _sat32(math.sqrt(acc_x_m_s2**2 + acc_y_m_s2**2 + acc_z_m_s2**2) * g)
    acc_nick = _sat32(math.degrees(math.atan2(acc_x_m_s2, -acc_z_m_s2 if acc_z_m_s2 else 1e-9)) * 1000.0)
    acc_roll = _sat32(math.degrees(math.atan2(-acc_y_m_s2, -acc_z_m_s2 if acc_z_m_s2 else 1e-9)) * 1000.0)
    h_mm = _sat32(height_m * 1000.0)
    dh = _sat32(dheight_m_s * 1000.0)
    return IMU_CALCDATA_FMT.pack(
        _sat32(pitch_rad * a),
        _sat32(roll_rad * a),
        yaw_m,
        _sat32(rate_y_rad_s * w),
        _sat32(rate_x_rad_s * w),
        _sat32(rate_z_rad_s * w),
        ax,
        ay,
        az,
        ax,
        ay,
        az,
        acc_nick,
        acc_roll,
        acc_abs,
        0,
        0,
        0,  # Hx, Hy, Hz: the emulator has no magnetometer model
        yaw_m,
        0,
        0,
        0,  # pseudo speeds (units unknown on the real LL)
        h_mm,
        dh,
        dh,
        h_mm,
    )


def pack_rc_data(
    channels_out: tuple[int, ...], lock: bool, channels_in: tuple[int, ...] | None = None
) -> bytes:
    if len(channels_out) != 8:
        raise ValueError("RC_DATA has 8 channels")
    out = tuple(max(0, min(RC_CHANNEL_MAX, int(c))) for c in channels_out)
    cin = channels_in if channels_in is not None else out
    return RC_DATA_FMT.pack(*cin, *out, int(lock))


def pack_ctrl_out(*, nick_norm: float, roll_norm: float, yaw_norm: float, thrust_norm: float) -> bytes:
    def sym(x: float) -> int:
        return max(0, min(200, round(100.0 + 100.0 * x)))

    return CTRL_OUT_FMT.pack(
        sym(nick_norm), sym(roll_norm), sym(yaw_norm), max(0, min(200, round(200.0 * thrust_norm)))
    )


@dataclass(frozen=True, slots=True)
class PollRequest:
    mask: int


@dataclass(frozen=True, slots=True)
class CtrlInputCommand:
    """A ``>*>di`` command whose checksum matched."""

    cmd: CtrlInput


@dataclass(frozen=True, slots=True)
class OtherCommand:
    """A two-letter ``>*>xx`` command we only acknowledge (waypoint / e-stop family)."""

    name: str


LlDeviceMessage = PollRequest | CtrlInputCommand | OtherCommand

# Two-letter commands without payload (waypoint navigation, CCNY's unverified "me" e-stop).
_NO_PAYLOAD_CMDS = {b"wg", b"wl", b"we", b"wh", b"me"}
WAYPOINT_LEN_B = 28
# The AscTec SDK's WAYPOINT struct after ">*>ws": wp_number u8, dummy_1 u8, dummy_2 u16,
# properties u8, max_speed u8, time u16, pos_acc u16, chksum int16, X, Y, yaw, height int32.
WAYPOINT_FMT = struct.Struct("<BBHBBHHhiiii")  # 28 B


def waypoint_checksum_ok(payload: bytes | bytearray | memoryview) -> bool:
    """The WAYPOINT struct's own check: ``chksum = 0xAAAA + yaw + height + time + X + Y +
    max_speed + pos_acc + properties + wp_number`` (16-bit wrap). The HL SDK declares the first
    four bytes as one ``unsigned int wp_activated`` instead, whose low 16 bits (wp_number +
    256 * dummy_1) are accepted in place of wp_number."""
    wp, d1, _d2, props, speed, time, acc, chk, x, y, yaw, height = WAYPOINT_FMT.unpack(bytes(payload))
    rest = CTRL_CHECKSUM_SEED + yaw + height + time + x + y + speed + acc + props - chk
    return (rest + wp) & 0xFFFF == 0 or (rest + wp + (d1 << 8)) & 0xFFFF == 0


class LlDeviceParser:
    """Parses the host -> LL byte stream (what the vehicle receives). Never raises on input.

    A command with a payload (``di``, ``ws``) is taken only when its checksum holds; otherwise
    one byte is dropped and the search for ``>*>`` starts again inside it, so a command that
    follows a damaged or truncated one is still found (counted in ``stats.bad_checksum``).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()

    def feed(self, data: bytes | bytearray | memoryview) -> list[LlDeviceMessage]:
        buf = self._buf
        buf += data
        out: list[LlDeviceMessage] = []
        st = self.stats
        while True:
            i = buf.find(START)
            if i < 0:
                # keep a possible partial start string at the end
                keep = 2 if buf.endswith(b">*") else 1 if buf.endswith(b">") else 0
                st.garbage_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                st.garbage_bytes += i
                del buf[:i]
            n = len(buf)
            if n < 4:
                break
            c = buf[3]
            if c == 0x70:  # 'p'
                if n < POLL_LEN_B:
                    break
                mask = buf[4] | (buf[5] << 8)
                del buf[:POLL_LEN_B]
                st.frames += 1
                st.count("poll")
                out.append(PollRequest(mask))
                continue
            if n < 5:
                break
            two = bytes(buf[3:5])
            if two == b"di":
                if n < CTRL_INPUT_CMD_LEN_B:
                    break
                p, r, y, t, ctrl, chk = CTRL_INPUT_FMT.unpack(bytes(buf[5:CTRL_INPUT_CMD_LEN_B]))
                cmd = CtrlInput(pitch=p, roll=r, yaw=y, thrust=t, ctrl=ctrl)
                if cmd.checksum != chk:
                    st.bad_checksum += 1
                    del buf[:1]
                    continue
                del buf[:CTRL_INPUT_CMD_LEN_B]
                st.frames += 1
                st.count("ctrl_input")
                out.append(CtrlInputCommand(cmd))
            elif two == b"ws":
                if n < 5 + WAYPOINT_LEN_B:
                    break
                if not waypoint_checksum_ok(buf[5 : 5 + WAYPOINT_LEN_B]):
                    # not a waypoint: what follows ">*>ws" may be the next command (resync)
                    st.bad_checksum += 1
                    del buf[:1]
                    continue
                del buf[: 5 + WAYPOINT_LEN_B]
                st.frames += 1
                st.count("ws")
                out.append(OtherCommand("ws"))
            elif two in _NO_PAYLOAD_CMDS:
                del buf[:5]
                st.frames += 1
                st.count(two.decode())
                out.append(OtherCommand(two.decode()))
            else:
                st.garbage_bytes += 1
                del buf[:1]
        return out


# ----------------------------------------------------------------------------- link budget


@dataclass(frozen=True, slots=True)
class LlSchedule:
    """What the backend polls each cycle and how often (see :func:`plan_ll_schedule`)."""

    cycle_hz: float
    rc_every: int  # RC_DATA in every n-th cycle
    ctrl_out_every: int  # CONTROLLER_OUTPUT in every n-th cycle (0: never)
    downlink_b_s: float
    uplink_b_s: float
    link_b_s: float

    def mask(self, cycle: int) -> int:
        m = POLL_IMU_CALCDATA | POLL_LL_STATUS
        if cycle % self.rc_every == 0:
            m |= POLL_RC_DATA
        elif self.ctrl_out_every and cycle % self.ctrl_out_every == self.ctrl_out_every // 2:
            m |= POLL_CTRL_OUT
        return m

    @property
    def downlink_utilisation(self) -> float:
        return self.downlink_b_s / self.link_b_s


def frame_len(pd: int) -> int:
    return FRAME_OVERHEAD_B + EXPECTED_LEN_B[pd]


def plan_ll_schedule(
    baud: int,
    *,
    utilisation: float = 0.86,
    max_cycle_hz: float = 100.0,
    rc_every: int = 5,
    ctrl_out_every: int = 0,
) -> LlSchedule:
    """Fastest poll/command cycle that fits the link, 8N1 (10 bits per byte).

    Every cycle the host sends a poll (6 B) and one ``di`` command (17 B); the LL answers with
    IMU_CALCDATA (103 B) + LL_STATUS (27 B) + the ack (5 B) = 135 B, plus RC_DATA (45 B) every
    ``rc_every``-th cycle. LL_STATUS rides in every cycle because its serial-enable and emergency
    bits are the pilot's override: the backend must see them within one cycle. The mean load must
    stay under ``utilisation`` of the downlink, and the worst cycle (with RC) within 1.25 periods so
    that replies never pile up (the slack of the following cycles absorbs the overrun).
    At 57600 baud (5760 B/s) this gives 34 Hz with RC at 6.8 Hz (85 % of the downlink).
    """
    if baud <= 0:
        raise ConfigError(f"baud must be > 0, got {baud}", "baud")
    if not 0 < utilisation <= 1:
        raise ConfigError("utilisation must be in (0, 1]", "utilisation")
    link = baud / 10.0
    base = frame_len(PD_IMUCALCDATA) + frame_len(PD_LLSTATUS) + ACK_LEN_B
    rc = frame_len(PD_RCDATA)
    co = frame_len(PD_CTRLOUT)
    mean = base + rc / rc_every + (co / ctrl_out_every if ctrl_out_every else 0.0)
    worst = base + max(rc, co if ctrl_out_every else 0)
    hz = min(max_cycle_hz, utilisation * link / mean, 1.25 * link / worst)
    # round down to a whole rate so that logs and benchmarks read cleanly
    hz = max(1.0, math.floor(hz))
    up = hz * (POLL_LEN_B + CTRL_INPUT_CMD_LEN_B)
    return LlSchedule(
        cycle_hz=hz,
        rc_every=rc_every,
        ctrl_out_every=ctrl_out_every,
        downlink_b_s=hz * mean,
        uplink_b_s=up,
        link_b_s=link,
    )
