"""A mission as frozen data: what ``load_mission`` returns and the runner, runtime and checks read.

Everything here is SI, NED and radians (degrees exist only in the YAML keys ending ``_deg``,
converted once by the loader). Positions are relative to the take-off point: ``x_m``/``y_m``
are metres north/east of where the vehicle took off and ``z_m`` is NED down from the take-off
ground (so 0.7 m up is ``z_m = -0.7``). The runner adds the take-off position it is given.

Each segment and expectation keeps ``line``, its line in the mission file (0 when built in
code), and :meth:`MissionSpec.where` maps any dotted key to ``FILE:LINE: KEY`` so that the
runtime can name the place in the file when something it validates later (for example a
controller override the parameter set does not have) is wrong.

The schema reference (every key, unit, default and limit) is docs/missions.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from flightstack.core.disturbances import Disturbance
from flightstack.core.errors import ConfigError
from flightstack.mission import limits as L
from flightstack.vehicle.model import MODELS, VehicleModel

Vec3 = tuple[float, float, float]
Window = tuple[float, float]

VEHICLES = tuple(MODELS)  # the named vehicle models ("hummingbird", "rotorpy", "boucek")
SENSOR_PROFILES = ("default", "ideal")
RC_POLICIES = ("required", "optional")  # the top-level ``rc:`` key
LOOP_CONTROLLERS = ("ude", "pid")
PARAM_SETS = ("paper", "paper_case5", "tuned_hummingbird")
FEEDFORWARDS = ("paper", "physical", "full")
ESTIMATOR_MODES = ("paper", "fused")
DIRECTIONS = ("cw", "ccw")
PILOT_ACTIONS = ("take_over", "sticks", "release")
FAULT_NAMES = (
    "flow_loss",
    "sonar_loss",
    "imu_loss",
    "link_loss",
    "loop_freeze",
    "rc_loss",
    "sonar_stuck",
    "sonar_spike",
    "flow_quality_collapse",
    "imu_frozen",
    "imu_bias_jump",
    "motor_efficiency",
    "side_force",
    "gusts",
)
# The magnitudes each fault kind accepts: key -> (lo, hi, unit); absent keys are errors. Units and
# defaults: docs/missions.md (the simulator's defaults are sim_backend.sim.FAULT_DEFAULTS).
FAULT_FIELDS: dict[str, dict[str, tuple[float, float, str]]] = {
    "sonar_spike": {"value": (0.1, 10.0, "spikes/s")},  # at most one per reading of a 10 Hz sonar
    "imu_bias_jump": {"gyro_rad_s": (-0.5, 0.5, "rad/s"), "accel_m_s2": (-3.0, 3.0, "m/s^2")},
    "motor_efficiency": {"value": (0.5, 1.0, ""), "motor": (1, 4, "")},
    "side_force": {"value": (-L.MAX_DIST_FORCE_N, L.MAX_DIST_FORCE_N, "N")},
    "gusts": {"value": (0.0, L.MAX_WIND_M_S, "m/s")},
}
# Failsafe names the safety supervisor and runtime report (flightstack/safety/rules.py); an
# ``expect: failsafe:`` outside this list is accepted (new rules may come) but docs list these.
KNOWN_FAILSAFES = (
    "estimator_unhealthy",
    "imu_stale",
    "link_lost",
    "loop_stalled",
    "loop_stall",
    "geofence_breach",
    "attitude_exceeded",
    "battery_low",
    "rc_lost",
)


def _finite(obj: object, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if v is not None and not math.isfinite(v):
            raise ConfigError(f"{n} must be finite, got {v!r}", where=type(obj).__name__)


def _positive(obj: object, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if v is not None and not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"{n} must be a finite number > 0, got {v!r}", where=type(obj).__name__)


# ============================================================================ controller, estimator


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerSpec:
    """Controller selection per loop, the named parameter set and inline overrides.

    ``overrides`` maps ``"<axis>.<parameter>"`` (axis one of x, y, z, roll, pitch, yaw; the
    parameter name with its unit suffix, as the parameter set spells it, e.g.
    ``"x.lambda_per_s"``) to a value in that parameter's unit. The loader checks the form and
    that values are finite; the control package checks the names when it builds the set.
    """

    position: str = "ude"
    attitude: str = "ude"
    params: str = "paper"
    feedforward: str = "paper"
    overrides: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        for n, allowed in (
            ("position", LOOP_CONTROLLERS),
            ("attitude", LOOP_CONTROLLERS),
            ("params", PARAM_SETS),
            ("feedforward", FEEDFORWARDS),
        ):
            if getattr(self, n) not in allowed:
                raise ConfigError(f"{n} must be one of {', '.join(allowed)}", where="ControllerSpec")
        for k, v in self.overrides.items():
            if not math.isfinite(v):
                raise ConfigError(f"override {k} must be finite", where="ControllerSpec")


@dataclass(frozen=True, slots=True, kw_only=True)
class EstimatorSpec:
    """``mode``: ``paper`` (the paper's integrate-flow pipeline) or ``fused`` (Kalman filter).

    ``source``: where PX4FLOW samples come from: ``backend`` (the vehicle backend's own flow
    stream; the simulator's camera) or a pymavlink URL / serial port for hardware; the CLI's
    ``--flow`` overrides it.
    """

    mode: str = "fused"
    source: str = "backend"

    def __post_init__(self) -> None:
        if self.mode not in ESTIMATOR_MODES:
            raise ConfigError(f"mode must be one of {', '.join(ESTIMATOR_MODES)}", where="EstimatorSpec")


# ============================================================================ segments


@dataclass(frozen=True, slots=True, kw_only=True)
class Point:
    """A position relative to the take-off point; ``z_m`` None keeps the current altitude."""

    x_m: float
    y_m: float
    z_m: float | None = None
    yaw_rad: float | None = None

    def __post_init__(self) -> None:
        _finite(self, "x_m", "y_m", "z_m", "yaw_rad")


@dataclass(frozen=True, slots=True, kw_only=True)
class TakeoffSegment:
    """Climb vertically from the ground (z = 0) through the sonar dead zone to ``z_m``."""

    kind: str = field(default="takeoff", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    z_m: float = -0.7
    climb_speed_m_s: float = L.DEFAULT_CLIMB_SPEED_M_S
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _positive(self, "climb_speed_m_s", "accel_m_s2")
        if not (math.isfinite(self.z_m) and self.z_m < 0.0):
            raise ConfigError("z_m must be above the ground (negative, NED)", where="TakeoffSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class HoverSegment:
    """Hold the current position for ``duration_s`` (turning to ``yaw_rad`` if given)."""

    kind: str = field(default="hover", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    duration_s: float = 1.0
    yaw_rad: float | None = None

    def __post_init__(self) -> None:
        _positive(self, "duration_s")
        _finite(self, "yaw_rad")


@dataclass(frozen=True, slots=True, kw_only=True)
class GotoSegment:
    """Fly straight to a point (None coordinates keep their current value), rest to rest.

    Exactly one of ``speed_m_s`` (cruise speed, S-curve acceleration at ``accel_m_s2``) and
    ``duration_s`` (a minimum-jerk move of that duration) is set.
    """

    kind: str = field(default="goto", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    speed_m_s: float | None = L.DEFAULT_SPEED_M_S
    duration_s: float | None = None
    yaw_rad: float | None = None
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _finite(self, "x_m", "y_m", "z_m", "yaw_rad")
        _positive(self, "speed_m_s", "duration_s", "accel_m_s2")
        if (self.speed_m_s is None) == (self.duration_s is None):
            raise ConfigError("exactly one of speed_m_s and duration_s", where="GotoSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class StepSegment:
    """A position step: the reference jumps to the point at the segment's start (velocity and
    acceleration references zero) and stays there for ``hold_s``; None coordinates keep their
    current value. The one segment whose start is not continuous (step responses)."""

    kind: str = field(default="step", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    hold_s: float = 5.0

    def __post_init__(self) -> None:
        _finite(self, "x_m", "y_m", "z_m")
        _positive(self, "hold_s")
        if self.x_m is None and self.y_m is None and self.z_m is None:
            raise ConfigError("a step needs at least one of x_m, y_m, z_m", where="StepSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class TurnSegment:
    """Turn in place by ``turn_rad`` relative to the current heading (positive: clockwise seen
    from above, NED), at ``yaw_rate_rad_s`` once up to rate. ``2 pi`` is one full revolution."""

    kind: str = field(default="turn", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    turn_rad: float
    yaw_rate_rad_s: float = math.radians(L.DEFAULT_TURN_RATE_DEG_S)

    def __post_init__(self) -> None:
        _positive(self, "yaw_rate_rad_s")
        if not (math.isfinite(self.turn_rad) and 0.0 < abs(self.turn_rad) <= 2.0 * math.pi + 1e-12):
            raise ConfigError("turn_rad must be non-zero and within +-2 pi", where="TurnSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class WaypointsSegment:
    """Fly through ``points`` in order, coming to rest (and dwelling ``dwell_s``) at each."""

    kind: str = field(default="waypoints", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    points: tuple[Point, ...] = ()
    speed_m_s: float = L.DEFAULT_SPEED_M_S
    dwell_s: float = 0.0
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _positive(self, "speed_m_s", "accel_m_s2")
        if not self.points:
            raise ConfigError("points must not be empty", where="WaypointsSegment")
        if not (math.isfinite(self.dwell_s) and self.dwell_s >= 0.0):
            raise ConfigError("dwell_s must be >= 0", where="WaypointsSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class LineSegment:
    """Fly from ``start`` to ``end`` at ``speed_m_s`` (approaching ``start`` first if needed)."""

    kind: str = field(default="line", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    start: Point
    end: Point
    speed_m_s: float = L.DEFAULT_SPEED_M_S
    approach_speed_m_s: float = L.DEFAULT_SPEED_M_S
    yaw_rad: float | None = None
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _positive(self, "speed_m_s", "approach_speed_m_s", "accel_m_s2")
        _finite(self, "yaw_rad")


@dataclass(frozen=True, slots=True, kw_only=True)
class CircleSegment:
    """Circle around a centre: ``laps`` turns at ``period_s`` per turn once up to speed.

    The angle is measured from north (+x) towards east (+y); ``cw`` (seen from above) flies
    north -> east -> south, i.e. increasing angle. The vehicle enters at ``start_angle_rad``
    (default: the point of the circle nearest to where it is), speeds up and slows down
    smoothly within the laps, and the approach to the entry point is planned automatically.
    """

    kind: str = field(default="circle", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    centre_x_m: float = 0.0
    centre_y_m: float = 0.0
    z_m: float | None = None
    diameter_m: float = 1.0
    period_s: float = 15.0
    laps: float = 1.0
    direction: str = "ccw"
    start_angle_rad: float | None = None
    yaw_rad: float | None = None
    approach_speed_m_s: float = L.DEFAULT_SPEED_M_S
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _finite(self, "centre_x_m", "centre_y_m", "z_m", "start_angle_rad", "yaw_rad")
        _positive(self, "diameter_m", "period_s", "laps", "approach_speed_m_s", "accel_m_s2")
        if self.direction not in DIRECTIONS:
            raise ConfigError("direction must be cw or ccw", where="CircleSegment")


@dataclass(frozen=True, slots=True, kw_only=True)
class FigureEightSegment:
    """A figure eight (lemniscate of Gerono) through its centre.

    Along the main axis (``axis_rad`` from north towards east) the offset is
    ``length_m / 2 * sin(phi)``, across it ``width_m / 2 * sin(2 phi)``; one figure per
    ``period_s`` once up to speed, ``laps`` figures in all, starting and ending at the centre.
    """

    kind: str = field(default="figure_eight", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    centre_x_m: float = 0.0
    centre_y_m: float = 0.0
    z_m: float | None = None
    length_m: float = 2.0
    width_m: float = 1.0
    axis_rad: float = 0.0
    period_s: float = 20.0
    laps: float = 1.0
    yaw_rad: float | None = None
    approach_speed_m_s: float = L.DEFAULT_SPEED_M_S
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2

    def __post_init__(self) -> None:
        _finite(self, "centre_x_m", "centre_y_m", "z_m", "axis_rad", "yaw_rad")
        _positive(self, "length_m", "width_m", "period_s", "laps", "approach_speed_m_s", "accel_m_s2")


@dataclass(frozen=True, slots=True, kw_only=True)
class LandSegment:
    """Descend vertically through the sonar dead zone; touchdown ends the mission."""

    kind: str = field(default="land", init=False)
    name: str = ""
    line: int = field(default=0, compare=False)  # source line (metadata)
    descent_speed_m_s: float = L.DEFAULT_DESCENT_SPEED_M_S
    accel_m_s2: float = L.DEFAULT_ACCEL_M_S2
    touchdown_thrust_frac: float = L.TOUCHDOWN_THRUST_FRAC
    touchdown_dwell_s: float = L.TOUCHDOWN_DWELL_S

    def __post_init__(self) -> None:
        _positive(self, "descent_speed_m_s", "accel_m_s2", "touchdown_thrust_frac", "touchdown_dwell_s")


Segment = (
    TakeoffSegment
    | HoverSegment
    | GotoSegment
    | StepSegment
    | TurnSegment
    | WaypointsSegment
    | LineSegment
    | CircleSegment
    | FigureEightSegment
    | LandSegment
)
SEGMENT_KINDS = (
    "takeoff",
    "hover",
    "goto",
    "step",
    "turn",
    "waypoints",
    "line",
    "circle",
    "figure_eight",
    "land",
)


def segment_label(index: int, seg: Segment) -> str:
    """How logs and events name a segment: its ``name`` or ``"<index>:<kind>"``."""
    return seg.name or f"{index}:{seg.kind}"


# ============================================================================ geofence


@dataclass(frozen=True, slots=True, kw_only=True)
class Geofence:
    """Where the vehicle may be, relative to the take-off point.

    Either a box (``x_min_m`` .. ``y_max_m``) or a cylinder of ``radius_m`` around the take-off
    point (then the box fields are +-radius), and at most ``max_altitude_m`` above the take-off
    ground. There is no lower bound: the ground is.
    """

    x_min_m: float = -L.DEFAULT_FENCE_HALF_WIDTH_M
    x_max_m: float = L.DEFAULT_FENCE_HALF_WIDTH_M
    y_min_m: float = -L.DEFAULT_FENCE_HALF_WIDTH_M
    y_max_m: float = L.DEFAULT_FENCE_HALF_WIDTH_M
    radius_m: float | None = None
    max_altitude_m: float = L.DEFAULT_FENCE_MAX_ALTITUDE_M

    def __post_init__(self) -> None:
        _finite(self, "x_min_m", "x_max_m", "y_min_m", "y_max_m", "radius_m", "max_altitude_m")
        if not (self.x_min_m < 0.0 < self.x_max_m and self.y_min_m < 0.0 < self.y_max_m):
            raise ConfigError("the fence must contain the take-off point", where="Geofence")
        _positive(self, "radius_m", "max_altitude_m")

    def contains(self, x_m: float, y_m: float, z_m: float, margin_m: float = 0.0) -> bool:
        """True when the point (take-off relative, NED) is ``margin_m`` or more inside the fence."""
        if -z_m > self.max_altitude_m - margin_m:
            return False
        if self.radius_m is not None:
            return math.hypot(x_m, y_m) <= self.radius_m - margin_m
        return (
            self.x_min_m + margin_m <= x_m <= self.x_max_m - margin_m
            and self.y_min_m + margin_m <= y_m <= self.y_max_m - margin_m
        )


# ============================================================================ expectations


@dataclass(frozen=True, slots=True, kw_only=True)
class AxisLimits:
    """Per-axis position limits [m]; None: not checked."""

    x: float | None = None
    y: float | None = None
    z: float | None = None

    def items(self) -> tuple[tuple[str, float], ...]:
        """The (axis, limit) pairs that are set."""
        return tuple((a, v) for a, v in (("x", self.x), ("y", self.y), ("z", self.z)) if v is not None)


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeLimits:
    """Per-axis attitude limits [rad] (YAML gives degrees); None: not checked."""

    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None

    def items(self) -> tuple[tuple[str, float], ...]:
        """The (axis, limit [rad]) pairs that are set; axis is roll, pitch or yaw."""
        return tuple(
            (a, v)
            for a, v in (("roll", self.roll_rad), ("pitch", self.pitch_rad), ("yaw", self.yaw_rad))
            if v is not None
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackingLimits:
    """Tracking-error limits over one window of mission time.

    ``window_s`` None is the report's default selection (the rows in ``mission`` mode).
    ``*_true_*`` compare the simulator's truth with the reference and are checked only when
    the log has truth. Attitude limits are in radians here (the report gives degrees).
    """

    window_s: Window | None = None
    rmse_m: AxisLimits | None = None
    max_error_m: AxisLimits | None = None
    rmse_true_m: AxisLimits | None = None
    max_error_true_m: AxisLimits | None = None
    rmse_att: AttitudeLimits | None = None
    max_error_att: AttitudeLimits | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)


@dataclass(frozen=True, slots=True, kw_only=True)
class DisturbanceLimits:
    """Limits on the report's per-disturbance figures (``name`` None: every disturbance)."""

    name: str | None = None
    min_peak_m: float | None = None
    max_peak_m: float | None = None
    max_recovery_s: float | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)


@dataclass(frozen=True, slots=True, kw_only=True)
class EventExpectation:
    """An event that must appear in the log's events: ``event`` equal, ``detail`` (if given)
    found in the event's detail as a whole word (``"->hold"`` matches ``"mission->hold: ..."``),
    at a mission time inside ``window_s`` (if given)."""

    event: str
    detail: str | None = None
    window_s: Window | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)


@dataclass(frozen=True, slots=True, kw_only=True)
class WholeFlightLimits:
    """Limits on the report's whole-flight figures (every row of the log, whatever the mode; see
    flightstack/report/metrics.py and docs/log-format.md "Whole flight"); None: not checked.

    Every figure but ``max_excursion_m`` (the estimate's) comes from the simulator's truth and
    is skipped when the log has none, as ``rmse_true_m`` is. ``max_outside_fence_true_m`` may
    be 0 (never outside the fence).
    """

    max_excursion_true_m: float | None = None
    max_excursion_m: float | None = None
    max_outside_fence_true_m: float | None = None
    max_altitude_true_m: float | None = None
    max_touchdown_speed_m_s: float | None = None
    max_divergence_m: float | None = None
    min_airborne_s: float | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)

    def items(self) -> tuple[tuple[str, float], ...]:
        """The (key, limit) pairs that are set, in declaration order."""
        names = (
            "max_excursion_true_m",
            "max_excursion_m",
            "max_outside_fence_true_m",
            "max_altitude_true_m",
            "max_touchdown_speed_m_s",
            "max_divergence_m",
            "min_airborne_s",
        )
        return tuple((n, v) for n in names if (v := getattr(self, n)) is not None)


@dataclass(frozen=True, slots=True, kw_only=True)
class Expectations:
    """What makes ``flightstack run`` exit 0. See :func:`flightstack.mission.expect.evaluate`.

    ``failsafe``: the failsafe this mission expects (then it must happen, and no other);
    ``no_failsafe``: any failsafe fails the mission (the default; ignored when ``failsafe``
    is set).
    """

    no_failsafe: bool = True
    failsafe: str | None = None
    limits: tuple[TrackingLimits, ...] = ()
    disturbances: tuple[DisturbanceLimits, ...] = ()
    events: tuple[EventExpectation, ...] = ()
    whole_flight: WholeFlightLimits | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)


# ============================================================================ pilot, faults, sim


@dataclass(frozen=True, slots=True, kw_only=True)
class PilotEvent:
    """A scripted safety-pilot action at mission time ``t_s`` (simulator backends).

    ``take_over``: the pilot asks for manual control (sticks centred); ``sticks``: stick
    positions from ``t_s`` until the next event (roll/pitch/yaw in [-1, 1], throttle in
    [0, 1], 0.5 = hover); ``release``: the pilot hands back (sticks centred).
    """

    t_s: float
    action: str
    roll_norm: float = 0.0
    pitch_norm: float = 0.0
    yaw_norm: float = 0.0
    throttle_norm: float = 0.5
    line: int = field(default=0, compare=False)  # source line (metadata)

    def __post_init__(self) -> None:
        if self.action not in PILOT_ACTIONS:
            raise ConfigError(f"action must be one of {', '.join(PILOT_ACTIONS)}", where="PilotEvent")
        _finite(self, "t_s", "roll_norm", "pitch_norm", "yaw_norm", "throttle_norm")


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultSpec:
    """An injected fault from ``start_s`` to ``end_s`` (mission time; inf: to the end).

    Magnitudes (None: the simulator's default; only the keys :data:`FAULT_FIELDS` lists for the
    fault's name are allowed): ``value`` (sonar_spike spikes/s, motor_efficiency thrust fraction,
    side_force N towards east, gusts sigma m/s), ``motor`` (motor_efficiency, 1..4),
    ``gyro_rad_s`` / ``accel_m_s2`` (imu_bias_jump, on every axis; one named, the other is 0).
    """

    name: str
    start_s: float
    end_s: float = math.inf
    value: float | None = None
    motor: int | None = None
    gyro_rad_s: float | None = None
    accel_m_s2: float | None = None
    line: int = field(default=0, compare=False)  # source line (metadata)

    def __post_init__(self) -> None:
        if self.name not in FAULT_NAMES:
            raise ConfigError(f"name must be one of {', '.join(FAULT_NAMES)}", where="FaultSpec")
        if not (self.end_s > self.start_s >= 0.0):
            raise ConfigError("need 0 <= start_s < end_s", where="FaultSpec")
        allowed = FAULT_FIELDS.get(self.name, {})
        for key in ("value", "motor", "gyro_rad_s", "accel_m_s2"):
            v = getattr(self, key)
            if v is None:
                continue
            if key not in allowed:
                raise ConfigError(f"{self.name} takes no {key}", where=f"FaultSpec.{key}")
            lo, hi, unit = allowed[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"must be a finite number, got {v!r}", where=f"FaultSpec.{key}")
            if key == "motor" and not isinstance(v, int):
                raise ConfigError(f"must be an integer 1..4, got {v!r}", where="FaultSpec.motor")
            if not lo <= v <= hi:
                raise ConfigError(f"must be in [{lo:g}, {hi:g}] {unit}".rstrip(), where=f"FaultSpec.{key}")
        if self.name == "side_force" and self.value == 0.0:
            raise ConfigError("a side force of 0 N is no fault", where="FaultSpec.value")


@dataclass(frozen=True, slots=True, kw_only=True)
class MismatchSpec:
    """Plant versus controller-nominal mismatch, ``(plant - nominal) / nominal``.

    The rule (issue 20): a ``sim: {mismatch: {...}}`` block replaces the simulator's default
    mismatch as a whole, so a field the block does not name is 0 (no mismatch on it); without a
    block (``SimSpec.mismatch`` None) the simulator's default mismatch stays. None here is kept
    for code that builds a spec by hand and means "the simulator's default for this field".
    """

    mass_frac: float | None = 0.0
    inertia_frac: float | None = 0.0
    thrust_constant_frac: float | None = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadChange:
    """``mass_kg`` added to the plant at mission time ``t_s`` (negative: dropped)."""

    t_s: float
    mass_kg: float


GUST_TAU_RANGE_S = (0.05, 60.0)  # sim.gust_tau_s limits: a 20-sample gust to a minute-long one


@dataclass(frozen=True, slots=True, kw_only=True)
class SimSpec:
    """Simulator settings (ignored by hardware backends); None leaves the simulator's default."""

    wind_ned_m_s: Vec3 | None = None
    gust_sigma_m_s: float | None = None
    gust_tau_s: float | None = None  # gust correlation time (first-order Gauss-Markov)
    mismatch: MismatchSpec | None = None
    ground_texture_norm: float | None = None
    lighting_norm: float | None = None
    payload_change: PayloadChange | None = None
    battery_sag: bool | None = None


# ============================================================================ the mission


@dataclass(frozen=True, slots=True, kw_only=True)
class MissionSpec:
    """A validated mission (SI, NED, take-off relative). Built by ``load_mission``."""

    name: str
    description: str = ""
    vehicle: str = "hummingbird"
    #: the nominal vehicle model (``vehicle:`` key: a named model, a vehicle file or inline
    #: values); None: the named model ``vehicle``
    vehicle_model: VehicleModel | None = None
    sensors: str = "default"
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    segments: tuple[Segment, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    geofence: Geofence = field(default_factory=Geofence)
    expect: Expectations = field(default_factory=Expectations)
    pilot: tuple[PilotEvent, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    sim: SimSpec = field(default_factory=SimSpec)
    seed: int | None = None
    #: "required" (default): no arming without the safety pilot's RC; "optional": bench/SITL flights
    rc: str = "required"
    source: str = field(default="", compare=False)
    locations: tuple[tuple[str, int], ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.vehicle_model is not None:
            if not isinstance(self.vehicle_model, VehicleModel) or self.vehicle_model.name != self.vehicle:
                raise ConfigError("vehicle_model must be a VehicleModel named vehicle", where="MissionSpec")
        elif self.vehicle not in VEHICLES:
            raise ConfigError(f"vehicle must be one of {', '.join(VEHICLES)}", where="MissionSpec")
        if self.rc not in RC_POLICIES:
            raise ConfigError(f"rc must be one of {', '.join(RC_POLICIES)}", where="MissionSpec")
        if self.sensors not in SENSOR_PROFILES:
            raise ConfigError(f"sensors must be one of {', '.join(SENSOR_PROFILES)}", where="MissionSpec")
        if len(self.segments) < 2 or self.segments[0].kind != "takeoff" or self.segments[-1].kind != "land":
            raise ConfigError("segments must start with takeoff and end with land", where="MissionSpec")

    def line_of(self, key: str) -> int | None:
        """The file line of a dotted key (``"controller.overrides.x.lambda_per_s"``), or None."""
        for k, line in self.locations:
            if k == key:
                return line
        return None

    def where(self, key: str) -> str:
        """``FILE:LINE: KEY`` for a dotted key, for errors found after loading.

        Falls back to the nearest enclosing key that has a line, then to the file alone.
        """
        probe = key
        while probe:
            line = self.line_of(probe)
            if line is not None:
                return f"{self.source}:{line}: {key}"
            cut = max(probe.rfind("."), probe.rfind("["))
            probe = probe[:cut] if cut > 0 else ""
        return f"{self.source}:1: {key}"
