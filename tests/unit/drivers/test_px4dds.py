"""px4dds backend: PX4's allocation map (pure) and the backend against a PX4 stand-in on real DDS
(cyclonedds participants on a domain of their own; tests/unit/drivers/px4dds_fake.py)."""

from __future__ import annotations

import asyncio
import math
import os
import time

import numpy as np
import pytest

from drivers.px4dds_alloc import TorqueMap, normalized_mix, rotors_from_params
from flightstack.core.errors import BackendUnreachable, CommandRejected, ConfigError
from flightstack.core.types import ThrustTorqueCommand

cyclonedds = pytest.importorskip("cyclonedds", reason="cyclonedds (pip install -e '.[px4dds]') is not installed")

from drivers import px4dds_msgs as m  # noqa: E402
from drivers.px4dds_backend import Px4DdsBackend  # noqa: E402
from tests.unit.drivers.px4dds_fake import FakePx4  # noqa: E402

# PX4 v1.15.2 ROMFS airframe 10040_sihsim_quadx
SIH_CA = {"CA_ROTOR_COUNT": 4,
          "CA_ROTOR0_PX": 1, "CA_ROTOR0_PY": 1, "CA_ROTOR0_KM": 0.05,
          "CA_ROTOR1_PX": -1, "CA_ROTOR1_PY": -1, "CA_ROTOR1_KM": 0.05,
          "CA_ROTOR2_PX": 1, "CA_ROTOR2_PY": -1, "CA_ROTOR2_KM": -0.05,
          "CA_ROTOR3_PX": -1, "CA_ROTOR3_PY": 1, "CA_ROTOR3_KM": -0.05,
          "COM_OF_LOSS_T": 0.3}
# the hummingbird profile (sim_backend/config.py)
HB = {"mass_kg": 0.675, "arm_length_m": 0.17, "thrust_coeff_n_s2": 8.54858e-06,
      "moment_coeff_nm_s2": 0.016 * 8.54858e-06, "rotor_speed_max_rad_s": 838.0}


def test_normalized_mix_is_px4s_for_the_sih_quad_x() -> None:
    mix = normalized_mix(rotors_from_params(SIH_CA))
    h = math.sqrt(0.5)
    # PX4's control allocator prints this matrix for airframe 10040 (roll, pitch, yaw, thrust z)
    want = np.array([[-h, h, 1.0, -1.0], [h, -h, 1.0, -1.0], [h, h, -1.0, -1.0], [-h, -h, -1.0, -1.0]])
    assert np.allclose(mix[:, [0, 1, 2, 5]], want, atol=1e-6)


def test_torque_map_round_trip_gains_and_saturation() -> None:
    tmax = HB["thrust_coeff_n_s2"] * HB["rotor_speed_max_rad_s"] ** 2
    tm = TorqueMap(rotors_from_params(SIH_CA), arm_length_m=0.17, yaw_moment_m=0.016, rotor_thrust_max_n=tmax)
    # one normalised unit of roll: four rotors at 0.17/sqrt(2) m moved by +-sqrt(1/2) of T_max
    assert tm.gain[0, 0] == pytest.approx(4 * 0.17 * math.sqrt(0.5) * tmax * math.sqrt(0.5), rel=1e-9)
    assert tm.gain[2, 2] == pytest.approx(4 * 0.016 * tmax, rel=1e-9)
    assert tm.hover_norm(0.675) == pytest.approx(0.675 * 9.80665 / (4 * tmax))
    n = tm.to_normalized(6.6, (0.05, -0.03, 0.01))
    assert not n.saturated
    assert tm.to_physical(n.thrust_z, n.torque) == pytest.approx((6.6, 0.05, -0.03, 0.01), abs=1e-9)
    big = tm.to_normalized(6.6, (3.0, 0.0, 0.0))
    assert big.saturated and 0 < big.achieved_nm[0] < 3.0
    tm.set_rotor_thrust_max(2 * tmax)  # a learned hover thrust half the prior: twice the rotor thrust
    assert tm.to_normalized(6.6, (0.05, 0.0, 0.0)).torque[0] == pytest.approx(n.torque[0] / 2)


def test_missing_allocation_parameter_is_a_one_line_config_error() -> None:
    bad = dict(SIH_CA)
    del bad["CA_ROTOR2_KM"]
    with pytest.raises(ConfigError, match="CA_ROTOR2_KM"):
        rotors_from_params(bad)


def _domain() -> int:
    return 100 + (os.getpid() * 7 + int(time.monotonic() * 1000)) % 100


def _backend(domain: int, **kw: object) -> Px4DdsBackend:
    return Px4DdsBackend("udpin://127.0.0.1:1", domain_id=domain, namespace="px4_3", params=dict(SIH_CA),
                         prestream_s=0.3, connect_timeout_s=5.0, **HB, **kw)  # type: ignore[arg-type]


async def test_arm_streams_thrust_and_torque_and_the_watchdog_stops_a_stalled_loop() -> None:
    dom = _domain()
    fake = FakePx4(dom)
    b = _backend(dom)
    try:
        await b.connect()
        await b.arm()
        assert fake.armed and fake.nav == m.NAVIGATION_STATE_OFFBOARD
        # offboard was only accepted because the idle stream ran first
        first_mode = next(t for t, c in fake.commands if c.command == m.VEHICLE_CMD_DO_SET_MODE)
        assert any(t < first_mode for t, n, _ in fake.setpoints if n == "offboard_control_mode")
        fake.landed = False
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:  # the "attitude loop": 250 Hz
            b.send_thrust_torque_nowait(ThrustTorqueCommand(0.0, 6.62, 0.02, -0.01, 0.005))
            await asyncio.sleep(0.004)
        await asyncio.sleep(0.05)
        sps = [(n, s) for _, n, s in fake.setpoints]
        thr = [s for n, s in sps if n == "vehicle_thrust_setpoint"]
        tor = [s for n, s in sps if n == "vehicle_torque_setpoint"]
        want = b.map.to_normalized(6.62, (0.02, -0.01, 0.005))  # type: ignore[union-attr]
        assert thr[-1].xyz[2] == pytest.approx(want.thrust_z, abs=1e-6) and -0.4 < thr[-1].xyz[2] < -0.2
        assert list(tor[-1].xyz) == pytest.approx(list(want.torque), abs=1e-6)
        # the stack's setpoints carry their own offboard_control_mode (at most every 10 ms)
        t_last = max(t for t, n, _ in fake.setpoints if n == "vehicle_torque_setpoint")
        assert fake.last_ocm_s == pytest.approx(t_last, abs=0.02)
        n_ocm = sum(1 for t, n, _ in fake.setpoints if n == "offboard_control_mode" and t > first_mode + 0.1)
        n_tor = sum(1 for t, n, _ in fake.setpoints if n == "vehicle_torque_setpoint" and t > first_mode + 0.1)
        assert 0.2 * n_tor < n_ocm < 0.8 * n_tor
        # the loop stalls: the watchdog leaves offboard (ALTCTL refused without RC -> LAND)
        t_stall = time.monotonic()
        while fake.nav == m.NAVIGATION_STATE_OFFBOARD and time.monotonic() - t_stall < 2.0:
            await asyncio.sleep(0.005)
        left = time.monotonic() - t_stall
        assert fake.nav == m.NAVIGATION_STATE_AUTO_LAND
        assert left < 0.3 + 0.15, left  # 0.3 s watchdog; a refused ALTCTL goes straight on to LAND
        assert b.link_stats()["watchdog_trips"] == 1
        # no setpoint gets out after the trip
        n_before = len(fake.setpoints)
        b.send_thrust_torque_nowait(ThrustTorqueCommand(0.0, 6.62, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.05)
        assert not [1 for _, n, _ in fake.setpoints[n_before:] if n == "vehicle_torque_setpoint"]
        assert b.link_stats()["setpoints_gated"] >= 1
    finally:
        await b.close()
        fake.close()


async def test_pilot_mode_switch_ends_autonomy_and_saturation_reaches_the_hook() -> None:
    dom = _domain()
    fake = FakePx4(dom)
    got: list[tuple[float, float, float]] = []
    b = _backend(dom, allocation_hook=lambda *t: got.append(t))
    try:
        await b.connect()
        await b.arm()
        b.send_thrust_torque_nowait(ThrustTorqueCommand(0.0, 6.62, 5.0, 0.0, 0.0))
        assert got and 0 < got[0][0] < 5.0
        fake.nav = m.NAVIGATION_STATE_POSCTL  # the pilot's switch
        await asyncio.sleep(0.15)
        ls = b.link.get()
        assert ls is not None and not ls.autonomy_accepted and "pilot took over" in ls.detail
        rc = b.rc.get()
        assert rc is not None and rc.override
        with pytest.raises(CommandRejected, match="PILOT_HAS_CONTROL"):
            await b.resume_control()
    finally:
        await b.close()
        fake.close()


async def test_refused_arm_and_silent_vehicle() -> None:
    dom = _domain()
    fake = FakePx4(dom)
    fake.refuse_arm = True
    b = _backend(dom)
    try:
        await b.connect()
        with pytest.raises(CommandRejected, match="DENIED"):
            await b.arm()
        fake.silent = True
        from flightstack.core.errors import LinkLost

        with pytest.raises(LinkLost, match="nothing from PX4"):
            await asyncio.wait_for(b.run(), 3.0)
    finally:
        await b.close()
        fake.close()


async def test_no_px4_on_the_domain_is_unreachable_with_a_hint() -> None:
    b = Px4DdsBackend("udpin://127.0.0.1:1", domain_id=_domain(), params=dict(SIH_CA), connect_timeout_s=0.5,
                      **HB)  # type: ignore[arg-type]
    try:
        with pytest.raises(BackendUnreachable, match="Agent"):
            await b.connect()
    finally:
        await b.close()


async def test_refused_disarm_in_the_air_answers_at_once_and_keeps_the_setpoints_flowing() -> None:
    dom = _domain()
    fake = FakePx4(dom)
    b = _backend(dom)
    try:
        await b.connect()
        await b.arm()
        fake.landed = False
        t0 = time.monotonic()
        with pytest.raises(CommandRejected, match="TEMPORARILY_REJECTED"):
            await b.disarm()
        assert time.monotonic() - t0 < 0.5  # the refusal, not the 1.5 s confirmation timeout
        n = len(fake.setpoints)
        b.send_thrust_torque_nowait(ThrustTorqueCommand(0.0, 6.62, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.05)
        assert any(name == "vehicle_torque_setpoint" for _, name, _ in fake.setpoints[n:])
        fake.landed = True
        await b.disarm()
        assert not fake.armed
    finally:
        await b.close()
        fake.close()
