"""Messages exchanged between backends, estimator, controllers and the runtime.

Every sample carries ``timestamp_s``: the time it was *taken* (sensor time), on the flight
clock (the runtime's monotonic or lockstep clock), not the time it arrived. Units are SI and
in the field names; world frame NED, body frame FRD. Angles in radians.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # Hamilton, scalar first [w, x, y, z], q_ned_frd


class CommandLevel(enum.Enum):
    """What a backend takes from the stack.

    MOTOR: rotor speeds, so our UDE attitude loop and mixer run on the companion.
    TORQUE: collective thrust + body torques, so our UDE attitude loop runs on the companion and
    the vehicle's own control allocation turns them into rotor commands (PX4 offboard
    thrust-and-torque).
    ATTITUDE: roll/pitch/yaw + thrust setpoints, so the vehicle's own attitude loop is inner.
    """

    MOTOR = "motor"
    TORQUE = "torque"
    ATTITUDE = "attitude"


# ----------------------------------------------------------------------------- sensors


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Attitude estimate, body rates and specific force from the vehicle's IMU.

    ``acc_*_m_s2`` is specific force in FRD (at rest, level: acc_z = -g).
    """

    timestamp_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_x_rad_s: float
    rate_y_rad_s: float
    rate_z_rad_s: float
    acc_x_m_s2: float
    acc_y_m_s2: float
    acc_z_m_s2: float


@dataclass(frozen=True, slots=True)
class FlowSample:
    """One PX4FLOW OPTICAL_FLOW_RAD-style sample (MAVLink conventions, docs/protocols.md#px4flow-mavlink).

    integrated_x_rad: flow about the sensor x axis (rotation-induced + translation: w_x - v_y/d)
    integrated_y_rad: flow about the sensor y axis (w_y + v_x/d)
    integrated_*gyro_rad: the flow sensor's own gyro, integrated over the same interval.
    distance_m: ground distance reported with the sample; <= 0 means invalid/unknown.
    quality: 0 (no flow) .. 255 (best).
    """

    timestamp_s: float
    integration_time_s: float
    integrated_x_rad: float
    integrated_y_rad: float
    integrated_xgyro_rad: float
    integrated_ygyro_rad: float
    integrated_zgyro_rad: float
    distance_m: float
    quality: int


@dataclass(frozen=True, slots=True)
class RangeSample:
    """Downward range (sonar). ``distance_m`` <= 0 or outside [min, max] is not a valid reading."""

    timestamp_s: float
    distance_m: float
    min_distance_m: float = 0.3
    max_distance_m: float = 5.0


@dataclass(frozen=True, slots=True)
class RcSample:
    """Safety pilot's input. Sticks normalised: roll/pitch/yaw in [-1, 1], throttle in [0, 1].

    ``override`` is the pilot asking for manual control (PX4 mode switch away from offboard,
    AscTec serial-enable switch off, the simulator's scripted pilot taking over).
    ``present`` is False when the RC link is lost.
    """

    timestamp_s: float
    roll_norm: float
    pitch_norm: float
    yaw_norm: float
    throttle_norm: float
    override: bool
    present: bool = True


@dataclass(frozen=True, slots=True)
class BatterySample:
    timestamp_s: float
    voltage_v: float
    remaining_frac: float | None = None


@dataclass(frozen=True, slots=True)
class LinkStatus:
    """Link and vehicle-side status.

    ``autonomy_accepted``: the vehicle is in the state where it flies our commands (PX4 in
    OFFBOARD, AscTec serial control enabled, sim not overridden).
    ``vehicle_mode``: the vehicle's own mode name, for logs.
    ``landed_state``: the vehicle's own land detector where it has one (PX4
    EXTENDED_SYS_STATE.landed_state): one of :data:`LANDED_STATES`; ``""`` when the vehicle
    reports none (the stack's land detector then decides alone).
    """

    timestamp_s: float
    connected: bool
    armed: bool
    autonomy_accepted: bool
    vehicle_mode: str = ""
    emergency: bool = False
    detail: str = ""
    landed_state: str = ""


#: Values of ``LinkStatus.landed_state`` (PX4's MAV_LANDED_STATE names, lower case); "" = unknown.
LANDED_STATES: tuple[str, ...] = ("", "on_ground", "in_air", "takeoff", "landing")


@dataclass(frozen=True, slots=True)
class TruthSample:
    """Simulator ground truth (only the simulator backends have it)."""

    timestamp_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_frd_rad_s: Vec3
    on_ground: bool
    hard_landing: bool


# ----------------------------------------------------------------------------- commands


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """Rotor speed commands, rotors 1 front, 2 right, 3 rear, 4 left (paper layout, FRD)."""

    timestamp_s: float
    rotor_speed_rad_s: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ThrustTorqueCommand:
    """Collective thrust [N] (along body -z) and body torques [N m] (FRD) for a vehicle-side
    control allocator (``CommandLevel.TORQUE``)."""

    timestamp_s: float
    thrust_n: float
    tau_roll_nm: float
    tau_pitch_nm: float
    tau_yaw_nm: float


@dataclass(frozen=True, slots=True)
class AttitudeThrustCommand:
    """Attitude + collective thrust setpoint for a vehicle-side attitude loop."""

    timestamp_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    yaw_rate_rad_s: float | None = None


# ----------------------------------------------------------------------------- estimator/control


@dataclass(frozen=True, slots=True)
class StateEstimate:
    """What the controllers fly on. Position NED (z negative up), velocity NED, attitude Euler ZYX.

    ``healthy`` False means the position estimate must not be trusted (the safety supervisor
    reads it); ``reason`` says why. ``pos_std_m``/``vel_std_m_s`` are 1-sigma confidences.
    """

    timestamp_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_x_rad_s: float
    rate_y_rad_s: float
    rate_z_rad_s: float
    healthy: bool = True
    reason: str = ""
    pos_std_m: Vec3 = (0.0, 0.0, 0.0)
    vel_std_m_s: Vec3 = (0.0, 0.0, 0.0)
    flow_quality: int = 0
    range_m: float = float("nan")
    # "" while every estimator integrity monitor passes, else the name of the first that failed
    # (flightstack.estimation.estimator.INTEGRITY_REASONS); latched until the vehicle is on the ground
    integrity: str = ""


@dataclass(frozen=True, slots=True)
class Reference:
    """Position reference with its first two derivatives (NED) and heading."""

    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    ax_m_s2: float = 0.0
    ay_m_s2: float = 0.0
    az_m_s2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
