"""The simulated PX4 vehicle's flight modes: what it flies in each behaviour the commander picks.

- :class:`ModeController`: PX4's manual, altitude, position, hold, land, descend and return
  behaviours as a small PX4-style cascade on the vehicle's own state (plain floats), with PX4's
  hover-thrust estimator.
- :class:`OffboardSetpoint`: the last SET_ATTITUDE_TARGET (attitude + thrust, or body rates +
  thrust integrated into an attitude).
- :class:`Px4Flight`: per tick, the attitude and thrust command for the behaviour (offboard
  setpoint, a mode, or idle), with PX4's auto-land thrust ramp after ground contact.

Pure: time steps are passed in; the shell (:mod:`sim_backend.mavlink_vehicle`) hands the result
to the simulator's attitude loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flightstack.core.rotation import wrap_pi
from sim_backend.px4_commander import (
    ALTCTL_B,
    DESCEND_B,
    IDLE,
    LAND_B,
    MPC_THR_MIN,
    OFFBOARD_B,
    POSCTL_B,
    RTL_B,
    STAB_B,
    Px4LandDetector,
)

G_M_S2 = 9.80665
# Manual-mode limits: PX4 v1.15 defaults (mc_pos_control / flight_mode_manager params).
MAN_TILT_MAX_RAD = math.radians(35.0)  # MPC_MAN_TILT_MAX
MAN_YAW_RATE_MAX_RAD_S = math.radians(150.0)  # MPC_MAN_Y_MAX
Z_VEL_MAX_UP_M_S = 3.0  # MPC_Z_VEL_MAX_UP
Z_VEL_MAX_DN_M_S = 1.5  # MPC_Z_VEL_MAX_DN
XY_VEL_MANUAL_M_S = 2.0  # chosen for indoor flight (PX4's MPC_VEL_MANUAL default is 10 m/s)
TILT_MAX_RAD = math.radians(35.0)  # MPC_TILTMAX_AIR is 45 deg; 35 keeps the sim's flow valid
XY_P = 0.95  # MPC_XY_P
XY_VEL_P = 1.8  # MPC_XY_VEL_P_ACC
XY_VEL_I = 0.4  # MPC_XY_VEL_I_ACC
Z_P = 1.0  # MPC_Z_P
Z_VEL_P = 4.0  # MPC_Z_VEL_P_ACC
Z_VEL_I = 2.0  # MPC_Z_VEL_I_ACC
STICK_DEADBAND = 0.1  # MPC_HOLD_DZ
RTL_ARRIVE_M = 0.3
HTE_TAU_S = 2.0  # hover-thrust estimate time constant (PX4's HTE converges in a few seconds)
LAND_THRUST_RAMP_1_S = 1.0  # PX4's auto-land lowers the thrust to MPC_THR_MIN after ground contact


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


@dataclass(slots=True)
class OffboardSetpoint:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_norm: float
    yaw_rate_rad_s: float | None
    rates_frd_rad_s: tuple[float, float, float] | None  # body-rate mode (type_mask bit 7)



class ModeController:
    """The vehicle's own flight behaviours other than offboard (a PX4-style cascade, plain floats).

    Position/velocity loops on the vehicle's state (the simulator's truth standing in for PX4's
    EKF2: baro height and vertical speed always, horizontal position only with a position
    estimate), tilt and thrust out to the simulator's attitude loop. The vertical velocity loop
    has an integrator, so a mass or thrust mismatch settles out as on PX4.
    """

    def __init__(self, *, mass_kg: float, max_thrust_n: float, hover_norm: float) -> None:
        self.mass_kg = mass_kg
        self.max_thrust_n = max_thrust_n
        self.hover_norm = hover_norm
        # PX4's hover-thrust estimator (MPC_USE_HTE = 1) in newtons: starts at MPC_THR_HOVER and
        # learns the true vehicle from thrust command and accelerometer while flying
        self.hover_thrust_n = hover_norm * max_thrust_n
        self.reset(0.0, 0.0, 0.0, 0.0)
        self._behaviour = ""

    def observe(self, thrust_cmd_n: float, acc_z_frd_m_s2: float, dt_s: float, in_air: bool) -> None:
        """Hover-thrust learning: the command that gives -acc_z = g hovers (HTE_TAU_S low-pass)."""
        f = -acc_z_frd_m_s2
        if not in_air or f < 0.5 * G_M_S2 or thrust_cmd_n <= 0.0 or not math.isfinite(f):
            return
        meas = thrust_cmd_n * G_M_S2 / f
        a = dt_s / (HTE_TAU_S + dt_s)
        lo, hi = (
            0.5 * self.hover_norm * self.max_thrust_n,
            min(0.9 * self.max_thrust_n, 2.0 * self.hover_norm * self.max_thrust_n),
        )
        self.hover_thrust_n = clamp(self.hover_thrust_n + a * (meas - self.hover_thrust_n), lo, hi)

    def reset(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> None:
        self.x_sp = x_m
        self.y_sp = y_m
        self.z_sp = z_m
        self.yaw_sp = yaw_rad
        self.vz_i = 0.0
        self.vx_i = 0.0
        self.vy_i = 0.0

    def step(
        self,
        behaviour: str,
        dt_s: float,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        att: tuple[float, float, float],
        sticks: tuple[float, float, float, float],
        home: tuple[float, float],
        land_speed_m_s: float,
    ) -> tuple[float, float, float, float, float | None]:
        """(roll, pitch, yaw [rad], thrust [N], yaw-rate feed-forward [rad/s]) for ``behaviour``."""
        if behaviour != self._behaviour:
            # entering a behaviour: hold where we are (PX4's flight tasks start from the state)
            self.reset(pos[0], pos[1], pos[2], att[2])
            self._behaviour = behaviour
        s_roll, s_pitch, s_yaw, s_thr = sticks
        yaw_rate = 0.0
        if behaviour in (ALTCTL_B, POSCTL_B, STAB_B) and abs(s_yaw) > STICK_DEADBAND:
            yaw_rate = s_yaw * MAN_YAW_RATE_MAX_RAD_S
            self.yaw_sp = wrap_pi(self.yaw_sp + yaw_rate * dt_s)
        yaw = self.yaw_sp
        if behaviour == STAB_B:
            thr = s_thr
            norm = (
                thr * 2.0 * self.hover_norm
                if thr < 0.5
                else self.hover_norm + (thr - 0.5) * 2.0 * (1.0 - self.hover_norm)
            )
            return (
                s_roll * MAN_TILT_MAX_RAD,
                s_pitch * MAN_TILT_MAX_RAD,
                yaw,
                norm * self.max_thrust_n,
                yaw_rate,
            )
        # vertical: velocity setpoint from the stick (ALTCTL/POSCTL), hold, or a fixed descent
        if behaviour in (LAND_B, DESCEND_B):
            vz_sp = land_speed_m_s
            self.z_sp = pos[2]
        else:
            climb = s_thr - 0.5
            if behaviour in (ALTCTL_B, POSCTL_B) and abs(climb) > STICK_DEADBAND / 2.0:
                vz_sp = -climb * 2.0 * (Z_VEL_MAX_UP_M_S if climb > 0 else Z_VEL_MAX_DN_M_S)
                self.z_sp = pos[2]
            else:
                vz_sp = clamp(Z_P * (self.z_sp - pos[2]), -Z_VEL_MAX_UP_M_S, Z_VEL_MAX_DN_M_S)
        ez = vz_sp - vel[2]
        self.vz_i = clamp(self.vz_i + Z_VEL_I * ez * dt_s, -0.5 * G_M_S2, 0.5 * G_M_S2)
        az = Z_VEL_P * ez + self.vz_i
        # horizontal
        if behaviour in (ALTCTL_B, DESCEND_B):
            roll_sp = s_roll * MAN_TILT_MAX_RAD if behaviour == ALTCTL_B else 0.0
            pitch_sp = s_pitch * MAN_TILT_MAX_RAD if behaviour == ALTCTL_B else 0.0
            c = math.cos(roll_sp) * math.cos(pitch_sp)
            thrust = self.hover_thrust_n * (G_M_S2 - az) / G_M_S2 / max(c, 0.5)
            return roll_sp, pitch_sp, yaw, clamp(thrust, 0.0, self.max_thrust_n), yaw_rate
        if behaviour == POSCTL_B and (abs(s_roll) > STICK_DEADBAND or abs(s_pitch) > STICK_DEADBAND):
            # stick = velocity in the heading frame (pitch stick back = nose up = backwards)
            cy, sy = math.cos(yaw), math.sin(yaw)
            v_fwd, v_right = -s_pitch * XY_VEL_MANUAL_M_S, s_roll * XY_VEL_MANUAL_M_S
            vx_sp, vy_sp = cy * v_fwd - sy * v_right, sy * v_fwd + cy * v_right
            self.x_sp, self.y_sp = pos[0], pos[1]
        else:
            if behaviour == RTL_B:
                self.x_sp, self.y_sp = home
            vx_sp = XY_P * (self.x_sp - pos[0])
            vy_sp = XY_P * (self.y_sp - pos[1])
            sp = math.hypot(vx_sp, vy_sp)
            if sp > XY_VEL_MANUAL_M_S:
                vx_sp, vy_sp = vx_sp * XY_VEL_MANUAL_M_S / sp, vy_sp * XY_VEL_MANUAL_M_S / sp
        ex, ey = vx_sp - vel[0], vy_sp - vel[1]
        self.vx_i = clamp(self.vx_i + XY_VEL_I * ex * dt_s, -2.0, 2.0)
        self.vy_i = clamp(self.vy_i + XY_VEL_I * ey * dt_s, -2.0, 2.0)
        ax = XY_VEL_P * ex + self.vx_i
        ay = XY_VEL_P * ey + self.vy_i
        return (*self._tilt(ax, ay, az, yaw), yaw_rate)

    def _tilt(self, ax: float, ay: float, az: float, yaw: float) -> tuple[float, float, float, float]:
        """Roll, pitch, yaw and thrust that produce the NED acceleration (ax, ay, az)."""
        tx, ty, tz = ax, ay, az - G_M_S2  # thrust/mass vector, NED
        # limit tilt
        h = math.hypot(tx, ty)
        up = max(-tz, 0.2 * G_M_S2)
        max_h = up * math.tan(TILT_MAX_RAD)
        if h > max_h:
            tx, ty = tx * max_h / h, ty * max_h / h
        tz = -up
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        bx, by, bz = -tx / n, -ty / n, -tz / n  # body z (down) in NED
        cy, sy = math.cos(yaw), math.sin(yaw)
        zx = cy * bx + sy * by
        zy = -sy * bx + cy * by
        roll = math.asin(clamp(-zy, -1.0, 1.0))
        pitch = math.atan2(zx, bz)
        return roll, pitch, yaw, clamp(self.hover_thrust_n * n / G_M_S2, 0.0, self.max_thrust_n)



class Px4Flight:
    """The attitude and thrust command for the behaviour the commander picked (pure, per tick).

    ``sp`` is the offboard setpoint (None until the first one); ``thrust_norm_cmd`` the thrust
    last commanded, normalised (what PX4's land detector looks at). With a ``land_detector``,
    LAND and DESCEND ramp the thrust down to ``MPC_THR_MIN`` after ground contact, as PX4's
    auto-land does, so that the detector sees idle thrust, declares landed and disarms.
    """

    def __init__(self, ctrl: ModeController, *, land_detector: Px4LandDetector | None) -> None:
        self.ctrl = ctrl
        self.land_detector = land_detector
        self.sp: OffboardSetpoint | None = None
        self.thrust_norm_cmd = 0.0
        self._land_thrust_n: float | None = None

    def command(
        self,
        behaviour: str,
        dt_s: float,
        truth: Any,
        att: tuple[float, float, float],
        sticks: tuple[float, float, float, float],
        home_xy: tuple[float, float],
        land_speed_m_s: float,
    ) -> tuple[float, float, float, float, float | None]:
        """(roll, pitch, yaw [rad], thrust [N], yaw-rate feed-forward [rad/s] or None)."""
        max_thrust_n = self.ctrl.max_thrust_n
        yaw_rate: float | None = None
        if behaviour == IDLE or (behaviour == OFFBOARD_B and self.sp is None):
            roll, pitch, yaw, thrust = 0.0, 0.0, att[2], 0.0
        elif behaviour == OFFBOARD_B:
            roll, pitch, yaw, thrust, yaw_rate = self._offboard(dt_s)
        else:
            roll, pitch, yaw, thrust, yaw_rate = self.ctrl.step(
                behaviour,
                max(dt_s, 1e-4),
                truth.pos_ned_m,
                truth.vel_ned_m_s,
                att,
                sticks,
                home_xy,
                land_speed_m_s,
            )
            thrust = self._auto_land_ramp(behaviour, thrust, dt_s)
        self.thrust_norm_cmd = thrust / max_thrust_n if max_thrust_n > 0 else 0.0
        return roll, pitch, yaw, thrust, yaw_rate

    def _offboard(self, dt_s: float) -> tuple[float, float, float, float, float | None]:
        sp = self.sp
        assert sp is not None
        if sp.rates_frd_rad_s is not None:
            # body-rate setpoints: integrate them into an attitude target (small-angle),
            # which the simulator's attitude loop then tracks with the rate as feed-forward
            p, q, r = sp.rates_frd_rad_s
            sp.roll_rad = clamp(sp.roll_rad + p * dt_s, -TILT_MAX_RAD, TILT_MAX_RAD)
            sp.pitch_rad = clamp(sp.pitch_rad + q * dt_s, -TILT_MAX_RAD, TILT_MAX_RAD)
            sp.yaw_rad = wrap_pi(sp.yaw_rad + r * dt_s)
            sp.yaw_rate_rad_s = r
        thrust_n = sp.thrust_norm * self.ctrl.max_thrust_n
        return sp.roll_rad, sp.pitch_rad, sp.yaw_rad, thrust_n, sp.yaw_rate_rad_s

    def _auto_land_ramp(self, behaviour: str, thrust_n: float, dt_s: float) -> float:
        ld = self.land_detector
        if ld is None or behaviour not in (LAND_B, DESCEND_B) or not ld.ground_contact:
            self._land_thrust_n = None
            return thrust_n
        max_thrust_n = self.ctrl.max_thrust_n
        prev = thrust_n if self._land_thrust_n is None else self._land_thrust_n
        floor = MPC_THR_MIN * max_thrust_n
        thrust_n = max(floor, min(thrust_n, prev - LAND_THRUST_RAMP_1_S * max_thrust_n * dt_s))
        self._land_thrust_n = thrust_n
        return thrust_n
