"""Cheap screening of MAVLink 2 datagrams before pymavlink sees them (pure, no I/O).

Why: pymavlink's robust parser works byte by byte in Python. Measured on the 2-core CI machine
under load, a 8-280 byte datagram of random bytes cost it about 440 us, a truncated frame about
100 us, a well-formed frame about 100-250 us. A flood of 18,500 datagrams in 3 s on the PX4
backend's vehicle port (issue 19) then needs more than one core in the router thread alone: it
holds the interpreter lock, the event loop and the attitude thread starve (position loop stalled
1.5 s), and the vehicle's own frames queue behind the flood in the socket buffer (IMU stale
0.2 s). Both were the cause of the flood runs that ended in a stall failsafe instead of a clean
flight.

A UDP datagram from a MAVLink endpoint holds whole frames, back to back (the MAVLink UDP
transport; PX4 packs several frames into one datagram). :func:`screen_datagram` walks them from
the headers alone and rejects, at C speed, anything that is not such a sequence: a first byte
that is no start byte, unknown incompatibility flags, an unknown message id, a length above the
message's size or one that does not end exactly at the datagram's end, a bad checksum
(:mod:`drivers.crc`). Frames from another system than the autopilot's (the HEARTBEAT excepted:
the link needs it to find the autopilot) are counted apart and never decoded. Only what passes
goes to pymavlink's ``decode`` (signature check, unpacking).

Frame layout (https://mavlink.io/en/guide/serialization.html): v2 ``FD len iflags cflags seq
sys comp msgid[3] payload crc[2] [signature 13]``; v1 ``FE len seq sys comp msgid payload crc[2]``.
"""

from __future__ import annotations

import math
import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from drivers.crc import MAVLINK_CRC_SEED, crc16_reflected
from drivers.plausibility import accel_problem, attitude_problem, position_velocity_problem, rates_problem

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
V2_HEADER = 10
V1_HEADER = 6
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MSG_ID_HEARTBEAT = 0
#: message id -> (CRC_EXTRA, full payload size) for the common dialect
MSG_INFO: dict[int, tuple[int, int]] = {
    mid: (cls.crc_extra, cls.unpacker.size) for mid, cls in mavlink2.mavlink_map.items()
}

#: verdicts of :func:`screen_datagram` besides "ok"
GARBAGE = "garbage"
OTHER_SYSTEM = "other_system"


def screen_datagram(data: bytes, target_system: int | None) -> tuple[str, list[tuple[int, int]]]:
    """Split a datagram into frames or reject it.

    Returns ``("ok", [(start, end), ...])`` with the spans of the frames to decode,
    ``(GARBAGE, [])`` when the datagram is not a sequence of whole, CRC-valid frames, or
    ``(OTHER_SYSTEM, [])`` when every frame came from another system than ``target_system``
    (None: not known yet, every system passes). Frames of another system inside an otherwise
    good datagram are left out of the spans.
    """
    end = len(data)
    i = 0
    spans: list[tuple[int, int]] = []
    other = 0
    while i < end:
        c = data[i]
        if c == MAGIC_V2:
            if end - i < V2_HEADER + 2:
                return GARBAGE, []
            mlen = data[i + 1]
            iflags = data[i + 2]
            if iflags & ~IFLAG_SIGNED:
                return GARBAGE, []
            sysid = data[i + 5]
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            hdr = V2_HEADER
            sig = SIGNATURE_LEN if iflags & IFLAG_SIGNED else 0
        elif c == MAGIC_V1:
            if end - i < V1_HEADER + 2:
                return GARBAGE, []
            mlen = data[i + 1]
            sysid = data[i + 3]
            msg_id = data[i + 5]
            hdr = V1_HEADER
            sig = 0
        else:
            return GARBAGE, []
        info = MSG_INFO.get(msg_id)
        if info is None or mlen > info[1]:
            return GARBAGE, []
        crc_at = i + hdr + mlen
        total = hdr + mlen + 2 + sig
        if i + total > end:
            return GARBAGE, []
        if target_system is not None and sysid != target_system and msg_id != MSG_ID_HEARTBEAT:
            other += 1  # not decoded, not checked further: nobody here acts on it
            i += total
            continue
        body = bytearray(data[i + 1 : crc_at])
        body.append(info[0])
        if crc16_reflected(body, MAVLINK_CRC_SEED) != (data[crc_at] | (data[crc_at + 1] << 8)):
            return GARBAGE, []
        spans.append((i, i + total))
        i += total
    if not spans:
        return (OTHER_SYSTEM if other else GARBAGE), []
    return "ok", spans


_ATTITUDE = struct.Struct("<I6f")  # time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed
_LOCAL_POSITION_NED = struct.Struct("<I6f")  # time_boot_ms, x, y, z, vx, vy, vz
_HIGHRES_IMU_ACC = struct.Struct("<Q3f")  # time_usec, xacc, yacc, zacc
_HIGHRES_IMU_FIELDS_AT = 60  # fields_updated (uint16) after 13 floats
NAMES = {
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU: "HIGHRES_IMU",
}


def frame_value_problem(data: bytes, start: int) -> tuple[int, str, str] | None:
    """(message id, what, detail) when the frame at ``data[start:]`` (a span from
    :func:`screen_datagram`) is a high-rate telemetry message whose values fail
    :mod:`drivers.plausibility`, else None. Unpacked with :mod:`struct` (C speed), so a flood of
    well-formed frames with absurd values costs no pymavlink decode; the time-stamp checks, which
    need the stream's state, stay with the decoder."""
    if data[start] == MAGIC_V2:
        mlen, hdr = data[start + 1], V2_HEADER
        msg_id = data[start + 7] | (data[start + 8] << 8) | (data[start + 9] << 16)
    else:
        mlen, hdr, msg_id = data[start + 1], V1_HEADER, data[start + 5]
    if msg_id not in NAMES:
        return None
    payload = bytes(data[start + hdr : start + hdr + mlen]).ljust(MSG_INFO[msg_id][1], b"\0")
    why: str | None
    if msg_id == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
        _, r, p, y, wx, wy, wz = _ATTITUDE.unpack_from(payload)
        if not all(math.isfinite(v) for v in (r, p, y, wx, wy, wz)):
            return msg_id, "not_finite", "ATTITUDE"
        why = attitude_problem(r, p, y)
        if why is not None:
            return msg_id, "attitude", f"ATTITUDE {why}"
        why = rates_problem(wx, wy, wz)
        return (msg_id, "rates", f"ATTITUDE {why}") if why is not None else None
    if msg_id == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        vals = _LOCAL_POSITION_NED.unpack_from(payload)[1:]
        if not all(math.isfinite(v) for v in vals):
            return msg_id, "not_finite", "LOCAL_POSITION_NED"
        bad = position_velocity_problem(*vals)
        return (msg_id, bad[0], f"LOCAL_POSITION_NED {bad[1]}") if bad is not None else None
    fields = payload[_HIGHRES_IMU_FIELDS_AT] | (payload[_HIGHRES_IMU_FIELDS_AT + 1] << 8)
    if not fields & 0x7:
        return None
    _, ax, ay, az = _HIGHRES_IMU_ACC.unpack_from(payload)
    why = accel_problem(ax, ay, az)
    return (msg_id, "accel", f"HIGHRES_IMU {why}") if why is not None else None
