"""Plausibility limits on vehicle-link values, the MAVLink datagram screen, and the PX4 vehicle link
under a hostile flood on a real socket (issue 19: absurd but finite values are dropped and counted,
never handed to the estimator; a flood costs the router little)."""

from __future__ import annotations

import math
import os
import random
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

from drivers import plausibility as pl
from drivers.mavlink_screen import GARBAGE, OTHER_SYSTEM, screen_datagram
from drivers.px4_params import Px4Mode
from drivers.px4_watchdog import LinkSinks, VehicleLink, free_udp_port
from flightstack.core.bus import Latest

# the cost check and the flood on a loopback socket need the machine to themselves (tests/conftest.py)
pytestmark = pytest.mark.realtime

# ----------------------------------------------------------------------------- limits


def test_a_hovering_vehicle_is_plausible() -> None:
    assert pl.imu_problem(0.05, -0.03, 3.1, 0.2, -0.1, 0.5, 0.3, -0.2, -9.81) is None
    assert pl.position_velocity_problem(3.0, -2.0, -1.5, 0.5, 0.2, -0.1) is None
    assert pl.battery_problem(11.1, 0.8) is None
    assert pl.range_problem(1.2, 5.0) is None
    assert pl.quaternion_problem(1.0, 0.0, 0.0, 0.0) is None


@pytest.mark.parametrize(
    ("imu", "what"),
    [
        ((4.0, 0, 0, 0, 0, 0, 0, 0, -9.8), "attitude"),  # roll beyond pi
        ((0, -3.5, 0, 0, 0, 0, 0, 0, -9.8), "attitude"),
        ((0, 0, 7.0, 0, 0, 0, 0, 0, -9.8), "attitude"),  # yaw beyond 2 pi
        ((0, 0, 0, 40.0, 0, 0, 0, 0, -9.8), "rates"),  # beyond a 2000 deg/s gyro
        ((0, 0, 0, 0, 0, -1e4, 0, 0, -9.8), "rates"),
        ((0, 0, 0, 0, 0, 0, 200.0, 0, -9.8), "accel"),  # beyond a 16 g accelerometer
        ((0, 0, 0, 0, 0, 0, 0, 0, math.nan), "accel"),
        ((math.inf, 0, 0, 0, 0, 0, 0, 0, -9.8), "attitude"),
    ],
)
def test_absurd_imu_values_are_named(imu: tuple[float, ...], what: str) -> None:
    bad = pl.imu_problem(*imu)
    assert bad is not None and bad[0] == what


def test_limits_hold_at_their_edges() -> None:
    assert pl.imu_problem(math.pi, -math.pi, 2 * math.pi, 35.0, -35.0, 35.0, 160.0, -160.0, 160.0) is None
    assert pl.position_velocity_problem(1e5, -1e5, 1e5, 60.0, -60.0, 60.0) is None
    assert pl.position_velocity_problem(1.01e5, 0, 0, 0, 0, 0)[0] == "position"  # type: ignore[index]
    assert pl.position_velocity_problem(0, 0, 0, 0, 61.0, 0)[0] == "velocity"  # type: ignore[index]
    assert pl.battery_problem(0.0) is not None and pl.battery_problem(70.0) is not None
    assert pl.battery_problem(12.0, 1.5) is not None
    assert pl.range_problem(-0.1, 5.0) is not None and pl.range_problem(6.0, 5.0) is not None
    assert pl.quaternion_problem(2.0, 0.0, 0.0, 0.0) is not None
    assert pl.quaternion_problem(math.nan, 0.0, 0.0, 0.0) is not None


def test_time_guard_drops_samples_that_go_back_or_leap() -> None:
    g = pl.TimeGuard()
    assert g.check(100.0, 0.0) is None
    assert g.check(100.004, 0.004) is None
    assert g.check(99.0, 0.008) is not None  # back
    assert g.check(100.0 + 86_400, 0.012) is not None  # a day ahead
    assert g.check(100.016, 0.016) is None  # the real stream goes on untouched
    assert g.check(100.0 + 5.0, 5.0) is None  # a 5 s link gap is no leap


def test_time_guard_follows_a_reboot_but_not_a_stray_frame() -> None:
    g = pl.TimeGuard(resync_s=0.3, resync_samples=5)
    t = 0.0
    for k in range(100):  # a stream at 250 Hz, one hostile frame at boot time in every 10
        t = k * 0.004
        assert g.check(500.0 + t, t) is None
        if k % 10 == 0:
            assert g.check(0.001, t) is not None
    # the vehicle reboots: its clock restarts at 0; dropped until it has stayed on the new line
    outs = [g.check(0.01 + k * 0.004, t + 0.01 + k * 0.004) for k in range(100)]
    first_ok = outs.index(None)
    assert 0.3 <= first_ok * 0.004 + 0.01 <= 0.35
    assert all(o is None for o in outs[first_ok:])


def test_time_guard_is_not_captured_by_a_repeated_forged_time_stamp() -> None:
    g = pl.TimeGuard(resync_s=0.3, resync_samples=5)
    assert g.check(500.0, 0.0) is None
    # the real stream stalls for 1 s (a loaded machine) while forged frames say "1 ms after boot"
    for k in range(200):
        assert g.check(0.001, 0.005 * k) is not None
    assert g.check(501.0, 1.0) is None  # the real stream resumes and is still the reference


def test_time_guard_follows_a_reboot_through_interleaved_forged_frames() -> None:
    g = pl.TimeGuard(resync_s=0.3, resync_samples=5)
    assert g.check(500.0, 0.0) is None
    ok = []
    for k in range(200):  # rebooted at 0.01 s local: new time line from 0, forged 86,400 s frames between
        t = 0.01 + 0.004 * k
        ok.append(g.check(t - 0.01, t) is None)
        assert g.check(86_400.0, t) is not None
    first = ok.index(True)
    assert all(ok[first:]) and 0.3 <= 0.004 * first <= 0.36


def test_rejections_are_counted_by_kind_and_reported_once_a_second() -> None:
    r = pl.Rejections()
    lines = [r.note("rates", "x", 0.001 * k) for k in range(2500)]
    reported = [ln for ln in lines if ln is not None]
    assert len(reported) == 3 and "1 implausible" in reported[0] and "(1001 in all)" in reported[1]
    assert r.stats() == {"implausible": 2500.0, "implausible_rates": 2500.0}


# ----------------------------------------------------------------------------- the datagram screen

OWN = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
OTHER = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)


def _att(mav: mavlink2.MAVLink, t_ms: int, roll: float = 0.0) -> bytes:
    return bytes(mav.attitude_encode(t_ms, roll, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))


def test_screen_passes_whole_frames_and_splits_a_packed_datagram() -> None:
    a, b = _att(OWN, 1), bytes(OWN.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(OWN))
    assert screen_datagram(a, 1) == ("ok", [(0, len(a))])
    assert screen_datagram(a + b, 1) == ("ok", [(0, len(a)), (len(a), len(a) + len(b))])
    assert screen_datagram(a, None)[0] == "ok"  # before the autopilot is known


def test_screen_rejects_garbage_truncation_bad_crc_and_other_systems() -> None:
    a = _att(OWN, 1)
    rng = random.Random(3)
    assert screen_datagram(rng.randbytes(100), 1)[0] == GARBAGE
    assert screen_datagram(a[:-3], 1)[0] == GARBAGE
    assert screen_datagram(a + b"\x00", 1)[0] == GARBAGE
    flipped = bytearray(a)
    flipped[12] ^= 0x40
    assert screen_datagram(bytes(flipped), 1)[0] == GARBAGE
    assert screen_datagram(_att(OTHER, 1), 1)[0] == OTHER_SYSTEM
    hb = bytes(OTHER.heartbeat_encode(2, 12, 128, 0, 4, 3).pack(OTHER))
    assert screen_datagram(hb, 1)[0] == "ok"  # the link itself judges heartbeats
    assert screen_datagram(a + _att(OTHER, 1), 1) == ("ok", [(0, len(a))])


def test_raw_payload_check_names_absurd_telemetry_without_a_decode() -> None:
    from drivers.mavlink_screen import frame_value_problem

    assert frame_value_problem(_att(OWN, 5, roll=0.1), 0) is None
    assert frame_value_problem(_att(OWN, 0), 0) is None  # an all-zero payload, truncated to 1 byte on the wire
    bad = frame_value_problem(_att(OWN, 5, roll=40.0), 0)
    assert bad is not None and bad[1] == "attitude"
    imu = bytes(OWN.highres_imu_encode(5, 1e4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 7).pack(OWN))
    assert frame_value_problem(imu, 0)[1] == "accel"  # type: ignore[index]
    imu_no_acc = bytes(OWN.highres_imu_encode(5, 1e4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x38).pack(OWN))
    assert frame_value_problem(imu_no_acc, 0) is None  # the accelerometer fields are not claimed
    lpos = bytes(OWN.local_position_ned_encode(5, 0, 0, 0, 0, math.nan, 0).pack(OWN))
    assert frame_value_problem(lpos, 0)[1] == "not_finite"  # type: ignore[index]
    hb = bytes(OWN.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(OWN))
    assert frame_value_problem(_att(OWN, 5) + hb, len(_att(OWN, 5))) is None


def test_screen_is_cheap_on_random_bytes() -> None:
    rng = random.Random(5)
    data = [rng.randbytes(rng.randint(8, 280)) for _ in range(5000)]
    t0 = time.process_time()
    for d in data:
        screen_datagram(d, 1)
    per_us = (time.process_time() - t0) / len(data) * 1e6
    assert per_us < 50.0, per_us  # pymavlink's robust parser: ~100-400 us each on this machine


# ----------------------------------------------------------------------------- the link under a flood


def test_px4_vehicle_link_drops_a_hostile_flood_and_answers_only_the_autopilot() -> None:
    port = free_udp_port()
    sinks = LinkSinks(Latest(), Latest(), Latest(), Latest(), Latest())
    events: list[tuple[str, str]] = []
    link = VehicleLink(
        f"udpin://127.0.0.1:{port}",
        sinks=sinks,
        clock=time.monotonic,
        watchdog_timeout_s=0.3,
        link_timeout_s=0.5,
        fallback_chain=(Px4Mode.ALTCTL,),
        on_event=lambda k, d: events.append((k, d)),
    )
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.01)
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    flood.bind(("127.0.0.1", 0))
    flood.settimeout(0.01)
    rng = random.Random(19)
    nan = math.nan
    hostile = [
        _att(OWN, 1, roll=40.0),  # absurd angle under the vehicle's own id
        bytes(OWN.attitude_encode(5, 0.0, 0.0, 0.0, 1e4, 0.0, 0.0).pack(OWN)),
        bytes(OWN.attitude_encode(5, nan, 0.0, 0.0, 0.0, 0.0, 0.0).pack(OWN)),
        _att(OWN, 86_400_000),  # plausible values, a day ahead
        bytes(OWN.highres_imu_encode(5, 1e4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 7).pack(OWN)),
        bytes(OWN.local_position_ned_encode(5, 1e7, 0, 0, 0, 0, 0).pack(OWN)),
        bytes(OWN.sys_status_encode(0, 0, 0, 0, 0, -1, 5, 0, 0, 0, 0, 0, 0).pack(OWN)),
        bytes(OTHER.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3).pack(OTHER)),
        _att(OTHER, 1, roll=1e6),
    ]
    link.start()
    try:
        hb = bytes(OWN.heartbeat_encode(2, 12, 128 | 1, 6 << 16, 4, 3).pack(OWN))  # armed, OFFBOARD
        vehicle.sendto(hb, ("127.0.0.1", port))
        t0 = time.monotonic()
        published: list[float] = []
        k = 0
        while time.monotonic() - t0 < 1.0:
            t_ms = 10_000 + int((time.monotonic() - t0) * 1000)
            vehicle.sendto(_att(OWN, t_ms, roll=0.1), ("127.0.0.1", port))
            if k % 50 == 0:
                vehicle.sendto(hb, ("127.0.0.1", port))
            for _ in range(8):  # ~8x the real stream
                d = rng.choice(hostile) if rng.random() < 0.5 else rng.randbytes(rng.randint(8, 280))
                flood.sendto(d, ("127.0.0.1", port))
            imu = sinks.imu.get()
            if imu is not None:
                published.append(imu.roll_rad)
            k += 1
            time.sleep(0.004)
        link.request_modes((Px4Mode.ALTCTL,), "test")  # a DO_SET_MODE goes out on our own link
        time.sleep(0.3)
        got_vehicle = got_flood = 0
        for sock in (vehicle, flood):
            while True:
                try:
                    sock.recv(4096)
                except (TimeoutError, BlockingIOError):
                    break
                if sock is vehicle:
                    got_vehicle += 1
                else:
                    got_flood += 1
        st = link.stats()
    finally:
        link.stop()
        vehicle.close()
        flood.close()
    assert published and all(r == pytest.approx(0.1) for r in published)  # no hostile sample got through
    assert st["implausible_attitude"] > 0 and st["implausible_rates"] > 0 and st["implausible_time"] > 0
    assert st["implausible_accel"] > 0 and st["implausible_position"] > 0 and st["implausible_battery"] > 0
    assert st["errors"] > 0 and st["other_system"] > 0
    assert link.state.connected and st["link_losses"] == 0
    assert any(k == "implausible" for k, _ in events)
    assert got_vehicle > 0 and got_flood == 0  # the flooder never hears from us
