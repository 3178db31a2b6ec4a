"""The simulated vehicle's own flight firmware: a PX4-like attitude controller and mixer.

In attitude mode (:meth:`sim_backend.sim.Simulation.command_attitude`) this is the inner loop
the flight stack's position controller sits on, like PX4's ``mc_att_control`` +
``mc_rate_control`` + control allocation on a real vehicle. It flies on the simulated IMU (the
AHRS attitude and the noisy, biased gyro), never on truth, and it knows only the NOMINAL vehicle
(``SimConfig.vehicle``), so the mismatch is felt here too.

Structure (after PX4 ``AttitudeControl.cpp`` and ``RateControl.cpp``):
0. sensing: the gyro is low-passed (PX4 ``IMU_GYRO_CUTOFF``); the attitude flown on is the
   gyro-propagated quaternion pulled towards the AHRS attitude with time constant
   ``attitude_filter_tau_s`` (PX4 flies on its EKF's smooth attitude, not on raw AHRS samples);
   without that, per-sample AHRS noise times the P gains jitters the rotors, and with the
   motors' faster spin-up than spin-down that jitter rectifies into a net thrust gain;
1. attitude: quaternion error with PX4's reduced-attitude split (tilt first, yaw weighted by
   ``yaw_weight``), P gains -> body-rate setpoint (+ yaw-rate feed-forward), limited;
2. rate: PID on the body rates, derivative on the filtered measured angular acceleration,
   integrator gated off near zero thrust (PX4 resets it while landed) and faded out for large
   errors (PX4's ``i_factor``), clamped; the output is an angular acceleration, times the
   nominal inertia = torque;
3. mixer: inverts paper eq 2 for the four rotor thrusts with the nominal h_F, h_M, l; on
   saturation it gives up yaw first (keeps the largest share of the yaw torque that fits), and
   if roll/pitch alone do not fit it shifts collective thrust to keep them (down always, up only
   when flying), then clips; rotor speed = sqrt(f / h_F).

Tuned on the nominal Hummingbird for a 10 deg roll/pitch step reaching 90 % in under 0.3 s
without overshoot beyond a few percent (see ``tests/unit/sim/test_vehicle_fc.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.rotation import euler_to_quat, quat_to_dcm
from sim_backend.layout import S_FC_OUT, S_IMU, S_SP

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True, kw_only=True)
class FcGains:
    """Gains of the simulated firmware (roll, pitch, yaw order). Rates in rad/s."""

    att_p_1_s: Vec3 = (9.0, 9.0, 3.0)  # rate setpoint per rad of attitude error (PX4 MC_*_P ~ 6.5/2.8)
    yaw_weight: float = 0.4  # PX4 MC_YAW_WEIGHT
    rate_p_1_s: Vec3 = (30.0, 30.0, 12.0)  # angular acceleration per rad/s of rate error
    rate_i_1_s2: Vec3 = (25.0, 25.0, 8.0)
    rate_d: Vec3 = (0.25, 0.25, 0.0)  # per rad/s^2 of measured angular acceleration
    rate_int_limit_rad_s2: Vec3 = (15.0, 15.0, 6.0)
    rate_max_rad_s: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))  # PX4 MC_*RATE_MAX
    d_cutoff_hz: float = 40.0  # low-pass on the differentiated gyro (PX4 IMU_DGYRO_CUTOFF 30)
    gyro_cutoff_hz: float = 40.0  # low-pass on the gyro the rate loop uses (PX4 IMU_GYRO_CUTOFF 40)
    attitude_filter_tau_s: float = 0.3  # gyro-propagated attitude pulled towards the AHRS's (see module doc)
    integrator_min_thrust_frac: float = 0.3  # below this share of nominal weight: treated as landed

    def __post_init__(self) -> None:
        for name in (
            "att_p_1_s",
            "rate_p_1_s",
            "rate_i_1_s2",
            "rate_d",
            "rate_int_limit_rad_s2",
            "rate_max_rad_s",
        ):
            v = getattr(self, name)
            if not (isinstance(v, tuple) and len(v) == 3 and all(math.isfinite(c) and c >= 0.0 for c in v)):
                raise ConfigError(f"must be 3 finite non-negative numbers, got {v!r}", f"FcGains.{name}")
        if not 0.0 < self.yaw_weight <= 1.0:
            raise ConfigError(f"must be in (0, 1], got {self.yaw_weight!r}", "FcGains.yaw_weight")
        for name in ("d_cutoff_hz", "gyro_cutoff_hz", "attitude_filter_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"must be > 0, got {v!r}", f"FcGains.{name}")
        if not 0.0 <= self.integrator_min_thrust_frac < 1.0:
            raise ConfigError("must be in [0, 1)", "FcGains.integrator_min_thrust_frac")


# FP: firmware parameters
FP_ATT_P = 0  # 3 (yaw already divided by the yaw weight, as PX4 does)
FP_YAW_W = 3
FP_RATE_P = 4  # 3
FP_RATE_I = 7  # 3
FP_RATE_D = 10  # 3
FP_INT_LIM = 13  # 3
FP_RATE_MAX = 16  # 3
FP_D_ALPHA = 19
FP_INERTIA = 20  # 3, nominal
FP_KF = 23
FP_KM = 24
FP_ARM = 25
FP_WMIN = 26
FP_WMAX = 27
FP_INT_MIN_THRUST = 28
FP_DT = 29
FP_GYRO_ALPHA = 30
FP_ATT_K = 31  # share of the AHRS attitude blended in per tick
NFP = 32

# FS: firmware state
FS_INT = 0  # 3
FS_PREV_RATE = 3  # 3
FS_ACC_F = 6  # 3, filtered angular acceleration
FS_HAVE_PREV = 9
FS_GYRO_F = 10  # 3, low-passed gyro
FS_Q = 13  # 4, the firmware's attitude estimate q_ned_frd
NFS = 18

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # PX4 RateControl: integrator fades for errors near 400 deg/s


def fc_params(
    gains: FcGains,
    *,
    inertia_kg_m2: Vec3,
    thrust_coeff_n_s2: float,
    moment_coeff_nm_s2: float,
    arm_length_m: float,
    rotor_speed_min_rad_s: float,
    rotor_speed_max_rad_s: float,
    mass_kg: float,
    rate_hz: float,
    g_m_s2: float,
) -> np.ndarray:
    """Pack the firmware's parameter array (nominal vehicle, gains, loop rate)."""
    fp = np.zeros(NFP)
    fp[FP_ATT_P : FP_ATT_P + 3] = gains.att_p_1_s
    fp[FP_ATT_P + 2] = gains.att_p_1_s[2] / gains.yaw_weight
    fp[FP_YAW_W] = gains.yaw_weight
    fp[FP_RATE_P : FP_RATE_P + 3] = gains.rate_p_1_s
    fp[FP_RATE_I : FP_RATE_I + 3] = gains.rate_i_1_s2
    fp[FP_RATE_D : FP_RATE_D + 3] = gains.rate_d
    fp[FP_INT_LIM : FP_INT_LIM + 3] = gains.rate_int_limit_rad_s2
    fp[FP_RATE_MAX : FP_RATE_MAX + 3] = gains.rate_max_rad_s
    dt = 1.0 / rate_hz
    rc = 1.0 / (2.0 * math.pi * gains.d_cutoff_hz)
    fp[FP_D_ALPHA] = dt / (dt + rc)
    fp[FP_INERTIA : FP_INERTIA + 3] = inertia_kg_m2
    fp[FP_KF] = thrust_coeff_n_s2
    fp[FP_KM] = moment_coeff_nm_s2
    fp[FP_ARM] = arm_length_m
    fp[FP_WMIN] = rotor_speed_min_rad_s
    fp[FP_WMAX] = rotor_speed_max_rad_s
    fp[FP_INT_MIN_THRUST] = gains.integrator_min_thrust_frac * mass_kg * g_m_s2
    fp[FP_DT] = dt
    rc_gyro = 1.0 / (2.0 * math.pi * gains.gyro_cutoff_hz)
    fp[FP_GYRO_ALPHA] = dt / (dt + rc_gyro)
    fp[FP_ATT_K] = min(1.0, dt / gains.attitude_filter_tau_s)
    return fp


def _qmul(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def attitude_rate_setpoint(
    FP: np.ndarray,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    dw: float,
    dx: float,
    dy: float,
    dz: float,
    yaw_rate_ff: float,
) -> tuple[float, float, float]:
    """PX4 ``AttitudeControl::update``: body-rate setpoint (FRD, rad/s) from the current attitude
    ``q`` and the setpoint ``d`` (both ``q_ned_frd``)."""
    c = quat_to_dcm(qw, qx, qy, qz)
    e_x, e_y, e_z = c[2], c[5], c[8]  # body z axis in NED
    cd = quat_to_dcm(dw, dx, dy, dz)
    f_x, f_y, f_z = cd[2], cd[5], cd[8]
    # Shortest rotation taking the current thrust axis onto the desired one (world frame).
    cr_x = e_y * f_z - e_z * f_y
    cr_y = e_z * f_x - e_x * f_z
    cr_z = e_x * f_y - e_y * f_x
    dot = e_x * f_x + e_y * f_y + e_z * f_z
    rw, rx, ry, rz = 1.0 + dot, cr_x, cr_y, cr_z
    n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    if n < 1e-9:
        rw, rx, ry, rz = 0.0, 1.0, 0.0, 0.0
    else:
        rw, rx, ry, rz = rw / n, rx / n, ry / n, rz / n
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        # Thrust axis flipped: take the full setpoint.
        ew, ex, ey, ez = dw, dx, dy, dz
    else:
        ew, ex, ey, ez = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)
    # Yaw part still missing, scaled by the yaw weight (yaw authority is weak on a quadrotor).
    mw, mx, my, mz = _qmul(ew, -ex, -ey, -ez, dw, dx, dy, dz)
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = min(1.0, max(-1.0, mw))
    mz = min(1.0, max(-1.0, mz))
    yw = FP[FP_YAW_W]
    aw = math.cos(yw * math.acos(mw))
    az = math.sin(yw * math.asin(mz))
    tw, tx, ty, tz = _qmul(ew, ex, ey, ez, aw, 0.0, 0.0, az)
    # Error q^-1 (x) q_target, canonical (shortest way round).
    qe_w, qe_x, qe_y, qe_z = _qmul(qw, -qx, -qy, -qz, tw, tx, ty, tz)
    s = 2.0 if qe_w >= 0.0 else -2.0
    sp_x = s * qe_x * FP[FP_ATT_P]
    sp_y = s * qe_y * FP[FP_ATT_P + 1]
    sp_z = s * qe_z * FP[FP_ATT_P + 2]
    # Yaw-rate feed-forward is about the world z axis: express it in the body frame.
    sp_x += c[6] * yaw_rate_ff
    sp_y += c[7] * yaw_rate_ff
    sp_z += c[8] * yaw_rate_ff
    sp_x = min(FP[FP_RATE_MAX], max(-FP[FP_RATE_MAX], sp_x))
    sp_y = min(FP[FP_RATE_MAX + 1], max(-FP[FP_RATE_MAX + 1], sp_y))
    sp_z = min(FP[FP_RATE_MAX + 2], max(-FP[FP_RATE_MAX + 2], sp_z))
    return sp_x, sp_y, sp_z


def mix(
    FP: np.ndarray,
    thrust_n: float,
    tau_x: float,
    tau_y: float,
    tau_z: float,
    airmode: bool,
    out: np.ndarray,
    out_offset: int,
) -> None:
    """Rotor speeds (rad/s) for collective thrust and body torques with the nominal model."""
    kf = FP[FP_KF]
    arm = FP[FP_ARM]
    c = FP[FP_KM] / kf
    fmin = kf * FP[FP_WMIN] * FP[FP_WMIN]
    fmax = kf * FP[FP_WMAX] * FP[FP_WMAX]
    base = 0.25 * thrust_n
    a1 = base + tau_y / (2.0 * arm)
    a2 = base - tau_x / (2.0 * arm)
    a3 = 2.0 * base - a1
    a4 = 2.0 * base - a2
    yz = tau_z / (4.0 * c)  # rotors 2, 4 (counter-clockwise) +yz, rotors 1, 3 -yz
    hi = max(a1, a2, a3, a4)
    lo = min(a1, a2, a3, a4)
    if hi <= fmax and lo >= fmin:
        # Roll/pitch fit: add as much of the yaw torque as still fits (PX4 gives up yaw first).
        s = 1.0
        if yz > 0.0:
            s = min(s, (fmax - a2) / yz, (fmax - a4) / yz, (a1 - fmin) / yz, (a3 - fmin) / yz)
        elif yz < 0.0:
            s = min(s, (fmin - a2) / yz, (fmin - a4) / yz, (a1 - fmax) / yz, (a3 - fmax) / yz)
        s = max(0.0, s)
        f1 = a1 - s * yz
        f2 = a2 + s * yz
        f3 = a3 - s * yz
        f4 = a4 + s * yz
    else:
        # Roll/pitch alone saturate: no yaw; shift collective thrust to keep them.
        shift = 0.0
        if hi > fmax:
            shift = fmax - hi
        elif lo < fmin and airmode:
            shift = fmin - lo
        f1 = min(fmax, max(fmin, a1 + shift))
        f2 = min(fmax, max(fmin, a2 + shift))
        f3 = min(fmax, max(fmin, a3 + shift))
        f4 = min(fmax, max(fmin, a4 + shift))
    out[out_offset] = math.sqrt(f1 / kf)
    out[out_offset + 1] = math.sqrt(f2 / kf)
    out[out_offset + 2] = math.sqrt(f3 / kf)
    out[out_offset + 3] = math.sqrt(f4 / kf)


def _rate_axis(
    FP: np.ndarray, FS: np.ndarray, i: int, sp: float, rate: float, flying: bool, have_prev: bool, dt: float
) -> float:
    """PX4 ``RateControl::update`` on one axis: angular acceleration command, rad/s^2."""
    if have_prev:
        raw = (rate - FS[FS_PREV_RATE + i]) / dt
        FS[FS_ACC_F + i] += FP[FP_D_ALPHA] * (raw - FS[FS_ACC_F + i])
    FS[FS_PREV_RATE + i] = rate
    err = sp - rate
    acc = FP[FP_RATE_P + i] * err + FS[FS_INT + i] - FP[FP_RATE_D + i] * FS[FS_ACC_F + i]
    if flying:
        fe = err / I_FACTOR_RATE_RAD_S
        i_factor = max(0.0, 1.0 - fe * fe)
        lim = FP[FP_INT_LIM + i]
        FS[FS_INT + i] = min(lim, max(-lim, FS[FS_INT + i] + i_factor * FP[FP_RATE_I + i] * err * dt))
    else:
        FS[FS_INT + i] = 0.0
    return acc


def fc_update(FP: np.ndarray, FS: np.ndarray, S: np.ndarray, armed: bool) -> None:
    """One firmware tick: IMU registers ``S[S_IMU:]`` and setpoint ``S[S_SP:]`` in, rotor speed
    commands out to ``S[S_FC_OUT:]``."""
    if not armed:
        for i in range(3):
            FS[FS_INT + i] = 0.0
            FS[FS_ACC_F + i] = 0.0
        FS[FS_HAVE_PREV] = 0.0
        for i in range(4):
            S[S_FC_OUT + i] = 0.0
        return
    dt = FP[FP_DT]
    have_prev = FS[FS_HAVE_PREV] != 0.0
    gx, gy, gz = S[S_IMU + 3], S[S_IMU + 4], S[S_IMU + 5]
    mw, mx, my, mz = euler_to_quat(S[S_IMU], S[S_IMU + 1], S[S_IMU + 2])
    if have_prev:
        ga = FP[FP_GYRO_ALPHA]
        FS[FS_GYRO_F] += ga * (gx - FS[FS_GYRO_F])
        FS[FS_GYRO_F + 1] += ga * (gy - FS[FS_GYRO_F + 1])
        FS[FS_GYRO_F + 2] += ga * (gz - FS[FS_GYRO_F + 2])
        # Attitude: propagate with the gyro, then blend towards the AHRS (a complementary
        # filter, as the vehicle's own estimator smooths the attitude it flies on).
        h = 0.5 * dt
        qw, qx, qy, qz = _qmul(
            FS[FS_Q], FS[FS_Q + 1], FS[FS_Q + 2], FS[FS_Q + 3], 1.0, h * gx, h * gy, h * gz
        )
        if qw * mw + qx * mx + qy * my + qz * mz < 0.0:
            mw, mx, my, mz = -mw, -mx, -my, -mz
        k = FP[FP_ATT_K]
        qw += k * (mw - qw)
        qx += k * (mx - qx)
        qy += k * (my - qy)
        qz += k * (mz - qz)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    else:
        FS[FS_GYRO_F] = gx
        FS[FS_GYRO_F + 1] = gy
        FS[FS_GYRO_F + 2] = gz
        qw, qx, qy, qz = mw, mx, my, mz
    FS[FS_Q] = qw
    FS[FS_Q + 1] = qx
    FS[FS_Q + 2] = qy
    FS[FS_Q + 3] = qz
    rate_x, rate_y, rate_z = FS[FS_GYRO_F], FS[FS_GYRO_F + 1], FS[FS_GYRO_F + 2]
    thrust_sp = max(0.0, S[S_SP + 3])
    ff = S[S_SP + 4] if S[S_SP + 5] != 0.0 else 0.0
    dw, dx, dy, dz = euler_to_quat(S[S_SP], S[S_SP + 1], S[S_SP + 2])
    sp_x, sp_y, sp_z = attitude_rate_setpoint(FP, qw, qx, qy, qz, dw, dx, dy, dz, ff)

    flying = thrust_sp >= FP[FP_INT_MIN_THRUST]
    acc_x = _rate_axis(FP, FS, 0, sp_x, rate_x, flying, have_prev, dt)
    acc_y = _rate_axis(FP, FS, 1, sp_y, rate_y, flying, have_prev, dt)
    acc_z = _rate_axis(FP, FS, 2, sp_z, rate_z, flying, have_prev, dt)
    FS[FS_HAVE_PREV] = 1.0
    tau_x = FP[FP_INERTIA] * acc_x
    tau_y = FP[FP_INERTIA + 1] * acc_y
    tau_z = FP[FP_INERTIA + 2] * acc_z
    mix(FP, thrust_sp, tau_x, tau_y, tau_z, flying, S, S_FC_OUT)
