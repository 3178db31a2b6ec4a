"""What both simulated vehicles share: the PX4FLOW output and the scripted pilot (one copy each).

The PX4FLOW frames go over a real loopback UDP link and are decoded with pymavlink.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4_params import Px4Mode
from flightstack.core.errors import ConfigError
from flightstack.core.types import FlowSample, RangeSample
from sim_backend import asctec_vehicle, mavlink_vehicle
from sim_backend.pilot_script import ScriptedPilot
from sim_backend.px4flow_out import SimPx4Flow


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_both_vehicles_send_the_px4flow_frames_as_the_firmware_does() -> None:
    port = _free_udp_port()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    rx.mav = mavlink2.MAVLink(rx, srcSystem=250)
    out = SimPx4Flow.open(f"udpout:127.0.0.1:{port}")
    try:
        rng = RangeSample(1.0, 1.234999, 0.3, 5.0)
        flow = FlowSample(1.02, 0.01, 0.001, -0.002, 0.0005, 0.0, 0.0, 1.23, 200)
        out.emit(1.02, [flow], [rng])
        got: dict[str, object] = {}
        deadline = time.monotonic() + 2.0
        while len(got) < 3 and time.monotonic() < deadline:
            m = rx.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                got[m.get_type()] = m
    finally:
        out.close()
        rx.close()
    hb, ds, of = got["HEARTBEAT"], got["DISTANCE_SENSOR"], got["OPTICAL_FLOW_RAD"]
    # PX4/Flow settings.c and communication.c: sysid 81, compid 50, MAV_TYPE_GENERIC,
    # MAV_AUTOPILOT_GENERIC, base mode / custom mode / system status 0
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (81, 50)  # type: ignore[attr-defined]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (  # type: ignore[attr-defined]
        mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 0
    )
    # the sonar in whole centimetres, nearest
    assert (ds.current_distance, ds.min_distance, ds.max_distance) == (123, 30, 500)  # type: ignore[attr-defined]
    assert of.sensor_id == 77 and of.integration_time_us == 10000  # type: ignore[attr-defined]
    assert of.time_delta_distance_us == 20000  # type: ignore[attr-defined]  # since the sonar sample
    assert out.sent == 3 and out.errors == 0
    # one implementation behind both vehicles
    assert mavlink_vehicle.SimPx4Flow is SimPx4Flow and asctec_vehicle.SimPx4Flow is SimPx4Flow


def test_one_pilot_script_parser_with_each_vehicles_actions() -> None:
    px4 = mavlink_vehicle.normalize_pilot_script([(2.0, "mode:hold"), (1.0, "sticks:2,0,0,0.5")])
    assert [(s.t_s, s.kind) for s in px4] == [(1.0, "sticks"), (2.0, "mode")]
    assert px4[0].sticks == (1.0, 0.0, 0.0, 0.5) and px4[1].mode is Px4Mode.HOLD
    asc = asctec_vehicle.normalize_pilot_script([(1.0, "take_over"), (0.5, "die")])
    assert [(s.t_s, s.action) for s in asc] == [(0.5, "unplug"), (1.0, "serial_enable_off")]
    assert type(px4[0]) is type(asc[0])
    with pytest.raises(ConfigError, match="AscTec pilot action"):
        asctec_vehicle.normalize_pilot_script([(1.0, "mode:hold")])  # no flight modes on the AscTec
    with pytest.raises(ConfigError, match="unknown pilot action"):
        mavlink_vehicle.normalize_pilot_script([(1.0, "unplug")])


def test_scripted_pilot_hands_out_each_step_once_in_order() -> None:
    pilot = ScriptedPilot(mavlink_vehicle.normalize_pilot_script([(1.0, "take_over"), (2.0, "release")]))
    assert pilot.due(0.5) == [] and pilot.pending
    assert [s.kind for s in pilot.due(2.5)] == ["take_over", "release"]
    assert pilot.due(3.0) == [] and not pilot.pending
    pilot.request("take_over")
    pilot.request("release")
    assert pilot.take_requests() == ["take_over", "release"] and pilot.take_requests() == []
