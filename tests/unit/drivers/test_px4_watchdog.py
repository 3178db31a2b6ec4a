"""Pure parts of the PX4 vehicle link: setpoint watchdog timelines, vehicle-time mapping, URLs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.px4_watchdog import SetpointWatchdog, TimeMap, mavsdk_url_to_pymavlink, pymavlink_device
from flightstack.core.errors import ConfigError

# ----------------------------------------------------------------------------- watchdog


def test_unarmed_watchdog_never_trips() -> None:
    wd = SetpointWatchdog(0.3)
    assert wd.check(100.0) is None


def test_stopped_setpoints_trip_after_the_timeout() -> None:
    # given a watchdog armed at t=10 and setpoints every 10 ms until t=11
    wd = SetpointWatchdog(0.3)
    wd.arm(10.0)
    t = 10.0
    while t < 11.0:
        t += 0.01
        wd.feed(t, t)
        assert wd.check(t + 0.005) is None
    # when nothing comes for 0.29 s it holds, and at 0.31 s it trips, naming the silence
    assert wd.check(t + 0.29) is None
    reason = wd.check(t + 0.31)
    assert reason is not None and reason.startswith("setpoints stopped") and "310 ms" in reason


def test_the_first_setpoint_gets_a_full_timeout_after_arming() -> None:
    wd = SetpointWatchdog(0.5)
    wd.arm(0.0)
    assert wd.check(0.49) is None
    assert wd.check(0.51) is not None


def test_stale_setpoints_trip_even_while_they_keep_coming() -> None:
    # given a loop that keeps calling but re-sends a command computed at t=5.0 (frozen upstream)
    wd = SetpointWatchdog(0.3)
    wd.arm(5.0)
    for k in range(1, 40):
        now = 5.0 + 0.01 * k
        wd.feed(now, 5.0)
        reason = wd.check(now)
        if now - 5.0 < 0.3 - 1e-6:
            assert reason is None
        elif now - 5.0 > 0.3 + 1e-6:
            assert reason is not None and reason.startswith("setpoints stale")
            return
    pytest.fail("stale setpoints never tripped the watchdog")


def test_disarm_stops_watching() -> None:
    wd = SetpointWatchdog(0.1)
    wd.arm(0.0)
    wd.disarm()
    assert not wd.armed
    assert wd.check(10.0) is None


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_watchdog_timeout_must_be_positive_and_finite(bad: float) -> None:
    with pytest.raises(ConfigError, match="watchdog timeout"):
        SetpointWatchdog(bad)


# ----------------------------------------------------------------------------- time map


def test_time_map_takes_the_fastest_frame_as_the_latency_floor() -> None:
    # given a vehicle clock 1000 s behind ours and transport delays of 1..20 ms (seeded)
    rng = np.random.default_rng(7)
    tm = TimeMap()
    out = []
    for k in range(2000):
        vt = 0.004 * k
        arrival = vt + 1000.0 + 0.001 + rng.uniform(0.0, 0.019)
        local = tm.to_local(vt, arrival)
        assert local <= arrival
        out.append(local - (vt + 1000.0))
    # then once the rate is measured (3 s of 1 s bins) the mapping is within the floor (1 ms) +
    # the creep allowance; before that the map allows the full 5 % creep (up to ~half the jitter)
    early = np.array(out[200:750])
    assert np.all(early >= 0.0005) and np.all(early <= 0.01)
    late = np.array(out[1000:])
    assert np.all(late >= 0.0005) and np.all(late <= 0.0025)
    assert tm.rate == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("rate", [0.95, 0.97, 0.98, 1.0, 1.03, 1.05])
def test_time_map_follows_a_clock_up_to_5_percent_off(rate: float) -> None:
    # given a SITL clock running at `rate` x wall time (PX4 v1.15 SIH: 0.977-0.983) and jittery transport
    rng = np.random.default_rng(3)
    tm = TimeMap()
    worst_late = 0.0
    for k in range(6000):  # 60 s at 100 Hz
        local_t = 0.01 * k
        vt = 50.0 + local_t * rate
        arrival = local_t + 0.001 + rng.exponential(0.002)
        mapped = tm.to_local(vt, arrival)
        assert mapped <= arrival
        if k > 100:
            worst_late = max(worst_late, local_t - mapped)  # how far behind the sample time the map is
    # then the mapped time never falls behind by more than a few ms (the IMU stays fresh: 0.2 s)
    assert worst_late < 0.01
    # and the measured rate is reported
    assert tm.rate == pytest.approx(rate, abs=1e-3)
    assert tm.rate_known
    assert tm.offset_s == pytest.approx(local_t + 0.001 - vt, abs=0.005)


def test_time_map_follows_a_slow_vehicle_clock() -> None:
    # given a vehicle clock running 100 ppm slow (offset grows by 0.1 ms per second)
    tm = TimeMap()
    err = 0.0
    for k in range(20000):
        local_t = 0.01 * k
        vt = local_t * (1.0 - 1e-4)
        arrival = local_t + 0.002
        err = local_t - tm.to_local(vt, arrival)
    # then the mapped time tracks it without falling behind (200 ppm creep > 100 ppm drift)
    assert abs(err) < 0.003


def test_time_map_restarts_after_a_vehicle_reboot() -> None:
    tm = TimeMap()
    tm.to_local(500.0, 1500.0)
    # vehicle rebooted: its clock restarts at 0 while ours moved on by 10 s
    assert tm.to_local(0.5, 1510.0) == pytest.approx(1510.0)


# ----------------------------------------------------------------------------- URLs


@pytest.mark.parametrize(
    ("url", "device", "baud"),
    [
        ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", 0),
        ("udpin://:14540", "udpin:0.0.0.0:14540", 0),
        ("udp://:14540", "udpin:0.0.0.0:14540", 0),
        ("udpout://192.168.1.5:14580", "udpout:192.168.1.5:14580", 0),
        ("udpout://:14580", "udpout:127.0.0.1:14580", 0),
        ("tcpout://10.0.0.2:5760", "tcp:10.0.0.2:5760", 0),
        ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760", 0),
        ("serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0", 57600),
        ("serial_flowcontrol:///dev/ttyACM0:921600", "/dev/ttyACM0", 921600),
    ],
)
def test_mavsdk_urls_translate_to_pymavlink(url: str, device: str, baud: int) -> None:
    assert mavsdk_url_to_pymavlink(url) == (device, baud)


@pytest.mark.parametrize(
    "url",
    [
        "udpin://0.0.0.0",
        "udpin://h:0",
        "udpin://h:70000",
        "bogus://x:1",
        "serial:///dev/ttyUSB0",
        "/dev/ttyUSB0",
    ],
)
def test_bad_mavsdk_urls_are_config_errors(url: str) -> None:
    with pytest.raises(ConfigError):
        mavsdk_url_to_pymavlink(url)


def test_pymavlink_devices_pass_through_with_optional_baud() -> None:
    assert pymavlink_device("udpout:127.0.0.1:14540") == ("udpout:127.0.0.1:14540", 115200)
    assert pymavlink_device("/dev/ttyUSB0,57600") == ("/dev/ttyUSB0", 57600)
    assert pymavlink_device("udpin://0.0.0.0:14540") == ("udpin:0.0.0.0:14540", 0)
    with pytest.raises(ConfigError):
        pymavlink_device("/dev/ttyUSB0,fast")
