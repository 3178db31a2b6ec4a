"""PX4FLOW over MAVLink: messages built with pymavlink decode to the right values, bytes-in
(split, garbled, fuzzed) and over a real loopback UDP socket and a real pseudo-terminal."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4flow_mavlink import (
    MAV_SENSOR_ROTATION_PITCH_270,
    Px4FlowMavlinkDecoder,
    Px4FlowMavlinkSource,
    flow_from_optical_flow,
    flow_from_optical_flow_rad,
    range_from_distance_sensor,
)
from flightstack.core.errors import BackendUnreachable
from flightstack.core.types import FlowSample, RangeSample

IO_TIMEOUT_S = 5.0  # bounded waits for real sockets and ptys


def _mav(version: int = 2) -> Any:
    mod = mavlink2 if version == 2 else mavlink1
    return mod.MAVLink(None, srcSystem=81, srcComponent=50)  # PX4FLOW's default ids


def rad_msg(mav: object, *, q: int = 201, distance: float = 0.73) -> object:
    return mav.optical_flow_rad_encode(  # type: ignore[attr-defined]
        time_usec=123_456_789, sensor_id=77, integration_time_us=10_250, integrated_x=0.0125,
        integrated_y=-0.0250, integrated_xgyro=0.0011, integrated_ygyro=-0.0022, integrated_zgyro=0.0033,
        temperature=2512, quality=q, time_delta_distance_us=42_000, distance=distance)


def dist_msg(mav: object, *, cm: int = 71, orientation: int = MAV_SENSOR_ROTATION_PITCH_270) -> object:
    return mav.distance_sensor_encode(  # type: ignore[attr-defined]
        time_boot_ms=1000, min_distance=30, max_distance=500, current_distance=cm, type=1, id=0,
        orientation=orientation, covariance=0)


def legacy_msg(mav: object, t_us: int, *, vx: float = 0.35, vy: float = -0.14, d: float = 0.7) -> object:
    return mav.optical_flow_encode(  # type: ignore[attr-defined]
        time_usec=t_us, sensor_id=77, flow_x=12, flow_y=-5, flow_comp_m_x=vx, flow_comp_m_y=vy, quality=180,
        ground_distance=d)


def packed(mav: object, msg: object) -> bytes:
    return msg.pack(mav)  # type: ignore[attr-defined]


def assert_rad_sample(s: FlowSample, t: float) -> None:
    assert s.timestamp_s == pytest.approx(t)
    assert s.integration_time_s == pytest.approx(0.01025)
    assert (s.integrated_x_rad, s.integrated_y_rad) == pytest.approx((0.0125, -0.0250))
    assert (s.integrated_xgyro_rad, s.integrated_ygyro_rad, s.integrated_zgyro_rad) == pytest.approx(
        (0.0011, -0.0022, 0.0033))
    assert s.distance_m == pytest.approx(0.73)
    assert s.quality == 201


# ----------------------------------------------------------------------------- sans-I/O


def test_optical_flow_rad_units() -> None:
    mav = _mav()
    assert_rad_sample(flow_from_optical_flow_rad(rad_msg(mav), 12.5), 12.5)
    rot = flow_from_optical_flow_rad(rad_msg(mav), 0.0, rotation_yaw_rad=math.pi / 2)
    assert (rot.integrated_x_rad, rot.integrated_y_rad) == pytest.approx((0.0250, 0.0125))


def test_distance_sensor_cm_to_m() -> None:
    r = range_from_distance_sensor(dist_msg(_mav(), cm=123), 4.0)
    assert r == RangeSample(4.0, 1.23, 0.3, 5.0)


def test_legacy_optical_flow_maps_velocity_to_integrated_angles() -> None:
    mav = _mav()
    s = flow_from_optical_flow(legacy_msg(mav, 0), 2.0, 0.1)
    assert s is not None
    # forward 0.35 m/s at 0.7 m for 0.1 s = +0.05 rad about y; right -0.14 m/s = +0.02 rad about x
    assert s.integrated_y_rad == pytest.approx(0.05)
    assert s.integrated_x_rad == pytest.approx(0.02)
    assert (s.integrated_xgyro_rad, s.integrated_ygyro_rad) == (0.0, 0.0)
    assert (s.integration_time_s, s.distance_m, s.quality) == (0.1, pytest.approx(0.7), 180)
    assert flow_from_optical_flow(legacy_msg(mav, 0, d=-1.0), 2.0, 0.1) is None


def test_decoder_splits_garbage_bad_crc_and_mavlink1() -> None:
    mav2, mav1 = _mav(2), _mav(1)
    good = packed(mav2, rad_msg(mav2))
    bad_crc = bytearray(packed(mav2, rad_msg(mav2)))
    bad_crc[-3] ^= 0x5A
    stream = b"\x00garbage\xfe\x03" + good[:17] + b"" + good[17:] + bytes(bad_crc) + good[:9] + packed(
        mav1, dist_msg(mav1)) + packed(mav1, rad_msg(mav1))
    dec = Px4FlowMavlinkDecoder()
    out: list[FlowSample | RangeSample] = []
    for i in range(0, len(stream), 7):  # arbitrary splits
        out += dec.feed(stream[i:i + 7], 1.0)
    flows = [s for s in out if isinstance(s, FlowSample)]
    ranges = [s for s in out if isinstance(s, RangeSample)]
    assert len(flows) == 2
    for f in flows:
        assert_rad_sample(f, 1.0)
    # the first RAD carried the range (until a DISTANCE_SENSOR appeared), then DISTANCE_SENSOR
    assert ranges[0].distance_m == pytest.approx(0.73) and ranges[0].timestamp_s == pytest.approx(1.0 - 0.042)
    assert ranges[-1].distance_m == pytest.approx(0.71)
    st_ = dec.stats()
    assert st_["bad_data"] >= 3  # leading garbage, the bad CRC, the truncated frame
    # the truncated frame did not swallow the two frames behind it; the bad CRC frame is dropped
    assert st_["optical_flow_rad"] == 2 and st_["distance_sensor"] == 1
    assert st_["range_from_flow"] == 1


def test_decoder_prefers_optical_flow_rad_and_distance_sensor_and_dedups_flow_ranges() -> None:
    mav = _mav()
    dec = Px4FlowMavlinkDecoder()
    out = dec.feed(packed(mav, legacy_msg(mav, 1_000_000)) + packed(mav, legacy_msg(mav, 1_100_000)), 1.0)
    assert [type(s) for s in out] == [FlowSample, FlowSample]
    assert isinstance(out[1], FlowSample) and out[1].integration_time_s == pytest.approx(0.1)
    # the same sonar reading in two flow messages, 10 ms apart -> one range
    out = dec.feed(packed(mav, rad_msg(mav)), 2.0) + dec.feed(packed(mav, rad_msg(mav)), 2.0)
    assert sum(isinstance(s, RangeSample) for s in out) == 1
    assert dec.stats()["range_duplicates"] == 1
    # once RAD is on the link, legacy is ignored; once DISTANCE_SENSOR is, flow distances are not ranges
    mixed = packed(mav, legacy_msg(mav, 1_200_000)) + packed(mav, dist_msg(mav)) + packed(mav, rad_msg(mav))
    out = dec.feed(mixed, 3.0)
    assert [type(s) for s in out] == [RangeSample, FlowSample]
    assert dec.stats()["optical_flow_ignored"] == 1
    # forward/up-facing distance sensors are not the sonar
    assert dec.feed(packed(mav, dist_msg(mav, orientation=0)), 4.0) == []
    assert dec.stats()["distance_sensor_not_down"] == 1


def test_decoder_passes_nan_through_for_the_estimator_to_count() -> None:
    mav = _mav()
    msg = mav.optical_flow_rad_encode(1, 77, 10000, math.nan, 0.0, 0.0, 0.0, 0.0, 0, 255, 0, 0.7)
    out = Px4FlowMavlinkDecoder().feed(packed(mav, msg), 1.0)
    assert math.isnan(out[0].integrated_x_rad)  # type: ignore[union-attr]


@st.composite
def mangled_streams(draw: st.DrawFn) -> bytes:
    mav = _mav()
    frames = [packed(mav, rad_msg(mav)), packed(mav, dist_msg(mav)), packed(mav, legacy_msg(mav, 5))]
    parts = []
    for _ in range(draw(st.integers(1, 6))):
        f = bytearray(draw(st.sampled_from(frames)))
        op = draw(st.sampled_from(["keep", "truncate", "flip", "junk"]))
        if op == "truncate":
            f = f[: draw(st.integers(0, len(f) - 1))]
        elif op == "flip":
            i = draw(st.integers(0, len(f) - 1))
            f[i] ^= draw(st.integers(1, 255))
        elif op == "junk":
            f = bytearray(draw(st.binary(max_size=64))) + f
        parts.append(bytes(f))
    return b"".join(parts)


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=600), mangled_streams()), st.integers(1, 64))
def test_fuzzed_byte_streams_never_raise(data: bytes, chunk: int) -> None:
    dec = Px4FlowMavlinkDecoder()
    for i in range(0, len(data), chunk):
        for s in dec.feed(data[i:i + chunk], 1.0):
            assert isinstance(s, (FlowSample, RangeSample))
    assert dec.stats()["bytes"] == len(data)


# ----------------------------------------------------------------------------- real links


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


async def _serve(src: Px4FlowMavlinkSource, body: Callable[[], object]) -> None:
    """Run the source's task next to ``body`` in a TaskGroup, bounded."""
    async with asyncio.timeout(IO_TIMEOUT_S):
        async with asyncio.TaskGroup() as tg:
            tg.create_task(src.run())
            try:
                await body()  # type: ignore[misc]
            finally:
                src.close()


@pytest.mark.parametrize("version", [1, 2])
async def test_udpin_loopback_decodes_flow_and_range(version: int) -> None:
    port = _free_udp_port()
    clock = Clock()
    src = Px4FlowMavlinkSource(f"udpin:127.0.0.1:{port}", clock, latency_s=0.004)
    await src.connect()
    mav = _mav(version)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    async def body() -> None:
        tx.sendto(packed(mav, rad_msg(mav)), ("127.0.0.1", port))
        f = await src.flow.wait_newer(0)
        assert_rad_sample(f, 100.0 - 0.004)
        clock.t = 101.0
        tx.sendto(packed(mav, dist_msg(mav, cm=64)), ("127.0.0.1", port))
        r = await src.range.wait_newer(1)  # seq 1 was the range inside OPTICAL_FLOW_RAD
        assert (r.timestamp_s, r.distance_m) == pytest.approx((101.0 - 0.004, 0.64))
        assert (r.min_distance_m, r.max_distance_m) == (0.3, 5.0)
        tx.sendto(b"\xfd\x09garbage-not-mavlink", ("127.0.0.1", port))
        tx.sendto(packed(mav, rad_msg(mav, q=17)), ("127.0.0.1", port))
        f2 = await src.flow.wait_newer(1)
        assert f2.quality == 17

    try:
        await _serve(src, body)
    finally:
        tx.close()
    assert src.stats()["bad_data"] >= 1
    assert src.stats()["flow_published"] == 2


async def test_udpout_sends_heartbeats_and_decodes_replies() -> None:
    # given a PX4FLOW-side peer listening (our side is udpout: it must announce itself)
    port = _free_udp_port()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", port))
    peer.setblocking(False)
    src = Px4FlowMavlinkSource(f"udpout:127.0.0.1:{port}", Clock(), heartbeat_period_s=0.05)
    await src.connect()
    mav = _mav()
    loop = asyncio.get_running_loop()

    async def body() -> None:
        hb, addr = await loop.sock_recvfrom(peer, 512)
        parsed = mavlink2.MAVLink(None).parse_buffer(hb) or mavlink1.MAVLink(None).parse_buffer(hb)
        assert parsed and parsed[0].get_type() == "HEARTBEAT"
        await loop.sock_sendto(peer, packed(mav, rad_msg(mav)), addr)
        f = await src.flow.wait_newer(0)
        assert_rad_sample(f, 100.0)

    try:
        await _serve(src, body)
    finally:
        peer.close()
    assert src.stats()["heartbeats"] >= 1


async def test_serial_over_a_real_pty_decodes_and_survives_the_device_going_away() -> None:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    src = Px4FlowMavlinkSource(path, Clock(), baud=115200, reconnect_delay_s=0.05)
    await src.connect()
    mav = _mav()
    stream = packed(mav, rad_msg(mav)) + b"\x55\xaa junk \x00" + packed(mav, dist_msg(mav, cm=88))

    async def body() -> None:
        for i in range(0, len(stream), 5):  # the bytes trickle in as over a UART
            os.write(master, stream[i:i + 5])
            await asyncio.sleep(0)
        f = await src.flow.wait_newer(0)
        assert_rad_sample(f, 100.0)
        r = await src.range.wait_newer(1)
        assert r.distance_m == pytest.approx(0.88)
        # the device goes away: an I/O error, counted, and reconnect attempts; nothing raises
        os.close(master)
        os.close(slave)
        deadline = time.monotonic() + IO_TIMEOUT_S
        while src.stats()["io_errors"] == 0 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)

    await _serve(src, body)
    st_ = src.stats()
    assert st_["io_errors"] >= 1
    assert st_["bad_data"] >= 1 and st_["flow_published"] == 1


async def test_unreachable_link_is_a_backend_unreachable_error() -> None:
    src = Px4FlowMavlinkSource("/dev/does-not-exist-px4flow", Clock())
    with pytest.raises(BackendUnreachable, match="does-not-exist"):
        await src.connect()


def test_messages_arriving_together_keep_their_sensor_spacing() -> None:
    # given three 100 Hz flow messages (sensor clock 10 ms apart) that arrive in one read
    mav = _mav()

    def rad_at(t_us: int) -> bytes:
        m = mav.optical_flow_rad_encode(t_us, 77, 10000, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 255, 0, 0.7)
        return packed(mav, m)

    dec = Px4FlowMavlinkDecoder()
    out = dec.feed(rad_at(5_000_000) + rad_at(5_010_000) + rad_at(5_020_000), 50.0)
    times = [s.timestamp_s for s in out if isinstance(s, FlowSample)]
    # then they are stamped 10 ms apart, the newest at its arrival
    assert times == pytest.approx([49.98, 49.99, 50.0])
    # and a later message delayed 5 ms more than the fastest keeps the learnt offset
    out = dec.feed(rad_at(5_100_000), 50.085)
    assert out[0].timestamp_s == pytest.approx(50.08)
    # a sender whose clock does not advance is stamped on arrival
    out = dec.feed(rad_at(5_100_000), 50.2)
    assert out[0].timestamp_s == pytest.approx(50.2)
    # a rebooted sender (clock back to near zero) re-learns the offset at once
    out = dec.feed(rad_at(1_000), 60.0)
    assert out[0].timestamp_s == pytest.approx(60.0)
