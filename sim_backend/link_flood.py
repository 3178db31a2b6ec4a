"""A bounded flood of garbage and hostile frames on the AscTec emulator's serial line (tests of
issue 19: no flood on a vehicle link may stall a control loop or lose the link).

``--flood after_motors_s=3,duration_s=3,fraction=0.5``: from ``after_motors_s`` after the first
motor start, for ``duration_s``, the emulator writes flood bytes at up to ``fraction`` of the line
rate (8N1 at the port's baud) into the gaps between its real frames (never inside one, and only
while its transmit queue is nearly empty, as a noisy line fills every idle moment). The bytes:

- random bytes, and runs of nested start strings (LL ``>*>`` / HL ``FF 09``) that open frames
  which never close;
- copies of real frames with one payload byte flipped (CRC fails) or cut short;
- well-formed frames (correct CRC) the host never asked for: unknown descriptors, a length past
  the largest payload, and telemetry with out-of-range values (attitude angles of thousands of
  degrees, a battery of 0 V).
"""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from flightstack.core.errors import ConfigError

QUIET_BACKLOG_B = 48  # flood only while the real frames' queue is below this


@dataclass(frozen=True, slots=True)
class FloodSpec:
    after_motors_s: float = 3.0
    duration_s: float = 3.0
    fraction: float = 0.5

    @classmethod
    def parse(cls, text: str) -> FloodSpec:
        """``key=value,...`` with the keys above; ConfigError (``--flood``) on anything else."""
        vals: dict[str, float] = {}
        for item in filter(None, (s.strip() for s in text.split(","))):
            key, sep, v = item.partition("=")
            if not sep or key not in cls.__dataclass_fields__:
                raise ConfigError(f"expected after_motors_s=S,duration_s=S,fraction=F: {item!r}", "--flood")
            try:
                vals[key] = float(v)
            except ValueError:
                raise ConfigError(f"{key} must be a number, got {v!r}", "--flood") from None
        spec = cls(**vals)
        if not (spec.after_motors_s >= 0 and 0 < spec.duration_s <= 600 and 0 < spec.fraction <= 1):
            raise ConfigError(f"flood out of range: {spec}", "--flood")
        return spec


def _absurd_ll_frames(rng: random.Random) -> list[bytes]:
    imu = bytearray(ll.IMU_CALCDATA_FMT.size)
    struct.pack_into("<3i", imu, 0, rng.randint(10**6, 10**9), -rng.randint(10**6, 10**9), 2**31 - 1)
    status = ll.pack_ll_status(
        battery_voltage_v=0.0, cpu_load_hz=0, flying=True, motors_on=True, flight_mode=0x21, up_time_s=0
    )
    return [
        ll.encode_frame(ll.PD_IMUCALCDATA, bytes(imu)),
        ll.encode_frame(ll.PD_LLSTATUS, status),
        ll.encode_frame(0x7E, rng.randbytes(40)),  # a descriptor nobody polls
        ll.START + struct.pack("<HB", 0xFFF0, ll.PD_IMUCALCDATA) + rng.randbytes(20),  # absurd length
    ]


def _absurd_hl_frames(rng: random.Random) -> list[bytes]:
    return [
        hl.encode_device_packet(0x55, rng.randbytes(30)),  # an unknown packet type
        hl.encode_device_packet(hl.HLI_PACKET_ID_STATUS, rng.randbytes(8)),  # wrong length
        b"\xff\x09" + bytes([250, hl.HLI_PACKET_ID_IMU]) + rng.randbytes(12),  # length past any payload
    ]


class SerialFlood:
    """Produces the flood bytes for one mode (``ll``/``hl``); the caller paces them."""

    def __init__(self, spec: FloodSpec, mode: str, baud: int, seed: int = 19) -> None:
        self.spec = spec
        self.mode = mode
        self.rate_b_s = spec.fraction * baud / 10.0
        self.rng = random.Random(seed)
        self._tokens = 0.0
        self._last_s: float | None = None
        self.bytes = 0
        self.chunks: dict[str, int] = {}
        self.start_s: float | None = None
        self.end_s: float | None = None
        self._recent: list[bytes] = []

    def observe_frame(self, frame: bytes) -> None:
        """A real frame the emulator sent (copied, corrupted, into the flood)."""
        if len(self._recent) < 8:
            self._recent.append(bytes(frame))
        else:
            self._recent[self.rng.randrange(8)] = bytes(frame)

    def active(self, since_motors_s: float | None) -> bool:
        if since_motors_s is None:
            return False
        return self.spec.after_motors_s <= since_motors_s < self.spec.after_motors_s + self.spec.duration_s

    def take(self, now_s: float, backlog_b: int) -> bytes:
        """The flood bytes due at ``now_s`` (empty while the real frames' queue is busy)."""
        dt = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        self._last_s = now_s
        self._tokens = min(self._tokens + dt * self.rate_b_s, 256.0)
        if self.start_s is None:
            self.start_s = now_s
        self.end_s = now_s
        if backlog_b > QUIET_BACKLOG_B or self._tokens < 16:
            return b""
        out = bytearray()
        while len(out) + 8 <= self._tokens:
            kind, chunk = self._chunk()
            if len(out) + len(chunk) > self._tokens and out:
                break
            out += chunk
            self.chunks[kind] = self.chunks.get(kind, 0) + 1
        self._tokens -= len(out)
        self.bytes += len(out)
        return bytes(out)

    def _chunk(self) -> tuple[str, bytes]:
        r = self.rng
        k = r.randrange(6)
        if k == 0:
            return "random", r.randbytes(r.randint(8, 64))
        if k == 1:
            pre = ll.START if self.mode == "ll" else b"\xff\x09"
            return "nested_start", pre * r.randint(3, 12)
        if k in (2, 3) and self._recent:
            f = bytearray(r.choice(self._recent))
            if k == 2 and len(f) > 8:
                f[r.randrange(6, len(f) - 3)] ^= 0x5A
                return "bad_crc", bytes(f)
            return "truncated", bytes(f[: r.randint(3, max(3, len(f) - 2))])
        frames = _absurd_ll_frames(r) if self.mode == "ll" else _absurd_hl_frames(r)
        return "hostile", r.choice(frames)

    def report(self) -> dict[str, object]:
        return {
            "bytes": self.bytes,
            "chunks": dict(self.chunks),
            "start_s": self.start_s,
            "end_s": self.end_s,
            "rate_b_s": self.rate_b_s,
        }
