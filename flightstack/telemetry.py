"""Live telemetry to a ground station: MAVLink NAMED_VALUE_FLOAT, DEBUG_VECT and STATUSTEXT.

What goes out (docs/telemetry.md has the list and how to see it in QGroundControl's MAVLink
Inspector and PlotJuggler's MAVLink input):

- HEARTBEAT at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER), so a ground station lists the stack;
- at ``rate_hz``, from the flight log's rows: NAMED_VALUE_FLOAT for scalars (``mode``, ``flow_q``,
  ``range``, ``thrust``, ``loop_dt``) and DEBUG_VECT triples for the references (``ref``), the
  estimate (``pos``, ``vel``), tracking errors (``err``), the position and attitude UDE estimates
  (``ude_pos``, ``ude_att``), attitude and its references (``att``, ``att_ref``) and the torques
  (``tau``);
- STATUSTEXT for every mode change, failsafe, pilot or operator action and error event, and for
  the standby daemon's own state changes.

It taps the flight log (:class:`TappedLog` wraps the writer the runtime already feeds: every row
and event passes through it), so the runtime needs no change. Sends are non-blocking UDP
datagrams (pymavlink ``udpout``), at most a few per position-loop tick; a send error is counted,
never raised into the control loop. MAVLink 2 signing with the configured key when given.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_SEVERITY = {"error": 3, "warning": 4, "notice": 5, "info": 6}
STATUSTEXT_MAX_CHARS = 50  # MAVLink STATUSTEXT text field
NAME_MAX_CHARS = 10  # NAMED_VALUE_FLOAT / DEBUG_VECT name field
HEARTBEAT_PERIOD_S = 1.0
MODE_CODES = {"disarmed": 0, "armed": 1, "takeoff": 2, "mission": 3, "hold": 4, "land": 5, "manual": 6,
              "emergency": 7}

#: DEBUG_VECT name -> the three log columns it carries
VECTORS: dict[str, tuple[str, str, str]] = {
    "ref": ("x_ref_m", "y_ref_m", "z_ref_m"),
    "pos": ("x_m", "y_m", "z_m"),
    "vel": ("vx_m_s", "vy_m_s", "vz_m_s"),
    "ude_pos": ("ude_x_m_s2", "ude_y_m_s2", "ude_z_m_s2"),
    "ude_att": ("ude_roll_rad_s2", "ude_pitch_rad_s2", "ude_yaw_rad_s2"),
    "att": ("roll_rad", "pitch_rad", "yaw_rad"),
    "att_ref": ("roll_ref_rad", "pitch_ref_rad", "yaw_ref_rad"),
    "tau": ("tau_roll_nm", "tau_pitch_nm", "tau_yaw_nm"),
}
#: NAMED_VALUE_FLOAT name -> log column
SCALARS: dict[str, str] = {"thrust": "thrust_n", "flow_q": "flow_quality", "range": "range_m"}
#: derived values: "err" (ref - estimate, DEBUG_VECT), "mode" (MODE_CODES), "loop_dt" (row spacing)
EVENTS_AS_TEXT = ("mode", "failsafe", "pilot", "operator", "error", "prearm", "takeoff", "land", "link")


class TelemetryLink:
    """A pymavlink ``udpout`` (or any pymavlink URL) sender with its counters.

    Parameters
    ----------
    url : str
        e.g. ``udpout:192.168.1.10:14550`` (QGroundControl's default port)
    rate_hz : float
        how often rows are sent (the log's rows come at 100 Hz)
    system_id, component_id : int
        our MAVLink ids (default 1 / 191 MAV_COMP_ID_ONBOARD_COMPUTER)
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: every frame goes out signed
    """

    def __init__(self, url: str, *, rate_hz: float = 10.0, system_id: int = 1, component_id: int = 191,
                 signing_key: bytes | None = None) -> None:
        from pymavlink import mavutil

        self.url = url
        self.rate_hz = float(rate_hz)
        self._conn: Any = mavutil.mavlink_connection(url, source_system=system_id,
                                                     source_component=component_id)
        if signing_key is not None:
            self._conn.setup_signing(bytes(signing_key), sign_outgoing=True)
        self._mav = self._conn.mav
        self._boot = time.monotonic()
        self._last_hb_s = -math.inf
        self._next_row_t_s = -math.inf
        self._last_row_t_s: float | None = None
        self.counts = {"sent": 0, "errors": 0, "rows": 0, "texts": 0}

    def _ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def _send(self, msg: Any) -> None:
        try:
            self._mav.send(msg)
            self.counts["sent"] += 1
        except OSError:
            self.counts["errors"] += 1

    def heartbeat(self, *, armed: bool = False) -> None:
        flags = 128 if armed else 0  # MAV_MODE_FLAG_SAFETY_ARMED
        hb = self._mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, flags, 0, 4)
        self._send(hb)
        self._last_hb_s = time.monotonic()

    def maybe_heartbeat(self, *, armed: bool = False) -> None:
        if time.monotonic() - self._last_hb_s >= HEARTBEAT_PERIOD_S:
            self.heartbeat(armed=armed)

    def text(self, text: str, severity: str = "info") -> None:
        """STATUSTEXT (cut to 50 characters: the field's size)."""
        t = text.replace("\n", " ")[:STATUSTEXT_MAX_CHARS].encode("utf-8", "replace")[:STATUSTEXT_MAX_CHARS]
        self._send(self._mav.statustext_encode(MAV_SEVERITY.get(severity, 6), t))
        self.counts["texts"] += 1

    def value(self, name: str, v: float) -> None:
        self._send(self._mav.named_value_float_encode(self._ms(), name[:NAME_MAX_CHARS].encode(), float(v)))

    def vector(self, name: str, x: float, y: float, z: float) -> None:
        self._send(self._mav.debug_vect_encode(name[:NAME_MAX_CHARS].encode(), self._ms() * 1000,
                                               float(x), float(y), float(z)))

    def row(self, columns: Sequence[str], index: dict[str, int], values: Sequence[Any]) -> None:
        """One log row: sent when ``rate_hz`` allows (by the row's own ``t_s``)."""
        t = values[0]
        if not isinstance(t, float | int):
            return
        t_s = float(t)
        prev = self._last_row_t_s
        self._last_row_t_s = t_s
        if t_s < self._next_row_t_s:
            return
        self._next_row_t_s = t_s + 1.0 / self.rate_hz
        self.counts["rows"] += 1

        def get(col: str) -> float:
            k = index.get(col)
            v = values[k] if k is not None else None
            return float(v) if isinstance(v, float | int) else math.nan

        for name, cols in VECTORS.items():
            self.vector(name, get(cols[0]), get(cols[1]), get(cols[2]))
        ex, ey = get("x_ref_m") - get("x_m"), get("y_ref_m") - get("y_m")
        self.vector("err", ex, ey, get("z_ref_m") - get("z_m"))
        for name, col in SCALARS.items():
            self.value(name, get(col))
        k = index.get("mode")
        mode = values[k] if k is not None else None
        self.value("mode", float(MODE_CODES.get(str(mode), -1)))
        self.value("loop_dt", (t_s - prev) if prev is not None else math.nan)
        self.value("t_s", t_s)
        self.maybe_heartbeat(armed=mode not in (None, "disarmed"))

    def event(self, t_s: float, event: str, detail: str) -> None:
        if event in EVENTS_AS_TEXT:
            sev = "warning" if event in ("failsafe", "error") else "info"
            self.text(f"{event}: {detail}", sev)

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass


class TappedLog:
    """The flight log writer with a telemetry tap: rows and events go to both; everything else
    (columns, flush, close, meta...) is the writer's. Pass it to ``Flight`` as ``log_writer``."""

    def __init__(self, log: Any, link: TelemetryLink) -> None:
        self._log = log
        self.link = link
        self._index = {name: i for i, name in enumerate(log.columns)}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._log, name)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self._log.columns)

    def write_row(self, values: Sequence[Any]) -> None:
        self._log.write_row(values)
        self.link.row(self._log.columns, self._index, values)

    def event(self, t_s: float, event: str, detail: str = "") -> None:
        self._log.event(t_s, event, detail)
        self.link.event(t_s, event, detail)
