"""PX4FLOW I2C: frames packed here from the documented layouts decode to the right values; the
smbus2 reader against an in-memory device that behaves like the firmware's I2C slave."""

from __future__ import annotations

import asyncio
import ctypes
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from smbus2 import i2c_msg

from drivers.px4flow_i2c import (
    I2C_ADDRESS_DEFAULT,
    REG_FRAME,
    REG_INTEGRAL,
    Px4FlowI2cReader,
    decode_frame,
    decode_integral_frame,
    decode_register0,
    flow_from_frame,
    flow_from_integral,
    range_from_integral,
)
from flightstack.core.types import FlowSample, RangeSample

# Layouts written out field by field from docs/protocols.md#px4flow-i2c / PX4-Flow i2c_frame.h (not imported
# from the module under test).
FRAME_FIELDS = [
    ("frame_count", "H"), ("pixel_flow_x_sum", "h"), ("pixel_flow_y_sum", "h"), ("flow_comp_m_x", "h"),
    ("flow_comp_m_y", "h"), ("qual", "h"), ("gyro_x_rate", "h"), ("gyro_y_rate", "h"), ("gyro_z_rate", "h"),
    ("gyro_range", "B"), ("sonar_timestamp", "B"), ("ground_distance", "h"),
]
INTEGRAL_FIELDS = [
    ("frame_count_since_last_readout", "H"), ("pixel_flow_x_integral", "h"), ("pixel_flow_y_integral", "h"),
    ("gyro_x_rate_integral", "h"), ("gyro_y_rate_integral", "h"), ("gyro_z_rate_integral", "h"),
    ("integration_timespan", "I"), ("sonar_timestamp", "I"), ("ground_distance", "H"),
    ("gyro_temperature", "h"), ("qual", "B"),
]


def pack(fields: list[tuple[str, str]], values: dict[str, int]) -> bytes:
    return struct.pack("<" + "".join(f for _, f in fields), *(values[n] for n, _ in fields))


FRAME_VALUES = {
    "frame_count": 4321, "pixel_flow_x_sum": -25, "pixel_flow_y_sum": 137, "flow_comp_m_x": 412,
    "flow_comp_m_y": -233, "qual": 198, "gyro_x_rate": 12, "gyro_y_rate": -7, "gyro_z_rate": 3,
    "gyro_range": 1, "sonar_timestamp": 37, "ground_distance": 715,
}
INTEGRAL_VALUES = {
    "frame_count_since_last_readout": 40, "pixel_flow_x_integral": -123, "pixel_flow_y_integral": 456,
    "gyro_x_rate_integral": 21, "gyro_y_rate_integral": -34, "gyro_z_rate_integral": 5,
    "integration_timespan": 99_500, "sonar_timestamp": 42_000, "ground_distance": 702,
    "gyro_temperature": 3150, "qual": 211,
}


def test_layout_sizes_are_the_documented_ones() -> None:
    assert len(pack(FRAME_FIELDS, FRAME_VALUES)) == 22
    assert len(pack(INTEGRAL_FIELDS, INTEGRAL_VALUES)) == 25


def test_22_byte_frame_decodes_to_si_values() -> None:
    f = decode_frame(pack(FRAME_FIELDS, FRAME_VALUES))
    assert f is not None
    assert f.frame_count == 4321
    assert f.pixel_flow_x_sum_px == pytest.approx(-2.5)
    assert f.pixel_flow_y_sum_px == pytest.approx(13.7)
    assert f.flow_comp_x_m_s == pytest.approx(0.412)
    assert f.flow_comp_y_m_s == pytest.approx(-0.233)
    assert f.quality == 198
    assert (f.gyro_x_raw, f.gyro_y_raw, f.gyro_z_raw, f.gyro_range) == (12, -7, 3, 1)
    assert f.sonar_age_s == pytest.approx(0.037)
    assert f.ground_distance_m == pytest.approx(0.715)


@pytest.mark.parametrize("pad", [b"", b"\x00", b"\x00\x00", b"\xaa\xbb\xcc"])
def test_integral_frame_decodes_with_or_without_the_struct_padding(pad: bytes) -> None:
    f = decode_integral_frame(pack(INTEGRAL_FIELDS, INTEGRAL_VALUES) + pad)
    assert f is not None
    assert f.frame_count_since_last_readout == 40
    assert f.integrated_x_rad == pytest.approx(-0.0123)
    assert f.integrated_y_rad == pytest.approx(0.0456)
    assert (f.integrated_xgyro_rad, f.integrated_ygyro_rad, f.integrated_zgyro_rad) == pytest.approx(
        (0.0021, -0.0034, 0.0005))
    assert f.integration_time_s == pytest.approx(0.0995)
    assert f.sonar_age_s == pytest.approx(0.042)
    assert f.ground_distance_m == pytest.approx(0.702)
    assert f.temperature_c == pytest.approx(31.5)
    assert f.quality == 211


def test_register_0_read_is_frame_then_integral_frame() -> None:
    data = pack(FRAME_FIELDS, FRAME_VALUES) + pack(INTEGRAL_FIELDS, INTEGRAL_VALUES) + b"\x00\x00\x00"
    frame, integral = decode_register0(data)
    assert frame is not None and frame.frame_count == 4321
    assert integral is not None and integral.quality == 211


@pytest.mark.parametrize("n", [0, 1, 21, 23, 24, 29, 47, 60])
def test_wrong_lengths_are_rejected(n: int) -> None:
    data = bytes(range(n))
    if n != 22:
        assert decode_frame(data) is None
    if not 25 <= n <= 28:
        assert decode_integral_frame(data) is None
    if not 47 <= n <= 50:
        assert decode_register0(data) == (None, None)


def test_idle_bus_and_impossible_fields_are_rejected() -> None:
    assert decode_frame(b"\xff" * 22) is None  # qual = -1
    assert decode_integral_frame(b"\xff" * 28) is None
    bad_range = dict(FRAME_VALUES, gyro_range=9)
    assert decode_frame(pack(FRAME_FIELDS, bad_range)) is None
    bad_q = dict(FRAME_VALUES, qual=300)
    assert decode_frame(pack(FRAME_FIELDS, bad_q)) is None


def test_integral_frame_to_flow_and_range_samples() -> None:
    f = decode_integral_frame(pack(INTEGRAL_FIELDS, INTEGRAL_VALUES))
    assert f is not None
    s = flow_from_integral(f, 10.0)
    assert (s.timestamp_s, s.quality) == (10.0, 211)
    assert (s.integration_time_s, s.integrated_x_rad, s.integrated_y_rad, s.integrated_xgyro_rad,
            s.integrated_ygyro_rad, s.integrated_zgyro_rad, s.distance_m) == pytest.approx(
        (0.0995, -0.0123, 0.0456, 0.0021, -0.0034, 0.0005, 0.702))
    r = range_from_integral(f, 10.0)
    assert r.timestamp_s == pytest.approx(10.0 - 0.042)
    assert r.distance_m == pytest.approx(0.702)
    assert (r.min_distance_m, r.max_distance_m) == (0.3, 5.0)
    # mounted with the sensor's y axis forward (PX4 SENS_FLOW_ROT 270 deg)
    rot = flow_from_integral(f, 10.0, rotation_yaw_rad=math.radians(270.0))
    assert rot.integrated_x_rad == pytest.approx(0.0456, abs=1e-9)
    assert rot.integrated_y_rad == pytest.approx(0.0123, abs=1e-9)
    # an empty accumulation is a quality-0 sample, and an unknown distance is flagged
    empty_vals = dict(INTEGRAL_VALUES, frame_count_since_last_readout=0, ground_distance=0)
    empty = decode_integral_frame(pack(INTEGRAL_FIELDS, empty_vals))
    assert empty is not None
    s0 = flow_from_integral(empty, 1.0)
    assert s0.quality == 0 and s0.distance_m < 0.0


def test_frame_velocities_map_to_integrated_angles() -> None:
    f = decode_frame(pack(FRAME_FIELDS, FRAME_VALUES))
    assert f is not None
    s = flow_from_frame(f, 5.0, 0.1)
    assert s is not None
    # v_x = 0.412 m/s at 0.715 m for 0.1 s -> +y flow; v_y = -0.233 m/s -> +x flow
    assert s.integrated_y_rad == pytest.approx(0.412 / 0.715 * 0.1)
    assert s.integrated_x_rad == pytest.approx(0.233 / 0.715 * 0.1)
    unknown = decode_frame(pack(FRAME_FIELDS, dict(FRAME_VALUES, ground_distance=-1)))
    assert unknown is not None
    assert flow_from_frame(unknown, 5.0, 0.1) is None


# ----------------------------------------------------------------------------- fake device


class FakePx4Flow:
    """In-memory PX4FLOW I2C slave, after PX4-Flow ``i2c.c``.

    A write sets the register index (``txDataIndex1``; ``txDataIndex2 = index - 22`` beyond the
    first frame). A read clocks out the 22-byte frame then the 28-byte integral struct; once the
    integral index reaches ``size - 1`` the accumulation is reset (``stop_accumulation``).
    """

    def __init__(self) -> None:
        self.address = I2C_ADDRESS_DEFAULT
        self.frame = pack(FRAME_FIELDS, FRAME_VALUES)
        self.frames_accumulated = 0
        self.accumulated_x = 0
        self.resets = 0
        self.fail_next = 0
        self.garbage: bytes | None = None
        self._idx1 = 0
        self._idx2 = 0

    def camera_frames(self, n: int, flow_x_per_frame: int = 3) -> None:
        self.frames_accumulated += n
        self.accumulated_x += n * flow_x_per_frame

    def _integral(self) -> bytes:
        vals = dict(INTEGRAL_VALUES, frame_count_since_last_readout=self.frames_accumulated,
                    pixel_flow_x_integral=self.accumulated_x,
                    integration_timespan=2500 * self.frames_accumulated)
        return pack(INTEGRAL_FIELDS, vals) + b"\x00\x00\x00"

    def i2c_rdwr(self, *msgs: i2c_msg) -> None:
        if self.fail_next:
            self.fail_next -= 1
            raise OSError(121, "Remote I/O error")  # EREMOTEIO: no ACK
        for m in msgs:
            if m.addr != self.address:
                raise OSError(121, "Remote I/O error")
            if not m.flags & 0x0001:  # write: register address
                reg = bytes(m)[0]
                self._idx1 = reg
                self._idx2 = reg - 22 if reg > 22 else 0
                continue
            if self.garbage is not None:
                out = (self.garbage * (m.len // max(len(self.garbage), 1) + 1))[: m.len]
                ctypes.memmove(m.buf, out, m.len)
                continue
            tx1, tx2 = self.frame, self._integral()
            out = bytearray()
            reset = False
            for _ in range(m.len):
                if self._idx1 < 22:
                    out.append(tx1[self._idx1])
                    self._idx1 += 1
                else:
                    out.append(tx2[self._idx2] if self._idx2 < len(tx2) else 0)
                    if self._idx2 < 28:
                        self._idx2 += 1
                if self._idx2 >= 28 - 1:
                    reset = True
            ctypes.memmove(m.buf, bytes(out), m.len)
            if reset:
                self.resets += 1
                self.frames_accumulated = 0
                self.accumulated_x = 0


@pytest.mark.parametrize("register", [REG_INTEGRAL, REG_FRAME])
def test_reader_reads_the_whole_struct_so_the_camera_resets_its_integrals(register: int) -> None:
    # given a camera that accumulated 40 frames
    dev = FakePx4Flow()
    reader = Px4FlowI2cReader(dev, register=register)
    dev.camera_frames(40)
    # when the reader reads
    flow, rng = reader.read(3.0)
    # then the values are the accumulated ones and the camera restarted its accumulation
    assert flow is not None and rng is not None
    assert flow.integrated_x_rad == pytest.approx(120 / 1e4)
    assert flow.integration_time_s == pytest.approx(0.1)
    assert dev.resets == 1
    # and the next read sees only what accumulated since
    dev.camera_frames(4)
    flow2, _ = reader.read(3.01)
    assert flow2 is not None and flow2.integrated_x_rad == pytest.approx(12 / 1e4)
    if register == REG_FRAME:
        assert reader.last_frame is not None and reader.last_frame.frame_count == 4321


def test_a_short_read_would_not_reset_the_camera() -> None:
    # the fake is faithful: reading only the 25 data bytes leaves the integrals accumulating
    dev = FakePx4Flow()
    dev.camera_frames(10)
    rd = i2c_msg.read(dev.address, 25)
    dev.i2c_rdwr(i2c_msg.write(dev.address, [REG_INTEGRAL]), rd)
    assert dev.resets == 0 and dev.frames_accumulated == 10


def test_reader_counts_io_errors_and_garbage_and_never_raises() -> None:
    dev = FakePx4Flow()
    reader = Px4FlowI2cReader(dev)
    dev.fail_next = 2
    assert reader.read(0.0) == (None, None)
    assert reader.poll(0.1) is False
    dev.garbage = b"\xff"
    assert reader.read(0.2) == (None, None)
    dev.garbage = None
    dev.camera_frames(5)
    assert reader.poll(0.3) is True
    st_ = reader.stats()
    assert (st_["io_errors"], st_["malformed"], st_["flow_published"], st_["range_published"]) == (2, 1, 1, 1)
    assert reader.flow.get() is not None and reader.range.get() is not None


def test_reader_validates_its_address() -> None:
    with pytest.raises(ValueError, match="0x42..0x49"):
        Px4FlowI2cReader(FakePx4Flow(), address=0x50)


async def test_reader_run_polls_in_a_worker_thread_and_stops_on_close() -> None:
    dev = FakePx4Flow()
    t = [0.0]
    reader = Px4FlowI2cReader(dev, clock=lambda: t[0], latency_s=0.001)

    async def camera() -> None:
        for k in range(5):
            dev.camera_frames(4)
            t[0] = 0.01 * (k + 1)
            await reader.flow.wait_newer(reader.flow.seq)
        reader.close()

    async with asyncio.timeout(5.0):
        async with asyncio.TaskGroup() as tg:
            tg.create_task(reader.run(period_s=0.002))
            tg.create_task(camera())
    assert reader.stats()["flow_published"] >= 5
    s = reader.flow.get()
    assert isinstance(s, FlowSample) and isinstance(reader.range.get(), RangeSample)


# ----------------------------------------------------------------------------- fuzzing


@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.binary(max_size=80))
def test_random_bytes_never_raise_in_the_decoders(data: bytes) -> None:
    for fn in (decode_frame, decode_integral_frame):
        r = fn(data)
        assert r is None or r.quality >= 0
    decode_register0(data)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(min_size=0, max_size=80), st.sampled_from([REG_INTEGRAL, REG_FRAME]))
def test_reader_on_a_bus_returning_random_bytes_never_raises(data: bytes, register: int) -> None:
    dev = FakePx4Flow()
    dev.garbage = data if data else b"\x00"
    reader = Px4FlowI2cReader(dev, register=register)
    flow, rng = reader.read(1.0)
    assert (flow is None) == (rng is None)
    if flow is not None:
        assert 0 <= flow.quality <= 255


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(min_value=0, max_value=27), st.binary(min_size=1, max_size=3))
def test_truncated_or_corrupted_integral_frames_never_raise(cut: int, junk: bytes) -> None:
    full = pack(INTEGRAL_FIELDS, INTEGRAL_VALUES) + b"\x00\x00\x00"
    assert decode_integral_frame(full[:cut]) is None or cut >= 25
    corrupted = bytearray(full)
    corrupted[cut % 25] ^= junk[0]
    decode_integral_frame(bytes(corrupted))
