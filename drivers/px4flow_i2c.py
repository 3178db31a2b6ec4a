"""PX4FLOW over I2C: sans-I/O frame decoding and a reader on a Linux I2C bus (smbus2).

Layouts (docs/protocols.md#px4flow-i2c; PX4-Flow ``i2c_frame.h`` and ``i2c.c``; PX4 ``px4flow.cpp``), all
little-endian:

``i2c_frame`` (22 bytes, ``<H 5h 3h B B h``): frame_count; pixel_flow_x_sum, pixel_flow_y_sum
(latest flow, pixels x 10); flow_comp_m_x, flow_comp_m_y (velocity, mm/s); qual (0..255);
gyro_x/y/z_rate (raw: rad/s times the firmware's int-cast scaling factor, 8/17/70, which PX4 does
not use either); gyro_range (0..7); sonar_timestamp (ms since the sonar reading, saturating at
255); ground_distance (mm, negative = unknown).

``i2c_integral_frame`` (25 data bytes, ``<H 5h I I H h B``; ``sizeof`` = 28 on the camera's ARM
compiler, 3 padding bytes): frame_count_since_last_readout; pixel_flow_x/y_integral and
gyro_x/y/z_rate_integral (rad x 10000, MAVLink OPTICAL_FLOW_RAD axes: x is rotation about x);
integration_timespan (us); sonar_timestamp (us since the sonar reading); ground_distance (mm);
gyro_temperature (degC x 100); qual (mean quality of the accumulated frames; only frames with
quality > 0 are accumulated).

Register 0x00 returns ``i2c_frame`` followed by ``i2c_integral_frame``; register 0x16 (= 22)
returns ``i2c_integral_frame`` only (what PX4 reads). The camera resets its integrals only once
the master has clocked out (almost) the whole integral struct (``txDataIndex2 >=
I2C_INTEGRAL_FRAME_SIZE - 1``), so the reader always reads the full 28-byte struct in one
``i2c_rdwr`` transaction (register write, repeated start, read).

Malformed input (wrong length, the all-0xFF of a bus without a device, impossible field values)
is dropped and counted, never raised.
"""

from __future__ import annotations

import asyncio
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from smbus2 import SMBus, i2c_msg

from flightstack.core.bus import Latest
from flightstack.core.types import FlowSample, RangeSample

I2C_ADDRESS_DEFAULT = 0x42  # 7-bit; +0..7 by solder jumpers (i2c.c readI2CAddressOffset)
I2C_ADDRESS_MIN = 0x42
I2C_ADDRESS_MAX = 0x49
REG_FRAME = 0x00
REG_INTEGRAL = 0x16
FRAME_SIZE = 22
INTEGRAL_DATA_SIZE = 25
INTEGRAL_STRUCT_SIZE = 28  # sizeof(i2c_integral_frame) with the ARM compiler's padding
# PX4's PX4FLOW driver publishes distance_sensor with these limits (PX4FLOW_MIN/MAX_DISTANCE)
RANGE_MIN_M = 0.3
RANGE_MAX_M = 5.0
# The 22-byte frame's gyro_range field is 0..7 (i2c_frame.h "[0 .. 7] equals [50 .. 2000] deg/s").
_GYRO_RANGE_MAX = 7
_QUALITY_MAX = 255

_FRAME = struct.Struct("<H5h3hBBh")
_INTEGRAL = struct.Struct("<H5hIIHhB")
assert _FRAME.size == FRAME_SIZE and _INTEGRAL.size == INTEGRAL_DATA_SIZE


@dataclass(frozen=True, slots=True)
class I2cFrame:
    """The 22-byte ``i2c_frame`` in SI units."""

    frame_count: int
    pixel_flow_x_sum_px: float
    pixel_flow_y_sum_px: float
    flow_comp_x_m_s: float
    flow_comp_y_m_s: float
    quality: int
    gyro_x_raw: int
    gyro_y_raw: int
    gyro_z_raw: int
    gyro_range: int
    sonar_age_s: float
    ground_distance_m: float


@dataclass(frozen=True, slots=True)
class I2cIntegralFrame:
    """The ``i2c_integral_frame`` in SI units (angles rad, times s, distance m)."""

    frame_count_since_last_readout: int
    integrated_x_rad: float
    integrated_y_rad: float
    integrated_xgyro_rad: float
    integrated_ygyro_rad: float
    integrated_zgyro_rad: float
    integration_time_s: float
    sonar_age_s: float
    ground_distance_m: float
    temperature_c: float
    quality: int


def decode_frame(data: bytes) -> I2cFrame | None:
    """Decode a 22-byte ``i2c_frame``; None when the length or a field is impossible.

    Parameters
    ----------
    data : bytes
        Exactly 22 bytes as read from register 0x00.
    """
    if len(data) != FRAME_SIZE:
        return None
    fc, pfx, pfy, vx, vy, q, gx, gy, gz, grange, sonar_ms, dist_mm = _FRAME.unpack(data)
    if not 0 <= q <= _QUALITY_MAX or grange > _GYRO_RANGE_MAX:
        return None  # e.g. the all-0xFF of a bus with nothing answering: qual = -1
    return I2cFrame(fc, pfx / 10.0, pfy / 10.0, vx / 1000.0, vy / 1000.0, q, gx, gy, gz, grange,
                    sonar_ms / 1000.0, dist_mm / 1000.0)


def decode_integral_frame(data: bytes) -> I2cIntegralFrame | None:
    """Decode an ``i2c_integral_frame`` (25 data bytes, up to 3 padding bytes); None if malformed.

    Parameters
    ----------
    data : bytes
        25 to 28 bytes as read from register 0x16 (or after the 22-byte frame from 0x00).
    """
    if not INTEGRAL_DATA_SIZE <= len(data) <= INTEGRAL_STRUCT_SIZE:
        return None
    body = bytes(data[:INTEGRAL_DATA_SIZE])
    if body == b"\xff" * INTEGRAL_DATA_SIZE:
        return None  # pulled-up bus, no device driving it
    fc, ix, iy, gx, gy, gz, span_us, sonar_us, dist_mm, temp, q = _INTEGRAL.unpack(body)
    return I2cIntegralFrame(fc, ix / 1e4, iy / 1e4, gx / 1e4, gy / 1e4, gz / 1e4, span_us * 1e-6,
                            sonar_us * 1e-6, dist_mm / 1000.0, temp / 100.0, q)


def decode_register0(data: bytes) -> tuple[I2cFrame | None, I2cIntegralFrame | None]:
    """Decode a read from register 0x00: the 22-byte frame followed by the integral frame.

    Parameters
    ----------
    data : bytes
        47 to 50 bytes (22 + the integral frame with or without its padding).

    Returns
    -------
    (I2cFrame or None, I2cIntegralFrame or None)
    """
    if not FRAME_SIZE + INTEGRAL_DATA_SIZE <= len(data) <= FRAME_SIZE + INTEGRAL_STRUCT_SIZE:
        return None, None
    return decode_frame(data[:FRAME_SIZE]), decode_integral_frame(data[FRAME_SIZE:])


def _rotate(x: float, y: float, yaw_rad: float) -> tuple[float, float]:
    if yaw_rad == 0.0:
        return x, y
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x - s * y, s * x + c * y


def flow_from_integral(f: I2cIntegralFrame, t_s: float, *, rotation_yaw_rad: float = 0.0) -> FlowSample:
    """FlowSample from an integral frame (the end of its integration interval is ``t_s``).

    Parameters
    ----------
    f : I2cIntegralFrame
        Decoded frame.
    t_s : float
        Flight-clock time the readout completed, minus any known latency, s.
    rotation_yaw_rad : float
        Sensor-to-body yaw of the mounting (PX4 SENS_FLOW_ROT), applied to x/y flow and gyro.
    """
    ix, iy = _rotate(f.integrated_x_rad, f.integrated_y_rad, rotation_yaw_rad)
    gx, gy = _rotate(f.integrated_xgyro_rad, f.integrated_ygyro_rad, rotation_yaw_rad)
    # an empty accumulation (no frame with quality > 0 since the last read) is a quality-0 sample
    q = f.quality if f.frame_count_since_last_readout > 0 else 0
    d = f.ground_distance_m if f.ground_distance_m > 0.0 else -1.0
    return FlowSample(t_s, f.integration_time_s, ix, iy, gx, gy, f.integrated_zgyro_rad, d, q)


def range_from_integral(f: I2cIntegralFrame, t_s: float) -> RangeSample:
    """RangeSample taken ``sonar_age_s`` before ``t_s`` (0 m is the firmware's "invalid").

    Parameters
    ----------
    f : I2cIntegralFrame
        Decoded frame.
    t_s : float
        Flight-clock time of the readout, s.
    """
    return RangeSample(t_s - f.sonar_age_s, f.ground_distance_m, RANGE_MIN_M, RANGE_MAX_M)


def flow_from_frame(f: I2cFrame, t_s: float, integration_time_s: float, *,
                    rotation_yaw_rad: float = 0.0) -> FlowSample | None:
    """FlowSample from the 22-byte frame's velocities (as legacy OPTICAL_FLOW); None without distance.

    ``flow_comp_m_x/y`` are the camera's gyro-compensated sensor-frame velocity (PX4-Flow
    ``main.c``: velocity = -pixel_flow / f / dt * distance, whose x equals ``integrated_y`` rate
    times distance), so ``integrated_x = -v_y / d * dt``, ``integrated_y = v_x / d * dt`` with zero
    gyro integrals (already compensated).

    Parameters
    ----------
    f : I2cFrame
        Decoded 22-byte frame.
    t_s : float
        Flight-clock time of the readout, s.
    integration_time_s : float
        Interval the velocity stands for (time since the previous readout), s.
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw.
    """
    d = f.ground_distance_m
    if not d > 0.0 or not integration_time_s > 0.0:
        return None
    vx, vy = _rotate(f.flow_comp_x_m_s, f.flow_comp_y_m_s, rotation_yaw_rad)
    return FlowSample(t_s, integration_time_s, -vy / d * integration_time_s, vx / d * integration_time_s,
                      0.0, 0.0, 0.0, d, f.quality)


class I2cBus(Protocol):
    """The part of ``smbus2.SMBus`` the reader uses."""

    def i2c_rdwr(self, *i2c_msgs: Any) -> None: ...


class Px4FlowI2cReader:
    """Reads a PX4FLOW on a Linux I2C bus through smbus2 and publishes flow and range.

    Parameters
    ----------
    bus : int, str or I2cBus
        Bus number (``/dev/i2c-N``), device path, or an object with smbus2's ``i2c_rdwr``.
    address : int
        7-bit address, 0x42..0x49.
    register : int
        ``REG_INTEGRAL`` (0x16, the integral frame only, as PX4) or ``REG_FRAME`` (0x00, both).
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw (PX4 SENS_FLOW_ROT).
    clock : callable, optional
        Flight clock for :meth:`run` (seconds).
    latency_s : float
        Subtracted from the readout time: the integral ends when the read starts.
    """

    def __init__(self, bus: int | str | I2cBus, address: int = I2C_ADDRESS_DEFAULT, *,
                 register: int = REG_INTEGRAL, rotation_yaw_rad: float = 0.0,
                 clock: Callable[[], float] | None = None, latency_s: float = 0.0) -> None:
        if not I2C_ADDRESS_MIN <= address <= I2C_ADDRESS_MAX:
            raise ValueError(f"PX4FLOW I2C address must be 0x42..0x49, got {address:#x}")
        if register not in (REG_FRAME, REG_INTEGRAL):
            raise ValueError(f"register must be 0x00 or 0x16, got {register:#x}")
        if isinstance(bus, (int, str)):
            self._bus: Any = SMBus(bus)
            self._owns_bus = True
        else:
            self._bus = bus
            self._owns_bus = False
        self.address = address
        self.register = register
        self.rotation_yaw_rad = rotation_yaw_rad
        self._clock = clock
        self.latency_s = latency_s
        self.read_len = INTEGRAL_STRUCT_SIZE + (FRAME_SIZE if register == REG_FRAME else 0)
        self.flow: Latest[FlowSample] = Latest()
        self.range: Latest[RangeSample] = Latest()
        self.last_frame: I2cFrame | None = None
        self._closed = False
        self._n = dict.fromkeys(
            ("reads", "io_errors", "malformed", "flow_published", "range_published", "empty_integrals"), 0
        )

    def read(self, t_s: float) -> tuple[FlowSample | None, RangeSample | None]:
        """One transaction: write the register, read the whole struct; decode; never raises.

        Parameters
        ----------
        t_s : float
            Flight-clock time of the read, s.

        Returns
        -------
        (FlowSample or None, RangeSample or None)
        """
        self._n["reads"] += 1
        wr = i2c_msg.write(self.address, [self.register])
        rd = i2c_msg.read(self.address, self.read_len)
        try:
            self._bus.i2c_rdwr(wr, rd)
        except OSError:
            self._n["io_errors"] += 1  # no ACK, bus error, device gone
            return None, None
        data = bytes(rd)
        if self.register == REG_FRAME:
            frame, integral = decode_register0(data)
            self.last_frame = frame
        else:
            integral = decode_integral_frame(data)
        if integral is None:
            self._n["malformed"] += 1
            return None, None
        if integral.frame_count_since_last_readout == 0:
            self._n["empty_integrals"] += 1
        t = t_s - self.latency_s
        flow = flow_from_integral(integral, t, rotation_yaw_rad=self.rotation_yaw_rad)
        return flow, range_from_integral(integral, t)

    def poll(self, t_s: float) -> bool:
        """:meth:`read` and publish to ``flow`` / ``range``; True when a sample was published.

        Parameters
        ----------
        t_s : float
            Flight-clock time of the read, s.
        """
        flow, rng = self.read(t_s)
        if flow is not None:
            self.flow.publish(flow)
            self._n["flow_published"] += 1
        if rng is not None:
            self.range.publish(rng)
            self._n["range_published"] += 1
        return flow is not None

    async def run(self, period_s: float = 0.01) -> None:
        """Poll every ``period_s`` (PX4: 10 ms .. 1 s) until :meth:`close`; the blocking ioctl runs
        in a worker thread so the event loop never waits on the bus.

        Parameters
        ----------
        period_s : float
            Poll period, s.
        """
        clock = self._clock
        if clock is None:
            raise ValueError("Px4FlowI2cReader.run needs a clock (pass clock= to the constructor)")
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while not self._closed:
            t = clock()
            flow, rng = await asyncio.to_thread(self.read, t)
            if flow is not None:
                self.flow.publish(flow)
                self._n["flow_published"] += 1
            if rng is not None:
                self.range.publish(rng)
                self._n["range_published"] += 1
            next_t += period_s
            delay = next_t - loop.time()
            if delay < 0.0:
                next_t = loop.time()  # overran: do not try to catch up with a burst
                delay = 0.0
            await asyncio.sleep(delay)

    def close(self) -> None:
        """Stop :meth:`run` and close the bus if this reader opened it."""
        self._closed = True
        if self._owns_bus:
            self._bus.close()

    def stats(self) -> dict[str, int]:
        """Counters: reads, io_errors, malformed, empty_integrals, flow/range_published."""
        return dict(self._n)
