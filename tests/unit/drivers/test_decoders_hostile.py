"""Decoders on hostile input (issue 20 item 6, issue 19 item 5): the C-speed CRC equals the
reference ones, crafted streams of false frame starts still let the next real frame through,
foreign system ids and bad signatures are refused and counted, and a flood on the flow port over
real loopback UDP is bounded in the work it causes (counted drops, the event loop stays live).

Speed itself is measured by ``python -m drivers.decoder_bench`` (numbers, not a timed test)."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

from drivers import asctec_hl as hl
from drivers.asctec_ll import crc16
from drivers.crc import crc16_asctec, crc16_mavlink
from drivers.px4flow_mavlink import Px4FlowMavlinkDecoder, Px4FlowMavlinkSource
from flightstack.core.types import FlowSample

KEY = bytes(range(32))


def _mav(sysid: int = 81, compid: int = 50, key: bytes | None = None) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = 0
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1
    return mav


def _rad(mav: Any, q: int = 200) -> bytes:
    m = mav.optical_flow_rad_encode(1_000_000, 0, 10_000, 0.01, -0.02, 0.0, 0.0, 0.0, 2500, q, 0, 0.8)
    return bytes(m.pack(mav))


def test_fast_crcs_equal_the_reference_ones() -> None:
    for n in (0, 1, 5, 44, 255, 600):
        d = os.urandom(n)
        assert crc16_asctec(d) == crc16(d)
        ref = x25crc(d)
        ref.accumulate(bytes((138,)))
        assert crc16_mavlink(d, 138) == ref.crc


@pytest.mark.parametrize(
    "garbage",
    [b"\xfe" * 3000, b"\xfd" * 3000, b"\x83\xfe" * 1500, b"\x00\xfe\x01\x6a" * 800, os.urandom(5000)],
    ids=["fe", "fd", "83fe", "00fe016a", "random"],
)
def test_flow_decoder_finds_the_real_frame_after_false_starts(garbage: bytes) -> None:
    dec = Px4FlowMavlinkDecoder()
    mav = _mav()
    out = dec.feed(garbage + _rad(mav, q=123) + _rad(mav, q=124), 1.0)
    flows = [s for s in out if isinstance(s, FlowSample)]
    # a false start may swallow at most the first frame when its claimed length runs into it
    assert [f.quality for f in flows][-1] == 124
    assert dec.stats()["bad_data"] >= 1


def test_flow_decoder_filters_system_and_component_ids() -> None:
    dec = Px4FlowMavlinkDecoder(system_id=81, component_id=50)
    foreign = _mav(sysid=1, compid=1)
    out = dec.feed(_rad(foreign) * 5 + _rad(_mav()), 1.0)
    assert len([s for s in out if isinstance(s, FlowSample)]) == 1
    assert dec.stats()["other_system"] == 5


def test_flow_decoder_with_a_key_takes_only_signed_frames() -> None:
    dec = Px4FlowMavlinkDecoder(signing_key=KEY)
    unsigned = _rad(_mav())
    wrong = _rad(_mav(key=bytes(32)))
    good = _rad(_mav(key=KEY), q=99)
    out = dec.feed(unsigned + wrong + good, 1.0)
    flows = [s for s in out if isinstance(s, FlowSample)]
    assert [f.quality for f in flows] == [99]
    assert dec.stats()["bad_signature"] == 2


def test_a_forged_far_future_timestamp_does_not_lock_the_sensor_out() -> None:
    """pymavlink's own check records a stream's timestamp before the signature: ours does not."""
    dec = Px4FlowMavlinkDecoder(signing_key=KEY)
    forger = _mav(key=bytes(32))
    forger.signing.timestamp = 2**47
    out = dec.feed(_rad(forger) + _rad(_mav(key=KEY), q=98), 1.0)
    assert [f.quality for f in out if isinstance(f, FlowSample)] == [98]
    replay = _rad(_mav(key=KEY), q=97)  # same timestamp as the accepted one: a replay
    assert not [f for f in dec.feed(replay, 2.0) if isinstance(f, FlowSample)]


def test_flow_decoder_passes_nan_and_absurd_values_on_counted() -> None:
    mav = _mav()
    m = mav.optical_flow_rad_encode(1, 0, 10_000, math.nan, 1e30, 0.0, 0.0, 0.0, 0, 255, 0, -1.0)
    out = Px4FlowMavlinkDecoder().feed(bytes(m.pack(mav)), 1.0)
    assert any(isinstance(s, FlowSample) for s in out)  # the estimator's gates reject and count it


@pytest.mark.parametrize(
    "garbage",
    [b"\xff\x09" * 2000, b"\xff\x09\xff" * 1000, b"\x01\xff\x09\xff\x09" * 700, os.urandom(5000)],
    ids=["ff09", "ff09ff", "01ff09ff09", "random"],
)
def test_hl_host_parser_finds_the_real_frame_after_nested_preambles(garbage: bytes) -> None:
    rc = hl.encode_device_packet(hl.HLI_PACKET_ID_RC, hl.pack_rc(timestamp_us=5, channels=(2047,) * 8))
    p = hl.HlHostParser()
    out = p.feed(garbage + rc + rc)
    assert isinstance(out[-1], hl.HlRc) and out[-1].channels == (2047,) * 8
    assert p.stats.dropped_frames + p.stats.garbage_bytes > 0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_flow_port_flood_is_bounded_and_counted_and_the_real_sensor_gets_through() -> None:
    """6,000 datagrams of garbage, crafted false starts, foreign-id and NaN frames in about 1 s on
    loopback (the issue's 18,500 in 3 s), while the real PX4FLOW sends at 100 Hz: the event loop
    keeps ticking at 100 Hz (worst tick gap measured), drops are counted, the real sensor's
    samples still arrive, and heartbeats go only to it."""
    port = _free_port()
    loop = asyncio.get_running_loop()
    src = Px4FlowMavlinkSource(f"udpin:127.0.0.1:{port}", loop.time, system_id=81, component_id=50,
                               heartbeat_period_s=0.1)
    await src.connect()
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.bind(("127.0.0.1", 0))
    sensor.setblocking(False)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.setblocking(False)
    foreign = _mav(sysid=1, compid=1)
    nan_mav = _mav()
    nan_frame = bytes(nan_mav.optical_flow_rad_encode(1, 0, 10_000, math.nan, 1e30, 0, 0, 0, 0, 255, 0, 0.5)
                      .pack(nan_mav))
    payloads = [os.urandom(1400), b"\xfe" * 1400, b"\x83\xfe" * 700, _rad(foreign) * 20, nan_frame * 20]
    mav = _mav()
    gaps: list[float] = []
    stop = asyncio.Event()

    async def ticker() -> None:
        last = loop.time()
        while not stop.is_set():
            await asyncio.sleep(0.01)
            now = loop.time()
            gaps.append(now - last)
            last = now

    async def flood() -> None:
        sent = 0
        t_end = loop.time() + 1.0
        while loop.time() < t_end:
            for _ in range(60):  # 60 datagrams per 10 ms: 6,000 per second
                with _suppress_full():
                    attacker.sendto(payloads[sent % len(payloads)], ("127.0.0.1", port))
                sent += 1
            with _suppress_full():
                sensor.sendto(_rad(mav), ("127.0.0.1", port))
            await asyncio.sleep(0.01)
        stop.set()

    t0 = time.perf_counter()
    async with asyncio.timeout(10.0):
        async with asyncio.TaskGroup() as tg:
            tg.create_task(src.run())
            tg.create_task(ticker())
            await flood()
            await asyncio.sleep(0.3)  # the tail of the flood drains
            src.close()
    wall = time.perf_counter() - t0
    st = src.stats()
    sensor.setblocking(True)
    sensor.settimeout(0.5)
    got_hb = sensor.recv(512)  # a heartbeat came back to the real sensor
    attacker.setblocking(False)
    with pytest.raises(BlockingIOError):
        while True:
            d = attacker.recv(512)
            assert _mav_type(d) != "HEARTBEAT", "a heartbeat went to the attacker"
    sensor.close()
    attacker.close()
    assert _mav_type(got_hb) == "HEARTBEAT"
    assert wall < 5.0
    assert max(gaps) < 0.1, f"event loop stalled {max(gaps):.3f} s"
    assert st["flow_published"] >= 30, st  # the real sensor at 100 Hz, most of it through
    assert st["other_system"] > 0 and st["bad_data"] > 0
    assert st["dropped_reads"] + st["reads"] > 1000


class _suppress_full:
    def __enter__(self) -> None:
        return None

    def __exit__(self, et: Any, e: Any, tb: Any) -> bool:
        return et is not None and issubclass(et, BlockingIOError)


def _mav_type(data: bytes) -> str:
    m = mavlink2.MAVLink(None)
    try:
        return str(m.decode(bytearray(data)).get_type())
    except Exception:
        return "?"


def test_decoder_bench_measures_every_decoder_and_input() -> None:
    """The benchmark runs (tiny input here) and reports a rate for each pair; no speed asserted."""
    from drivers.decoder_bench import run

    rows = run(8192)
    assert {r["decoder"] for r in rows} >= {"px4flow_mavlink", "asctec_hl host", "asctec_ll host"}
    assert all(float(r["kb_s"]) > 0 for r in rows)  # type: ignore[arg-type]
