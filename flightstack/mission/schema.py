"""Mission files: YAML -> validated, frozen :class:`MissionSpec` (SI, NED, radians).

``load_mission(path)`` reads the file safely (``yamlsafe.py``: bounded size, aliases and
depth, no object tags), checks every key against the schema (docs/missions.md is its
reference page) and every number against the vehicle's limits (``limits.py``), builds the
nominal trajectory once to check what only the whole flight shows (speeds of circles, the
geofence, the timeline that disturbances, faults, pilot events and expectation windows must
fall into), and returns the spec. Any problem raises
:class:`~flightstack.core.errors.ConfigError` whose text is one line ``FILE:LINE: KEY: problem``.

Conventions the file follows (docs/missions.md):
- positions are relative to the take-off point, NED: ``x_m`` north, ``y_m`` east, ``z_m``
  down (negative up); ``altitude_m: 0.7`` is the convenience for ``z_m: -0.7``;
- every key carries its unit; angles are given in degrees in keys ending ``_deg`` and are
  converted to radians here, once;
- mission time ``t_s`` is 0 when the take-off starts; every time in the file (disturbances,
  faults, pilot, expectation windows) is on that clock, as in the flight log.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from types import MappingProxyType
from typing import Any

from flightstack.core.disturbances import INJECTION_POINTS, Disturbance
from flightstack.core.errors import ConfigError
from flightstack.mission import limits as L
from flightstack.mission.spec import (
    DIRECTIONS,
    ESTIMATOR_MODES,
    FAULT_FIELDS,
    FAULT_NAMES,
    FEEDFORWARDS,
    GUST_TAU_RANGE_S,
    LOOP_CONTROLLERS,
    PARAM_SETS,
    PILOT_ACTIONS,
    RC_POLICIES,
    SEGMENT_KINDS,
    SENSOR_PROFILES,
    AttitudeLimits,
    AxisLimits,
    CircleSegment,
    ControllerSpec,
    DisturbanceLimits,
    EstimatorSpec,
    EventExpectation,
    Expectations,
    FaultSpec,
    FigureEightSegment,
    Geofence,
    GotoSegment,
    HoverSegment,
    LandSegment,
    LineSegment,
    MismatchSpec,
    MissionSpec,
    PayloadChange,
    PilotEvent,
    Point,
    Segment,
    SimSpec,
    StepSegment,
    TakeoffSegment,
    TrackingLimits,
    TurnSegment,
    WaypointsSegment,
    WholeFlightLimits,
    Window,
)
from flightstack.mission.trajectory import (
    FigureEightCurve,
    Trajectory,
    build_trajectory,
    ground_contact_time,
)
from flightstack.mission.yamlsafe import Mapping, Value, key_lines, read_document
from flightstack.vehicle.file import vehicle_from_value
from flightstack.vehicle.model import VehicleModel

__all__ = ["load_mission", "parse_mission", "MissionSpec", "nominal_trajectory", "KEYS", "SEGMENT_KEYS"]

NAME_RE = re.compile(r"[A-Za-z0-9_.\-]+")
DETAIL_RE = re.compile(r"[A-Za-z0-9_.:>\- ]*[A-Za-z0-9_]")  # event detail text to look for
OVERRIDE_RE = re.compile(r"(x|y|z|roll|pitch|yaw)\.[A-Za-z][A-Za-z0-9_]*")  # T_s, Q: as the sets spell them
_LIMIT_KEYS = ("rmse_m", "max_error_m", "rmse_true_m", "max_error_true_m", "rmse_deg", "max_error_deg")
# Every mapping of the schema and the keys it admits (docs/missions.md documents each one; a
# test checks that it does). Segment options are in SEGMENT_KEYS.
KEYS: dict[str, tuple[str, ...]] = {
    "mission": ("name", "description", "vehicle", "sensors", "controller", "estimator", "segments",
                "disturbances", "geofence", "expect", "pilot", "faults", "sim", "seed", "rc"),
    "controller": ("position", "attitude", "params", "feedforward", "overrides"),
    "estimator": ("mode", "source"),
    "geofence": ("x_m", "y_m", "radius_m", "max_altitude_m"),
    "point": ("x_m", "y_m", "z_m", "altitude_m", "yaw_deg"),
    "centre": ("x_m", "y_m"),
    "disturbances": ("name", "point", "kind", "start_s", "end_s", "frequency_hz", "phase_deg")
    + tuple(f"{q}_{u}" for q in ("magnitude", "amplitude") for u in ("deg", "nm", "n")),
    "pilot": ("t_s", "action", "roll_norm", "pitch_norm", "yaw_norm", "throttle_norm"),
    "faults": ("name", "start_s", "end_s", "value", "motor", "gyro_rad_s", "accel_m_s2"),
    "expect": ("no_failsafe", "failsafe", "window_s", "limits", "disturbances", "events", "whole_flight")
    + _LIMIT_KEYS,
    "expect.whole_flight": ("max_excursion_true_m", "max_excursion_m", "max_outside_fence_true_m",
                            "max_altitude_true_m", "max_touchdown_speed_m_s", "max_divergence_m",
                            "min_airborne_s"),
    "expect.limits": ("window_s",) + _LIMIT_KEYS,
    "expect.disturbances": ("name", "min_peak_m", "max_peak_m", "max_recovery_s"),
    "expect.events": ("event", "detail", "window_s"),
    "expect.axes_m": ("x", "y", "z"),
    "expect.axes_deg": ("roll", "pitch", "yaw"),
    "sim": ("wind_ned_m_s", "gust_sigma_m_s", "gust_tau_s", "mismatch", "ground_texture_norm",
            "lighting_norm", "payload_change", "battery_sag"),
    "sim.mismatch": ("mass_frac", "inertia_frac", "thrust_constant_frac"),
    "sim.payload_change": ("t_s", "mass_kg"),
}  # fmt: skip
MAX_SEGMENTS = 1000
MAX_LIST = 1000
SAMPLE_DT_S = 0.02  # the whole-trajectory check samples at 50 Hz
TOL = 1e-6  # relative slack on limit checks of sampled values


def load_mission(path: str | Path) -> MissionSpec:
    """Read and validate a mission file.

    Parameters
    ----------
    path : str | Path
        the mission YAML file

    Returns
    -------
    MissionSpec
        the validated mission, SI units, NED, take-off relative

    Raises
    ------
    ConfigError
        one line ``FILE:LINE: KEY: problem``
    """
    return parse_mission(read_document(path))


def nominal_trajectory(
    spec: MissionSpec, start_x_m: float = 0.0, start_y_m: float = 0.0, start_yaw_rad: float = 0.0
) -> Trajectory:
    """The mission's nominal trajectory from a take-off point (see ``trajectory.py``)."""
    return build_trajectory(spec.segments, start_x_m, start_y_m, start_yaw_rad)


# ============================================================================ small readers


def _opt_num(m: Mapping, key: str, default: float | None = None, **bounds: Any) -> float | None:
    v = m.get(key)
    return default if v is None else v.number(**bounds)


def _num(m: Mapping, key: str, default: float, **bounds: Any) -> float:
    v = m.get(key)
    return default if v is None else v.number(**bounds)


def _opt_str(m: Mapping, key: str, default: str, choices: tuple[str, ...] | None = None) -> str:
    v = m.get(key)
    return default if v is None else v.string(choices)


def _deg(m: Mapping, key: str, lo: float = -360.0, hi: float = 360.0) -> float | None:
    v = m.get(key)
    return None if v is None else math.radians(v.number(lo=lo, hi=hi, unit="deg"))


def _heading(m: Mapping, key: str = "yaw_deg") -> float | None:
    """An absolute heading target [deg] -> rad; inside (-360, 360) (360 would be north again,
    which a relative ``turn`` says unambiguously)."""
    v = m.get(key)
    if v is None:
        return None
    deg = v.number(unit="deg")
    if not -360.0 < deg < 360.0:
        raise v.error(
            f"heading {deg:g} deg is outside (-360, 360) deg (0 north, 90 east); "
            "for a full turn use '- turn: {turn_deg: 360}'"
        )
    return math.radians(deg)


def _name(m: Mapping) -> str:
    v = m.get("name")
    return "" if v is None else v.string(pattern=NAME_RE, max_len=64)


def _window(v: Value, duration_s: float) -> Window:
    a, b = v.number_list(2, lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
    if not b > a:
        raise v.error(f"window end must be after its start (got [{a:g}, {b:g}])")
    if b > duration_s + 1e-9:
        raise v.error(f"window ends at {b:g} s, after the mission's nominal end ({duration_s:.2f} s)")
    return (a, b)


# ============================================================================ geofence


def _geofence(v: Value | None) -> Geofence:
    if v is None:
        return Geofence()
    m = v.mapping(KEYS["geofence"], "fence limits")
    alt = _num(
        m,
        "max_altitude_m",
        L.DEFAULT_FENCE_MAX_ALTITUDE_M,
        lo=L.MIN_FLIGHT_ALTITUDE_M + L.GEOFENCE_MARGIN_M,
        hi=L.MAX_FENCE_ALTITUDE_M,
        unit="m",
    )
    m.exclusive("radius_m", "x_m")
    m.exclusive("radius_m", "y_m")
    rv = m.get("radius_m")
    if rv is not None:
        r = rv.number(lo=2.0 * L.GEOFENCE_MARGIN_M, lo_open=True, hi=L.MAX_FENCE_EXTENT_M, unit="m")
        return Geofence(x_min_m=-r, x_max_m=r, y_min_m=-r, y_max_m=r, radius_m=r, max_altitude_m=alt)
    box: dict[str, float] = {}
    for key in ("x_m", "y_m"):
        kv = m.get(key)
        if kv is None:
            lo, hi = -L.DEFAULT_FENCE_HALF_WIDTH_M, L.DEFAULT_FENCE_HALF_WIDTH_M
        else:
            lo, hi = kv.number_list(2, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
            if not (lo < -L.GEOFENCE_MARGIN_M and hi > L.GEOFENCE_MARGIN_M):
                raise kv.error(
                    f"[min, max] must contain the take-off point (0) with "
                    f"{L.GEOFENCE_MARGIN_M:g} m to spare (got [{lo:g}, {hi:g}])"
                )
        box[key[0] + "_min_m"], box[key[0] + "_max_m"] = lo, hi
    return Geofence(max_altitude_m=alt, **box)


def _check_xy(v: Value, x: float, y: float, fence: Geofence) -> None:
    mg = L.GEOFENCE_MARGIN_M
    if not fence.contains(x, y, 0.0, mg):
        if fence.radius_m is not None:
            raise v.error(
                f"({x:g}, {y:g}) m is outside the geofence (radius {fence.radius_m:g} m, "
                f"less the {mg:g} m margin)"
            )
        raise v.error(
            f"({x:g}, {y:g}) m is outside the geofence (x [{fence.x_min_m:g}, {fence.x_max_m:g}], "
            f"y [{fence.y_min_m:g}, {fence.y_max_m:g}] m, less the {mg:g} m margin)"
        )


# ============================================================================ segments


def _z(m: Mapping, fence: Geofence, *, required: bool) -> float | None:
    """``z_m`` (NED, negative up) or ``altitude_m`` (positive up) -> z [m]; flight altitudes only."""
    key = m.exclusive("z_m", "altitude_m", required=required)
    if key is None:
        return None
    v = m.require(key)
    top = min(L.MAX_FLIGHT_ALTITUDE_M, fence.max_altitude_m - L.GEOFENCE_MARGIN_M)
    if key == "altitude_m":
        alt = v.number(unit="m")
    else:
        alt = -v.number(unit="m")
    if alt < L.MIN_FLIGHT_ALTITUDE_M:
        shown = f"altitude {alt:g} m" if key == "altitude_m" else f"z_m {-alt:g} m (altitude {alt:g} m)"
        raise v.error(
            f"{shown} is below the {L.MIN_FLIGHT_ALTITUDE_M:g} m a flight segment needs "
            f"(sonar dead zone below {L.SONAR_MIN_RANGE_M:g} m; NED z is negative up)"
        )
    if alt > top:
        why = (
            "the geofence's max_altitude_m less its margin"
            if top < L.MAX_FLIGHT_ALTITUDE_M
            else "the highest altitude the sonar supports"
        )
        raise v.error(f"altitude {alt:g} m is above {top:g} m, {why}")
    return -alt


def _speed(m: Mapping, key: str, default: float, hi: float = L.MAX_SPEED_M_S) -> float:
    return _num(m, key, default, lo=0.0, lo_open=True, hi=hi, unit="m/s")


def _accel(m: Mapping) -> float:
    return _num(m, "accel_m_s2", L.DEFAULT_ACCEL_M_S2, lo=L.MIN_ACCEL_M_S2, hi=L.MAX_ACCEL_M_S2, unit="m/s^2")


def _point(v: Value, fence: Geofence, *, allow_yaw: bool) -> Point:
    keys = KEYS["point"] if allow_yaw else tuple(k for k in KEYS["point"] if k != "yaw_deg")
    m = v.mapping(keys, "point coordinates")
    x = m.require("x_m").number(lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    y = m.require("y_m").number(lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    _check_xy(m.require("x_m"), x, y, fence)
    return Point(x_m=x, y_m=y, z_m=_z(m, fence, required=False), yaw_rad=_heading(m) if allow_yaw else None)


SEGMENT_KEYS: dict[str, tuple[str, ...]] = {
    "takeoff": ("name", "altitude_m", "z_m", "climb_speed_m_s", "accel_m_s2"),
    "hover": ("name", "duration_s", "yaw_deg"),
    "goto": ("name", "x_m", "y_m", "z_m", "altitude_m", "speed_m_s", "duration_s", "yaw_deg", "accel_m_s2"),
    "step": ("name", "x_m", "y_m", "z_m", "altitude_m", "hold_s"),
    "turn": ("name", "turn_deg", "yaw_rate_deg_s"),
    "waypoints": ("name", "points", "speed_m_s", "dwell_s", "accel_m_s2"),
    "line": ("name", "start", "end", "speed_m_s", "approach_speed_m_s", "yaw_deg", "accel_m_s2"),
    "circle": (
        "name",
        "centre",
        "z_m",
        "altitude_m",
        "diameter_m",
        "period_s",
        "laps",
        "direction",
        "start_angle_deg",
        "yaw_deg",
        "approach_speed_m_s",
        "accel_m_s2",
    ),
    "figure_eight": (
        "name",
        "centre",
        "z_m",
        "altitude_m",
        "length_m",
        "width_m",
        "axis_deg",
        "period_s",
        "laps",
        "yaw_deg",
        "approach_speed_m_s",
        "accel_m_s2",
    ),
    "land": ("name", "descent_speed_m_s", "accel_m_s2", "touchdown_thrust_frac", "touchdown_dwell_s"),
}


def _centre(m: Mapping, fence: Geofence) -> tuple[float, float]:
    v = m.get("centre")
    if v is None:
        return 0.0, 0.0
    c = v.mapping(KEYS["centre"], "centre coordinates")
    x = _num(c, "x_m", 0.0, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    y = _num(c, "y_m", 0.0, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    return x, y


def _period_checks(v: Value, speed_m_s: float, accel_m_s2: float, what: str) -> None:
    if speed_m_s > L.MAX_SPEED_M_S:
        raise v.error(
            f"{what} at this period needs {speed_m_s:.2f} m/s, above the {L.MAX_SPEED_M_S:g} m/s limit; "
            "make period_s longer"
        )
    tilt = math.degrees(math.atan2(accel_m_s2, L.G_M_S2))
    if accel_m_s2 > L.MAX_ACCEL_M_S2 or tilt > L.MAX_TILT_DEG:
        raise v.error(
            f"{what} at this period needs {accel_m_s2:.2f} m/s^2 ({tilt:.1f} deg tilt), above the "
            f"{L.MAX_ACCEL_M_S2:g} m/s^2 limit; make period_s longer"
        )


def _takeoff(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    z = _z(m, fence, required=True)
    assert z is not None
    return TakeoffSegment(
        name=name,
        line=line,
        z_m=z,
        climb_speed_m_s=_speed(m, "climb_speed_m_s", L.DEFAULT_CLIMB_SPEED_M_S, L.MAX_CLIMB_SPEED_M_S),
        accel_m_s2=_accel(m),
    )


def _hover(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    return HoverSegment(
        name=name,
        line=line,
        duration_s=_num(m, "duration_s", 1.0, lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s"),
        yaw_rad=_heading(m),
    )


def _step(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    sx = _opt_num(m, "x_m", None, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    sy = _opt_num(m, "y_m", None, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    sz = _z(m, fence, required=False)
    if sx is None and sy is None and sz is None:
        raise body.error("a step needs at least one of x_m, y_m, z_m/altitude_m")
    sxv, syv = m.get("x_m"), m.get("y_m")
    if sxv is not None or syv is not None:
        x, y = sx if sx is not None else 0.0, sy if sy is not None else 0.0
        _check_xy(sxv or m.require("y_m"), x, y, fence)
    return StepSegment(
        name=name,
        line=line,
        x_m=sx,
        y_m=sy,
        z_m=sz,
        hold_s=m.require("hold_s", "how long to hold the step [s]").number(
            lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s"
        ),
    )


def _turn(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    tv = m.require("turn_deg", "the relative heading change [deg], positive clockwise from above")
    turn = tv.number(lo=-360.0, hi=360.0, unit="deg")
    if turn == 0.0:
        raise tv.error("a turn of 0 deg does nothing (use hover to wait)")
    rate = _num(m, "yaw_rate_deg_s", L.DEFAULT_TURN_RATE_DEG_S, lo=0.0, lo_open=True, hi=L.MAX_YAW_RATE_DEG_S,
                unit="deg/s")
    return TurnSegment(name=name, line=line, turn_rad=math.radians(turn), yaw_rate_rad_s=math.radians(rate))


def _goto(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    x = _opt_num(m, "x_m", None, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    y = _opt_num(m, "y_m", None, lo=-L.MAX_FENCE_EXTENT_M, hi=L.MAX_FENCE_EXTENT_M, unit="m")
    z = _z(m, fence, required=False)
    yaw = _heading(m)
    if x is None and y is None and z is None and yaw is None:
        raise body.error("goto needs at least one of x_m, y_m, z_m/altitude_m, yaw_deg")
    # With one coordinate given the other is only known in flight; (x, 0) and (0, y) inside
    # the fence are necessary, and the whole-trajectory check has the final word.
    xv, yv = m.get("x_m"), m.get("y_m")
    if xv is not None or yv is not None:
        _check_xy(xv or m.require("y_m"), x if x is not None else 0.0, y if y is not None else 0.0, fence)
    how = m.exclusive("speed_m_s", "duration_s")
    speed = _speed(m, "speed_m_s", L.DEFAULT_SPEED_M_S) if how != "duration_s" else None
    dur = (
        _opt_num(m, "duration_s", None, lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s")
        if how == "duration_s"
        else None
    )
    return GotoSegment(
        name=name,
        line=line,
        x_m=x,
        y_m=y,
        z_m=z,
        speed_m_s=speed,
        duration_s=dur,
        yaw_rad=yaw,
        accel_m_s2=_accel(m),
    )


def _waypoints(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    points = m.require("points", "a list of {x_m, y_m, altitude_m}").sequence(min_len=1, max_len=MAX_LIST)
    return WaypointsSegment(
        name=name,
        line=line,
        points=tuple(_point(p, fence, allow_yaw=True) for p in points),
        speed_m_s=_speed(m, "speed_m_s", L.DEFAULT_SPEED_M_S),
        dwell_s=_num(m, "dwell_s", 0.0, lo=0.0, hi=600.0, unit="s"),
        accel_m_s2=_accel(m),
    )


def _line(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    start = _point(m.require("start", "{x_m, y_m, altitude_m}"), fence, allow_yaw=False)
    end = _point(m.require("end", "{x_m, y_m, altitude_m}"), fence, allow_yaw=False)
    return LineSegment(
        name=name,
        line=line,
        start=start,
        end=end,
        speed_m_s=_speed(m, "speed_m_s", L.DEFAULT_SPEED_M_S),
        approach_speed_m_s=_speed(m, "approach_speed_m_s", L.DEFAULT_SPEED_M_S),
        yaw_rad=_heading(m),
        accel_m_s2=_accel(m),
    )


def _circle_inside(fence: Geofence, cx: float, cy: float, r: float) -> bool:
    """A circle of radius ``r`` around (cx, cy) stays inside the fence, less its margin."""
    mg = L.GEOFENCE_MARGIN_M
    if fence.radius_m is not None:
        return math.hypot(cx, cy) + r <= fence.radius_m - mg
    return (
        fence.x_min_m + mg <= cx - r
        and cx + r <= fence.x_max_m - mg
        and fence.y_min_m + mg <= cy - r
        and cy + r <= fence.y_max_m - mg
    )


def _circle(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    cx, cy = _centre(m, fence)
    dv = m.require("diameter_m")
    d = dv.number(lo=0.0, lo_open=True, hi=2.0 * L.MAX_FENCE_EXTENT_M, unit="m")
    pv = m.require("period_s")
    period = pv.number(lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s")
    r = 0.5 * d
    w = 2.0 * math.pi / period
    _period_checks(pv, w * r, w * w * r, f"a {d:g} m circle")
    if not _circle_inside(fence, cx, cy, r):
        raise dv.error(
            f"a {d:g} m circle around ({cx:g}, {cy:g}) m leaves the geofence "
            f"(less its {L.GEOFENCE_MARGIN_M:g} m margin)"
        )
    return CircleSegment(
        name=name,
        line=line,
        centre_x_m=cx,
        centre_y_m=cy,
        z_m=_z(m, fence, required=False),
        diameter_m=d,
        period_s=period,
        laps=_num(m, "laps", 1.0, lo=0.0, lo_open=True, hi=L.MAX_LAPS),
        direction=_opt_str(m, "direction", "ccw", DIRECTIONS),
        start_angle_rad=_deg(m, "start_angle_deg"),
        yaw_rad=_heading(m),
        approach_speed_m_s=_speed(m, "approach_speed_m_s", L.DEFAULT_SPEED_M_S),
        accel_m_s2=_accel(m),
    )


def _figure_eight(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    cx, cy = _centre(m, fence)
    lv = m.require("length_m")
    length = lv.number(lo=0.0, lo_open=True, hi=2.0 * L.MAX_FENCE_EXTENT_M, unit="m")
    width = _num(m, "width_m", 0.5 * length, lo=0.0, lo_open=True, hi=2.0 * L.MAX_FENCE_EXTENT_M, unit="m")
    axis = _deg(m, "axis_deg") or 0.0
    pv = m.require("period_s")
    period = pv.number(lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s")
    z = _z(m, fence, required=False)
    curve = FigureEightCurve(cx, cy, 0.0, length, width, axis)
    w = 2.0 * math.pi / period
    what = f"a {length:g} m x {width:g} m figure eight"
    _period_checks(pv, curve.max_tangent() * w, curve.max_curvature_accel() * w * w, what)
    for i in range(360):
        px, py, *_ = curve.at(2.0 * math.pi * i / 360)
        if not fence.contains(px, py, 0.0, L.GEOFENCE_MARGIN_M):
            raise lv.error(
                f"the figure eight reaches ({px:.2f}, {py:.2f}) m, outside the geofence "
                f"(less its {L.GEOFENCE_MARGIN_M:g} m margin)"
            )
    return FigureEightSegment(
        name=name,
        line=line,
        centre_x_m=cx,
        centre_y_m=cy,
        z_m=z,
        length_m=length,
        width_m=width,
        axis_rad=axis,
        period_s=period,
        laps=_num(m, "laps", 1.0, lo=0.0, lo_open=True, hi=L.MAX_LAPS),
        yaw_rad=_heading(m),
        approach_speed_m_s=_speed(m, "approach_speed_m_s", L.DEFAULT_SPEED_M_S),
        accel_m_s2=_accel(m),
    )


def _land(m: Mapping, body: Value, name: str, line: int, fence: Geofence) -> Segment:
    return LandSegment(
        name=name,
        line=line,
        descent_speed_m_s=_speed(
            m, "descent_speed_m_s", L.DEFAULT_DESCENT_SPEED_M_S, L.MAX_DESCENT_SPEED_M_S
        ),
        accel_m_s2=_accel(m),
        touchdown_thrust_frac=_num(m, "touchdown_thrust_frac", L.TOUCHDOWN_THRUST_FRAC, lo=0.1, hi=0.95),
        touchdown_dwell_s=_num(m, "touchdown_dwell_s", L.TOUCHDOWN_DWELL_S, lo=0.1, hi=5.0, unit="s"),
    )


# One reader a segment kind: (options mapping, its Value, name, line, fence) -> segment. A new kind
# adds its keys to SEGMENT_KEYS, its reader here, its dataclass in spec.py and its pieces in
# trajectory.py.
SegmentReader = Callable[[Mapping, Value, str, int, Geofence], Segment]
SEGMENT_READERS: dict[str, SegmentReader] = {
    "takeoff": _takeoff,
    "hover": _hover,
    "goto": _goto,
    "step": _step,
    "turn": _turn,
    "waypoints": _waypoints,
    "line": _line,
    "circle": _circle,
    "figure_eight": _figure_eight,
    "land": _land,
}
_DEFAULTS_ONLY = ("hover", "land")  # the kinds that may stand without options


def _segment_kind(v: Value) -> tuple[str, Value | None]:
    """One list item of ``segments`` -> (its kind, its options or None for a bare kind)."""
    if v.is_scalar:
        kind = v.string(SEGMENT_KINDS)
        if kind not in _DEFAULTS_ONLY:
            raise v.error(
                f"'{kind}' needs options (e.g. '- {kind}: {{...}}'); only hover and land have defaults"
            )
        return kind, None
    item = v.mapping(SEGMENT_KINDS, "one segment kind")
    if len(item.values) != 1:
        raise v.error(
            f"each segment item has exactly one kind ({', '.join(SEGMENT_KINDS)}), "
            f"got {len(item.values)}: {', '.join(item.values)}"
        )
    kind, body = next(iter(item.values.items()))
    if body.is_null:
        if kind not in _DEFAULTS_ONLY:
            raise body.error(f"'{kind}' needs options; only hover and land have defaults")
        return kind, None
    return kind, body


def _segment(v: Value, fence: Geofence) -> tuple[Segment, Value]:
    """One list item of ``segments`` -> (segment, the Value to blame for whole-flight errors)."""
    kind, body = _segment_kind(v)
    line = (body or v).line
    if body is None:
        return (HoverSegment(line=line) if kind == "hover" else LandSegment(line=line)), v
    m = body.mapping(SEGMENT_KEYS[kind], f"{kind} options")
    name = _name(m)
    return SEGMENT_READERS[kind](m, body, name, line, fence), body


def _segments(v: Value, fence: Geofence) -> tuple[tuple[Segment, ...], list[Value]]:
    items = v.sequence(min_len=2, max_len=MAX_SEGMENTS)
    segs: list[Segment] = []
    blame: list[Value] = []
    names: dict[str, int] = {}
    for item in items:
        seg, b = _segment(item, fence)
        if seg.name:
            if seg.name in names:
                raise item.error(f"segment name {seg.name!r} already used by segments[{names[seg.name]}]")
            names[seg.name] = len(segs)
        segs.append(seg)
        blame.append(b)
    last = len(segs) - 1
    for i, (seg, item) in enumerate(zip(segs, items, strict=True)):
        if i == 0 and seg.kind != "takeoff":
            raise item.error("the first segment must be takeoff (a mission starts on the ground)")
        if i == last and seg.kind != "land":
            raise item.error("the last segment must be land (a mission ends disarmed on the ground)")
        if 0 < i and seg.kind == "takeoff":
            raise item.error("takeoff only as the first segment")
        if i < last and seg.kind == "land":
            raise item.error("land only as the last segment")
    return tuple(segs), blame


_SPEED_BLAME = {
    "goto": ("duration_s", "speed_m_s"),
    "takeoff": ("climb_speed_m_s",),
    "land": ("descent_speed_m_s",),
    "circle": ("period_s",),
    "figure_eight": ("period_s",),
    "line": ("speed_m_s",),
    "waypoints": ("speed_m_s",),
}


def _blame(seg_value: Value, kind: str, role: str) -> Value:
    """The key to name for a whole-flight limit violation within a segment."""
    if seg_value.is_mapping:
        node_keys = {k.value for k, _ in seg_value.node.value}
        candidates = ("approach_speed_m_s",) if role == "approach" else _SPEED_BLAME.get(kind, ())
        for key in candidates:
            if key in node_keys:
                return seg_value.mapping(SEGMENT_KEYS[kind]).require(key)
    return seg_value


def _check_step(before: tuple[float, ...], after: tuple[float, ...], seg_value: Value) -> None:
    """A position step may jump at most MAX_STEP_XY_M horizontally and MAX_STEP_Z_M vertically."""
    dxy = math.hypot(after[0] - before[0], after[1] - before[1])
    dz = abs(after[2] - before[2])
    b = ", ".join(f"{v:.2f}" for v in before[:3])
    a = ", ".join(f"{v:.2f}" for v in after[:3])
    for what, size, top in (("horizontal", dxy, L.MAX_STEP_XY_M), ("vertical", dz, L.MAX_STEP_Z_M)):
        if size > top * (1 + TOL):
            raise seg_value.error(
                f"step: a {size:.2f} m {what} step (from ({b}) to ({a}) m) is above the {top:g} m "
                "a step may jump; use goto for a longer move"
            )


def _check_trajectory(
    traj: Trajectory, segs: tuple[Segment, ...], blame: list[Value], fence: Geofence
) -> None:
    """Sample the nominal flight: speeds, accelerations, tilt, yaw rate and the fence."""
    vh_max = L.MAX_SPEED_M_S * (1 + TOL)
    climb_max = L.MAX_CLIMB_SPEED_M_S * (1 + TOL)
    desc_max = L.MAX_DESCENT_SPEED_M_S * (1 + TOL)
    a_max = L.MAX_ACCEL_M_S2 * (1 + TOL)
    yaw_max = L.MAX_YAW_RATE_RAD_S * (1 + TOL)
    prev_end: tuple[float, ...] | None = None
    for tp in traj.pieces:
        piece = tp.piece
        n = max(1, int(math.ceil(piece.duration_s / SAMPLE_DT_S)))
        seg = segs[tp.segment_index]
        if seg.kind == "step" and prev_end is not None:
            _check_step(prev_end, piece.at(0.0), blame[tp.segment_index])
        prev_end = piece.end()
        for k in range(n + 1):
            t = piece.duration_s * k / n
            s = piece.at(t)
            vh = math.hypot(s[3], s[4])
            ah = math.hypot(s[6], s[7])
            acc = math.sqrt(ah * ah + s[8] * s[8])
            tilt = math.atan2(ah, L.G_M_S2 - s[8])
            at = f" at t = {tp.t0_s + t:.2f} s"
            problem = None
            if vh > vh_max:
                problem = f"horizontal speed {vh:.2f} m/s{at} is above the {L.MAX_SPEED_M_S:g} m/s limit"
            elif -s[5] > climb_max:
                problem = f"climb rate {-s[5]:.2f} m/s{at} is above the {L.MAX_CLIMB_SPEED_M_S:g} m/s limit"
            elif s[5] > desc_max:
                problem = (
                    f"descent rate {s[5]:.2f} m/s{at} is above the {L.MAX_DESCENT_SPEED_M_S:g} m/s limit"
                )
            elif acc > a_max:
                problem = f"acceleration {acc:.2f} m/s^2{at} is above the {L.MAX_ACCEL_M_S2:g} m/s^2 limit"
            elif tilt > L.MAX_TILT_RAD * (1 + TOL):
                problem = (
                    f"needs {math.degrees(tilt):.1f} deg of tilt{at}, above the {L.MAX_TILT_DEG:g} deg limit"
                )
            elif abs(s[10]) > yaw_max:
                rate_deg_s = math.degrees(abs(s[10]))
                problem = f"yaw rate {rate_deg_s:.0f} deg/s{at} is above {L.MAX_YAW_RATE_DEG_S:g} deg/s"
            elif not fence.contains(s[0], s[1], s[2], L.GEOFENCE_MARGIN_M - 1e-9):
                problem = (
                    f"the reference reaches ({s[0]:.2f}, {s[1]:.2f}, {s[2]:.2f}) m{at}, outside the geofence "
                    f"(less its {L.GEOFENCE_MARGIN_M:g} m margin)"
                )
            if problem is not None:
                who = "approach leg" if tp.role == "approach" else seg.kind
                raise _blame(blame[tp.segment_index], seg.kind, tp.role).error(f"{who}: {problem}")


# ============================================================================ disturbances

_POINT_UNIT = {
    "roll_ref": "deg",
    "pitch_ref": "deg",
    "tau_roll": "nm",
    "tau_pitch": "nm",
    "tau_yaw": "nm",
    "force_x": "n",
    "force_y": "n",
    "force_z": "n",
}
_UNIT_LIMIT = {"deg": L.MAX_DIST_ANGLE_DEG, "nm": L.MAX_DIST_TORQUE_NM, "n": L.MAX_DIST_FORCE_N}
_UNIT_TEXT = {"deg": "deg", "nm": "N m", "n": "N"}


def _disturbances(v: Value | None, duration_s: float) -> tuple[Disturbance, ...]:
    if v is None:
        return ()
    out: list[Disturbance] = []
    names: set[str] = set()
    for i, item in enumerate(v.sequence(max_len=MAX_LIST)):
        m = item.mapping(KEYS["disturbances"], "disturbance keys")
        point = m.require("point", f"one of {', '.join(INJECTION_POINTS)}").string(INJECTION_POINTS)
        kind = m.require("kind", "step or sinusoid").string(("step", "sinusoid"))
        unit = _POINT_UNIT[point]
        for key in m:
            if key.startswith(("magnitude_", "amplitude_")) and not key.endswith("_" + unit):
                q = key.split("_")[0]
                raise m.require(key).error(f"point {point} takes {q}_{unit} ({_UNIT_TEXT[unit]})")
        name = _name(m) or f"d{i}_{point}"
        if name in names:
            raise (m.get("name") or item).error(f"disturbance name {name!r} used twice")
        names.add(name)
        sv = m.require("start_s")
        start = sv.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
        if start >= duration_s:
            raise sv.error(f"starts at {start:g} s, after the mission's nominal end ({duration_s:.2f} s)")
        ev = m.get("end_s")
        end = math.inf
        if ev is not None:
            end = ev.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
            if not end > start:
                raise ev.error(f"end_s ({end:g} s) must be after start_s ({start:g} s)")
        lim = _UNIT_LIMIT[unit]
        scale = math.pi / 180.0 if unit == "deg" else 1.0
        if kind == "step":
            for bad in ("frequency_hz", "phase_deg", f"amplitude_{unit}"):
                if bad in m:
                    raise m.require(bad).error(f"a step has no {bad}; it has magnitude_{unit}")
            mag = m.require(f"magnitude_{unit}", _UNIT_TEXT[unit]).number(
                lo=-lim, hi=lim, unit=_UNIT_TEXT[unit]
            )
            d = Disturbance(
                name=name, point=point, kind=kind, start_s=start, end_s=end, magnitude=mag * scale
            )
        else:
            if f"magnitude_{unit}" in m:
                raise m.require(f"magnitude_{unit}").error(f"a sinusoid has amplitude_{unit}, not magnitude")
            amp = m.require(f"amplitude_{unit}", _UNIT_TEXT[unit]).number(
                lo=-lim, hi=lim, unit=_UNIT_TEXT[unit]
            )
            f = m.require("frequency_hz").number(lo=0.0, lo_open=True, hi=L.MAX_DIST_FREQUENCY_HZ, unit="Hz")
            ph = _deg(m, "phase_deg") or 0.0
            d = Disturbance(
                name=name,
                point=point,
                kind=kind,
                start_s=start,
                end_s=end,
                amplitude=amp * scale,
                frequency_hz=f,
                phase_rad=ph,
            )
        out.append(d)
    return tuple(out)


# ============================================================================ pilot, faults


def _pilot(v: Value | None, duration_s: float) -> tuple[PilotEvent, ...]:
    if v is None:
        return ()
    out: list[PilotEvent] = []
    overridden = False
    last_t = 0.0
    for item in v.sequence(max_len=MAX_LIST):
        m = item.mapping(KEYS["pilot"], "pilot event")
        tv = m.require("t_s")
        t = tv.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
        if t < last_t:
            raise tv.error(f"pilot events must be in time order ({t:g} s after {last_t:g} s)")
        if t >= duration_s:
            raise tv.error(f"at {t:g} s, after the mission's nominal end ({duration_s:.2f} s)")
        last_t = t
        av = m.require("action", ", ".join(PILOT_ACTIONS))
        action = av.string(PILOT_ACTIONS)
        sticks = {k: m.get(k) for k in ("roll_norm", "pitch_norm", "yaw_norm", "throttle_norm")}
        if action != "sticks":
            for k, sv in sticks.items():
                if sv is not None:
                    raise sv.error(f"only a 'sticks' event has {k} ({action} centres the sticks)")
        if action == "take_over":
            if overridden:
                raise av.error("the pilot has already taken over")
            overridden = True
        elif not overridden:
            raise av.error(f"'{action}' before the pilot takes over (add a take_over event first)")
        if action == "release":
            overridden = False
        vals = {
            k: (
                sv.number(lo=0.0 if k == "throttle_norm" else -1.0, hi=1.0)
                if sv is not None
                else (0.5 if k == "throttle_norm" else 0.0)
            )
            for k, sv in sticks.items()
        }
        out.append(PilotEvent(t_s=t, action=action, line=item.line, **vals))
    if overridden:
        raise v.error("the pilot takes over and never releases: the mission could not finish")
    return tuple(out)


def _fault_fields(m: Mapping, name: str) -> dict[str, Any]:
    """The optional magnitudes of one fault (FAULT_FIELDS says which keys a kind takes)."""
    allowed = FAULT_FIELDS.get(name, {})
    out: dict[str, Any] = {}
    for key in ("value", "motor", "gyro_rad_s", "accel_m_s2"):
        kv = m.get(key)
        if kv is None:
            continue
        if key not in allowed:
            takes = f"; it takes {', '.join(allowed)}" if allowed else "; it takes no magnitude"
            raise kv.error(f"{name} takes no {key}{takes}")
        lo, hi, unit = allowed[key]
        if key == "motor":
            out[key] = kv.integer(lo=int(lo), hi=int(hi))
        else:
            out[key] = kv.number(lo=lo, hi=hi, unit=unit)
        if name == "side_force" and out[key] == 0.0:
            raise kv.error("a side force of 0 N is no fault")
    return out


def _faults(v: Value | None, duration_s: float) -> tuple[FaultSpec, ...]:
    if v is None:
        return ()
    out: list[FaultSpec] = []
    for item in v.sequence(max_len=MAX_LIST):
        m = item.mapping(KEYS["faults"], "fault keys")
        name = m.require("name", ", ".join(FAULT_NAMES)).string(FAULT_NAMES)
        sv = m.require("start_s")
        start = sv.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
        if start >= duration_s:
            raise sv.error(f"starts at {start:g} s, after the mission's nominal end ({duration_s:.2f} s)")
        ev = m.get("end_s")
        end = math.inf
        if ev is not None:
            end = ev.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
            if not end > start:
                raise ev.error(f"end_s ({end:g} s) must be after start_s ({start:g} s)")
        for f in out:
            if f.name == name and start < f.end_s and f.start_s < end:
                raise sv.error(f"overlaps the earlier {name} fault ({f.start_s:g} to {f.end_s:g} s)")
        out.append(FaultSpec(name=name, start_s=start, end_s=end, line=item.line, **_fault_fields(m, name)))
    return tuple(out)


# ============================================================================ expectations


def _axis_limits(v: Value | None) -> AxisLimits | None:
    if v is None:
        return None
    m = v.mapping(KEYS["expect.axes_m"], "per-axis limits [m]")
    if not m.values:
        raise v.error("give a limit for at least one of x, y, z")
    b = {"lo": 0.0, "lo_open": True, "hi": L.MAX_FENCE_EXTENT_M, "unit": "m"}
    return AxisLimits(
        x=_opt_num(m, "x", None, **b), y=_opt_num(m, "y", None, **b), z=_opt_num(m, "z", None, **b)
    )


def _att_limits(v: Value | None) -> AttitudeLimits | None:
    if v is None:
        return None
    m = v.mapping(KEYS["expect.axes_deg"], "per-axis limits [deg]")
    if not m.values:
        raise v.error("give a limit for at least one of roll, pitch, yaw")

    def one(k: str) -> float | None:
        x = _opt_num(m, k, None, lo=0.0, lo_open=True, hi=180.0, unit="deg")
        return None if x is None else math.radians(x)

    return AttitudeLimits(roll_rad=one("roll"), pitch_rad=one("pitch"), yaw_rad=one("yaw"))


def _tracking(m: Mapping, window: Window | None, line: int) -> TrackingLimits:
    return TrackingLimits(
        window_s=window,
        rmse_m=_axis_limits(m.get("rmse_m")),
        max_error_m=_axis_limits(m.get("max_error_m")),
        rmse_true_m=_axis_limits(m.get("rmse_true_m")),
        max_error_true_m=_axis_limits(m.get("max_error_true_m")),
        rmse_att=_att_limits(m.get("rmse_deg")),
        max_error_att=_att_limits(m.get("max_error_deg")),
        line=line,
    )


def _whole_flight(v: Value | None, duration_s: float) -> WholeFlightLimits | None:
    if v is None:
        return None
    m = v.mapping(KEYS["expect.whole_flight"], "whole-flight limits")
    if not m.values:
        raise v.error("give at least one of " + ", ".join(KEYS["expect.whole_flight"]))
    dist = {"lo": 0.0, "lo_open": True, "hi": L.MAX_FENCE_EXTENT_M, "unit": "m"}
    return WholeFlightLimits(
        max_excursion_true_m=_opt_num(m, "max_excursion_true_m", None, **dist),
        max_excursion_m=_opt_num(m, "max_excursion_m", None, **dist),
        # 0 is a limit here: "never outside the fence"
        max_outside_fence_true_m=_opt_num(
            m, "max_outside_fence_true_m", None, lo=0.0, hi=L.MAX_FENCE_EXTENT_M, unit="m"
        ),
        max_altitude_true_m=_opt_num(m, "max_altitude_true_m", None, **dist),
        max_touchdown_speed_m_s=_opt_num(
            m, "max_touchdown_speed_m_s", None, lo=0.0, lo_open=True, hi=L.MAX_SPEED_M_S, unit="m/s"
        ),
        max_divergence_m=_opt_num(m, "max_divergence_m", None, **dist),
        min_airborne_s=_opt_num(m, "min_airborne_s", None, lo=0.0, lo_open=True, hi=duration_s, unit="s"),
        line=v.line,
    )


def _expect(v: Value | None, duration_s: float, disturbances: tuple[Disturbance, ...]) -> Expectations:
    if v is None:
        return Expectations()
    m = v.mapping(
        KEYS["expect"],
        "expectations",
    )
    fs_v = m.get("failsafe")
    failsafe = None if fs_v is None else fs_v.string(pattern=re.compile(r"[a-z][a-z0-9_]*"), max_len=64)
    nf_v = m.get("no_failsafe")
    no_failsafe = failsafe is None if nf_v is None else nf_v.boolean()
    if failsafe is not None and no_failsafe:
        raise (nf_v or v).error("no_failsafe: true contradicts failsafe: " + failsafe)
    limits: list[TrackingLimits] = []
    wv = m.get("window_s")
    top_window = None if wv is None else _window(wv, duration_s)
    if any(k in m for k in _LIMIT_KEYS):
        limits.append(_tracking(m, top_window, v.line))
    elif wv is not None:
        raise wv.error("window_s without any limit (rmse_m, max_error_m, ...) beside it")
    lv = m.get("limits")
    if lv is not None:
        for item in lv.sequence(min_len=1, max_len=MAX_LIST):
            im = item.mapping(KEYS["expect.limits"], "windowed limits")
            if not any(k in im for k in _LIMIT_KEYS):
                raise item.error(f"give at least one of {', '.join(_LIMIT_KEYS)}")
            iw = im.get("window_s")
            limits.append(_tracking(im, None if iw is None else _window(iw, duration_s), item.line))
    dist: list[DisturbanceLimits] = []
    dv = m.get("disturbances")
    if dv is not None:
        known = {d.name for d in disturbances}
        for item in dv.sequence(min_len=1, max_len=MAX_LIST):
            dm = item.mapping(KEYS["expect.disturbances"], "disturbance limits")
            nv = dm.get("name")
            dname = None if nv is None else nv.string(pattern=NAME_RE, max_len=64)
            if nv is not None and dname not in known:
                raise nv.error(
                    f"no disturbance named {dname!r} in disturbances:"
                    + (f" (have {', '.join(sorted(known))})" if known else "")
                )
            if not known:
                raise item.error("limits on disturbances, but the mission injects none")
            b = {"lo": 0.0, "lo_open": True, "hi": L.MAX_FENCE_EXTENT_M, "unit": "m"}
            lo_p = _opt_num(dm, "min_peak_m", None, **b)
            hi_p = _opt_num(dm, "max_peak_m", None, **b)
            if lo_p is not None and hi_p is not None and not lo_p < hi_p:
                raise dm.require("max_peak_m").error(f"max_peak_m must exceed min_peak_m ({lo_p:g} m)")
            rec = _opt_num(
                dm, "max_recovery_s", None, lo=0.0, lo_open=True, hi=L.MAX_MISSION_DURATION_S, unit="s"
            )
            if lo_p is None and hi_p is None and rec is None:
                raise item.error("give at least one of min_peak_m, max_peak_m, max_recovery_s")
            dist.append(
                DisturbanceLimits(
                    name=dname, min_peak_m=lo_p, max_peak_m=hi_p, max_recovery_s=rec, line=item.line
                )
            )
    events: list[EventExpectation] = []
    ev = m.get("events")
    if ev is not None:
        for item in ev.sequence(min_len=1, max_len=MAX_LIST):
            em = item.mapping(KEYS["expect.events"], "event expectation")
            name = em.require("event").string(pattern=NAME_RE, max_len=64)
            det_v = em.get("detail")
            detail = None if det_v is None else det_v.string(pattern=DETAIL_RE, max_len=64)
            ew = em.get("window_s")
            events.append(
                EventExpectation(
                    event=name,
                    detail=detail,
                    window_s=None if ew is None else _window(ew, duration_s),
                    line=item.line,
                )
            )
    return Expectations(
        no_failsafe=no_failsafe,
        failsafe=failsafe,
        limits=tuple(limits),
        disturbances=tuple(dist),
        events=tuple(events),
        whole_flight=_whole_flight(m.get("whole_flight"), duration_s),
        line=v.line,
    )


# ============================================================================ sim, controller, estimator


def _sim(v: Value | None, duration_s: float) -> SimSpec:
    if v is None:
        return SimSpec()
    m = v.mapping(KEYS["sim"], "simulator settings")
    wind = None
    wv = m.get("wind_ned_m_s")
    if wv is not None:
        w = wv.number_list(3, lo=-L.MAX_WIND_M_S, hi=L.MAX_WIND_M_S, unit="m/s")
        wind = (w[0], w[1], w[2])
    mismatch = None
    mv = m.get("mismatch")
    if mv is not None:
        mm = mv.mapping(KEYS["sim.mismatch"], "mismatch fractions")
        b = {"lo": -L.MAX_MISMATCH_FRAC, "hi": L.MAX_MISMATCH_FRAC}
        # a block replaces the default mismatch as a whole: a field it does not name is 0
        mismatch = MismatchSpec(
            mass_frac=_num(mm, "mass_frac", 0.0, **b),
            inertia_frac=_num(mm, "inertia_frac", 0.0, **b),
            thrust_constant_frac=_num(mm, "thrust_constant_frac", 0.0, **b),
        )
    payload = None
    pv = m.get("payload_change")
    if pv is not None:
        pm = pv.mapping(KEYS["sim.payload_change"], "payload change")
        tv = pm.require("t_s")
        t = tv.number(lo=0.0, hi=L.MAX_MISSION_DURATION_S, unit="s")
        if t >= duration_s:
            raise tv.error(f"at {t:g} s, after the mission's nominal end ({duration_s:.2f} s)")
        payload = PayloadChange(
            t_s=t, mass_kg=pm.require("mass_kg").number(lo=-L.MAX_PAYLOAD_KG, hi=L.MAX_PAYLOAD_KG, unit="kg")
        )
    bs = m.get("battery_sag")
    return SimSpec(
        wind_ned_m_s=wind,
        gust_sigma_m_s=_opt_num(m, "gust_sigma_m_s", None, lo=0.0, hi=L.MAX_WIND_M_S, unit="m/s"),
        gust_tau_s=_opt_num(m, "gust_tau_s", None, lo=GUST_TAU_RANGE_S[0], hi=GUST_TAU_RANGE_S[1], unit="s"),
        mismatch=mismatch,
        ground_texture_norm=_opt_num(m, "ground_texture_norm", None, lo=0.0, hi=1.0),
        lighting_norm=_opt_num(m, "lighting_norm", None, lo=0.0, hi=1.0),
        payload_change=payload,
        battery_sag=None if bs is None else bs.boolean(),
    )


def _controller(v: Value | None) -> ControllerSpec:
    if v is None:
        return ControllerSpec()
    m = v.mapping(KEYS["controller"], "controller settings")
    overrides: dict[str, float] = {}
    ov = m.get("overrides")
    if ov is not None:
        om = ov.mapping(None, "parameter overrides")
        for key, val in om.values.items():
            if not OVERRIDE_RE.fullmatch(key):
                raise val.error(
                    "override keys are '<axis>.<parameter_with_unit>' with axis x, y, z, roll, pitch "
                    "or yaw (e.g. x.lambda_per_s)"
                )
            overrides[key] = val.number()
    return ControllerSpec(
        position=_opt_str(m, "position", "ude", LOOP_CONTROLLERS),
        attitude=_opt_str(m, "attitude", "ude", LOOP_CONTROLLERS),
        params=_opt_str(m, "params", "paper", PARAM_SETS),
        feedforward=_opt_str(m, "feedforward", "paper", FEEDFORWARDS),
        overrides=MappingProxyType(overrides),
    )


def _estimator(v: Value | None) -> EstimatorSpec:
    if v is None:
        return EstimatorSpec()
    m = v.mapping(KEYS["estimator"], "estimator settings")
    return EstimatorSpec(
        mode=_opt_str(m, "mode", "fused", ESTIMATOR_MODES), source=_opt_str(m, "source", "backend")
    )


# ============================================================================ the vehicle


def _vehicle(v: Value | None, root: Value) -> VehicleModel:
    """``vehicle:``: a named model, a vehicle file (relative to the mission file) or inline
    values (``flightstack/vehicle/file.py``; docs/vehicle.md)."""
    return vehicle_from_value(v, Path(root.src.name).parent)


# ============================================================================ the mission


def parse_mission(root: Value) -> MissionSpec:
    """Validate a parsed document (see :func:`load_mission`)."""
    m = root.mapping(KEYS["mission"], "mission keys")
    nv = m.require("name", "a short mission name")
    name = nv.string(max_len=100)
    if not name.strip():
        raise nv.error("must not be empty")
    desc_v = m.get("description")
    description = "" if desc_v is None else desc_v.string(max_len=10_000)
    fence = _geofence(m.get("geofence"))
    segs_v = m.require("segments", "a list starting with takeoff and ending with land")
    segments, blame = _segments(segs_v, fence)
    traj = build_trajectory(segments)
    _check_trajectory(traj, segments, blame, fence)
    duration = traj.duration_s
    if duration > L.MAX_MISSION_DURATION_S:
        raise segs_v.error(
            f"the mission lasts {duration:.0f} s, above the {L.MAX_MISSION_DURATION_S:g} s a battery allows"
        )
    flight_end = ground_contact_time(traj)
    disturbances = _disturbances(m.get("disturbances"), flight_end)
    seed_v = m.get("seed")
    vehicle = _vehicle(m.get("vehicle"), root)
    try:
        return MissionSpec(
            name=name,
            description=description,
            vehicle=vehicle.name,
            vehicle_model=vehicle,
            sensors=_opt_str(m, "sensors", "default", SENSOR_PROFILES),
            controller=_controller(m.get("controller")),
            estimator=_estimator(m.get("estimator")),
            segments=segments,
            disturbances=disturbances,
            geofence=fence,
            expect=_expect(m.get("expect"), flight_end, disturbances),
            pilot=_pilot(m.get("pilot"), flight_end),
            faults=_faults(m.get("faults"), flight_end),
            sim=_sim(m.get("sim"), flight_end),
            seed=None if seed_v is None else seed_v.integer(lo=0, hi=2**63 - 1),
            rc=_opt_str(m, "rc", "required", RC_POLICIES),
            source=root.src.name,
            locations=key_lines(root),
        )
    except ConfigError as exc:
        if exc.where is not None and ":" in exc.where:
            raise
        # a dataclass invariant the schema did not catch first: still name the file
        raise root.error(str(exc)) from None


def describe_timeline(spec: MissionSpec) -> list[str]:
    """Human-readable segment timeline (mission time), as ``flightstack check`` can show it."""
    traj = nominal_trajectory(spec)
    lines = [f"{t.start_s:8.2f} .. {t.end_s:8.2f} s  {t.label}" for t in traj.timings]
    lines.append(f"{ground_contact_time(traj):8.2f} s  landing reference reaches the ground")
    return lines
