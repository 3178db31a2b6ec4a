"""CRC-16/MCRF4XX family at C speed, for decoders that must keep up with hostile input.

MAVLink's X.25 checksum (seed 0xFFFF) and the AscTec CRC16 (seed 0x00FF) are both the
bit-reflected CCITT CRC (polynomial 0x8408). ``binascii.crc_hqx`` computes the non-reflected
CCITT CRC (0x1021) in C; fed bit-reversed bytes and a bit-reversed seed, its bit-reversed result
is the reflected CRC. About 50x faster than a Python table loop, which is what bounds a decoder's
work per byte on a stream of false frame starts (issue 20 item 6). The tests hold the results equal
to ``pymavlink.generator.mavcrc.x25crc`` and ``drivers.asctec_ll.crc16``.
"""

from __future__ import annotations

from binascii import crc_hqx as _crc_hqx

_REV8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))

MAVLINK_CRC_SEED = 0xFFFF
ASCTEC_CRC_SEED = 0x00FF


def crc16_reflected(data: bytes | bytearray, seed: int) -> int:
    """Reflected CCITT CRC-16 (poly 0x8408) of ``data`` from ``seed``, no final XOR."""
    rseed = (_REV8[seed & 0xFF] << 8) | _REV8[(seed >> 8) & 0xFF]
    c = _crc_hqx(data.translate(_REV8), rseed)
    return (_REV8[c & 0xFF] << 8) | _REV8[c >> 8]


def crc16_mavlink(data: bytes | bytearray, crc_extra: int) -> int:
    """MAVLink frame checksum: X.25 over header-after-magic + payload, then the CRC_EXTRA byte."""
    return crc16_reflected(bytes(data) + bytes((crc_extra,)), MAVLINK_CRC_SEED)


def crc16_asctec(data: bytes | bytearray, seed: int = ASCTEC_CRC_SEED) -> int:
    """AscTec CRC16 (``drivers.asctec_ll.crc16``)."""
    return crc16_reflected(data, seed)
