"""The AscTec emulator on a serial command timeout in the air (issue 14 item 8): the LL hands the
vehicle to the RC pilot; with no pilot scripted the emulated pilot lands it and stops the motors
on the ground; with one, the pilot holds height as before. Stepped on explicit times."""

from __future__ import annotations

import pytest

from drivers import asctec_ll as ll
from sim_backend.asctec_vehicle import EMERGENCY_DESCENT_M_S, LL_CMD_HOLD_S, AsctecVehicle

DT = 0.005


def _run(v: AsctecVehicle, t0: float, t1: float, cmd: ll.CtrlInput | None = None) -> tuple[float, list]:
    t, trace = t0, []
    while t < t1:
        if cmd is not None:
            v._on_bytes(ll.encode_ctrl_input(cmd), t)
        v._step(t)
        tr = v.sim.truth()
        trace.append((t, tr.pos_ned_m[2], tr.vel_ned_m_s[2], v.motors_on))
        t += DT
    return t, trace


def _hovering(v: AsctecVehicle) -> float:
    start = ll.CtrlInput(pitch=0, roll=0, yaw=-2047, thrust=0, ctrl=ll.CTRL_YAW | ll.CTRL_THRUST)
    t, _ = _run(v, 0.0, 0.4, start)
    assert v.motors_on
    t, _ = _run(v, t, 1.2, ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=1700, ctrl=ll.CTRL_ALL_AXES))
    t, _ = _run(v, t, 2.6, ll.CtrlInput(pitch=0, roll=0, yaw=0, thrust=1385, ctrl=ll.CTRL_ALL_AXES))
    assert v.sim.truth().pos_ned_m[2] < -0.5
    return t


@pytest.mark.parametrize("mode", ["ll"])
def test_serial_timeout_without_a_pilot_lands_and_stops_the_motors(mode: str) -> None:
    v = AsctecVehicle(None, None, mode=mode, baud=57600, seed=3)
    v.open()
    try:
        t = _hovering(v)
        z0 = v.sim.truth().pos_ned_m[2]
        t_cut = t
        t, trace = _run(v, t, t + 12.0)  # the host falls silent
        v._on_bytes(ll.encode_poll(ll.POLL_LL_STATUS), t)
        status = [m for m in ll.LlHostParser().feed(bytes(v._port.tx)) if isinstance(m, ll.LlStatus)][-1]
    finally:
        v.close()
    # held for the LL's command timeout, then a ~0.5 m/s descent
    start = v.rep["auto_land"][0][0] - v._t0_mono
    assert start == pytest.approx(t_cut + LL_CMD_HOLD_S, abs=0.02)
    mid = [vz for tt, z, vz, _ in trace if z0 * 0.7 < z < z0 * 0.3]
    assert mid and sum(mid) / len(mid) == pytest.approx(EMERGENCY_DESCENT_M_S, abs=0.15)
    tr = v.sim.truth()
    assert tr.on_ground and not v.motors_on and not v.sim.armed
    assert 0.0 < v.sim.touchdown_speed_m_s < 1.0 and not v.sim.hard_landing
    assert v.rep["auto_land"][0][1] is not None  # motors off recorded
    assert not status.motors_on and not status.emergency


def test_serial_timeout_with_a_pilot_scripted_holds_height() -> None:
    v = AsctecVehicle(None, None, mode="ll", baud=57600, seed=3, pilot_script=[(500.0, "rc_loss")])
    v.open()
    try:
        t = _hovering(v)
        z0 = v.sim.truth().pos_ned_m[2]
        _run(v, t, t + 6.0)
    finally:
        v.close()
    tr = v.sim.truth()
    assert not tr.on_ground and v.motors_on and abs(tr.pos_ned_m[2] - z0) < 0.5
    assert abs(tr.vel_ned_m_s[2]) < 0.2 and v.rep["auto_land"] == []


def test_an_explicit_release_is_not_a_timeout() -> None:
    """ctrl = 0 keeps arriving: the host released on purpose; the RC side holds as before."""
    v = AsctecVehicle(None, None, mode="ll", baud=57600, seed=3)
    v.open()
    try:
        t = _hovering(v)
        z0 = v.sim.truth().pos_ned_m[2]
        _run(v, t, t + 4.0, ll.RELEASE_ALL)
    finally:
        v.close()
    assert v.rep["auto_land"] == [] and v.motors_on
    assert abs(v.sim.truth().pos_ned_m[2] - z0) < 0.5


def test_hl_firmware_command_timeout_without_a_pilot_lands_too() -> None:
    from drivers import asctec_hl as hl

    v = AsctecVehicle(None, None, mode="hl", baud=921600, seed=2)
    v.open()
    try:
        v._on_bytes(hl.encode_motors(True), 0.0)
        t = 0.0
        while t < 0.6:
            v._step(t)
            t += DT
        assert v.motors_on
        v._on_bytes(hl.encode_config(axis_enable=ll.CTRL_ALL_AXES), t)
        for thrust, until in ((1700, 1.6), (1385, 3.0)):
            while t < until:
                v._on_bytes(hl.encode_control_ll(0, 0, 0, thrust), t)
                v._step(t)
                t += DT
        assert v.sim.truth().pos_ned_m[2] < -0.5
        t, _ = _run(v, t, t + 12.0)  # CONTROL_LL stops; the axes stay enabled
    finally:
        v.close()
    assert len(v.rep["auto_land"]) == 1
    assert v.sim.truth().on_ground and not v.motors_on and v.sim.touchdown_speed_m_s < 1.0
