"""The AscTec emulator's simulated PX4FLOW on its MAVLink link (--flow URL), read with pymavlink."""

from __future__ import annotations

import time

import pytest
from asctec_helpers import free_udp_port
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sim_backend.config import default_sim_config

pytestmark = pytest.mark.timeout(60)


def test_flow_link_carries_optical_flow_rad_and_distance_sensor(emulator):
    port = free_udp_port()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    rx.mav = mavlink2.MAVLink(rx, srcSystem=250)
    rx.mav.robust_parsing = True
    try:
        emulator("ll", 57600, extra=("--flow", f"udpout:127.0.0.1:{port}"))
        seen: dict[str, list] = {"OPTICAL_FLOW_RAD": [], "DISTANCE_SENSOR": [], "HEARTBEAT": []}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            m = rx.recv_match(blocking=True, timeout=0.2)
            if m is not None and m.get_type() in seen:
                seen[m.get_type()].append((time.monotonic(), m))
        flows = [m for _, m in seen["OPTICAL_FLOW_RAD"]]
        ranges = [m for _, m in seen["DISTANCE_SENSOR"]]
        assert seen["HEARTBEAT"], "no heartbeat from the PX4FLOW"
        hb = seen["HEARTBEAT"][0][1]
        assert hb.get_srcSystem() == 81 and hb.get_srcComponent() == 50
        sensors = default_sim_config().sensors
        # the first second may be lost while the receiver starts: judge the rate on the rest
        span = seen["OPTICAL_FLOW_RAD"][-1][0] - seen["OPTICAL_FLOW_RAD"][0][0]
        assert (len(flows) - 1) / span == pytest.approx(sensors.flow_rate_hz, rel=0.3)
        f = flows[-1]
        assert f.sensor_id == 77
        assert f.integration_time_us == pytest.approx(1e6 / sensors.flow_rate_hz, rel=0.2)
        assert abs(f.integrated_x) < 0.01 and abs(f.integrated_y) < 0.01  # standing still
        assert ranges, "no DISTANCE_SENSOR"
        r = ranges[-1]
        assert r.orientation == mavlink2.MAV_SENSOR_ROTATION_PITCH_270
        assert r.min_distance == round(sensors.sonar_min_m * 100) and r.max_distance == round(
            sensors.sonar_max_m * 100
        )
        assert 0 <= r.current_distance <= r.max_distance  # cm; on the ground the sonar is below its minimum
    finally:
        rx.close()
