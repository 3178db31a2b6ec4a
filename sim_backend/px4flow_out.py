"""The simulated PX4FLOW's MAVLink output, as both simulated vehicles send it on their ``--flow`` link.

What a real PX4FLOW sends (the public firmware, github.com/PX4/Flow, ``src/modules/flow``):

- system 81, component 50, sensor id 77 (``settings.c`` defaults SYS_ID, SYS_COMP_ID,
  SENSOR_ID);
- a 1 Hz HEARTBEAT of type MAV_TYPE_GENERIC, autopilot MAV_AUTOPILOT_GENERIC (``settings.c``
  defaults SYS_TYPE and SYS_AP_TYPE), base mode, custom mode and system status all 0
  (``communication.c`` ``communication_system_state_send``);
- OPTICAL_FLOW_RAD with the integration time in us, the integrated flow and gyro angles, the
  time since the sonar reading and the sonar distance in metres (``main.c``).

The firmware puts its sonar only inside the flow message; PX4 expects a MAVLink flow sensor to
come with a DISTANCE_SENSOR (PX4 user guide, "Optical Flow"), so every simulated sonar sample also
goes out as one: centimetres rounded to the nearest, ultrasound, facing down.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable
from typing import Any

from drivers.px4_watchdog import mavlink2, open_mavlink
from flightstack.core.types import FlowSample, RangeSample

FLOW_SYSID = 81  # PX4FLOW firmware defaults (settings.c; docs/protocols.md#px4flow-mavlink)
FLOW_COMPID = 50
FLOW_SENSOR_ID = 77
HEARTBEAT_PERIOD_S = 1.0
FLOW_TEMPERATURE_CDEG = 2500  # the camera's gyro temperature, cdegC (a constant 25 degC here)


def _cm(m: float) -> int:
    """Metres as whole centimetres (nearest) within uint16; not finite or not positive -> 0."""
    cm = round(m * 100.0) if math.isfinite(m) and m > 0 else 0
    return max(0, min(cm, 65535))


class SimPx4Flow:
    """Sends simulator flow and sonar samples as a PX4FLOW would, on an open pymavlink ``conn``.

    ``emit(t_s, flows, ranges)`` sends the sonar samples first (each a DISTANCE_SENSOR), then the
    flow samples (each an OPTICAL_FLOW_RAD, ``time_delta_distance_us`` counted from the newest
    sonar sample so far), then the heartbeat when one is due. A send that fails (nobody listening
    yet: ECONNREFUSED on loopback UDP) is counted in ``errors``, like a camera on an unplugged port.
    """

    def __init__(self, conn: Any) -> None:
        self._conn = conn
        self._last_range: RangeSample | None = None
        self._next_hb_s = 0.0
        self.sent = 0
        self.errors = 0

    @classmethod
    def open(cls, url: str) -> SimPx4Flow:
        """Open ``url`` (a pymavlink device) as the camera; raises BackendUnreachable."""
        return cls(open_mavlink(url, source_system=FLOW_SYSID, source_component=FLOW_COMPID))

    def _send(self, msg: Any) -> None:
        try:
            self._conn.mav.send(msg)
            self.sent += 1
        except OSError:
            self.errors += 1

    def emit(self, t_s: float, flows: Iterable[FlowSample], ranges: Iterable[RangeSample]) -> None:
        for r in ranges:
            self._send(
                mavlink2.MAVLink_distance_sensor_message(
                    int(r.timestamp_s * 1000.0) & 0xFFFFFFFF,
                    _cm(r.min_distance_m),
                    _cm(r.max_distance_m),
                    _cm(r.distance_m),
                    mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND,
                    0,
                    mavlink2.MAV_SENSOR_ROTATION_PITCH_270,
                    255,
                )
            )
            self._last_range = r
        for f in flows:
            rng = self._last_range
            dt_dist = int(max(0.0, f.timestamp_s - rng.timestamp_s) * 1e6) if rng is not None else 0
            self._send(
                mavlink2.MAVLink_optical_flow_rad_message(
                    int(f.timestamp_s * 1e6),
                    FLOW_SENSOR_ID,
                    round(f.integration_time_s * 1e6),
                    f.integrated_x_rad,
                    f.integrated_y_rad,
                    f.integrated_xgyro_rad,
                    f.integrated_ygyro_rad,
                    f.integrated_zgyro_rad,
                    FLOW_TEMPERATURE_CDEG,
                    int(f.quality),
                    dt_dist,
                    f.distance_m if f.distance_m > 0 else -1.0,
                )
            )
        if t_s >= self._next_hb_s:
            self._next_hb_s = t_s + HEARTBEAT_PERIOD_S
            self._send(
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GENERIC,
                    mavlink2.MAV_AUTOPILOT_GENERIC,
                    0,
                    0,
                    mavlink2.MAV_STATE_UNINIT,
                    3,
                )
            )

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._conn.close()
