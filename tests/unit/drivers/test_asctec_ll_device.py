"""AscTec LL device-side parser (the emulator's half): a damaged command never hides the next.

Frames are built here from the documented layouts with struct.pack (WAYPOINT: the AscTec SDK's
28-byte struct and its checksum formula), not with the codec's own helpers.
"""

from __future__ import annotations

import random
import struct

from drivers import asctec_ll as ll
from sim_backend.asctec_vehicle import AsctecVehicle

WP_FMT = "<BBHBBHHhiiii"  # wp_number, dummy_1, dummy_2, properties, max_speed, time, pos_acc, chksum, X, Y, yaw, height


def waypoint_cmd(
    *, wp=1, d1=0, d2=0, props=0x13, speed=100, time=200, acc=2500, x=1000, y=-2000, yaw=90000, height=5000
) -> bytes:
    chk = (0xAAAA + yaw + height + time + x + y + speed + acc + props + wp) & 0xFFFF
    chk = chk - 0x10000 if chk >= 0x8000 else chk
    return b">*>ws" + struct.pack(WP_FMT, wp, d1, d2, props, speed, time, acc, chk, x, y, yaw, height)


def poll(mask: int) -> bytes:
    return b">*>p" + struct.pack("<H", mask)


def ctrl(p: int, r: int, y: int, t: int, c: int) -> bytes:
    chk = (p + r + y + t + c + 0xAAAA) & 0xFFFF
    chk = chk - 0x10000 if chk >= 0x8000 else chk
    return b">*>di" + struct.pack("<6h", p, r, y, t, c, chk)


FILLER = [b for b in range(256) if b != 0x3E and not 0x61 <= b <= 0x7A]  # no ">", no a-z


def feed_bytewise(data: bytes) -> tuple[list[ll.LlDeviceMessage], ll.LlDeviceParser]:
    p = ll.LlDeviceParser()
    out: list[ll.LlDeviceMessage] = []
    for b in data:
        out += p.feed(bytes([b]))
    return out, p


def test_poll_after_a_bare_ws_is_found():
    # the reproduction: ">*>ws" with no waypoint behind it, then a valid poll
    p = ll.LlDeviceParser()
    out = p.feed(b">*>ws" + ll.encode_poll(0x15) + bytes(40))
    assert out == [ll.PollRequest(0x15)]
    assert p.stats.bad_checksum == 1
    assert p.stats.by_type == {"poll": 1}


def test_valid_waypoint_is_one_command_then_the_next_is_read():
    assert len(waypoint_cmd()) == 5 + ll.WAYPOINT_LEN_B
    out, p = feed_bytewise(waypoint_cmd() + poll(0x0105) + ctrl(-400, 300, -1700, 1200, 0x0F))
    assert out == [
        ll.OtherCommand("ws"),
        ll.PollRequest(0x0105),
        ll.CtrlInputCommand(ll.CtrlInput(pitch=-400, roll=300, yaw=-1700, thrust=1200, ctrl=0x0F)),
    ]
    assert p.stats.bad_checksum == 0


def test_waypoint_whose_payload_looks_like_a_poll_is_not_split():
    # given: wp_number '>', dummy_1 '*', dummy_2 '>p': the payload starts with ">*>p"
    ws = waypoint_cmd(wp=0x3E, d1=0x2A, d2=0x703E, props=0x05)
    assert ws[5:9] == b">*>p"
    out, _ = feed_bytewise(ws + poll(4))
    assert out == [ll.OtherCommand("ws"), ll.PollRequest(4)]


def test_waypoint_checksum_over_the_hl_sdk_wp_activated_word():
    # the HL SDK's first field is one uint32 wp_activated: its low 16 bits enter the sum
    d1 = 0x12
    chk = (0xAAAA + 90000 + 5000 + 200 + 1000 - 2000 + 100 + 2500 + 0x13 + 1 + (d1 << 8)) & 0xFFFF
    chk = chk - 0x10000 if chk >= 0x8000 else chk
    body = struct.pack(WP_FMT, 1, d1, 0, 0x13, 100, 200, 2500, chk, 1000, -2000, 90000, 5000)
    assert ll.LlDeviceParser().feed(b">*>ws" + body) == [ll.OtherCommand("ws")]


def test_damaged_waypoint_is_dropped_and_counted():
    bad = bytearray(waypoint_cmd())
    bad[-4] ^= 0x40  # height's low byte changed, checksum not (the sum keeps 16 bits)
    p = ll.LlDeviceParser()
    assert p.feed(bytes(bad) + poll(2)) == [ll.PollRequest(2)]
    assert p.stats.bad_checksum == 1
    assert "ws" not in p.stats.by_type


def test_truncated_commands_never_hide_the_following_ones():
    # given: before every valid command, a cut-off ws or di and a few bytes that cannot start
    # a command themselves (no '>', and no letter to complete a ">*>"), in many
    # random arrangements (seeded: the checksums of the windows are deterministic)
    rng = random.Random(20)
    for case in range(400):
        want: list[ll.LlDeviceMessage] = []
        data = b""
        for _ in range(rng.randint(1, 6)):
            head = rng.choice([b">*>ws", b">*>di", b">*>w", b">*>", b""])
            filler = bytes(rng.choice(FILLER) for _ in range(rng.randint(0, 20)))
            kind = rng.randrange(3)
            if kind == 0:
                m = rng.randrange(0x10000)
                cmd, msg = poll(m), ll.PollRequest(m)
            elif kind == 1:
                v = [rng.randint(-2047, 2047) for _ in range(3)]
                t, c = rng.randint(0, 4095), rng.randint(0, 15)
                cmd = ctrl(*v, t, c)
                msg = ll.CtrlInputCommand(ll.CtrlInput(pitch=v[0], roll=v[1], yaw=v[2], thrust=t, ctrl=c))
            else:
                cmd, msg = waypoint_cmd(x=rng.randint(-(10**6), 10**6)), ll.OtherCommand("ws")
            data += head + filler + cmd
            want.append(msg)
        got, _ = feed_bytewise(data + bytes(40))  # trailing idle bytes complete any window
        assert got == want, case


# ----------------------------------------------------------------------------- RC centre (2048)
def test_rc_centre_is_2048_in_codec_and_emulator():
    # the codec: 2048 is centre, and the full 0..4095 range reaches -1 and +1 on both sides
    def sticks(ch: int) -> tuple[float, float, float, float]:
        return ll.decode_rc_data(
            struct.pack("<8H8HBx", *([0] * 8), ch, ch, 0, ch, 0, 0, 0, 0, 1)
        ).sticks_norm()

    assert ll.RC_CENTER == 2048
    assert sticks(2048)[:3] == (0.0, 0.0, 0.0)
    assert sticks(4095)[:3] == (1.0, 1.0, 1.0) and sticks(1)[:3] == (-1.0, -1.0, -1.0)
    # the emulator: sticks at rest are sent as 2048 and decode to exactly 0
    v = AsctecVehicle(None, None, mode="ll", baud=57600, seed=1)
    v.open()
    try:
        v._step(0.01)
        v._on_bytes(ll.encode_poll(ll.POLL_RC_DATA), 0.01)
        (rc,) = ll.LlHostParser().feed(bytes(v._port.tx))
    finally:
        v.close()
    assert (rc.channels_out[0], rc.channels_out[1], rc.channels_out[3]) == (2048, 2048, 2048)
    assert rc.sticks_norm()[:3] == (0.0, 0.0, 0.0)
