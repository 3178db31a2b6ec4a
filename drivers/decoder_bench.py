"""Benchmark: every wire decoder's throughput on hostile and ordinary input, against its link's
line rate (issue 20 item 6: at least 10x the line rate on ANY input).

``python -m drivers.decoder_bench [--json] [--mib N]`` prints one line per (decoder, input):
kB/s decoded and the multiple of the link's line rate. Inputs: a stream of one frame-start byte
(``0xFE`` / ``0xFD`` for MAVLink), nested preambles (``FF 09 FF`` for the AscTec HL host parser,
``>*>`` for the LL one), the crafted false-start patterns found slowest by a search over short
periodic streams (``83 FE``, ``00 FE 01 6A``), random bytes, and a stream of valid frames.

Line rates: a UART at B baud moves B/10 bytes/s (8N1): the PX4FLOW and the AscTec HL at 921600
baud (the fastest either runs at), the AscTec LL at 57600; I2C at 400 kHz moves ~44 kB/s
(9 clocks a byte). Over UDP the flow source's own decode budget (``DEFAULT_DECODE_BUDGET_B_S``)
bounds the work whatever arrives.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers import px4flow_i2c as i2c
from drivers.px4flow_mavlink import Px4FlowMavlinkDecoder

UART_921600_B_S = 92_160.0
UART_57600_B_S = 5_760.0
I2C_400K_B_S = 400_000.0 / 9.0
CHUNK_B = 4096  # what one read hands a decoder (the flow source's read size)


def _rate(feed: Callable[[bytes], object], data: bytes) -> float:
    t0 = time.perf_counter()
    for k in range(0, len(data), CHUNK_B):
        feed(data[k : k + CHUNK_B])
    return len(data) / (time.perf_counter() - t0)


def _repeat(pattern: bytes, n_b: int) -> bytes:
    return (pattern * (n_b // len(pattern) + 1))[:n_b]


def _valid_flow(n_b: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=81, srcComponent=50)
    frames = bytearray()
    k = 0
    while len(frames) < n_b:
        m = mav.optical_flow_rad_encode(k * 10_000, 0, 10_000, 0.01, 0.0, 0.0, 0.0, 0.0, 2500, 200, 0, 0.8)
        frames += m.pack(mav)
        k += 1
    return bytes(frames)


def _valid_hl(n_b: int) -> bytes:
    rc = hl.encode_device_packet(hl.HLI_PACKET_ID_RC, hl.pack_rc(timestamp_us=1, channels=(2047,) * 8))
    return _repeat(rc, n_b)


def run(n_b: int = 1 << 20) -> list[dict[str, object]]:
    """Measure every (decoder, input) pair on ``n_b`` bytes; returns rows with kB/s and ratio."""
    rnd = os.urandom(n_b)
    rows: list[dict[str, object]] = []

    def add(decoder: str, inp: str, line_b_s: float, make: Callable[[], Callable[[bytes], object]],
            data: bytes) -> None:
        r = _rate(make(), data)
        rows.append({"decoder": decoder, "input": inp, "kb_s": r / 1e3, "line_kb_s": line_b_s / 1e3,
                     "x_line_rate": r / line_b_s})

    def flow() -> Callable[[bytes], object]:
        d = Px4FlowMavlinkDecoder()
        return lambda b: d.feed(b, 0.0)

    for name, data in (
        ("0xFE stream", b"\xfe" * n_b), ("0xFD stream", b"\xfd" * n_b),
        ("83 FE crafted", _repeat(b"\x83\xfe", n_b)),
        ("00 FE 01 6A crafted", _repeat(b"\x00\xfe\x01\x6a", n_b)),
        ("random", rnd), ("valid OPTICAL_FLOW_RAD", _valid_flow(n_b)),
    ):
        add("px4flow_mavlink", name, UART_921600_B_S, flow, data)
    for name, data in (
        ("FF 09 FF nested", _repeat(b"\xff\x09\xff", n_b)), ("FF 09 stream", _repeat(b"\xff\x09", n_b)),
        ("random", rnd), ("valid RC", _valid_hl(n_b)),
    ):
        add("asctec_hl host", name, UART_921600_B_S, lambda: hl.HlHostParser().feed, data)
    for name, data in ((">*> nested", _repeat(b">*>", n_b)), ("random", rnd)):
        add("asctec_ll host", name, UART_57600_B_S, lambda: ll.LlHostParser().feed, data)
    frame = bytes(i2c.INTEGRAL_STRUCT_SIZE)

    def i2c_feed() -> Callable[[bytes], object]:
        def feed(b: bytes) -> None:
            for k in range(0, len(b) - i2c.INTEGRAL_STRUCT_SIZE + 1, i2c.INTEGRAL_STRUCT_SIZE):
                i2c.decode_integral_frame(b[k : k + i2c.INTEGRAL_STRUCT_SIZE])
        return feed

    add("px4flow_i2c integral", "zeros", I2C_400K_B_S, i2c_feed, _repeat(frame, n_b // 8))
    add("px4flow_i2c integral", "random", I2C_400K_B_S, i2c_feed, rnd[: n_b // 8])
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drivers.decoder_bench", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--mib", type=float, default=1.0, help="bytes per input, MiB")
    a = ap.parse_args(argv)
    rows = run(int(a.mib * (1 << 20)))
    if a.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{'decoder':22s} {'input':24s} {'kB/s':>9s} {'line kB/s':>10s} {'x line':>7s}")
    for r in rows:
        print(
            f"{r['decoder']:22s} {r['input']:24s} {r['kb_s']:9.0f} {r['line_kb_s']:10.1f}"
            f" {r['x_line_rate']:7.1f}"
        )
    worst = min(rows, key=lambda r: float(r["x_line_rate"]))  # type: ignore[arg-type]
    print(f"worst: {worst['decoder']} on {worst['input']}: {worst['x_line_rate']:.1f}x its line rate")
    return 0


if __name__ == "__main__":
    sys.exit(main())
