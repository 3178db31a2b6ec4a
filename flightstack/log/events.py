"""Event names and the ``detail`` format of the events sidecar (``LOG.events.csv``).

The sidecar has the header ``t_s,event,detail``; ``t_s`` is mission time [s]. ``detail`` is a
name followed by optional ``key=value`` tokens separated by spaces, for example::

    disturbance_on,  "case3a_x point=pitch_ref kind=step axis=x"
    mode,            "hold reason=flow_lost"

The report parses disturbance events with ``parse_detail``: the name pairs ``disturbance_on``
with ``disturbance_off``, and ``axis=`` (or else ``point=``) tells it which position error the
disturbance drives. Pure code: no I/O.
"""

from __future__ import annotations

import re

EVENT_MODE = "mode"  # detail: "<new mode> reason=<why>"
EVENT_FAILSAFE = "failsafe"  # detail: "<reason> action=<action>"
EVENT_DISTURBANCE_ON = "disturbance_on"  # detail: disturbance_detail(...)
EVENT_DISTURBANCE_OFF = "disturbance_off"
EVENT_FAULT_ON = "fault_on"  # detail: "<fault name> ..."
EVENT_FAULT_OFF = "fault_off"
EVENT_PILOT = "pilot"  # detail: "<action> ..."
EVENT_MISSION_START = "mission_start"
EVENT_MISSION_END = "mission_end"
EVENT_SEGMENT = "segment"  # detail: "<segment name> index=<i>"

# Which position axis a disturbance at each injection point (core/disturbances.py) drives:
# the x position controller outputs the pitch reference and the y controller the roll
# reference (paper Sec 5.3, Case III), so pitch disturbances show up in x and roll in y.
AXIS_BY_POINT: dict[str, str] = {
    "pitch_ref": "x",
    "tau_pitch": "x",
    "force_x": "x",
    "roll_ref": "y",
    "tau_roll": "y",
    "force_y": "y",
    "force_z": "z",
    "tau_yaw": "yaw",
}
AXES = ("x", "y", "z", "xy", "yaw")

_UNSAFE = re.compile(r"[\s=,\"]+")


def _token(text: str) -> str:
    # Whitespace, '=' , ',' and quotes would break the space-separated key=value format.
    return _UNSAFE.sub("_", text) or "_"


def format_detail(name: str, **fields: object) -> str:
    """Build a detail string ``"name k1=v1 k2=v2"``.

    Parameters
    ----------
    name : str
        the subject (disturbance name, new mode, failsafe reason); characters that would break
        the format (whitespace, ``=``, ``,``, quotes) are replaced by ``_``
    **fields : object
        ``key=value`` pairs; floats are written with ``repr``, other values with ``str``; ``None``
        values are left out
    """
    parts = [_token(name)]
    for key, value in fields.items():
        if value is None:
            continue
        text = repr(value) if isinstance(value, float) else str(value)
        parts.append(f"{_token(key)}={_token(text)}")
    return " ".join(parts)


def parse_detail(detail: str) -> tuple[str, dict[str, str]]:
    """Split a detail string into its name and its ``key=value`` fields.

    The name is the first token without ``=`` (empty if there is none); later tokens without
    ``=`` are ignored.
    """
    name = ""
    fields: dict[str, str] = {}
    for tok in detail.split():
        if "=" in tok:
            key, _, value = tok.partition("=")
            fields[key] = value
        elif not name:
            name = tok
    return name, fields


def disturbance_detail(name: str, point: str, *, kind: str | None = None, axis: str | None = None) -> str:
    """Detail for ``disturbance_on``/``disturbance_off`` events, in the format the report parses.

    Parameters
    ----------
    name : str
        the disturbance's name (pairs the on and off events)
    point : str
        injection point (core/disturbances.py INJECTION_POINTS)
    kind : str, optional
        ``step`` or ``sinusoid``
    axis : str, optional
        affected axis; by default derived from ``point`` via AXIS_BY_POINT
    """
    return format_detail(
        name, point=point, kind=kind, axis=axis if axis is not None else AXIS_BY_POINT.get(point)
    )


def disturbance_axis(fields: dict[str, str]) -> str:
    """Affected axis of a parsed disturbance detail: ``axis=`` if valid, else from ``point=``,
    else ``"xy"`` (the report then uses the horizontal distance error)."""
    axis = fields.get("axis")
    if axis in AXES:
        return axis
    return AXIS_BY_POINT.get(fields.get("point", ""), "xy")
