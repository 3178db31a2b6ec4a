"""The nominal vehicle model: the one description of an airframe that the stack reads.

A :class:`VehicleModel` is what the flight stack *believes* about the vehicle: mass, inertia,
rotor geometry and constants, rotor speed range, motor time constants and the mixer layout.
Its readers (docs/vehicle.md has the table):

- control: the position loop's ``m g`` and ``m g / F`` (``mass_kg``, ``g``); the parameter sets'
  inertia- and mass-dependent gains and the thrust and torque limits are re-expressed for the
  model by :func:`flightstack.control.params.params_for_vehicle`;
- the mixer (``flightstack.control.mixer``): arm length, thrust and moment constants, rotor
  speed range, layout;
- the estimator and the hover-thrust learner: ``mass_kg`` and ``hover_thrust_n``
  (``flightstack.runtime.build.Components``);
- the hardware backends: the PX4 and AscTec thrust scaling (``mass_kg``), the PX4 DDS
  newton/newton-metre map (arm, constants, maximum rotor speed);
- the simulator: its nominal vehicle is this model plus the plant-only terms (drag, rotor
  inertia, ``sim_backend.config.VehicleParams``); the simulated *true* vehicle is that times the
  mission's mismatch, built in ``sim_backend`` only.

Pure data: no I/O (``flightstack.vehicle.file`` reads vehicle files). SI units, FRD body.

Named models (:data:`MODELS`), each constant with its public source (docs/vehicle.md#sources has
them in full, docs/vehicle.md#fields what each field is):

``hummingbird`` (the paper's vehicle, the default)
    Mass 0.675 kg: the paper (AscTec Hummingbird with its sensors, Sec 5.1.1). Everything else
    from RotorS (ethz-asl/rotors_simulator @ cd813b7, ``rotors_description/urdf/hummingbird.xacro``,
    whose header takes them from Wang et al., "Novel Dynamic Inversion Architecture Design for
    Quadrocopter Control"): arm 0.17 m; inertia 0.007, 0.007, 0.012 kg m^2; ``motor_constant``
    8.54858e-06 N/(rad/s)^2; ``moment_constant`` 0.016 m (yaw drag torque = 0.016 m x rotor
    thrust); ``time_constant_up`` 0.0125 s, ``time_constant_down`` 0.025 s; ``max_rot_velocity``
    838 rad/s. Idle (minimum armed) speed 1100 rpm = 115.2 rad/s: the AscTec Autopilot SDK's
    direct individual motor command range on the Hummingbird, 1100..8600 rpm (``sdkio.h``).
``rotorpy``
    RotorPy ``rotorpy/vehicles/hummingbird_params.py`` (from a UNM thesis and IEEE 7991501):
    mass 0.500 kg, inertia 3.65e-3, 3.68e-3, 7.03e-3 kg m^2, ``k_eta`` 5.57e-06 N/(rad/s)^2,
    ``k_m`` 1.36e-07 N m/(rad/s)^2, ``tau_m`` 0.005 s, 0..1500 rad/s. RotorPy mounts the rotors
    in an "x"; here they sit on "+" arms at the same 0.17 m.
``boucek``
    Boucek and Flidr, "Explicit Interpolating Control of UAV", MMAR 2019
    (doi 10.1109/MMAR.2019.8864719): mass 0.5 kg, arm 0.174 m, inertia 6.4e-3, 6.4e-3, 0.0125
    kg m^2, ``k_T`` 3.2032e-06, ``k_tau`` 1.33191e-07, speed 2 pi 64 (18..200) / 60 rad/s. It
    gives no motor time constants: RotorS's Hummingbird values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from flightstack.core.errors import ConfigError

#: standard gravity [m/s^2] (the runtime and the simulator use the same value)
G_STANDARD_M_S2 = 9.80665

#: mixer layouts: "+" (paper Fig 1): rotor 1 front, 2 right, 3 rear, 4 left; 1 and 3 clockwise
#: seen from above
LAYOUTS = ("+",)

#: the numeric fields a vehicle file gives, in the order docs/vehicle.md lists them
NUMBER_FIELDS = (
    "mass_kg",
    "inertia_xx_kg_m2",
    "inertia_yy_kg_m2",
    "inertia_zz_kg_m2",
    "arm_length_m",
    "thrust_coeff_n_s2",
    "moment_coeff_nm_s2",
    "rotor_speed_min_rad_s",
    "rotor_speed_max_rad_s",
    "motor_tau_up_s",
    "motor_tau_down_s",
)


def _number(name: str, value: object, *, positive: bool = True) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= 0.0 if positive else value < 0.0):  # type: ignore[operator]
        raise ConfigError(f"must be a finite number {'>' if positive else '>='} 0, got {value!r}", where=name)


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleModel:
    """The nominal model of a quadrotor (what the stack is told, not the truth).

    Rotor thrust ``f = thrust_coeff_n_s2 w^2`` [N], rotor drag torque ``moment_coeff_nm_s2 w^2``
    [N m] (paper eq 1); first-order motors with ``motor_tau_up_s`` spinning up and
    ``motor_tau_down_s`` spinning down; ``rotor_speed_min_rad_s`` is the idle speed while armed.
    ``layout``: see :data:`LAYOUTS`. ``name``: how missions and logs call it.
    """

    mass_kg: float
    inertia_xx_kg_m2: float
    inertia_yy_kg_m2: float
    inertia_zz_kg_m2: float
    arm_length_m: float
    thrust_coeff_n_s2: float  # [N per (rad/s)^2]
    moment_coeff_nm_s2: float  # [N m per (rad/s)^2]
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    g: float = G_STANDARD_M_S2  # [m/s^2]
    motor_tau_up_s: float
    motor_tau_down_s: float
    layout: str = "+"
    name: str = "custom"

    def __post_init__(self) -> None:
        self._check()

    def _check(self) -> None:
        for f in (*NUMBER_FIELDS, "g"):
            _number(f, getattr(self, f), positive=f != "rotor_speed_min_rad_s")
        if not self.rotor_speed_min_rad_s < self.rotor_speed_max_rad_s:
            raise ConfigError("must be below rotor_speed_max_rad_s", where="rotor_speed_min_rad_s")
        ixx, iyy, izz = self.inertia_xx_kg_m2, self.inertia_yy_kg_m2, self.inertia_zz_kg_m2
        # a physical rigid body satisfies the triangle inequality on its principal moments
        if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
            raise ConfigError(
                "principal moments violate the triangle inequality (Ixx + Iyy >= Izz, ...)",
                where="inertia_zz_kg_m2",
            )
        if self.layout not in LAYOUTS:
            raise ConfigError(f"must be one of {', '.join(LAYOUTS)}, got {self.layout!r}", where="layout")
        if not (isinstance(self.name, str) and self.name.strip()):
            raise ConfigError(f"must be a non-empty string, got {self.name!r}", where="name")

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust with every rotor at its maximum speed [N]."""
        return 4.0 * self.thrust_coeff_n_s2 * self.rotor_speed_max_rad_s**2

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust that carries the nominal mass [N]."""
        return self.mass_kg * self.g

    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the nominal mass [rad/s]."""
        return math.sqrt(self.mass_kg * self.g / (4.0 * self.thrust_coeff_n_s2))

    def values(self) -> dict[str, object]:
        """Every field by name (a vehicle file's keys, plus ``g``)."""
        return {f.name: getattr(self, f.name) for f in fields(VehicleModel)}


# RotorS hummingbird.xacro (module docstring)
_ROTORS_KF_N_S2 = 8.54858e-06  # motor_constant
_ROTORS_MOMENT_ARM_M = 0.016  # moment_constant: yaw torque = 0.016 m x rotor thrust

HUMMINGBIRD = VehicleModel(
    name="hummingbird",
    mass_kg=0.675,  # the paper, Sec 5.1.1: 675 g with sensors
    inertia_xx_kg_m2=0.007,  # RotorS body_inertia ixx
    inertia_yy_kg_m2=0.007,  # RotorS iyy
    inertia_zz_kg_m2=0.012,  # RotorS izz
    arm_length_m=0.17,  # RotorS arm_length
    thrust_coeff_n_s2=_ROTORS_KF_N_S2,  # RotorS motor_constant
    moment_coeff_nm_s2=_ROTORS_MOMENT_ARM_M * _ROTORS_KF_N_S2,  # RotorS moment_constant x motor_constant
    rotor_speed_min_rad_s=1100.0 * 2.0 * math.pi / 60.0,  # AscTec SDK: 1100..8600 rpm
    rotor_speed_max_rad_s=838.0,  # RotorS max_rot_velocity
    motor_tau_up_s=0.0125,  # RotorS time_constant_up
    motor_tau_down_s=0.025,  # RotorS time_constant_down
)

ROTORPY = VehicleModel(
    name="rotorpy",
    mass_kg=0.500,  # RotorPy mass
    inertia_xx_kg_m2=3.65e-3,  # RotorPy Ixx
    inertia_yy_kg_m2=3.68e-3,  # RotorPy Iyy
    inertia_zz_kg_m2=7.03e-3,  # RotorPy Izz
    arm_length_m=0.17,  # RotorPy arm length (on "+" arms here)
    thrust_coeff_n_s2=5.57e-06,  # RotorPy k_eta
    moment_coeff_nm_s2=1.36e-07,  # RotorPy k_m
    rotor_speed_min_rad_s=0.0,  # RotorPy rotor_speed_min
    rotor_speed_max_rad_s=1500.0,  # RotorPy rotor_speed_max
    motor_tau_up_s=0.005,  # RotorPy tau_m (one constant for both directions)
    motor_tau_down_s=0.005,  # RotorPy tau_m
)

BOUCEK = VehicleModel(
    name="boucek",
    mass_kg=0.5,  # Boucek m
    inertia_xx_kg_m2=6.4e-3,  # Boucek Ix
    inertia_yy_kg_m2=6.4e-3,  # Boucek Iy
    inertia_zz_kg_m2=0.0125,  # Boucek Iz
    arm_length_m=0.174,  # Boucek arm
    thrust_coeff_n_s2=3.2032e-06,  # Boucek k_T
    moment_coeff_nm_s2=1.33191e-07,  # Boucek k_tau
    rotor_speed_min_rad_s=2.0 * math.pi * 64.0 * 18.0 / 60.0,  # Boucek w_min = 2 pi 64 18 / 60
    rotor_speed_max_rad_s=2.0 * math.pi * 64.0 * 200.0 / 60.0,  # Boucek w_max = 2 pi 64 200 / 60
    motor_tau_up_s=0.0125,  # not given: RotorS time_constant_up
    motor_tau_down_s=0.025,  # not given: RotorS time_constant_down
)

#: the named models a mission's ``vehicle:`` key (or a vehicle file's ``base:``) can name
MODELS: dict[str, VehicleModel] = {m.name: m for m in (HUMMINGBIRD, ROTORPY, BOUCEK)}


def named_model(name: str) -> VehicleModel:
    """One of :data:`MODELS` by name (ConfigError naming the choices otherwise)."""
    if name not in MODELS:
        raise ConfigError(f"unknown vehicle {name!r}; one of {', '.join(MODELS)}", where="vehicle")
    return MODELS[name]


__all__ = [
    "BOUCEK",
    "G_STANDARD_M_S2",
    "HUMMINGBIRD",
    "LAYOUTS",
    "MODELS",
    "NUMBER_FIELDS",
    "ROTORPY",
    "VehicleModel",
    "named_model",
]
