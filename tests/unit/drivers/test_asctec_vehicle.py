"""The AscTec emulator's vehicle logic, stepped on explicit times (no wall clock, no pacing).

Bytes go in through the emulator's receive path and come out of its transmit queue; they are
decoded with the host-side codecs, whose own tests build frames independently.
"""

from __future__ import annotations

import math

import pytest

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from flightstack.core.errors import ConfigError
from sim_backend.asctec_vehicle import AsctecVehicle, normalize_pilot_script

DT = 0.005


@pytest.fixture
def veh():
    v = AsctecVehicle(None, None, mode="ll", baud=57600, seed=1)
    v.open()
    yield v
    v.close()


def drain(v: AsctecVehicle, parser) -> list:
    port = v._port
    data = bytes(port.tx)
    port.tx.clear()
    return parser.feed(data)


def run_for(v: AsctecVehicle, t0: float, t1: float, cmd: ll.CtrlInput | None = None) -> float:
    t = t0
    while t < t1:
        if cmd is not None:
            v._on_bytes(ll.encode_ctrl_input(cmd), t)
        v._step(t)
        t += DT
    return t


def test_poll_answered_in_bit_order_with_valid_frames(veh):
    host = ll.LlHostParser()
    veh._step(0.01)
    veh._on_bytes(
        ll.encode_poll(ll.POLL_LL_STATUS | ll.POLL_IMU_CALCDATA | ll.POLL_RC_DATA | ll.POLL_CTRL_OUT), 0.01
    )
    out = drain(veh, host)
    assert [type(m) for m in out] == [ll.LlStatus, ll.ImuCalcData, ll.RcData, ll.CtrlOut]
    status, imu, rc, _ = out
    assert status.serial_enabled and not status.motors_on and not status.emergency
    assert status.battery_voltage_1_v == pytest.approx(veh.sim.battery_voltage_v, abs=0.01)
    assert imu.acc_z_m_s2 == pytest.approx(-9.81, abs=0.5)
    assert rc.lock and rc.serial_switch_on
    assert host.stats.dropped_frames == 0


def test_ctrl_input_acknowledged_and_bad_checksum_ignored(veh):
    host = ll.LlHostParser()
    good = ll.encode_ctrl_input(ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=0))
    bad = bytearray(good)
    bad[-2] ^= 1
    veh._on_bytes(bytes(bad) + good, 0.0)
    assert drain(veh, host) == [ll.Ack(ll.PD_CTRLINPUT)]
    assert veh._ll_parser.stats.bad_checksum == 1


def test_motor_start_needs_full_yaw_held_then_release(veh):
    start = ll.CtrlInput(pitch=0, roll=0, yaw=-2047, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
    t = run_for(veh, 0.0, 0.2, start)
    assert not veh.motors_on  # held under 0.3 s
    t = run_for(veh, t, 0.45, start)
    assert veh.motors_on
    t = run_for(veh, t, 1.5, start)  # still held: no second toggle without a release
    assert veh.motors_on
    neutral = ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
    t = run_for(veh, t, 1.7, neutral)
    t = run_for(veh, t, 2.1, start)
    assert not veh.motors_on  # the same sequence stops them


def test_serial_disabled_ignores_ctrl_bits(veh):
    veh._set_switch(False, 0.0)
    start = ll.CtrlInput(pitch=0, roll=0, yaw=-2047, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
    run_for(veh, 0.0, 1.0, start)
    assert not veh.motors_on
    veh._on_bytes(ll.encode_poll(ll.POLL_LL_STATUS), 1.0)
    (status,) = drain(veh, ll.LlHostParser())[-1:]
    assert not status.serial_enabled


def _airborne(veh: AsctecVehicle) -> float:
    start = ll.CtrlInput(pitch=0, roll=0, yaw=-2047, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
    t = run_for(veh, 0.0, 0.4, start)
    assert veh.motors_on
    climb = ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=1700, ctrl=ll.CTRL_ALL_AXES)
    t = run_for(veh, t, 2.0, climb)
    assert veh.sim.truth().pos_ned_m[2] < -0.2
    return t


def test_serial_attitude_command_tilts_the_vehicle(veh):
    t = _airborne(veh)
    # +400 roll stick with k_stick 25 = 10 deg, right side down
    cmd = ll.CtrlInput(pitch=0, roll=400, yaw=0, thrust=1500, ctrl=ll.CTRL_ALL_AXES)
    run_for(veh, t, t + 0.6, cmd)
    assert math.degrees(veh.sim.truth().roll_rad) == pytest.approx(10.0, abs=2.0)


def test_pilot_holds_height_after_switch_off(veh):
    t = _airborne(veh)
    hold = ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=1400, ctrl=ll.CTRL_ALL_AXES)
    t = run_for(veh, t, t + 0.5, hold)
    z0 = veh.sim.truth().pos_ned_m[2]
    veh._set_switch(False, t)
    run_for(veh, t, t + 4.0, hold)  # commands keep coming but the LL ignores them
    tr = veh.sim.truth()
    assert not tr.on_ground
    assert abs(tr.pos_ned_m[2] - z0) < 0.5
    assert veh._pilot_in_charge_thrust


def test_rc_loss_is_emergency_then_descends(veh):
    t = _airborne(veh)
    veh._apply_action(normalize_pilot_script([(0.0, "rc_loss")])[0], t)
    drain(veh, ll.LlHostParser())  # the acks of the commands so far
    veh._on_bytes(ll.encode_poll(ll.POLL_LL_STATUS | ll.POLL_RC_DATA), t)
    status, rc = drain(veh, ll.LlHostParser())
    assert status.emergency and not status.serial_enabled
    assert not rc.lock and rc.channels_out == (0,) * 8
    # full serial thrust keeps coming, but the LL flies its emergency descent
    run_for(veh, t, t + 3.0, ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=3000, ctrl=ll.CTRL_ALL_AXES))
    tr = veh.sim.truth()
    assert 0.2 < tr.vel_ned_m_s[2] < 1.0  # a controlled descent (EMERGENCY_DESCENT_M_S 0.5)
    assert abs(tr.roll_rad) < 0.05 and abs(tr.pitch_rad) < 0.05


def test_hl_firmware_validity_config_and_motors():
    v = AsctecVehicle(None, None, mode="hl", baud=921600, seed=2)
    v.open()
    try:
        host = hl.HlHostParser()
        v._on_bytes(
            b"a" + hl.encode_baudrate_probe() + hl.encode_subscription(hl.Subscription(imu_ms=5, rc_ms=10)),
            0.0,
        )
        acks = [m for m in drain(v, host) if isinstance(m, hl.HlAck)]
        assert [a.packet_id for a in acks] == [hl.HLI_PACKET_ID_BAUDRATE, hl.HLI_PACKET_ID_SUBSCRIPTION]
        # MOTORS start: the HLP runs the stick sequence itself
        v._on_bytes(hl.encode_motors(True), 0.0)
        t = 0.0
        while t < 0.6:
            v._step(t)
            v._hl_emit(t)
            t += DT
        assert v.motors_on and v._motor_state == 2
        msgs = drain(v, host)
        imus = [m for m in msgs if isinstance(m, hl.HlImu)]
        rcs = [m for m in msgs if isinstance(m, hl.HlRc)]
        assert len(imus) == pytest.approx(0.6 / 0.005, abs=3) and len(rcs) == pytest.approx(0.6 / 0.01, abs=2)
        # CONTROL_LL without CONFIG axis bits: not applied; with them, after 3 windows of 100 ms
        v._on_bytes(hl.encode_config(axis_enable=ll.CTRL_ALL_AXES), t)
        applied_at = None
        while t < 1.2:
            v._on_bytes(hl.encode_control_ll(0, 0, 0, 1600), t)
            v._step(t)
            if applied_at is None and v._applied.thrust == 1600:
                applied_at = t
            t += DT
        assert applied_at is not None and 0.2 <= applied_at - 0.6 <= 0.35
        # commands stop: the firmware falls back to the sticks after 3 empty windows
        stop_t = t
        while v._applied.thrust == 1600 and t < stop_t + 1.0:
            v._step(t)
            t += DT
        assert 0.2 <= t - stop_t <= 0.4
    finally:
        v.close()


def test_pilot_script_normalisation():
    steps = normalize_pilot_script([(17.0, "release"), (12.0, "take_over"), (14.0, "sticks:0.5,0,0,0.5")])
    assert [(s.t_s, s.action) for s in steps] == [
        (12.0, "serial_enable_off"),
        (14.0, "sticks"),
        (17.0, "serial_enable_on"),
    ]
    assert steps[1].sticks == (0.5, 0.0, 0.0, 0.5)
    with pytest.raises(ConfigError):
        normalize_pilot_script([(1.0, "barrel_roll")])
    with pytest.raises(ConfigError):
        normalize_pilot_script([(float("nan"), "rc_loss")])
