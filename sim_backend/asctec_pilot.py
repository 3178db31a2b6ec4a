"""The AscTec emulator's safety pilot at the RC sticks (pure: truth and time step passed in).

When the pilot is in charge of the thrust (serial switch off, a host that commands no thrust, an
emergency or the pilot-less landing) the pilot holds the height (a PID on the simulator's truth,
like a person watching the vehicle), damps horizontal drift, and flies the scripted stick
deflections on top; in an emergency it keeps the vehicle level with the heading held and lets it
descend at :data:`EMERGENCY_DESCENT_M_S`. The sticks come out as the LL's stick-equivalent
inputs (:class:`LlSticks`), which is also what RC_DATA reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drivers import asctec_ll as ll
from sim_backend.pilot_script import CENTRED_STICKS

G_M_S2 = 9.80665
EMERGENCY_DESCENT_M_S = 0.5
PILOT_MAX_TILT_RAD = math.radians(20.0)
PILOT_MAX_YAW_RATE_RAD_S = math.radians(90.0)
PILOT_MAX_CLIMB_M_S = 1.0
PILOT_KP_1_S2 = 3.0
PILOT_KD_1_S = 3.0
PILOT_KI_1_S3 = 1.0
PILOT_KV_1_S = 0.8  # horizontal velocity damping (tilt per m/s, x g)
PILOT_TILT_LIMIT_RAD = 0.2


@dataclass(slots=True)
class LlSticks:
    """Stick-equivalent LL inputs: pitch/roll/yaw -2047..2047, thrust 0..4095; on the RC channels
    pitch/roll/yaw are offsets from ``ll.RC_CENTER`` (2048, as the codec decodes them)."""

    pitch: int = 0
    roll: int = 0
    yaw: int = 0
    thrust: int = 0


def thrust_cmd_to_n(cmd: int, full_thrust_n: float) -> float:
    """LL thrust command 0..4095 -> newtons, linear up to the full nominal thrust."""
    return max(0, min(ll.THRUST_MAX_CMD, cmd)) / ll.THRUST_MAX_CMD * full_thrust_n


def thrust_n_to_cmd(t_n: float, full_thrust_n: float) -> int:
    return max(0, min(ll.THRUST_MAX_CMD, round(t_n / full_thrust_n * ll.THRUST_MAX_CMD)))


class SafetyPilot:
    """The pilot's sticks each step (see the module doc).

    Parameters
    ----------
    mass_nom_kg : the nominal mass (the pilot's feel for the vehicle)
    hover_cmd_n : the thrust command (nominal newtons) that holds the true vehicle in hover: where
        an experienced pilot's throttle stick sits
    full_thrust_n : the LL's full-scale thrust, nominal newtons
    stick : the LL's stick scaling
    """

    def __init__(
        self, *, mass_nom_kg: float, hover_cmd_n: float, full_thrust_n: float, stick: ll.StickScaling
    ) -> None:
        self.mass_nom_kg = mass_nom_kg
        self.hover_cmd_n = hover_cmd_n
        self.full_thrust_n = full_thrust_n
        self.stick = stick
        #: the scripted deflections (roll, pitch, yaw -1..1, throttle 0..1; 0.5 = hold height)
        self.sticks_script: tuple[float, float, float, float] = CENTRED_STICKS
        self.z_hold_m = 0.0
        self.iz = 0.0
        #: the pilot flew the thrust in the last step
        self.in_charge_thrust = False
        self.sticks = LlSticks()

    def step(
        self,
        tr: Any,
        dt: float,
        *,
        in_charge_thrust: bool,
        motors_on: bool,
        emergency: bool,
        auto_land: bool,
    ) -> LlSticks:
        """The sticks for this step, from the truth ``tr`` (also kept in :attr:`sticks`)."""
        roll_n, pitch_n, yaw_n, thr_n = self.sticks_script
        flying = motors_on and not tr.on_ground
        z, vz = tr.pos_ned_m[2], tr.vel_ned_m_s[2]
        if emergency or auto_land:
            in_charge_thrust = True
            self.z_hold_m += EMERGENCY_DESCENT_M_S * dt
        if not in_charge_thrust or not flying:
            self.z_hold_m = z
            # the pilot's throttle starts from the vehicle's hover throttle when taking over
            self.iz = (self.hover_cmd_n / self.mass_nom_kg - G_M_S2) / PILOT_KI_1_S3
            self.in_charge_thrust = False
        else:
            self.in_charge_thrust = True
            self.z_hold_m -= (thr_n - 0.5) * 2.0 * PILOT_MAX_CLIMB_M_S * dt  # throttle up = climb (z up)
            ez = z - self.z_hold_m
            self.iz += ez * dt
        if flying:
            acc = G_M_S2 + PILOT_KP_1_S2 * (z - self.z_hold_m) + PILOT_KD_1_S * vz + PILOT_KI_1_S3 * self.iz
            thrust_n = max(0.0, self.mass_nom_kg * acc)
            cy, sy = math.cos(tr.yaw_rad), math.sin(tr.yaw_rad)
            vx_b = cy * tr.vel_ned_m_s[0] + sy * tr.vel_ned_m_s[1]
            vy_b = -sy * tr.vel_ned_m_s[0] + cy * tr.vel_ned_m_s[1]
            lim = PILOT_TILT_LIMIT_RAD
            pitch = max(-lim, min(lim, PILOT_KV_1_S * vx_b / G_M_S2)) - pitch_n * PILOT_MAX_TILT_RAD
            roll = max(-lim, min(lim, -PILOT_KV_1_S * vy_b / G_M_S2)) + roll_n * PILOT_MAX_TILT_RAD
            if emergency:
                roll = pitch = 0.0
        else:
            thrust_n, roll, pitch = 0.0, 0.0, 0.0
        yaw_rate = 0.0 if emergency else yaw_n * PILOT_MAX_YAW_RATE_RAD_S
        p_cmd, r_cmd, y_cmd = self.stick.attitude_to_sticks(roll, pitch, yaw_rate)
        thrust_cmd = thrust_n_to_cmd(thrust_n, self.full_thrust_n)
        self.sticks = LlSticks(pitch=p_cmd, roll=r_cmd, yaw=y_cmd, thrust=thrust_cmd)
        return self.sticks
