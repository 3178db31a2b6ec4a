"""ETH HL interface codec: bytes in, values out, frames built from HL_interface.h layouts.

Framing per ETH ``comm.cpp``: host -> HLP ``'a' '*' '>'`` size id flag payload crc(id, flag,
payload); HLP -> host ``0xFF 0x09`` size type payload crc(type, payload); AscTec CRC seeded 0xFF.
The CRC here is the manual's byte update, written out independently of the codec.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import asctec_hl as hl

G = 9.80665
DEG = math.pi / 180.0


def crc_manual(data: bytes, crc: int = 0xFF) -> int:
    for b in data:
        d = (b ^ (crc & 0xFF)) & 0xFF
        d = (d ^ (d << 4)) & 0xFF
        crc = (((d << 8) | ((crc >> 8) & 0xFF)) ^ (d >> 4) ^ (d << 3)) & 0xFFFF
    return crc


def dev_frame(ptype: int, payload: bytes, *, crc: int | None = None) -> bytes:
    body = bytes([ptype]) + payload
    c = crc_manual(body) if crc is None else crc
    return b"\xff\x09" + bytes([len(payload)]) + body + struct.pack("<H", c)


def host_frame(pid: int, payload: bytes, flag: int = 0) -> bytes:
    body = bytes([pid, flag]) + payload
    return b"a*>" + bytes([len(payload)]) + body + struct.pack("<H", crc_manual(body))


def imu_payload(
    ts=123456789, acc=(100, -50, 1000), w=(100, 200, 300), roll=1000, pitch=500, yaw=9000, height=700, dh=-100
) -> bytes:
    # int64 timestamp; int16 acc_x/y/z [mg]; int16 ang_vel roll/pitch/yaw [0.015 deg/s];
    # int16 ang_roll, ang_pitch [deg*100]; uint16 ang_yaw [deg*100]; int32 height [mm]; int16 dheight
    return (
        struct.pack("<q", ts)
        + struct.pack("<3h", *acc)
        + struct.pack("<3h", *w)
        + struct.pack("<2h", roll, pitch)
        + struct.pack("<H", yaw)
        + struct.pack("<i", height)
        + struct.pack("<h", dh)
    )


def status_payload(mv=11900, fm=0x20 | 0x40 | 0x01, motors=2, flight_time=12) -> bytes:
    # int64 ts; int16 battery; uint16 state_est, pos_ctrl, flight_mode, flight_time, cpu_load;
    # int32 debug1, debug2; int8 motors; uint32 rx_packets, rx_packets_good; int8 have_ssdk; int64 offset
    return (
        struct.pack("<q", 55)
        + struct.pack("<h", mv)
        + struct.pack("<5H", 1, 0x10, fm, flight_time, 7)
        + struct.pack("<2i", 0, 0)
        + struct.pack("<b", motors)
        + struct.pack("<2I", 100, 99)
        + struct.pack("<b", 0)
        + struct.pack("<q", 0)
    )


def rc_payload(ch=(2048, 2048, 1000, 2048, 4095, 0, 0, 0)) -> bytes:
    return struct.pack("<q", 77) + struct.pack("<8H", *ch)


def test_struct_sizes():
    assert len(imu_payload()) == 32 == hl.IMU_FMT.size
    assert len(status_payload()) == 46 == hl.STATUS_FMT.size
    assert len(rc_payload()) == 24 == hl.RC_FMT.size


def test_imu_enu_wire_converted_to_frd_ned():
    p = hl.HlHostParser()
    (m,) = p.feed(dev_frame(0x01, imu_payload()))
    assert isinstance(m, hl.HlImu)
    assert m.timestamp_us == 123456789
    assert m.roll_rad == pytest.approx(10.0 * DEG)
    assert m.pitch_rad == pytest.approx(-5.0 * DEG)  # FLU pitch +5 deg (nose down) = FRD -5 deg
    assert m.yaw_rad == pytest.approx(-90.0 * DEG)  # 90 deg counter-clockwise = NED -90 deg
    assert m.rate_x_rad_s == pytest.approx(100 * 0.015 * DEG)
    assert m.rate_y_rad_s == pytest.approx(-200 * 0.015 * DEG)
    assert m.rate_z_rad_s == pytest.approx(-300 * 0.015 * DEG)
    assert m.acc_x_m_s2 == pytest.approx(0.1 * G)
    assert m.acc_y_m_s2 == pytest.approx(0.05 * G)
    assert m.acc_z_m_s2 == pytest.approx(-G)  # +1 g up in FLU = specific force -g in FRD
    assert m.height_m == pytest.approx(0.7)
    assert m.dheight_m_s == pytest.approx(-0.1)


def test_status_decoded():
    p = hl.HlHostParser()
    (m,) = p.feed(dev_frame(0x02, status_payload()))
    assert isinstance(m, hl.HlStatus)
    assert m.battery_voltage_v == pytest.approx(11.9)
    assert m.serial_enabled and m.serial_active and not m.emergency
    assert m.motors_running and m.motors == 2
    assert m.flight_time_s == 12 and m.rx_packets == 100 and m.rx_packets_good == 99


def test_status_emergency_motors_off():
    (m,) = hl.HlHostParser().feed(dev_frame(0x02, status_payload(fm=0x80 | 0x01, motors=-1)))
    assert m.emergency and not m.serial_enabled and not m.motors_running and m.motors == -1


def test_rc_decoded():
    (m,) = hl.HlHostParser().feed(dev_frame(0x04, rc_payload((3072, 1024, 4095, 2048, 4095, 0, 1, 2))))
    assert isinstance(m, hl.HlRc)
    assert m.channels == (3072, 1024, 4095, 2048, 4095, 0, 1, 2)
    assert m.serial_switch_on and m.present
    roll, pitch, yaw, thr = m.sticks_norm()
    assert (roll, pitch, yaw, thr) == pytest.approx(((1024 - 2048) / 2047, (3072 - 2048) / 2047, 0.0, 1.0))


def test_rc_switch_off_and_lost():
    (m,) = hl.HlHostParser().feed(dev_frame(0x04, rc_payload((2048, 2048, 0, 2048, 0, 0, 0, 0))))
    assert not m.serial_switch_on and m.present
    (m,) = hl.HlHostParser().feed(dev_frame(0x04, rc_payload((0,) * 8)))
    assert not m.present


def test_ack_decoded():
    p = hl.HlHostParser()
    (m,) = p.feed(dev_frame(0x11, bytes([0x0F])))
    assert m == hl.HlAck(0x0F)
    assert p.stats.acks == 1


def test_unknown_type_raw():
    (m,) = hl.HlHostParser().feed(dev_frame(0x13, struct.pack("<q3h", 1, 2, 3, 4)))
    assert isinstance(m, hl.HlRawPacket) and m.packet_type == 0x13


def test_crc_covers_type_byte():
    # a CRC over the payload only (the LL convention) must be rejected on the HL path
    payload = imu_payload()
    p = hl.HlHostParser()
    assert p.feed(dev_frame(0x01, payload, crc=crc_manual(payload))) == []
    assert p.stats.crc_errors == 1


def _stream() -> tuple[bytes, list[type]]:
    parts = [
        dev_frame(0x01, imu_payload()),
        dev_frame(0x04, rc_payload()),
        dev_frame(0x02, status_payload()),
        dev_frame(0x11, b"\x09"),
    ]
    return b"".join(parts), [hl.HlImu, hl.HlRc, hl.HlStatus, hl.HlAck]


@given(st.lists(st.integers(min_value=1, max_value=len(_stream()[0])), max_size=8))
def test_split_frames_anywhere(cuts):
    data, types = _stream()
    p = hl.HlHostParser()
    out, prev = [], 0
    for c in [*sorted(set(cuts)), len(data)]:
        out += p.feed(data[prev:c])
        prev = c
    assert [type(m) for m in out] == types


def test_garbage_wrong_length_and_bad_crc_counted():
    good = dev_frame(0x02, status_payload())
    short = dev_frame(0x01, imu_payload()[:30])  # CRC-valid, wrong size for IMU
    bad = bytearray(dev_frame(0x04, rc_payload()))
    bad[8] ^= 0xFF
    p = hl.HlHostParser()
    out = p.feed(b"\x00\x01\xff\xffzz" + short + bytes(bad) + good)
    assert [type(m) for m in out] == [hl.HlStatus]
    assert p.stats.bad_length == 1
    assert p.stats.crc_errors >= 1
    assert p.stats.garbage_bytes > 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_host_parser_never_raises(data):
    p = hl.HlHostParser()
    for i in range(0, len(data), 29):
        p.feed(data[i : i + 29])
    assert p.buffered_b <= len(data)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0, 1, 2]), st.binary(max_size=40)), min_size=1, max_size=6))
def test_fuzz_frames_survive_garbage(items):
    frames = [
        dev_frame(0x01, imu_payload()),
        dev_frame(0x04, rc_payload()),
        dev_frame(0x02, status_payload()),
    ]
    kinds = [hl.HlImu, hl.HlRc, hl.HlStatus]
    data = b"".join(g + frames[k] for k, g in items) + bytes(270)
    out = hl.HlHostParser().feed(data)
    assert [type(m) for m in out if not isinstance(m, hl.HlRawPacket | hl.HlAck)] == [
        kinds[k] for k, _ in items
    ]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_fuzz_device_parser_never_raises(data):
    hl.HlDeviceParser().feed(data)


# ----------------------------------------------------------------------------- host encoders
def test_control_ll_bytes():
    got = hl.encode_control_ll(-400, 300, -1700, 1200)
    assert got == host_frame(0x06, struct.pack("<4h", -400, 300, -1700, 1200))
    assert len(got) == 16


def test_control_ll_clamped():
    assert hl.encode_control_ll(9999, -9999, 3000, 5000) == host_frame(
        0x06, struct.pack("<4h", 2047, -2047, 2047, 4095)
    )


def test_motors_bytes_ack_flag():
    assert hl.encode_motors(True) == host_frame(0x09, b"\x01", flag=0x01)
    assert hl.encode_motors(False) == host_frame(0x09, b"\x00", flag=0x01)


def test_subscription_bytes():
    sub = hl.Subscription(imu_ms=5, rc_ms=10)
    assert hl.encode_subscription(sub) == host_frame(0x0F, struct.pack("<6H", 5, 10, 0, 0, 0, 0), flag=0x01)


def test_config_bytes():
    # uint16 mode_state_estimation, mode_position_control, position_control_axis_enable, battery_warning
    assert hl.encode_config(axis_enable=0x0F, battery_warning_mv=10200) == host_frame(
        0x12, struct.pack("<4H", 0x01, 0x10, 0x0F, 10200), flag=0x01
    )


def test_baudrate_probe_bytes():
    assert hl.encode_baudrate_probe() == host_frame(0x0A, bytes(8), flag=0x01)


def test_device_parser_decodes_host_packets():
    data = b"a" + host_frame(0x06, struct.pack("<4h", 1, 2, 3, 4)) + host_frame(0x09, b"\x01", flag=1)
    p = hl.HlDeviceParser()
    out = []
    for b in data:  # byte by byte, with the leading autobaud 'a'
        out += p.feed(bytes([b]))
    assert [(o.packet_id, o.wants_ack) for o in out] == [(0x06, False), (0x09, True)]
    assert hl.decode_control_ll(out[0].payload) == (1, 2, 3, 4)


def test_device_parser_rejects_wrong_size_command():
    p = hl.HlDeviceParser()
    assert p.feed(host_frame(0x06, struct.pack("<3h", 1, 2, 3))) == []
    assert p.stats.bad_length == 1


def test_device_encoders_roundtrip():
    imu = hl.pack_imu(
        timestamp_us=5,
        roll_rad=0.1,
        pitch_rad=-0.2,
        yaw_rad=2.5,
        rate_x_rad_s=0.3,
        rate_y_rad_s=-0.4,
        rate_z_rad_s=0.5,
        acc_x_m_s2=1.0,
        acc_y_m_s2=-2.0,
        acc_z_m_s2=-9.0,
        height_m=0.5,
        dheight_m_s=0.2,
    )
    data = hl.encode_device_packet(0x01, imu) + hl.encode_device_packet(0x11, hl.pack_ack(0x0F))
    m, a = hl.HlHostParser().feed(data)
    assert (m.roll_rad, m.pitch_rad, m.yaw_rad) == pytest.approx((0.1, -0.2, 2.5), abs=2e-4)
    assert (m.rate_x_rad_s, m.rate_y_rad_s, m.rate_z_rad_s) == pytest.approx((0.3, -0.4, 0.5), abs=3e-4)
    assert (m.acc_x_m_s2, m.acc_y_m_s2, m.acc_z_m_s2) == pytest.approx((1.0, -2.0, -9.0), abs=1e-2)
    assert a == hl.HlAck(0x0F)


# ----------------------------------------------------------------------------- firmware logic
def test_cmd_validity_counter_like_eth_firmware():
    v = hl.CmdValidity()
    t = 0.0
    v.tick(t)
    engaged_at = None
    # commands at 100 Hz
    for i in range(1, 60):
        t = i * 0.01
        v.on_command()
        if v.tick(t) and engaged_at is None:
            engaged_at = t
    assert engaged_at is not None and 0.25 <= engaged_at <= 0.35  # 3 windows of 100 ms
    # commands stop: falls back after 3 empty windows
    stop_t = t
    while v.tick(t):
        t += 0.01
    assert 0.2 <= t - stop_t <= 0.4


# ----------------------------------------------------------------------------- budget
def test_hl_schedule_921600():
    s = hl.plan_hl_schedule(921600)
    assert s.subscription.imu_ms == 5 and s.subscription.rc_ms == 10
    assert s.command_hz == 200.0
    assert s.downlink_utilisation < 0.15 and s.uplink_utilisation < 0.05


def test_hl_schedule_57600_scaled_to_fit():
    s = hl.plan_hl_schedule(57600)
    assert s.downlink_b_s <= 0.85 * 5760
    assert s.imu_hz >= 80.0 and s.rc_hz >= 40.0
    assert s.command_hz >= 100.0
