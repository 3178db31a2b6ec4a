"""Issue 15 item 3: the backend follows a vehicle clock running up to 5 % off wall time.

The simulated PX4 vehicle's clock is skewed by +-3 % (PX4 v1.15 SITL ran at 0.977-0.983x); over
a flight-length stretch the mapped IMU times must stay fresh on the flight clock (the runtime's
``imu_stale`` limit for PX4 is 0.2 s) and ``link_stats`` must report the measured rate.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any

import pytest

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("skew", [0.97, 1.03])
async def test_imu_stays_fresh_with_the_vehicle_clock_skewed(
    skew: float, vehicles: Callable[..., Any], backends: Callable[..., Any]
) -> None:
    v = vehicles(extra=["--clock-skew", str(skew), "--sitl-profile"])
    b = backends(v)
    await b.connect()
    worst_age = 0.0
    t_end = time.monotonic() + 12.0
    seq = b.imu.seq
    n = 0
    while time.monotonic() < t_end:
        await b.imu.wait_newer(seq)
        seq = b.imu.seq
        imu = b.imu.get()
        assert imu is not None
        age = time.monotonic() - imu.timestamp_s
        if n > 50:
            worst_age = max(worst_age, age)
        n += 1
        await asyncio.sleep(0)
    st = b.link_stats()
    link = b.link.get()
    print(f"skew {skew}: worst IMU age {worst_age * 1e3:.1f} ms, rate {st['clock_rate']:.4f}, "
          f"offset {st['clock_offset_s']:.3f} s, ATTITUDE {st.get('rx_ATTITUDE_hz', 0):.0f} Hz, "
          f"mode {link.vehicle_mode if link else '?'}")
    # without following the rate, a 3 % skew puts the IMU 0.36 s behind after 12 s
    assert worst_age < 0.05
    assert st["clock_rate"] == pytest.approx(skew, abs=2e-3) and st["clock_rate_known"] == 1.0
    # the SITL profile: boots in HOLD, ATTITUDE at PX4's 100 Hz, no RC_CHANNELS without an RC
    assert link is not None and link.vehicle_mode == "HOLD" and link.landed_state == "on_ground"
    assert 80.0 <= st["rx_ATTITUDE_hz"] <= 115.0
