"""Rigid-body quadrotor dynamics: NED world, FRD body, quaternion attitude.

This is the reference implementation (pure Python) of the plant; flights run its C port in
:mod:`sim_backend._cplant`, held equal to it by ``tests/unit/sim/test_sim_native.py``.

State ``x`` (see :mod:`sim_backend.layout`): position and velocity NED, ``q_ned_frd`` (Hamilton,
scalar first), body rates FRD, rotor speeds 1..4. Paper layout: rotor 1 front (+x), 2 right (+y),
3 rear (-x), 4 left (-y).

Rotors (paper eqs 1-2): thrust ``f_k = h_F w_k^2`` along -z_FRD, so the moments of the thrusts
about the centre of gravity are roll ``l (f4 - f2)``, pitch ``l (f1 - f3)`` (``r x F`` with
``r_1 = (l, 0, 0)``, ``F = (0, 0, -f)``: nose up for rotor 1, as eq 2 states).

Spin directions and yaw: "clockwise seen from above" is clockwise for an observer looking down
the +z_FRD (down) axis, i.e. a positive right-handed rotation about +z_FRD. So rotors 1 and 3
spin with angular velocity ``+w e_z`` and rotors 2 and 4 with ``-w e_z``
(``ROTOR_SPIN = (+1, -1, +1, -1)``). Each rotor's aerodynamic drag torque acts on the body
against its spin, ``-spin_k h_M w_k^2 e_z``; summed, ``tau_z = h_M (w2^2 + w4^2 - w1^2 - w3^2)``,
exactly eq 2 in FRD (positive = nose to the right).

Rotational dynamics: Euler's equation for the body carrying the rotors' angular momentum
``h_r = J sum(spin_k w_k) e_z = -J Omega e_z`` with ``Omega = w2 + w4 - w1 - w3`` (eqs 3-5):

    I w_dot = tau - w x (I w + h_r) - dh_r/dt

which expands to ``(I_y - I_z) q r + J Omega q`` on roll, ``(I_z - I_x) p r - J Omega p`` on
pitch, ``(I_x - I_y) p q + J Omega_dot`` on yaw. The coupling terms are eqs 3-5's; the rotor
terms here follow from the spin directions above and the FRD axes, and their sign is opposite to
the one printed in eqs 3-4 (which the paper inherits from a z-up model with the opposite spin
convention). The test suite checks it by conservation of total angular momentum, body plus
rotors. ``J Omega_dot`` is the motors' reaction torque when rotor speeds change (the paper's
small-angle model drops it).

Forces: thrust, linear rotor drag ``-c_rd sum|w_k| v_air`` in the rotor plane (RotorS), quadratic
parasitic drag in body axes (RotorPy), gravity, and external force disturbances (NED).
Motors: first-order ``w_dot = (w_target - w) / tau``, ``tau`` the spin-up or spin-down constant.
Integration: classical RK4, inputs held over the step, quaternion renormalised after each step.
"""

from __future__ import annotations

import math

import numpy as np

# the rotation helpers live in flightstack.core.rotation (one copy, mirrored in _cplant.c);
# re-exported here for code that imports them from the plant
from flightstack.core.rotation import euler_to_quat as euler_to_quat
from flightstack.core.rotation import quat_to_dcm as quat_to_dcm
from flightstack.core.rotation import quat_to_euler as quat_to_euler
from flightstack.core.rotation import wrap_pi as wrap_pi
from sim_backend.layout import (
    NX,
    P_ARM,
    P_BAT_CAP_AH,
    P_BAT_CELLS,
    P_BAT_ENABLED,
    P_BAT_EXP,
    P_BAT_I_HOVER,
    P_BAT_I_IDLE,
    P_BAT_R,
    P_BAT_W3_HOVER,
    P_CD_XY,
    P_CD_Z,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JROT,
    P_KF,
    P_KM,
    P_ROTOR_DRAG,
    P_TAU_DOWN,
    P_TAU_UP,
    X_POS,
    X_Q,
    X_ROTOR,
    X_VEL,
    X_W,
)

ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)  # +1: spin vector along +z_FRD (clockwise seen from above)

# Open-circuit (rest) voltage of one LiPo cell vs state of charge: a rounded generic curve
# (4.20 V full, about 3.8 V at half charge, 3.3 V empty, steep at both ends), not a fit to one pack.
LIPO_OCV_TABLE = (
    (0.00, 3.30),
    (0.05, 3.55),
    (0.10, 3.65),
    (0.20, 3.73),
    (0.40, 3.80),
    (0.60, 3.87),
    (0.80, 3.97),
    (0.90, 4.06),
    (1.00, 4.20),
)
_OCV_SOC = np.array([p[0] for p in LIPO_OCV_TABLE])
_OCV_V = np.array([p[1] for p in LIPO_OCV_TABLE])


def derivatives(
    x: np.ndarray,
    xdot: np.ndarray,
    P: np.ndarray,
    mass: float,
    w_target: np.ndarray,
    f_ext_n: float,
    f_ext_e: float,
    f_ext_d: float,
    wind_n: float,
    wind_e: float,
    wind_d: float,
) -> float:
    """Write dx/dt into ``xdot``; return the total rotor thrust, N.

    ``w_target``: the speeds the motors are driven towards (rad/s); ``f_ext_*``: external force
    NED (N); ``wind_*``: air velocity NED (m/s).
    """
    qw, qx, qy, qz = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    p, q, r = x[X_W], x[X_W + 1], x[X_W + 2]
    w1, w2, w3, w4 = x[X_ROTOR], x[X_ROTOR + 1], x[X_ROTOR + 2], x[X_ROTOR + 3]
    kf = P[P_KF]
    f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
    thrust = f1 + f2 + f3 + f4
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_dcm(qw, qx, qy, qz)

    # Air-relative velocity in FRD (R^T v_air).
    van = x[X_VEL] - wind_n
    vae = x[X_VEL + 1] - wind_e
    vad = x[X_VEL + 2] - wind_d
    vbx = r00 * van + r10 * vae + r20 * vad
    vby = r01 * van + r11 * vae + r21 * vad
    vbz = r02 * van + r12 * vae + r22 * vad
    rd = P[P_ROTOR_DRAG] * (abs(w1) + abs(w2) + abs(w3) + abs(w4))
    cxy = P[P_CD_XY]
    fbx = -rd * vbx - cxy * abs(vbx) * vbx
    fby = -rd * vby - cxy * abs(vby) * vby
    fbz = -thrust - P[P_CD_Z] * abs(vbz) * vbz

    inv_m = 1.0 / mass
    xdot[X_POS] = x[X_VEL]
    xdot[X_POS + 1] = x[X_VEL + 1]
    xdot[X_POS + 2] = x[X_VEL + 2]
    xdot[X_VEL] = (r00 * fbx + r01 * fby + r02 * fbz + f_ext_n) * inv_m
    xdot[X_VEL + 1] = (r10 * fbx + r11 * fby + r12 * fbz + f_ext_e) * inv_m
    xdot[X_VEL + 2] = (r20 * fbx + r21 * fby + r22 * fbz + f_ext_d) * inv_m + P[P_G]

    # q_dot = 0.5 q (x) (0, w)
    xdot[X_Q] = 0.5 * (-qx * p - qy * q - qz * r)
    xdot[X_Q + 1] = 0.5 * (qw * p + qy * r - qz * q)
    xdot[X_Q + 2] = 0.5 * (qw * q - qx * r + qz * p)
    xdot[X_Q + 3] = 0.5 * (qw * r + qx * q - qy * p)

    # Motors: first order, separate spin-up / spin-down time constants.
    tu, td = P[P_TAU_UP], P[P_TAU_DOWN]
    d1 = w_target[0] - w1
    d2 = w_target[1] - w2
    d3 = w_target[2] - w3
    d4 = w_target[3] - w4
    wd1 = d1 / (tu if d1 > 0.0 else td)
    wd2 = d2 / (tu if d2 > 0.0 else td)
    wd3 = d3 / (tu if d3 > 0.0 else td)
    wd4 = d4 / (tu if d4 > 0.0 else td)
    xdot[X_ROTOR] = wd1
    xdot[X_ROTOR + 1] = wd2
    xdot[X_ROTOR + 2] = wd3
    xdot[X_ROTOR + 3] = wd4

    # Euler's equation with the rotors' angular momentum h_r = J (w1 - w2 + w3 - w4) e_z.
    ixx, iyy, izz, jr = P[P_IXX], P[P_IYY], P[P_IZZ], P[P_JROT]
    arm = P[P_ARM]
    km = P[P_KM]
    tau_x = arm * (f4 - f2)
    tau_y = arm * (f1 - f3)
    tau_z = km * (w2 * w2 + w4 * w4 - w1 * w1 - w3 * w3)
    hz = jr * (w1 - w2 + w3 - w4)
    hz_dot = jr * (wd1 - wd2 + wd3 - wd4)
    lx = ixx * p
    ly = iyy * q
    lz = izz * r + hz
    # w x L
    cx = q * lz - r * ly
    cy = r * lx - p * lz
    cz = p * ly - q * lx
    xdot[X_W] = (tau_x - cx) / ixx
    xdot[X_W + 1] = (tau_y - cy) / iyy
    xdot[X_W + 2] = (tau_z - cz - hz_dot) / izz
    return thrust


def rk4_step(
    x: np.ndarray,
    work: np.ndarray,
    P: np.ndarray,
    mass: float,
    w_target: np.ndarray,
    dt: float,
    f_ext_n: float,
    f_ext_e: float,
    f_ext_d: float,
    wind_n: float,
    wind_e: float,
    wind_d: float,
) -> float:
    """Advance ``x`` in place by ``dt`` (classical RK4, inputs held). ``work``: (5, NX) scratch.
    Returns the total rotor thrust at the end state, N."""
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    derivatives(x, k1, P, mass, w_target, f_ext_n, f_ext_e, f_ext_d, wind_n, wind_e, wind_d)
    h2 = 0.5 * dt
    for i in range(NX):
        xt[i] = x[i] + h2 * k1[i]
    derivatives(xt, k2, P, mass, w_target, f_ext_n, f_ext_e, f_ext_d, wind_n, wind_e, wind_d)
    for i in range(NX):
        xt[i] = x[i] + h2 * k2[i]
    derivatives(xt, k3, P, mass, w_target, f_ext_n, f_ext_e, f_ext_d, wind_n, wind_e, wind_d)
    for i in range(NX):
        xt[i] = x[i] + dt * k3[i]
    derivatives(xt, k4, P, mass, w_target, f_ext_n, f_ext_e, f_ext_d, wind_n, wind_e, wind_d)
    h6 = dt / 6.0
    for i in range(NX):
        x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(x[X_Q] ** 2 + x[X_Q + 1] ** 2 + x[X_Q + 2] ** 2 + x[X_Q + 3] ** 2)
    for i in range(4):
        x[X_Q + i] /= n
    kf = P[P_KF]
    return kf * (x[X_ROTOR] ** 2 + x[X_ROTOR + 1] ** 2 + x[X_ROTOR + 2] ** 2 + x[X_ROTOR + 3] ** 2)


def lipo_ocv_cell_v(soc: float) -> float:
    """Open-circuit voltage of one LiPo cell at state of charge ``soc`` (0..1), V."""
    if soc <= _OCV_SOC[0]:
        return _OCV_V[0]
    n = _OCV_SOC.shape[0]
    for i in range(1, n):
        if soc <= _OCV_SOC[i]:
            a = (soc - _OCV_SOC[i - 1]) / (_OCV_SOC[i] - _OCV_SOC[i - 1])
            return _OCV_V[i - 1] + a * (_OCV_V[i] - _OCV_V[i - 1])
    return _OCV_V[n - 1]


def battery_update(
    P: np.ndarray, used_ah: float, w_sum3: float, armed: bool, dt: float
) -> tuple[float, float, float]:
    """One step of the pack: returns (used_ah, terminal voltage V, speed gain)."""
    cells = P[P_BAT_CELLS]
    v_full = 4.2 * cells
    if P[P_BAT_ENABLED] == 0.0:
        return used_ah, v_full, 1.0
    current = P[P_BAT_I_IDLE]
    if armed and P[P_BAT_W3_HOVER] > 0.0:
        current += P[P_BAT_I_HOVER] * w_sum3 / P[P_BAT_W3_HOVER]
    used_ah += current * dt / 3600.0
    soc = 1.0 - used_ah / P[P_BAT_CAP_AH]
    soc = max(0.0, soc)
    v = cells * lipo_ocv_cell_v(soc) - P[P_BAT_R] * current
    v = max(0.0, v)
    gain = (v / v_full) ** P[P_BAT_EXP]
    return used_ah, v, gain
