"""Parameters of the simulated vehicle, its sensors and its environment.

Everything here is a frozen, validated dataclass; nothing changes during a flight. The plant that
is simulated is the *true* vehicle, ``SimConfig.vehicle`` scaled by ``SimConfig.mismatch``, plus
any payload; ``SimConfig.vehicle`` itself is the *nominal* model, the one the flight stack (and
the simulated vehicle firmware in :mod:`sim_backend.vehicle_fc`) is told about: the stack's
vehicle model (:mod:`flightstack.vehicle.model`) plus the plant-only terms (:data:`PLANT_TERMS`).
That split is the controller-nominal vs true mismatch the paper's UDE is meant to absorb (paper
Sec. 1, "model uncertainties ... caused by aerodynamic effects, battery voltage dropping, and
payload change").

Frames: world NED (z down, ground plane at z = 0), body FRD. Units SI, in the field names.
Vehicle constants cite their public source beside each value (flightstack/vehicle/model.py for
the model's, here for the plant-only ones; docs/vehicle.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from flightstack.core.disturbances import DisturbanceSet
from flightstack.core.errors import ConfigError
from flightstack.vehicle.model import MODELS, VehicleModel
from sim_backend.vehicle_fc import FcGains

Vec3 = tuple[float, float, float]

PLANT_DT_MAX_S = 0.001  # issue 2: "fixed-step integration at 1 kHz or faster"


def _finite(obj: object, name: str) -> float:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"must be a finite number, got {v!r}", f"{type(obj).__name__}.{name}")
    return float(v)


def _positive(obj: object, *names: str) -> None:
    for n in names:
        if not _finite(obj, n) > 0.0:
            raise ConfigError(f"must be > 0, got {getattr(obj, n)!r}", f"{type(obj).__name__}.{n}")


def _non_negative(obj: object, *names: str) -> None:
    for n in names:
        if not _finite(obj, n) >= 0.0:
            raise ConfigError(f"must be >= 0, got {getattr(obj, n)!r}", f"{type(obj).__name__}.{n}")


def _unit_interval(obj: object, *names: str) -> None:
    for n in names:
        v = _finite(obj, n)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"must be in [0, 1], got {v!r}", f"{type(obj).__name__}.{n}")


def _vec3(obj: object, name: str) -> None:
    v = getattr(obj, name)
    if not (
        isinstance(v, tuple)
        and len(v) == 3
        and all(isinstance(c, (int, float)) and math.isfinite(c) for c in v)
    ):
        raise ConfigError(f"must be a tuple of 3 finite numbers, got {v!r}", f"{type(obj).__name__}.{name}")


# ----------------------------------------------------------------------------- vehicle


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleParams(VehicleModel):
    """A vehicle model (:class:`flightstack.vehicle.model.VehicleModel`: mass, inertia, rotors,
    motors, "+" layout) plus what only the simulated plant needs: rotor inertia, drag and the
    hard-landing threshold.

    Rotor 1 front (+x), 2 right (+y), 3 rear (-x), 4 left (-y); rotors 1 and 3 spin clockwise
    seen from above. Thrust per rotor ``f = h_F w^2``, drag torque ``h_M w^2`` (paper eq 1).
    """

    rotor_inertia_kg_m2: float  # J, one rotor about its spin axis
    rotor_drag_coeff: float  # N/((rad/s)(m/s)): force = -coeff * sum|w| * v_air in the rotor plane
    body_drag_xy_n_s2_m2: float = 0.5e-2  # RotorPy hummingbird_params.py c_Dx = c_Dy (parasitic, quadratic)
    body_drag_z_n_s2_m2: float = 1.0e-2  # RotorPy hummingbird_params.py c_Dz
    # Touchdown vertical speed above which a landing is reported hard.
    hard_landing_speed_m_s: float = 1.0  # chosen: ~3x a normal 0.3-0.5 m/s landing descent; AscTec gives none

    def __post_init__(self) -> None:
        _positive(
            self,
            "mass_kg",
            "arm_length_m",
            "inertia_xx_kg_m2",
            "inertia_yy_kg_m2",
            "inertia_zz_kg_m2",
            "thrust_coeff_n_s2",
            "moment_coeff_nm_s2",
            "motor_tau_up_s",
            "motor_tau_down_s",
            "rotor_speed_max_rad_s",
            "hard_landing_speed_m_s",
            "g",
        )
        _non_negative(
            self,
            "rotor_inertia_kg_m2",
            "rotor_speed_min_rad_s",
            "rotor_drag_coeff",
            "body_drag_xy_n_s2_m2",
            "body_drag_z_n_s2_m2",
        )
        if not self.rotor_speed_min_rad_s < self.rotor_speed_max_rad_s:
            raise ConfigError("must be below rotor_speed_max_rad_s", "VehicleParams.rotor_speed_min_rad_s")
        ixx, iyy, izz = self.inertia_xx_kg_m2, self.inertia_yy_kg_m2, self.inertia_zz_kg_m2
        # A physical rigid body satisfies the triangle inequality on its principal moments.
        if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
            raise ConfigError("principal moments violate the triangle inequality", "VehicleParams.inertia_*")
        try:
            VehicleModel._check(self)  # layout, name
        except ConfigError as exc:
            raise ConfigError(str(exc), f"VehicleParams.{exc.where}") from None

    @classmethod
    def from_model(cls, model: VehicleModel, **plant: Any) -> VehicleParams:
        """The simulated vehicle of a model: its fields plus the plant-only ones in ``plant``."""
        return cls(**{f.name: getattr(model, f.name) for f in fields(VehicleModel)}, **plant)

    def model(self) -> VehicleModel:
        """The vehicle model alone (what a flight stack is told)."""
        return VehicleModel(**{f.name: getattr(self, f.name) for f in fields(VehicleModel)})

    def hover_rotor_speed_rad_s(self, g_m_s2: float = 9.80665) -> float:
        """Rotor speed at which four rotors carry ``mass_kg`` (nominal model)."""
        return math.sqrt(self.mass_kg * g_m_s2 / (4.0 * self.thrust_coeff_n_s2))

    def max_total_thrust_n(self) -> float:
        return 4.0 * self.thrust_coeff_n_s2 * self.rotor_speed_max_rad_s**2

    def rotor_speed_for_thrust_rad_s(self, thrust_n: float) -> float:
        """Thrust-to-speed map of one rotor (inverse of eq 1), clamped to the speed limits."""
        w = math.sqrt(max(0.0, thrust_n) / self.thrust_coeff_n_s2)
        return min(self.rotor_speed_max_rad_s, max(self.rotor_speed_min_rad_s, w))


# Plant-only terms of the named models (the models themselves, with their sources, are in
# flightstack/vehicle/model.py). RotorS: ethz-asl/rotors_simulator @ cd813b7,
# rotors_description/urdf/hummingbird.xacro. RotorS rotor_inertia: box_inertia(x=radius 0.1,
# y=0.015, z=0.003, mass_rotor 0.009) about the spin axis, m (x^2 + y^2) / 12 (without RotorS's
# x10 "rotor_velocity_slowdown_sim" hack).
_ROTORS_ROTOR_INERTIA = 0.009 * (0.1**2 + 0.015**2) / 12.0
_ROTORS_ROTOR_DRAG = 8.06428e-05  # RotorS rotor_drag_coefficient

#: per named model: rotor inertia, drag and hard-landing threshold of the simulated plant; a
#: model with another name (a vehicle file) is simulated with the ``hummingbird`` entry
PLANT_TERMS: dict[str, dict[str, float]] = {
    "hummingbird": {
        "rotor_inertia_kg_m2": _ROTORS_ROTOR_INERTIA,  # RotorS rotor box inertia (see above)
        "rotor_drag_coeff": _ROTORS_ROTOR_DRAG,
        "hard_landing_speed_m_s": 1.0,
    },
    # RotorPy rotorpy/vehicles/hummingbird_params.py
    "rotorpy": {
        "rotor_inertia_kg_m2": _ROTORS_ROTOR_INERTIA,  # RotorPy gives none: RotorS value
        "rotor_drag_coeff": 1.19e-04,  # RotorPy k_d (rotor drag)
        "body_drag_xy_n_s2_m2": 0.5e-2,  # RotorPy c_Dx, c_Dy
        "body_drag_z_n_s2_m2": 1.0e-2,  # RotorPy c_Dz
        "hard_landing_speed_m_s": 1.0,
    },
    "boucek": {
        "rotor_inertia_kg_m2": _ROTORS_ROTOR_INERTIA,  # not given: RotorS value
        "rotor_drag_coeff": _ROTORS_ROTOR_DRAG,  # not given: RotorS rotor_drag_coefficient
        "hard_landing_speed_m_s": 1.0,
    },
}


def sim_vehicle(model: VehicleModel) -> VehicleParams:
    """The simulator's nominal vehicle for a model: the model plus its plant-only terms
    (:data:`PLANT_TERMS` by the model's name, the ``hummingbird`` entry for any other name)."""
    if isinstance(model, VehicleParams):
        return model
    return VehicleParams.from_model(model, **PLANT_TERMS.get(model.name, PLANT_TERMS["hummingbird"]))


VEHICLE_PROFILES: dict[str, VehicleParams] = {name: sim_vehicle(m) for name, m in MODELS.items()}


# ----------------------------------------------------------------------------- sensors


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorProfile:
    """Rates, noise, biases and latencies of the simulated sensors.

    Noise values are 1-sigma *per sample* (white, Gaussian). Biases: a turn-on value drawn once
    per flight, plus a random walk whose increment over ``dt`` has sigma ``walk * sqrt(dt)``.
    Latency is from the instant a sample is taken to the instant it is delivered.

    Attitude (the IMU's own AHRS estimate): roll/pitch error = turn-on offset + a leaky random
    walk (gravity aiding keeps it bounded, correlation time ``attitude_walk_tau_s``) + white noise.
    Yaw: with ``heading_source`` on (default, magnetometer-like) the yaw error behaves like the
    roll/pitch error; with it off the AHRS integrates its biased z gyro, so yaw drifts at the
    gyro's z bias (turn-on + random walk) without bound.

    PX4FLOW: flow noise on the mean flow *rate* over one sample is ``flow_noise_rad_s`` x
    ``(1 + flow_noise_height_gain_per_m d)`` x ``(1 + flow_noise_quality_gain (1 - q / 255))``
    (d: distance along the optical axis, q: quality), see
    :func:`sim_backend.sensors.flow_noise_sigma_rad_s`.
    Quality follows the firmware's block-match count (docs/protocols.md#px4flow-quality), see
    :func:`sim_backend.sensors.flow_match_probability`.

    Sonar: measures the distance along its axis (body z), ``h / cos(tilt)``, like the flow's d;
    reads 0 beyond ``sonar_max_m`` (the reported PX4FLOW failure, PX4-Flow issue #30);
    below ``sonar_min_m`` (e.g. standing on the ground) it reads ``sonar_below_min_reading_m``,
    like a MaxBotix reporting its blanking floor, placed under ``sonar_min_m`` so that a consumer
    can tell it from a valid reading. ``sonar_spike_prob`` of the in-range readings are spikes,
    uniform in [sonar_min_m, sonar_max_m].
    """

    imu_rate_hz: float = 500.0
    imu_latency_s: float = 0.002
    attitude_noise_rad: float = 0.0025  # 0.14 deg; issue 2 demands >= 0.1 deg
    attitude_bias_sigma_rad: float = 0.0017  # 0.1 deg turn-on level error of the AHRS
    attitude_walk_rad_s_sqrt_s: float = 2.0e-4
    attitude_walk_tau_s: float = 30.0
    heading_source: bool = True
    rate_noise_rad_s: float = 0.006  # issue 2: >= 0.005 rad/s
    rate_bias_sigma_rad_s: float = 0.005  # turn-on, after the AHRS's power-up calibration
    rate_bias_walk_rad_s_sqrt_s: float = 3.8785e-5  # RotorS ADIS16448 gyroscope_random_walk
    accel_noise_m_s2: float = 0.09  # RotorS ADIS16448 4e-3 m/s^2/sqrt(Hz) at 500 Hz
    accel_bias_sigma_m_s2: float = 0.05
    accel_bias_walk_m_s2_sqrt_s: float = 6.0e-3  # RotorS ADIS16448 accelerometer_random_walk

    flow_rate_hz: float = 100.0
    flow_latency_s: float = 0.02  # PX4 EKF2_OF_DELAY default 20 ms; issue 2: >= 10 ms
    flow_noise_rad_s: float = 0.06  # issue 2: >= 0.05 rad/s per 100 Hz sample
    flow_noise_height_gain_per_m: float = 0.3
    flow_noise_quality_gain: float = 2.0
    flow_gyro_bias_sigma_rad_s: float = 0.003  # issue 2: >= 0.002 rad/s
    flow_gyro_noise_rad_s: float = 0.005
    flow_min_distance_m: float = 0.05  # floor on d in w - v/d (lens-to-ground when landed)
    flow_quality_rate_scale_rad_s: float = 4.0  # "you can't have large rotation rates" (PX4 #7053)

    sonar_rate_hz: float = 10.0  # PX4FLOW SONAR_TIMER_COUNT 100 ms
    sonar_latency_s: float = 0.02
    sonar_noise_m: float = 0.006  # issue 2: >= 5 mm
    sonar_spike_prob: float = 0.01  # issue 2: about 1 %
    sonar_min_m: float = 0.3  # PX4 px4flow.cpp PX4FLOW_MIN_DISTANCE
    sonar_max_m: float = 5.0  # PX4 px4flow.cpp PX4FLOW_MAX_DISTANCE
    sonar_below_min_reading_m: float = 0.25

    battery_rate_hz: float = 10.0
    battery_latency_s: float = 0.0
    battery_noise_v: float = 0.01

    def __post_init__(self) -> None:
        _positive(
            self, "imu_rate_hz", "flow_rate_hz", "sonar_rate_hz", "battery_rate_hz", "attitude_walk_tau_s"
        )
        _positive(self, "flow_min_distance_m", "flow_quality_rate_scale_rad_s", "sonar_min_m")
        _non_negative(
            self,
            "imu_latency_s",
            "attitude_noise_rad",
            "attitude_bias_sigma_rad",
            "attitude_walk_rad_s_sqrt_s",
            "rate_noise_rad_s",
            "rate_bias_sigma_rad_s",
            "rate_bias_walk_rad_s_sqrt_s",
            "accel_noise_m_s2",
            "accel_bias_sigma_m_s2",
            "accel_bias_walk_m_s2_sqrt_s",
            "flow_latency_s",
            "flow_noise_rad_s",
            "flow_noise_height_gain_per_m",
            "flow_noise_quality_gain",
            "flow_gyro_bias_sigma_rad_s",
            "flow_gyro_noise_rad_s",
            "sonar_latency_s",
            "sonar_noise_m",
            "battery_latency_s",
            "battery_noise_v",
        )
        _unit_interval(self, "sonar_spike_prob")
        if not isinstance(self.heading_source, bool):
            raise ConfigError("must be a bool", "SensorProfile.heading_source")
        if not self.sonar_max_m > self.sonar_min_m:
            raise ConfigError("must be above sonar_min_m", "SensorProfile.sonar_max_m")
        if not 0.0 < _finite(self, "sonar_below_min_reading_m") < self.sonar_min_m:
            raise ConfigError("must be in (0, sonar_min_m)", "SensorProfile.sonar_below_min_reading_m")


SENSOR_PROFILES: dict[str, SensorProfile] = {
    "default": SensorProfile(),
    # Debugging: no noise, no bias, no latency, no spikes; same rates and ranges.
    "ideal": SensorProfile(
        imu_latency_s=0.0,
        attitude_noise_rad=0.0,
        attitude_bias_sigma_rad=0.0,
        attitude_walk_rad_s_sqrt_s=0.0,
        rate_noise_rad_s=0.0,
        rate_bias_sigma_rad_s=0.0,
        rate_bias_walk_rad_s_sqrt_s=0.0,
        accel_noise_m_s2=0.0,
        accel_bias_sigma_m_s2=0.0,
        accel_bias_walk_m_s2_sqrt_s=0.0,
        flow_latency_s=0.0,
        flow_noise_rad_s=0.0,
        flow_gyro_bias_sigma_rad_s=0.0,
        flow_gyro_noise_rad_s=0.0,
        sonar_latency_s=0.0,
        sonar_noise_m=0.0,
        sonar_spike_prob=0.0,
        battery_noise_v=0.0,
    ),
}


# ----------------------------------------------------------------------------- uncertainty, environment


@dataclass(frozen=True, slots=True, kw_only=True)
class Mismatch:
    """True plant = nominal x scale. Defaults: the plant is 10 % heavier, has 10 % more inertia
    and 10 % less thrust per rad^2/s^2 than the controller is told (issue 2: at least 10 %)."""

    mass_scale: float = 1.10
    inertia_scale: float = 1.10
    thrust_coeff_scale: float = 0.90
    moment_coeff_scale: float = 1.0

    def __post_init__(self) -> None:
        _positive(self, "mass_scale", "inertia_scale", "thrust_coeff_scale", "moment_coeff_scale")

    @classmethod
    def none(cls) -> Mismatch:
        return cls(mass_scale=1.0, inertia_scale=1.0, thrust_coeff_scale=1.0, moment_coeff_scale=1.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class BatteryModel:
    """LiPo pack whose terminal voltage sags over the flight and with load.

    Open-circuit voltage follows a typical LiPo per-cell curve of state of charge (4.20 V full,
    3.30 V empty, see :data:`sim_backend.dynamics.LIPO_OCV_TABLE`); the terminal voltage is that
    minus ``internal_resistance_ohm`` x current. Current is ``idle_current_a`` plus
    ``hover_current_a`` scaled by rotor aerodynamic power (sum w^3) relative to hover.
    The ESCs' command-to-speed map was calibrated on a full pack, so the rotor speed actually
    reached is the commanded one times ``(V / V_full) ** speed_voltage_exponent``: as the pack
    sags, the same command gives less thrust (paper: "battery voltage dropping"). With
    ``enabled=False`` the voltage stays at ``V_full`` and commands are met exactly.
    """

    enabled: bool = True
    cells: int = 3  # AscTec Hummingbird: 3S LiPo
    capacity_mah: float = 2100.0  # AscTec Hummingbird standard pack, 2100 mAh
    internal_resistance_ohm: float = 0.03
    hover_current_a: float = 6.0  # ~20 min on 2100 mAh
    idle_current_a: float = 0.3  # flight electronics
    speed_voltage_exponent: float = 1.0  # open-loop ESC: speed ~ voltage x duty
    initial_charge_frac: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError("must be a bool", "BatteryModel.enabled")
        if not isinstance(self.cells, int) or isinstance(self.cells, bool) or not 1 <= self.cells <= 12:
            raise ConfigError(f"must be an integer 1..12, got {self.cells!r}", "BatteryModel.cells")
        _positive(self, "capacity_mah")
        _non_negative(
            self, "internal_resistance_ohm", "hover_current_a", "idle_current_a", "speed_voltage_exponent"
        )
        _unit_interval(self, "initial_charge_frac")

    @property
    def full_voltage_v(self) -> float:
        return 4.2 * self.cells


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadChange:
    """At sim time ``t_s`` the vehicle's mass changes by ``mass_kg`` (> 0 picks up, < 0 drops).

    Modelled as a point mass at the centre of gravity (inertia unchanged)."""

    t_s: float
    mass_kg: float

    def __post_init__(self) -> None:
        _non_negative(self, "t_s")
        _finite(self, "mass_kg")


@dataclass(frozen=True, slots=True, kw_only=True)
class Wind:
    """Steady wind (NED, the air's velocity over ground) plus first-order Gauss-Markov gusts per
    axis with stationary sigma ``gust_sigma_m_s`` and correlation time ``gust_tau_s``."""

    steady_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 2.0

    def __post_init__(self) -> None:
        _vec3(self, "steady_ned_m_s")
        _non_negative(self, "gust_sigma_m_s")
        _positive(self, "gust_tau_s")


@dataclass(frozen=True, slots=True, kw_only=True)
class GroundParams:
    """What the PX4FLOW camera sees. texture: 0 (blank floor) .. 1 (rich); lighting: 0 (dark) .. 1."""

    texture: float = 0.9
    lighting: float = 1.0

    def __post_init__(self) -> None:
        _unit_interval(self, "texture", "lighting")


# ----------------------------------------------------------------------------- top level


@dataclass(frozen=True, slots=True, kw_only=True)
class SimConfig:
    """Everything a :class:`sim_backend.sim.Simulation` needs besides its random generator.

    ``vehicle`` is NOMINAL (what controllers are told); the true plant is ``vehicle`` x
    ``mismatch`` (+ ``payload`` once it happens). ``forces``: only its ``force_x/y/z`` points
    (NED world, N) are applied by the plant, at disturbance time = sim time - the epoch set with
    :meth:`Simulation.set_disturbance_epoch` (0 by default); the runtime applies the others.
    """

    vehicle: VehicleParams
    mismatch: Mismatch = field(default_factory=Mismatch)
    sensors: SensorProfile = field(default_factory=SensorProfile)
    battery: BatteryModel = field(default_factory=BatteryModel)
    payload: PayloadChange | None = None
    wind: Wind = field(default_factory=Wind)
    ground: GroundParams = field(default_factory=GroundParams)
    forces: DisturbanceSet = field(default_factory=DisturbanceSet)
    plant_dt_s: float = 0.001
    attitude_fc_rate_hz: float = 500.0
    fc_gains: FcGains = field(default_factory=FcGains)
    initial_pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
    yaw0_rad: float = 0.0

    def __post_init__(self) -> None:
        checks: tuple[tuple[str, type | tuple[type, ...]], ...] = (
            ("vehicle", VehicleParams),
            ("mismatch", Mismatch),
            ("sensors", SensorProfile),
            ("battery", BatteryModel),
            ("wind", Wind),
            ("ground", GroundParams),
            ("forces", DisturbanceSet),
            ("fc_gains", FcGains),
        )
        for name, typ in checks:
            if not isinstance(getattr(self, name), typ):
                raise ConfigError(
                    f"must be a {typ}, got {type(getattr(self, name)).__name__}", f"SimConfig.{name}"
                )
        if self.payload is not None and not isinstance(self.payload, PayloadChange):
            raise ConfigError("must be a PayloadChange or None", "SimConfig.payload")
        dt = _finite(self, "plant_dt_s")
        if not 0.0 < dt <= PLANT_DT_MAX_S:
            raise ConfigError(f"must be in (0, {PLANT_DT_MAX_S}], got {dt!r}", "SimConfig.plant_dt_s")
        plant_rate_hz = 1.0 / dt
        s = self.sensors
        for name, rate in (
            ("sensors.imu_rate_hz", s.imu_rate_hz),
            ("sensors.flow_rate_hz", s.flow_rate_hz),
            ("sensors.sonar_rate_hz", s.sonar_rate_hz),
            ("sensors.battery_rate_hz", s.battery_rate_hz),
            ("attitude_fc_rate_hz", _finite(self, "attitude_fc_rate_hz")),
        ):
            if not 0.0 < rate <= plant_rate_hz * (1.0 + 1e-9):
                raise ConfigError(
                    f"must be in (0, plant rate {plant_rate_hz:g} Hz], got {rate!r}", f"SimConfig.{name}"
                )
        _vec3(self, "initial_pos_ned_m")
        if self.initial_pos_ned_m[2] > 0.0:
            raise ConfigError("z must be <= 0 (NED, ground at z = 0)", "SimConfig.initial_pos_ned_m")
        _finite(self, "yaw0_rad")
        if (
            self.payload is not None
            and self.vehicle.mass_kg * self.mismatch.mass_scale + self.payload.mass_kg <= 0.0
        ):
            raise ConfigError("payload would make the mass non-positive", "SimConfig.payload.mass_kg")

    def true_vehicle(self) -> VehicleParams:
        """The plant actually simulated (before any payload change)."""
        v, m = self.vehicle, self.mismatch
        return replace(
            v,
            mass_kg=v.mass_kg * m.mass_scale,
            inertia_xx_kg_m2=v.inertia_xx_kg_m2 * m.inertia_scale,
            inertia_yy_kg_m2=v.inertia_yy_kg_m2 * m.inertia_scale,
            inertia_zz_kg_m2=v.inertia_zz_kg_m2 * m.inertia_scale,
            thrust_coeff_n_s2=v.thrust_coeff_n_s2 * m.thrust_coeff_scale,
            moment_coeff_nm_s2=v.moment_coeff_nm_s2 * m.moment_coeff_scale,
        )


def default_sim_config(
    vehicle: str | VehicleModel = "hummingbird", sensors: str | SensorProfile = "default", **overrides: Any
) -> SimConfig:
    """The shipped configuration: a named vehicle profile and sensor profile, default mismatch,
    battery, calm wind, textured well-lit floor, start on the ground at the origin.

    ``vehicle`` / ``sensors``: a profile name (:data:`VEHICLE_PROFILES`, :data:`SENSOR_PROFILES`)
    or the object itself (a :class:`VehicleModel` gets its plant terms from :func:`sim_vehicle`).
    ``overrides`` replace any other :class:`SimConfig` field, e.g.
    ``mismatch=Mismatch.none()``.
    """
    if isinstance(vehicle, str):
        if vehicle not in VEHICLE_PROFILES:
            raise ConfigError(
                f"unknown vehicle profile {vehicle!r}; one of {', '.join(VEHICLE_PROFILES)}", "vehicle"
            )
        vehicle = VEHICLE_PROFILES[vehicle]
    vehicle = sim_vehicle(vehicle)
    if isinstance(sensors, str):
        if sensors not in SENSOR_PROFILES:
            raise ConfigError(
                f"unknown sensor profile {sensors!r}; one of {', '.join(SENSOR_PROFILES)}", "sensors"
            )
        sensors = SENSOR_PROFILES[sensors]
    known = {f.name for f in fields(SimConfig)} - {"vehicle", "sensors"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(f"unknown SimConfig field(s) {', '.join(unknown)}", "default_sim_config")
    return SimConfig(vehicle=vehicle, sensors=sensors, **overrides)
