"""docs/missions.md documents every key the schema accepts (and names every limit)."""

from __future__ import annotations

import re
from pathlib import Path

from flightstack.mission import limits as L
from flightstack.mission.schema import KEYS, SEGMENT_KEYS
from flightstack.mission.spec import FAULT_NAMES, PILOT_ACTIONS, SEGMENT_KINDS

DOC = (Path(__file__).resolve().parents[3] / "docs" / "missions.md").read_text()
# identifiers written in code spans: `key`, `{x_m, y_m}`, `a` / `b`
_PROSE = re.sub(r"```.*?```", "", DOC, flags=re.S)
CODE_WORDS = {
    w for span in re.findall(r"`([^`]+)`", _PROSE) for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", span)
}


def test_every_schema_key_is_documented() -> None:
    keys = {k for ks in KEYS.values() for k in ks} | {k for ks in SEGMENT_KEYS.values() for k in ks}
    keys |= set(SEGMENT_KINDS) | set(PILOT_ACTIONS) | set(FAULT_NAMES) | set(KEYS)
    keys = {k for k in keys if "." not in k}
    missing = sorted(k for k in keys if k not in CODE_WORDS)
    assert missing == []


def test_limits_and_defaults_in_the_doc_match_the_code() -> None:
    for text in (
        f"| horizontal speed | {L.MAX_SPEED_M_S:g} m/s |",
        f"| acceleration | {L.MAX_ACCEL_M_S2:g} m/s^2 |",
        f"| tilt (from the reference acceleration) | {L.MAX_TILT_DEG:g} deg |",
        f"| flight altitude | {L.MIN_FLIGHT_ALTITUDE_M:g} to {L.MAX_FLIGHT_ALTITUDE_M:g} m |",
        f"| geofence margin | {L.GEOFENCE_MARGIN_M:g} m |",
        f"| mission duration | {L.MAX_MISSION_DURATION_S:g} s |",
        f"| `climb_speed_m_s` | m/s | {L.DEFAULT_CLIMB_SPEED_M_S:g} |",
        f"| `descent_speed_m_s` | m/s | {L.DEFAULT_DESCENT_SPEED_M_S:g} |",
        f"| `touchdown_thrust_frac` | | {L.TOUCHDOWN_THRUST_FRAC:g} |",
        f"| `touchdown_dwell_s` | s | {L.TOUCHDOWN_DWELL_S:g} |",
        f"down to {L.LAND_REF_FLOOR_M:.1f} m below it",
    ):
        assert text in DOC, text
