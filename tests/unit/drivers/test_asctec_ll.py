"""AscTec LL scientific-interface codec: bytes in, values out.

Every frame here is built independently from the documented layouts (docs/protocols.md#asctec-ll) with
struct.pack and the CRC written out from the AutoPilot manual's byte update, not with the codec's
own encoders or table.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import asctec_ll as ll
from flightstack.core.errors import ConfigError

G = 9.80665
DEG = math.pi / 180.0


# ----------------------------------------------------------------------------- independent helpers
def crc_manual(data: bytes, crc: int = 0xFF) -> int:
    """The AutoPilot manual's crc_update, byte by byte (8-bit data, 16-bit crc)."""
    for b in data:
        d = (b ^ (crc & 0xFF)) & 0xFF
        d = (d ^ (d << 4)) & 0xFF
        crc = (((d << 8) | ((crc >> 8) & 0xFF)) ^ (d >> 4) ^ (d << 3)) & 0xFFFF
    return crc


def frame(
    pd: int, payload: bytes, *, crc: int | None = None, length: int | None = None, stop: bytes = b"<#<"
) -> bytes:
    n = len(payload) if length is None else length
    c = crc_manual(payload) if crc is None else crc
    return b">*>" + struct.pack("<H", n) + bytes([pd]) + payload + struct.pack("<H", c) + stop


def ll_status_payload(
    v1_mv=11800,
    v2_mv=11700,
    status=0,
    cpu=1000,
    compass=1,
    chk=0,
    flying=1,
    motors=1,
    fm=0x20 | 0x40 | 0x01,
    up=42,
) -> bytes:
    # short battery_voltage_1, battery_voltage_2, status, cpu_load; char compass_enabled,
    # chksum_error, flying, motors_on; short flightMode, up_time
    return struct.pack("<4h4b2h", v1_mv, v2_mv, status, cpu, compass, chk, flying, motors, fm, up)


def imu_calc_payload(
    nick=10000,
    roll=-5000,
    yaw=350000,
    w_nick=1000,
    w_roll=-2000,
    w_yaw=500,
    acc_calib=(1000, -500, -10000),
    height=700,
    dheight=-120,
) -> bytes:
    ints_a = (nick, roll, yaw, w_nick, w_roll, w_yaw)
    shorts = (*acc_calib, 0, 0, -10000)  # acc_*_calib, then acc_x/y/z
    rest = (
        0,
        0,  # acc_angle_nick, acc_angle_roll
        10000,  # acc_absolute_value
        1,
        2,
        3,  # Hx, Hy, Hz
        90000,  # mag_heading
        0,
        0,
        0,  # speed_x/y/z
        height,
        dheight,
        0,
        0,  # height, dheight, dheight_reference, height_reference
    )
    return (
        b"".join(struct.pack("<i", v) for v in ints_a)
        + b"".join(struct.pack("<h", v) for v in shorts)
        + b"".join(struct.pack("<i", v) for v in rest)
    )


def rc_payload(ch_out=(2048, 2048, 0, 2048, 4095, 0, 0, 0), lock=1) -> bytes:
    ch_in = tuple(1000 + c // 4 for c in ch_out)
    return struct.pack("<8H", *ch_in) + struct.pack("<8H", *ch_out) + bytes([lock, 0])


# ----------------------------------------------------------------------------- CRC
def test_crc_check_value():
    assert crc_manual(b"123456789") == 0x9DB8
    assert ll.crc16(b"123456789") == 0x9DB8


@given(st.binary(max_size=300))
def test_crc_matches_manual_formula(data):
    assert ll.crc16(data) == crc_manual(data)


def test_crc_is_chainable():
    assert ll.crc16(b"6789", ll.crc16(b"12345")) == 0x9DB8


# ----------------------------------------------------------------------------- struct sizes
def test_struct_sizes_match_documented_layouts():
    assert len(ll_status_payload()) == 16 == ll.LL_STATUS_FMT.size
    assert len(imu_calc_payload()) == 92 == ll.IMU_CALCDATA_FMT.size
    assert len(rc_payload()) == 34 == ll.RC_DATA_FMT.size
    assert ll.CTRL_OUT_FMT.size == 16
    assert ll.CTRL_INPUT_FMT.size == 12


# ----------------------------------------------------------------------------- decoding
def test_ll_status_decoded_into_si():
    # given an LL_STATUS frame: 11.8 V, flying, motors on, serial enabled + active, attitude mode
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x02, ll_status_payload()))
    assert isinstance(m, ll.LlStatus)
    assert m.battery_voltage_1_v == pytest.approx(11.8)
    assert m.battery_voltage_2_v == pytest.approx(11.7)
    assert m.cpu_load_hz == 1000
    assert m.flying and m.motors_on and m.compass_enabled and not m.chksum_error
    assert m.serial_enabled and m.serial_active and not m.emergency
    assert m.up_time_s == 42
    assert p.stats.frames == 1 and p.stats.dropped_frames == 0


def test_ll_status_emergency_and_serial_off_bits():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x02, ll_status_payload(fm=0x80 | 0x01, flying=0, motors=0)))
    assert m.emergency and not m.serial_enabled and not m.serial_active
    assert not m.flying and not m.motors_on


def test_imu_calcdata_decoded_into_si_frd_ned():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x03, imu_calc_payload()))
    assert isinstance(m, ll.ImuCalcData)
    assert m.pitch_rad == pytest.approx(10.0 * DEG)  # angle_nick 10000 = 10 deg
    assert m.roll_rad == pytest.approx(-5.0 * DEG)
    assert m.yaw_rad == pytest.approx(-10.0 * DEG)  # 350 deg clockwise = -10 deg, wrapped
    assert m.rate_y_rad_s == pytest.approx(1000 * 0.0154 * DEG)
    assert m.rate_x_rad_s == pytest.approx(-2000 * 0.0154 * DEG)
    assert m.rate_z_rad_s == pytest.approx(500 * 0.0154 * DEG)
    assert m.acc_x_m_s2 == pytest.approx(0.1 * G)
    assert m.acc_y_m_s2 == pytest.approx(-0.05 * G)
    assert m.acc_z_m_s2 == pytest.approx(-G)  # specific force at rest, FRD
    assert m.height_m == pytest.approx(0.7)
    assert m.dheight_m_s == pytest.approx(-0.12)
    assert m.mag_heading_rad == pytest.approx(90.0 * DEG)


def test_rc_data_decoded():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x15, rc_payload((3072, 1024, 4095, 2048, 4095, 0, 7, 8))))
    assert isinstance(m, ll.RcData)
    assert m.channels_out == (3072, 1024, 4095, 2048, 4095, 0, 7, 8)
    assert m.channels_in[0] == 1000 + 3072 // 4
    assert m.lock and m.serial_switch_on
    roll, pitch, yaw, thr = m.sticks_norm()
    assert roll == pytest.approx((1024 - 2048) / 2047)
    assert pitch == pytest.approx((3072 - 2048) / 2047)
    assert yaw == pytest.approx(0.0)
    assert thr == pytest.approx(1.0)


def test_rc_data_serial_switch_off_and_no_lock():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x15, rc_payload((2048, 2048, 0, 2048, 0, 0, 0, 0), lock=0)))
    assert not m.serial_switch_on and not m.lock


def test_ctrl_out_decoded():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x11, struct.pack("<4i", 150, 100, 0, 80)))
    assert isinstance(m, ll.CtrlOut)
    assert m.nick_norm == pytest.approx(0.5)
    assert m.roll_norm == pytest.approx(0.0)
    assert m.yaw_norm == pytest.approx(-1.0)
    assert m.thrust_norm == pytest.approx(0.4)


def test_ack_decoded():
    p = ll.LlHostParser()
    (m,) = p.feed(b">a\x17a<")
    assert m == ll.Ack(descriptor=0x17)
    assert p.stats.acks == 1


def test_unknown_descriptor_returned_raw_and_counted():
    p = ll.LlHostParser()
    (m,) = p.feed(frame(0x01, bytes(28)))  # IMU_RAWDATA: not decoded into SI
    assert isinstance(m, ll.RawFrame) and m.descriptor == 0x01 and len(m.payload) == 28
    assert p.stats.unknown == 1


# ----------------------------------------------------------------------------- robustness
def _mixed_stream() -> tuple[bytes, list[type]]:
    parts = [
        frame(0x02, ll_status_payload()),
        b">a\x17a<",
        frame(0x03, imu_calc_payload()),
        frame(0x15, rc_payload()),
        frame(0x11, struct.pack("<4i", 100, 100, 100, 0)),
    ]
    return b"".join(parts), [ll.LlStatus, ll.Ack, ll.ImuCalcData, ll.RcData, ll.CtrlOut]


def test_split_frames_byte_by_byte():
    data, types = _mixed_stream()
    p = ll.LlHostParser()
    out = []
    for i in range(len(data)):
        out += p.feed(data[i : i + 1])
    assert [type(m) for m in out] == types
    assert p.stats.dropped_frames == 0 and p.stats.garbage_bytes == 0


@given(st.lists(st.integers(min_value=1, max_value=len(_mixed_stream()[0])), max_size=8))
def test_split_frames_at_any_points(cuts):
    data, types = _mixed_stream()
    points = sorted(set(cuts))
    p = ll.LlHostParser()
    out = []
    prev = 0
    for c in [*points, len(data)]:
        out += p.feed(data[prev:c])
        prev = c
    assert [type(m) for m in out] == types


def test_garbage_between_frames_skipped_and_counted():
    a = frame(0x02, ll_status_payload())
    b = frame(0x03, imu_calc_payload())
    garbage = b"\x00\x13noise>>x>*" + b"\xff" * 7
    p = ll.LlHostParser()
    out = p.feed(garbage + a + garbage + b + b"tail")
    assert [type(m) for m in out] == [ll.LlStatus, ll.ImuCalcData]
    assert p.stats.garbage_bytes >= 2 * len(garbage)


def test_wrong_length_dropped_and_counted():
    # a CRC-valid frame whose length is not LL_STATUS's 16 bytes
    p = ll.LlHostParser()
    out = p.feed(frame(0x02, ll_status_payload()[:15]) + frame(0x02, ll_status_payload()))
    assert [type(m) for m in out] == [ll.LlStatus]
    assert p.stats.bad_length == 1


def test_absurd_length_dropped_without_waiting_forever():
    p = ll.LlHostParser()
    bogus = b">*>" + struct.pack("<H", 60000) + b"\x03"
    out = p.feed(bogus + frame(0x02, ll_status_payload()))
    assert [type(m) for m in out] == [ll.LlStatus]
    assert p.stats.bad_length == 1


def test_bad_crc_dropped_and_counted_next_frame_survives():
    good = frame(0x02, ll_status_payload())
    bad = bytearray(frame(0x03, imu_calc_payload()))
    bad[10] ^= 0x40
    p = ll.LlHostParser()
    out = p.feed(bytes(bad) + good)
    assert [type(m) for m in out] == [ll.LlStatus]
    assert p.stats.crc_errors == 1


def test_bad_stop_string_dropped():
    p = ll.LlHostParser()
    out = p.feed(frame(0x02, ll_status_payload(), stop=b"<#>") + frame(0x02, ll_status_payload()))
    assert [type(m) for m in out] == [ll.LlStatus]
    assert p.stats.bad_stop == 1


def test_ccny_short_crc_bug_not_reproduced():
    # CCNY validated LL_STATUS over 2 bytes only; a CRC over the first 2 payload bytes must fail here
    payload = ll_status_payload()
    p = ll.LlHostParser()
    assert p.feed(frame(0x02, payload, crc=crc_manual(payload[:2]))) == []
    assert p.stats.crc_errors == 1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_arbitrary_bytes_never_raise(data):
    p = ll.LlHostParser()
    for i in range(0, len(data), 37):
        p.feed(data[i : i + 37])
    s = p.stats
    assert min(s.frames, s.crc_errors, s.bad_length, s.bad_stop, s.garbage_bytes) >= 0
    assert p.buffered_b <= len(data)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0, 1, 2, 3]), st.binary(max_size=40)), min_size=1, max_size=6))
def test_fuzz_frames_survive_arbitrary_garbage(items):
    # any garbage between frames; trailing padding so a bogus length seen in garbage resolves
    frames = [
        frame(0x02, ll_status_payload(up=1)),
        frame(0x03, imu_calc_payload()),
        b">a\x17a<",
        frame(0x15, rc_payload()),
    ]
    kinds = [ll.LlStatus, ll.ImuCalcData, ll.Ack, ll.RcData]
    data = b"".join(g + frames[k] for k, g in items) + bytes(140)
    p = ll.LlHostParser()
    out = p.feed(data)
    decoded = [type(m) for m in out if not isinstance(m, ll.RawFrame)]
    assert decoded == [kinds[k] for k, _ in items]


# ----------------------------------------------------------------------------- host encoders
def test_poll_request_bytes():
    mask = 0x0001 | 0x0004 | 0x0008 | 0x0200
    assert ll.encode_poll(mask) == b">*>p" + struct.pack("<H", mask)
    assert ll.encode_poll(0x0100) == b">*>p\x00\x01"  # above 0x100: CCNY's %c would have sent 0x00
    with pytest.raises(ValueError):
        ll.encode_poll(0x10000)


def _expected_ctrl_bytes(p: int, r: int, y: int, t: int, c: int) -> bytes:
    chk = (p + r + y + t + c + 0xAAAA) & 0xFFFF
    if chk >= 0x8000:
        chk -= 0x10000
    return b">*>di" + struct.pack("<6h", p, r, y, t, c, chk)


@pytest.mark.parametrize(
    "vals", [(0, 0, 0, 0, 0), (-400, 300, -1700, 1200, 0x0F), (2047, -2047, 2047, 4095, 0x0C)]
)
def test_ctrl_input_bytes_and_checksum(vals):
    p, r, y, t, c = vals
    got = ll.encode_ctrl_input(ll.CtrlInput(pitch=p, roll=r, yaw=y, thrust=t, ctrl=c))
    assert got == _expected_ctrl_bytes(*vals)
    assert len(got) == 17


def test_ctrl_input_clamped_to_wire_ranges():
    got = ll.encode_ctrl_input(ll.CtrlInput(pitch=5000, roll=-5000, yaw=9999, thrust=-3, ctrl=0x0F))
    assert got == _expected_ctrl_bytes(2047, -2047, 2047, 0, 0x0F)


def test_ccny_checksum_constant_equivalence():
    # CCNY writes the seed as (short)0xAAAA = -21846; the sum must agree after 16-bit wrap
    c = ll.CtrlInput(pitch=10, roll=20, yaw=30, thrust=40, ctrl=15)
    assert c.checksum == ((10 + 20 + 30 + 40 + 15 - 21846 + 0x8000) & 0xFFFF) - 0x8000


# ----------------------------------------------------------------------------- scaling
def test_stick_scaling_defaults_eth():
    s = ll.StickScaling()
    # given 10 deg roll right, 10 deg nose up, 60 deg/s yaw clockwise (FRD)
    pitch, roll, yaw = s.attitude_to_sticks(10.0 * DEG, 10.0 * DEG, 60.0 * DEG)
    assert roll == 400  # 10 * 1000 / 25
    assert pitch == -400  # nose up = stick back
    assert yaw == -500  # 60 * 1000 / 120, clockwise = negative stick
    r, p, w = s.sticks_to_attitude(pitch, roll, yaw)
    assert (r, p, w) == pytest.approx((10.0 * DEG, 10.0 * DEG, 60.0 * DEG))
    assert s.max_tilt_rad == pytest.approx(2047 * 25 / 1000 * DEG)  # 51.2 deg


def test_stick_scaling_clamps_yaw_below_motor_toggle():
    s = ll.StickScaling()
    _, _, yaw = s.attitude_to_sticks(0.0, 0.0, -10.0)
    assert yaw == 1700
    p, r, _ = s.attitude_to_sticks(2.0, -2.0, 0.0)
    assert (p, r) == (2047, 2047)


def test_stick_scaling_configurable():
    s = ll.StickScaling(k_stick=50.0, k_stick_yaw=200.0, pitch_sign=1, yaw_sign=1)
    pitch, roll, yaw = s.attitude_to_sticks(5.0 * DEG, 5.0 * DEG, 20.0 * DEG)
    assert (pitch, roll, yaw) == (100, 100, 100)


@pytest.mark.parametrize(
    "kw", [{"k_stick": 0.0}, {"k_stick_yaw": -1.0}, {"pitch_sign": 2}, {"max_yaw_cmd": 3000}]
)
def test_stick_scaling_validation(kw):
    with pytest.raises(ConfigError):
        ll.StickScaling(**kw)


def test_yaw_rate_command_from_heading():
    assert ll.yaw_rate_command(0.1, 0.0, None, 2.0, 4.0) == pytest.approx(0.2)
    # wraps the short way round
    assert ll.yaw_rate_command(math.pi - 0.05, -math.pi + 0.05, None, 1.0, 4.0) == pytest.approx(-0.1)
    assert ll.yaw_rate_command(0.0, 0.0, 10.0, 1.0, 4.0) == 4.0


# ----------------------------------------------------------------------------- thrust map
def test_thrust_map_hover_and_limits():
    m = ll.HoverThrustMap(ll.HoverThrustParams(hover_cmd=1200.0, mass_kg=0.7))
    w = 0.7 * G
    assert m.thrust_to_cmd(w) == 1200
    assert m.thrust_to_cmd(0.5 * w) == 600
    assert m.thrust_to_cmd(0.0) == 0
    assert m.thrust_to_cmd(float("nan")) == 0
    assert m.thrust_to_cmd(100.0) == 4095
    assert m.cmd_to_thrust_n(1200) == pytest.approx(w)


def _hover_20s(m: ll.HoverThrustMap, true_hover: float) -> None:
    for _ in range(2000):  # 20 s of hover at 100 Hz
        cmd = round(true_hover)  # what the closed loop (UDE integral action) ends up sending at hover
        m.update(cmd, -G * cmd / true_hover, 0.01, airborne=True)


def test_thrust_map_learns_in_flight_applies_at_next_arm():
    # given a plant whose true hover command is 1380 (heavier, weaker rotors than nominal)
    m = ll.HoverThrustMap(ll.HoverThrustParams(hover_cmd=1130.0, mass_kg=0.675, tau_s=2.0))
    _hover_20s(m, 1380.0)
    assert m.estimate == pytest.approx(1380.0, rel=0.01)
    assert m.updates > 0
    assert m.hover_cmd == 1130.0  # the map does not move under the controller in flight
    assert m.apply()
    assert m.hover_cmd == pytest.approx(1380.0, rel=0.01)
    assert m.thrust_to_cmd(0.675 * G) == pytest.approx(1380, abs=15)
    assert not m.apply()


def test_thrust_map_apply_in_flight_option():
    m = ll.HoverThrustMap(
        ll.HoverThrustParams(hover_cmd=1130.0, mass_kg=0.675, tau_s=2.0, apply_in_flight=True)
    )
    _hover_20s(m, 1380.0)
    assert m.hover_cmd == pytest.approx(1380.0, rel=0.01)


def test_thrust_map_ignores_ground_and_implausible_samples():
    m = ll.HoverThrustMap(ll.HoverThrustParams(hover_cmd=1200.0, mass_kg=0.7))
    assert not m.update(1200, -G * 1.3, 0.01, airborne=False)
    assert not m.update(1200, -0.2 * G, 0.01, airborne=True)  # free fall-ish: not thrust
    assert not m.update(300, -G, 0.01, airborne=True)  # far from hover: outside the window
    assert not m.update(1200, float("nan"), 0.01, airborne=True)
    assert m.estimate == 1200.0 and m.updates == 0


def test_thrust_map_bounded():
    m = ll.HoverThrustMap(ll.HoverThrustParams(hover_cmd=1200.0, mass_kg=0.7, tau_s=0.1, bound_frac=0.2))
    for _ in range(1000):
        m.update(round(m.estimate * 1.25), -G * 0.8, 0.01, airborne=True)
    assert m.estimate == pytest.approx(1440.0)


@pytest.mark.parametrize("kw", [{"hover_cmd": 0.0}, {"hover_cmd": 5000.0}, {"mass_kg": -1.0}, {"tau_s": 0.0}])
def test_thrust_params_validation(kw):
    base = {"hover_cmd": 1200.0, "mass_kg": 0.7}
    base.update(kw)
    with pytest.raises(ConfigError):
        ll.HoverThrustParams(**base)


# ----------------------------------------------------------------------------- device side (emulator)
def test_device_parser_poll_and_ctrl_input():
    p = ll.LlDeviceParser()
    data = b">*>p" + struct.pack("<H", 0x0105) + _expected_ctrl_bytes(-400, 300, -1700, 1200, 0x0F)
    out = p.feed(data)
    assert out[0] == ll.PollRequest(0x0105)
    assert out[1] == ll.CtrlInputCommand(
        ll.CtrlInput(pitch=-400, roll=300, yaw=-1700, thrust=1200, ctrl=0x0F)
    )


def test_device_parser_bad_checksum_dropped():
    bad = bytearray(_expected_ctrl_bytes(1, 2, 3, 4, 0x0F))
    bad[-1] ^= 0x01
    p = ll.LlDeviceParser()
    out = p.feed(bytes(bad) + b">*>p\x04\x00")
    assert out == [ll.PollRequest(0x0004)]
    assert p.stats.bad_checksum == 1


def test_device_parser_split_and_other_commands():
    data = b"junk>*>me" + b">*>p\x01\x00"
    p = ll.LlDeviceParser()
    out = []
    for b in data:
        out += p.feed(bytes([b]))
    assert out == [ll.OtherCommand("me"), ll.PollRequest(1)]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_device_parser_fuzz_never_raises(data):
    ll.LlDeviceParser().feed(data)


def test_device_encoders_roundtrip_through_host_parser():
    payload = ll.pack_imu_calcdata(
        roll_rad=0.1,
        pitch_rad=-0.2,
        yaw_rad=-3.0,
        rate_x_rad_s=0.5,
        rate_y_rad_s=-0.4,
        rate_z_rad_s=0.3,
        acc_x_m_s2=0.5,
        acc_y_m_s2=-0.25,
        acc_z_m_s2=-9.7,
        height_m=0.7,
        dheight_m_s=0.1,
    )
    data = ll.encode_frame(ll.PD_IMUCALCDATA, payload) + ll.encode_ack(ll.PD_CTRLINPUT)
    assert data[:3] == b">*>" and data[-5:] == b">a\x17a<"
    (m, a) = ll.LlHostParser().feed(data)
    assert m.roll_rad == pytest.approx(0.1, abs=1e-4)
    assert m.pitch_rad == pytest.approx(-0.2, abs=1e-4)
    assert m.yaw_rad == pytest.approx(-3.0, abs=1e-4)
    assert m.rate_x_rad_s == pytest.approx(0.5, abs=3e-4)
    assert m.acc_z_m_s2 == pytest.approx(-9.7, abs=1e-3)
    assert m.height_m == pytest.approx(0.7)
    assert a == ll.Ack(0x17)


# ----------------------------------------------------------------------------- schedule / budget
def test_ll_schedule_fits_57600():
    s = ll.plan_ll_schedule(57600)
    # 5760 B/s; per cycle 103 + 27 + 5 B down, RC 45 B every 5th cycle
    assert s.link_b_s == 5760.0
    assert s.cycle_hz == 34.0
    assert s.downlink_b_s <= 0.86 * 5760.0
    assert s.uplink_b_s == 34.0 * 23
    masks = [s.mask(k) for k in range(10)]
    assert all(m & ll.POLL_LL_STATUS and m & ll.POLL_IMU_CALCDATA for m in masks)
    assert sum(1 for m in masks if m & ll.POLL_RC_DATA) == 2


def test_ll_schedule_capped_at_high_baud():
    s = ll.plan_ll_schedule(921600)
    assert s.cycle_hz == 100.0
    assert s.downlink_utilisation < 0.2
