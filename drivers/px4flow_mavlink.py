"""PX4FLOW over MAVLink (USB, serial or UDP via pymavlink): sans-I/O conversion and decoding, and an
asyncio source publishing FlowSample / RangeSample.

Units (docs/protocols.md#px4flow-mavlink, MAVLink ``common.xml``):

- OPTICAL_FLOW_RAD (106): ``integration_time_us`` us -> s; ``integrated_x/y`` and
  ``integrated_x/y/zgyro`` rad, kept in MAVLink's axes, which are the FlowSample's (x: rotation
  about x, so vehicle motion along +y gives -x flow; y: motion along +x gives +y flow);
  ``distance`` m, negative = unknown; ``time_delta_distance_us`` us since the distance was
  sampled.
- OPTICAL_FLOW (100, legacy): ``flow_comp_m_x/y`` m/s, the camera's gyro-compensated sensor-frame
  velocity (PX4-Flow ``main.c``: ``velocity = -pixel_flow / focal_px / dt * distance``; its x is
  the ``integrated_y`` rate times distance), ``ground_distance`` m. Mapped to a FlowSample as the
  angles the camera would have integrated: ``integrated_x = -v_y / d * dt``,
  ``integrated_y = v_x / d * dt``, gyro integrals 0 (already compensated), over ``dt`` = the time
  between consecutive messages' ``time_usec`` (BFLOW_RATE 10 Hz when unknown). Without a known
  distance no angle can be formed and the message is dropped (counted). When OPTICAL_FLOW_RAD is
  on the link (PX4-Flow sends both) the legacy message is ignored.
- DISTANCE_SENSOR (132): ``current/min/max_distance`` cm -> m; only downward-facing
  (MAV_SENSOR_ROTATION_PITCH_270) sensors are used. Until a DISTANCE_SENSOR is seen, the distance
  inside OPTICAL_FLOW_RAD is published as the range (sampled ``time_delta_distance_us`` earlier;
  the same sonar reading repeated in the next flow message is not published twice).

Sample times: MAVLink ``time_usec`` / ``time_boot_ms`` are the sender's boot clock. They are
mapped onto the flight clock (arrival time minus a configured latency) with a minimum-delay offset
(:class:`SensorClock`), so messages that arrive together keep their own spacing; a sender whose
clock does not advance is stamped with its arrival. A FlowSample's time is the end of its
integration interval (the camera sends the message when the interval closes).

Malformed input (bad CRC, garbage between frames, truncated frames) is dropped and counted by the
decoder, never raised.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import math
import re
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from drivers.crc import MAVLINK_CRC_SEED, crc16_reflected
from flightstack.core.bus import Latest
from flightstack.core.errors import BackendUnreachable
from flightstack.core.types import FlowSample, RangeSample

MAV_SENSOR_ROTATION_PITCH_270 = 25  # "downward facing" (MAVLink MAV_SENSOR_ORIENTATION)
# PX4-Flow's default MAVLink output rate BFLOW_RATE is 10 Hz (settings.c): the legacy message's
# integration interval when consecutive time_usec do not give one.
LEGACY_DEFAULT_INTERVAL_S = 0.1
_LEGACY_MAX_INTERVAL_S = 1.0
# PX4's PX4FLOW driver limits (PX4FLOW_MIN/MAX_DISTANCE), for ranges taken from flow messages.
RANGE_MIN_M = 0.3
RANGE_MAX_M = 5.0
# Two flow messages carrying the same sonar reading map to times this close.
_SAME_SONAR_READING_S = 0.005
_READ_CHUNK = 4096
_UDP_MAX_B = 65535
# Bounded drain per readiness callback so one chatty link cannot starve the event loop.
_MAX_READS_PER_WAKEUP = 64
# At most this many bytes are decoded per readiness callback (about 2 ms of the decoder's worst
# case, ~2 MB/s on crafted input; see flightstack/bench.py "decoders")...
_MAX_DECODE_PER_WAKEUP_B = 4096
# ...and at most this many per second: a PX4FLOW sends under 20 kB/s (OPTICAL_FLOW_RAD, legacy
# OPTICAL_FLOW and DISTANCE_SENSOR at 100-400 Hz), so 10x that leaves a margin and bounds the
# decoder's share of a core under a flood to ~10 % in the worst case.
DEFAULT_DECODE_BUDGET_B_S = 200_000.0
_BUDGET_BURST_S = 0.1
# Signing: a new stream's first timestamp may lag the newest one seen by one minute (units of
# 10 us, as pymavlink and the MAVLink signing guide); at most this many signed streams are tracked.
_SIGNING_NEW_STREAM_WINDOW = 60 * 100_000
_MAX_SIGNED_STREAMS = 64  # bucket depth: this much of the budget may come at once
# MAVLink framing (mavlink.io/en/guide/serialization.html): start byte, then header + payload + CRC
_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD
_MAGIC_RE = re.compile(b"[\xfd\xfe]")
_V1_OVERHEAD = 6 + 2
_V2_OVERHEAD = 10 + 2
_V2_SIGNATURE_LEN = 13
_V2_IFLAG_SIGNED = 0x01
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_ONBOARD_COMPUTER = 191
# message id -> (CRC_EXTRA, full payload size) for every message of the dialect: a header naming
# an unknown id, or a length above the message's size, is no frame (checked before any CRC)
_USED_IDS = frozenset(
    (
        mavlink2.MAVLINK_MSG_ID_OPTICAL_FLOW_RAD,
        mavlink2.MAVLINK_MSG_ID_OPTICAL_FLOW,
        mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR,
    )
)
# Messages we do not use are CRC-checked (to skip them whole and count them) only up to this
# payload length: what a PX4FLOW sends besides flow and range (HEARTBEAT, PARAM_VALUE, DEBUG_VECT,
# STATUSTEXT, ...) is shorter. A longer one is treated as a false start (its bytes count as
# bad_bytes), so a crafted stream of long-message headers costs at most a 64-byte CRC per candidate.
_MAX_OTHER_CHECKED_LEN = 64
_MSG_INFO: dict[int, tuple[int, int]] = {
    mid: (cls.crc_extra, min(cls.unpacker.size, 255 if mid in _USED_IDS else _MAX_OTHER_CHECKED_LEN))
    for mid, cls in mavlink2.mavlink_map.items()
}


def _rotate(x: float, y: float, yaw_rad: float) -> tuple[float, float]:
    if yaw_rad == 0.0:
        return x, y
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x - s * y, s * x + c * y


def flow_from_optical_flow_rad(msg: Any, t_s: float, *, rotation_yaw_rad: float = 0.0) -> FlowSample:
    """FlowSample from an OPTICAL_FLOW_RAD message (pymavlink message object).

    Parameters
    ----------
    msg : MAVLink_optical_flow_rad_message
        Decoded message.
    t_s : float
        Flight-clock time at the end of the integration interval (arrival minus latency), s.
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw (PX4 SENS_FLOW_ROT), applied to x/y flow and gyro.

    Returns
    -------
    FlowSample
        Values as sent (a NaN stays NaN for the estimator to reject and count);
        ``distance_m`` < 0 when unknown.
    """
    ix, iy = _rotate(float(msg.integrated_x), float(msg.integrated_y), rotation_yaw_rad)
    gx, gy = _rotate(float(msg.integrated_xgyro), float(msg.integrated_ygyro), rotation_yaw_rad)
    return FlowSample(
        timestamp_s=t_s,
        integration_time_s=int(msg.integration_time_us) * 1e-6,
        integrated_x_rad=ix,
        integrated_y_rad=iy,
        integrated_xgyro_rad=gx,
        integrated_ygyro_rad=gy,
        integrated_zgyro_rad=float(msg.integrated_zgyro),
        distance_m=float(msg.distance),
        quality=int(msg.quality),
    )


def flow_from_optical_flow(msg: Any, t_s: float, integration_time_s: float, *,
                           rotation_yaw_rad: float = 0.0) -> FlowSample | None:
    """FlowSample from a legacy OPTICAL_FLOW message; None when the distance is unknown.

    Parameters
    ----------
    msg : MAVLink_optical_flow_message
        Decoded message.
    t_s : float
        Flight-clock time at the end of the averaging interval, s.
    integration_time_s : float
        The interval the velocities were averaged over (time between messages), s.
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw.
    """
    d = float(msg.ground_distance)
    if not (d > 0.0 and math.isfinite(d)) or not integration_time_s > 0.0:
        return None
    vx, vy = _rotate(float(msg.flow_comp_m_x), float(msg.flow_comp_m_y), rotation_yaw_rad)
    dt = integration_time_s
    return FlowSample(t_s, dt, -vy / d * dt, vx / d * dt, 0.0, 0.0, 0.0, d, int(msg.quality))


def range_from_distance_sensor(msg: Any, t_s: float) -> RangeSample:
    """RangeSample from DISTANCE_SENSOR (cm -> m).

    Parameters
    ----------
    msg : MAVLink_distance_sensor_message
        Decoded message.
    t_s : float
        Flight-clock time the reading was taken (arrival minus latency), s.
    """
    return RangeSample(t_s, int(msg.current_distance) / 100.0, int(msg.min_distance) / 100.0,
                       int(msg.max_distance) / 100.0)


def range_from_optical_flow_rad(msg: Any, t_s: float) -> RangeSample:
    """RangeSample from the distance inside OPTICAL_FLOW_RAD, taken ``time_delta_distance_us`` earlier.

    Parameters
    ----------
    msg : MAVLink_optical_flow_rad_message
        Decoded message (``distance`` m, negative = unknown).
    t_s : float
        Flight-clock time of the flow message, s.
    """
    t_taken = t_s - int(msg.time_delta_distance_us) * 1e-6
    return RangeSample(t_taken, float(msg.distance), RANGE_MIN_M, RANGE_MAX_M)


class SensorClock:
    """Maps a sender's boot clock (``time_usec``, ``time_boot_ms``) onto the flight clock.

    The offset is the smallest ``arrival - sensor_time`` seen (the least-delayed message, as a
    timesync does), allowed to creep up by ``DRIFT`` s/s for crystal drift, and reset when the
    sender reboots (its clock goes back) or the offset jumps by more than ``RESET_S``. Samples in
    one burst (several messages in one read) thus keep their own spacing. A clock that does not
    advance (a sender writing 0) is not used: the arrival time is.
    """

    DRIFT = 1e-4
    RESET_S = 1.0

    def __init__(self) -> None:
        self.offset_s: float | None = None
        self._prev_sensor_s: float | None = None
        self._t_update_s = 0.0
        self._stuck = False

    def observe(self, sensor_s: float, t_arrival_s: float) -> None:
        """Learn from one message's sensor time and arrival time (call for all of a burst first).

        Parameters
        ----------
        sensor_s : float
            The message's own timestamp (sender's boot clock), s.
        t_arrival_s : float
            Flight-clock arrival time (minus the configured latency), s.
        """
        prev = self._prev_sensor_s
        if prev is not None and sensor_s == prev:
            self._stuck = True
            return
        self._stuck = False
        self._prev_sensor_s = sensor_s
        cand = t_arrival_s - sensor_s
        off = self.offset_s
        if off is None or (prev is not None and sensor_s < prev) or abs(cand - off) > self.RESET_S:
            off = cand
        else:
            crept = off + self.DRIFT * max(t_arrival_s - self._t_update_s, 0.0)
            off = cand if cand < crept else crept
        self.offset_s = off
        self._t_update_s = t_arrival_s

    def to_flight(self, sensor_s: float, t_arrival_s: float) -> float:
        """Flight-clock time of a sensor timestamp that arrived at ``t_arrival_s`` (never later).

        Parameters
        ----------
        sensor_s : float
            The message's own timestamp (sender's boot clock), s.
        t_arrival_s : float
            Flight-clock arrival time (minus the configured latency), s.
        """
        off = self.offset_s
        if off is None or self._stuck:
            return t_arrival_s
        t = sensor_s + off
        return t if t < t_arrival_s else t_arrival_s


class Px4FlowMavlinkDecoder:
    """Sans-I/O: bytes in (any split, any garbage), samples out, with counters.

    Parameters
    ----------
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw.
    sensor_id : int, optional
        Only flow messages with this ``sensor_id`` (None: any).
    """

    def __init__(
        self,
        *,
        rotation_yaw_rad: float = 0.0,
        sensor_id: int | None = None,
        system_id: int | None = None,
        component_id: int | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.rotation_yaw_rad = rotation_yaw_rad
        self.sensor_id = sensor_id
        self.system_id = system_id
        self.component_id = component_id
        self._mav = self._new_parser()
        # MAVLink 2 signing (mavlink.io/en/guide/message_signing.html): with a key, unsigned
        # frames and frames with a wrong signature or a replayed timestamp are refused and counted
        # as bad_signature. Checked here, not by pymavlink's decode: that one records a stream's
        # timestamp before it checks the signature, so one forged frame with a far-future
        # timestamp would lock the real sensor out.
        self._key = bytes(signing_key) if signing_key is not None else None
        self._stream_ts: dict[tuple[int, int, int], int] = {}
        self._max_ts = 0
        self._buf = bytearray()
        self._seen_rad = False
        self._seen_distance_sensor = False
        self._legacy_prev_us: int | None = None
        self._flow_clock = SensorClock()
        self._range_clock = SensorClock()
        self._last_flow_range: tuple[float, float] | None = None
        self._n = dict.fromkeys(
            (
                "bytes", "messages", "bad_data", "bad_bytes", "optical_flow_rad", "optical_flow",
                "optical_flow_ignored", "optical_flow_no_distance", "distance_sensor",
                "distance_sensor_not_down", "range_from_flow", "range_duplicates", "other_sensor_id",
                "other_messages", "nonfinite_values", "other_system", "bad_signature",
            ),
            0,
        )

    @staticmethod
    def _new_parser() -> Any:
        return mavlink2.MAVLink(None)  # used only for decode(): CRC check and unpacking

    def feed(self, data: bytes, t_s: float) -> list[FlowSample | RangeSample]:
        """Parse ``data`` (continuing any frame split across calls) into samples stamped ``t_s``.

        Parameters
        ----------
        data : bytes
            Raw link bytes (MAVLink 1 or 2 frames, any split, any garbage).
        t_s : float
            Flight-clock time to stamp the samples completed by these bytes (arrival minus latency), s.
        """
        n = self._n
        n["bytes"] += len(data)
        out: list[FlowSample | RangeSample] = []
        msgs = self._frames(data)
        # the least-delayed message of a burst is its last: learn the clock offsets first
        for msg in msgs:
            kind = msg.get_type()
            if kind == "OPTICAL_FLOW_RAD" or (kind == "OPTICAL_FLOW" and not self._seen_rad):
                self._flow_clock.observe(int(msg.time_usec) * 1e-6, t_s)
            elif kind == "DISTANCE_SENSOR":
                self._range_clock.observe(int(msg.time_boot_ms) * 1e-3, t_s)
        for msg in msgs:
            kind = msg.get_type()
            n["messages"] += 1
            if kind == "OPTICAL_FLOW_RAD":
                self._on_rad(msg, t_s, out)
            elif kind == "OPTICAL_FLOW":
                self._on_legacy(msg, t_s, out)
            elif kind == "DISTANCE_SENSOR":
                n["distance_sensor"] += 1
                if int(msg.orientation) != MAV_SENSOR_ROTATION_PITCH_270:
                    n["distance_sensor_not_down"] += 1
                    continue
                self._seen_distance_sensor = True
                t_r = self._range_clock.to_flight(int(msg.time_boot_ms) * 1e-3, t_s)
                out.append(range_from_distance_sensor(msg, t_r))
            else:
                n["other_messages"] += 1
        return out

    def _frames(self, data: bytes) -> list[Any]:
        """Framing with byte-wise resynchronisation and bounded work per byte.

        pymavlink's own robust parser drops a whole claimed frame length on a bad CRC, so a
        truncated frame swallows the good one behind it. Here a candidate that fails (bad CRC,
        a length running into the next frame, an ID we cannot check) costs only its start byte:
        the scan resumes right after it, and the next real frame is found.

        Cost on hostile input (issue 20 item 6): a start byte is found by a C search; a candidate
        whose header cannot be a frame (unknown message id, a length above that message's size,
        undefined incompatibility flags) is rejected from its header alone; the CRC runs in C
        (:mod:`drivers.crc`); only CRC-valid frames of the messages we use reach pymavlink's
        ``decode`` (signature check, unpacking). Frames from another system or component than the
        configured ones are dropped and counted after their CRC.
        """
        n = self._n
        buf = self._buf
        buf += data
        msgs: list[Any] = []
        i = 0
        end = len(buf)
        search = _MAGIC_RE.search
        sysid = self.system_id
        bad = bad_b = 0  # bad_data, bad_bytes: local while scanning (the hot path on garbage)
        compid = self.component_id
        while i < end:
            c = buf[i]
            if c != _MAGIC_V2 and c != _MAGIC_V1:
                m = search(buf, i + 1)
                j = m.start() if m is not None else end
                bad += 1
                bad_b += j - i
                i = j
                continue
            if c == _MAGIC_V1:
                if end - i < 6:
                    break
                mlen = buf[i + 1]
                msg_id = buf[i + 5]
                src_sys, src_comp = buf[i + 3], buf[i + 4]
                sig = 0
                hdr = 6
            else:
                if end - i < 10:
                    break
                mlen = buf[i + 1]
                iflags = buf[i + 2]
                if iflags & ~_V2_IFLAG_SIGNED:
                    bad += 1
                    bad_b += 1
                    i += 1
                    continue
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
                src_sys, src_comp = buf[i + 5], buf[i + 6]
                sig = _V2_SIGNATURE_LEN if iflags & _V2_IFLAG_SIGNED else 0
                hdr = 10
            info = _MSG_INFO.get(msg_id)
            if info is None or mlen > info[1] or mlen == 0:  # no message has an empty payload
                bad += 1
                bad_b += 1
                i += 1
                continue
            total = hdr + mlen + 2 + sig
            if end - i < total:
                break  # wait for the rest of this frame
            crc_at = i + hdr + mlen
            body = buf[i + 1 : crc_at]
            body.append(info[0])
            if crc16_reflected(body, MAVLINK_CRC_SEED) != (buf[crc_at] | (buf[crc_at + 1] << 8)):
                bad += 1
                bad_b += 1
                i += 1
                continue
            if (sysid is not None and src_sys != sysid) or (compid is not None and src_comp != compid):
                n["other_system"] += 1
                i += total
                continue
            if self._key is not None and not self._signature_ok(buf, i, total, sig, src_sys, src_comp):
                n["bad_signature"] += 1
                i += total  # a whole, CRC-valid frame: not a false start
                continue
            if msg_id not in _USED_IDS:
                n["messages"] += 1
                n["other_messages"] += 1
                i += total
                continue
            try:
                msg = self._mav.decode(bytearray(buf[i:i + total]))
            except (mavlink2.MAVError, struct.error, ValueError, IndexError, TypeError):
                msg = None
            if msg is None or msg.get_type().startswith("UNKNOWN"):
                bad += 1
                bad_b += 1
                i += 1
                continue
            msgs.append(msg)
            i += total
        if i:
            del buf[:i]
        n["bad_data"] += bad
        n["bad_bytes"] += bad_b
        return msgs

    def _signature_ok(
        self, buf: bytearray, i: int, total: int, sig: int, src_sys: int, src_comp: int
    ) -> bool:
        """MAVLink 2 signature of the frame at ``buf[i:i+total]``: the key's SHA-256 over the frame
        up to the signature's own 6 bytes, then a timestamp newer than the stream's last one."""
        if not sig:
            return False
        key = self._key
        assert key is not None
        frame_end = i + total
        if hashlib.sha256(key + bytes(buf[i:frame_end - 6])).digest()[:6] != buf[frame_end - 6:frame_end]:
            return False
        link_id = buf[frame_end - 13]
        ts = int.from_bytes(buf[frame_end - 12:frame_end - 6], "little")
        stream = (link_id, src_sys, src_comp)
        last = self._stream_ts.get(stream)
        if last is not None:
            if ts <= last:
                return False  # replayed
        elif ts + _SIGNING_NEW_STREAM_WINDOW < self._max_ts or len(self._stream_ts) >= _MAX_SIGNED_STREAMS:
            return False
        self._stream_ts[stream] = ts
        if ts > self._max_ts:
            self._max_ts = ts
        return True

    def _wanted(self, msg: Any) -> bool:
        if self.sensor_id is not None and int(msg.sensor_id) != self.sensor_id:
            self._n["other_sensor_id"] += 1
            return False
        return True

    def _on_rad(self, msg: Any, t_s: float, out: list[FlowSample | RangeSample]) -> None:
        n = self._n
        n["optical_flow_rad"] += 1
        if not self._wanted(msg):
            return
        self._seen_rad = True
        t_s = self._flow_clock.to_flight(int(msg.time_usec) * 1e-6, t_s)
        f = flow_from_optical_flow_rad(msg, t_s, rotation_yaw_rad=self.rotation_yaw_rad)
        if not all(math.isfinite(v) for v in (f.integrated_x_rad, f.integrated_y_rad, f.integrated_xgyro_rad,
                                              f.integrated_ygyro_rad, f.integrated_zgyro_rad)):
            n["nonfinite_values"] += 1  # passed on: the estimator rejects and counts it
        out.append(f)
        if not self._seen_distance_sensor:
            r = range_from_optical_flow_rad(msg, t_s)
            last = self._last_flow_range
            same = last is not None and abs(r.timestamp_s - last[0]) < _SAME_SONAR_READING_S
            if same and last is not None and r.distance_m == last[1]:
                n["range_duplicates"] += 1
                return
            self._last_flow_range = (r.timestamp_s, r.distance_m)
            n["range_from_flow"] += 1
            out.append(r)

    def _on_legacy(self, msg: Any, t_s: float, out: list[FlowSample | RangeSample]) -> None:
        n = self._n
        n["optical_flow"] += 1
        if not self._wanted(msg):
            return
        t_us = int(msg.time_usec)
        prev = self._legacy_prev_us
        self._legacy_prev_us = t_us
        if self._seen_rad:
            n["optical_flow_ignored"] += 1
            return
        dt = LEGACY_DEFAULT_INTERVAL_S
        if prev is not None and 0 < t_us - prev <= _LEGACY_MAX_INTERVAL_S * 1e6:
            dt = (t_us - prev) * 1e-6
        t_s = self._flow_clock.to_flight(t_us * 1e-6, t_s)
        f = flow_from_optical_flow(msg, t_s, dt, rotation_yaw_rad=self.rotation_yaw_rad)
        if f is None:
            n["optical_flow_no_distance"] += 1
            return
        out.append(f)

    def stats(self) -> dict[str, int]:
        """Counters: bytes, messages, bad_data, per-message counts and drops."""
        return dict(self._n)


class Px4FlowMavlinkSource:
    """PX4FLOW on a pymavlink link, read without blocking the event loop, published to ``Latest``.

    Parameters
    ----------
    url : str
        pymavlink connection string: ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, or a serial
        device path (``/dev/ttyACM0``; ``/dev/ttyUSB0,921600`` sets the baud rate).
    clock : callable
        Flight clock, seconds.
    latency_s : float
        Link and processing latency subtracted from the arrival time to stamp samples.
    baud : int
        Serial baud rate when the URL gives none (PX4FLOW USART default 115200).
    rotation_yaw_rad : float
        Sensor-to-body mounting yaw.
    heartbeat_period_s : float or None
        Send a HEARTBEAT this often (a ``udpout`` peer only learns our address from what we
        send); None: never.
    reconnect_delay_s : float
        After an I/O error (serial unplugged), wait this long and reopen.

    Notes
    -----
    The link's file descriptor is watched with ``loop.add_reader``: bytes are read only when
    the kernel has them (non-blocking socket / ``timeout=0`` serial), so nothing here blocks or
    polls.
    """

    def __init__(self, url: str, clock: Callable[[], float], latency_s: float = 0.0, *, baud: int = 115200,
                 rotation_yaw_rad: float = 0.0, heartbeat_period_s: float | None = 1.0,
                 reconnect_delay_s: float = 1.0, system_id: int | None = None,
                 component_id: int | None = None, signing_key: bytes | None = None,
                 decode_budget_b_s: float = DEFAULT_DECODE_BUDGET_B_S) -> None:
        if not (decode_budget_b_s > 0 and math.isfinite(decode_budget_b_s)):
            raise ValueError(f"decode_budget_b_s must be a positive number, got {decode_budget_b_s!r}")
        self.url = url
        self._clock = clock
        self.latency_s = latency_s
        self.baud = baud
        self.heartbeat_period_s = heartbeat_period_s
        self.reconnect_delay_s = reconnect_delay_s
        self.decoder = Px4FlowMavlinkDecoder(
            rotation_yaw_rad=rotation_yaw_rad, system_id=system_id, component_id=component_id,
            signing_key=signing_key,
        )
        self._signing_key = signing_key
        self.decode_budget_b_s = float(decode_budget_b_s)
        self._tokens_b = float(decode_budget_b_s) * _BUDGET_BURST_S
        self._tokens_t_s: float | None = None
        self._sock: Any = None  # UDP: read and answer the socket ourselves (see _on_readable)
        self._peer: Any = None
        self.flow: Latest[FlowSample] = Latest()
        self.range: Latest[RangeSample] = Latest()
        self._conn: Any = None
        self._fd: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._io_failed = False
        self._wake = asyncio.Event()  # set on close() and on an I/O failure
        self._n = dict.fromkeys(("reads", "io_errors", "reconnects", "heartbeats", "flow_published",
                                 "range_published", "dropped_reads", "dropped_bytes", "peer_changes"), 0)

    async def connect(self) -> None:
        """Open the link. Raises BackendUnreachable when it cannot be opened."""
        # imported here, not at module import: mavutil fixes its MAVLink version from MAVLINK20 in
        # the environment when first imported, which should not be a side effect of importing us
        from pymavlink import mavutil

        if self._conn is not None:
            self._drop_link()
        try:
            conn = mavutil.mavlink_connection(self.url, baud=self.baud, source_system=1,
                                              source_component=MAV_COMP_ID_ONBOARD_COMPUTER)
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            raise BackendUnreachable(f"PX4FLOW link {self.url!r}: {exc}") from exc
        fd = conn.fd if conn.fd is not None else conn.port.fileno()
        self._conn = conn
        self._fd = fd
        self._sock = conn.port if isinstance(conn, mavutil.mavudp) else None
        self._udp_server = bool(getattr(conn, "udp_server", False))
        self._peer = None if self._udp_server else getattr(conn, "destination_addr", None)
        if self._signing_key is not None:
            # our heartbeats are signed with the same key (link id 0)
            conn.mav.signing.secret_key = bytes(self._signing_key)
            conn.mav.signing.link_id = 0
            conn.mav.signing.sign_outgoing = True
            conn.mav.signing.timestamp = 0
        self._loop = asyncio.get_running_loop()
        self._io_failed = False
        self._loop.add_reader(fd, self._on_readable)
        self._send_heartbeat()

    async def run(self) -> None:
        """Serve the link until :meth:`close`: heartbeats, and reopening it after I/O errors."""
        if self._conn is None:
            await self.connect()
        while not self._closed:
            try:
                async with asyncio.timeout(self.heartbeat_period_s):
                    await self._wake.wait()
            except TimeoutError:
                pass  # heartbeat time
            self._wake.clear()
            if self._closed:
                break
            if self._io_failed:
                self._drop_link()
                await asyncio.sleep(self.reconnect_delay_s)
                if self._closed:
                    break
                with contextlib.suppress(BackendUnreachable):
                    await self.connect()
                    self._n["reconnects"] += 1
                if self._conn is None:
                    self._fail()  # still down: try again after the delay
                continue
            self._send_heartbeat()

    def close(self) -> None:
        """Stop :meth:`run` and close the link (idempotent)."""
        self._closed = True
        self._wake.set()
        self._drop_link()

    def stats(self) -> dict[str, int]:
        """Link counters (reads, io_errors, reconnects, published samples) plus the decoder's."""
        out = dict(self._n)
        out.update(self.decoder.stats())
        return out

    # ------------------------------------------------------------------ internals

    def _fail(self) -> None:
        self._io_failed = True
        self._wake.set()

    def _drop_link(self) -> None:
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(ValueError, OSError):
                self._loop.remove_reader(self._fd)
        self._fd = None
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()
        self._conn = None

    def _send_heartbeat(self) -> None:
        if self.heartbeat_period_s is None or self._conn is None:
            return
        try:
            if self._sock is not None:
                # UDP: only to the peer whose frames we accepted (pymavlink's udpin answers every
                # address that ever sent a datagram), or the udpout destination
                if self._peer is None:
                    return
                mav = self._conn.mav
                msg = mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self._sock.sendto(msg.pack(mav), self._peer)
            else:
                self._conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._n["heartbeats"] += 1
        except OSError:
            self._n["io_errors"] += 1

    def _take_tokens(self, n_b: int) -> bool:
        """Decode budget (token bucket on the flight clock): True if ``n_b`` bytes may be decoded."""
        now = self._clock()
        last = self._tokens_t_s
        self._tokens_t_s = now
        cap = self.decode_budget_b_s * _BUDGET_BURST_S
        if last is not None and now > last:
            self._tokens_b = min(cap, self._tokens_b + (now - last) * self.decode_budget_b_s)
        if self._tokens_b < n_b:
            return False
        self._tokens_b -= n_b
        return True

    def _on_readable(self) -> None:
        """Read what the kernel has, decode within the budget, drop (and count) the rest.

        Bounded per wake-up: at most ``_MAX_READS_PER_WAKEUP`` reads and ``_MAX_DECODE_PER_WAKEUP_B``
        decoded bytes, and over time at most ``decode_budget_b_s`` decoded bytes per second; what a
        flood sends beyond that is read and discarded unparsed (``dropped_reads`` /
        ``dropped_bytes``), so no input can hold the event loop for long (issue 19 item 5).
        """
        conn = self._conn
        if conn is None:
            return
        sock = self._sock
        decoded = 0
        for _ in range(_MAX_READS_PER_WAKEUP):
            addr = None
            try:
                if sock is not None:
                    try:
                        data, addr = sock.recvfrom(_UDP_MAX_B)
                    except (BlockingIOError, InterruptedError):
                        return
                    except ConnectionRefusedError:  # ICMP for an earlier udpout datagram
                        continue
                else:
                    data = conn.recv(_READ_CHUNK)
            except OSError:  # includes serial.SerialException (device gone, pty closed)
                self._n["io_errors"] += 1
                if self._fd is not None and self._loop is not None:
                    with contextlib.suppress(ValueError, OSError):
                        self._loop.remove_reader(self._fd)
                self._fail()
                return
            if not data:
                if sock is None:
                    return
                continue
            if isinstance(data, str):  # pymavlink's serial recv may return str
                data = data.encode("latin-1")
            if decoded >= _MAX_DECODE_PER_WAKEUP_B or not self._take_tokens(len(data)):
                self._n["dropped_reads"] += 1
                self._n["dropped_bytes"] += len(data)
                continue
            decoded += len(data)
            self._n["reads"] += 1
            t = self._clock() - self.latency_s
            n_before = self.decoder._n["messages"]
            for s in self.decoder.feed(data, t):
                if isinstance(s, FlowSample):
                    self.flow.publish(s)
                    self._n["flow_published"] += 1
                else:
                    self.range.publish(s)
                    self._n["range_published"] += 1
            if addr is not None and self._udp_server and self.decoder._n["messages"] > n_before:
                if addr != self._peer:
                    if self._peer is not None:
                        self._n["peer_changes"] += 1
                    self._peer = addr
