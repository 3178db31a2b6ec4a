"""The simulator's inner loop: ``run_steps`` advances plant, firmware and sensors by N fixed steps
in one call. This file is the readable reference (pure Python, slow); flights run its
line-by-line C port, :mod:`sim_backend._cplant`, chosen by :mod:`sim_backend.native`, so a 1 kHz
plant with all sensors runs far faster than real time. Change the two together: the equivalence
test (``tests/unit/sim/test_sim_native.py``) compares them on every code path.

Per plant step k (time t_k = k dt -> t_{k+1}):
1. payload change and the firmware tick (attitude mode, on the firmware's schedule, reading the
   IMU registers sampled at t_k);
2. motor targets: command (motor mode) or firmware output, clamped to the rotor speed limits and
   scaled by the battery's speed gain; zero when disarmed (the rotors spin down);
3. gusts (first-order Gauss-Markov, exact discretisation) and force disturbances;
4. RK4 step of the rigid body + motors (:func:`sim_backend.dynamics.rk4_step`); ground contact:
   resting on the ground the body is held until the net force lifts it; crossing z = 0 downward
   is a touchdown (hard if faster than ``hard_landing_speed_m_s``), after which it rests level;
5. battery; optical-flow integration; sensor samples due at t_{k+1} (sonar before flow, so the
   flow sample carries the newest distance).

A sensor with rate r (samples per step ``r dt``) samples at the end of step k when
``floor((k+1) r dt) > floor(k r dt)``: stateless, exact for rates dividing the plant rate.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.core.rotation import euler_to_quat, quat_to_dcm, quat_to_euler
from sim_backend.dynamics import battery_update, derivatives, rk4_step
from sim_backend.layout import (
    I_ARMED,
    I_FAULT_MOTOR,
    I_FAULT_SIDE_FORCE,
    I_FC_FORCE,
    I_HARD,
    I_MODE,
    I_ON_GROUND,
    I_STEP,
    I_TOUCHDOWNS,
    KIND_STEP,
    MODE_ATTITUDE,
    NX,
    P_DT,
    P_G,
    P_GUST_SIGMA,
    P_GUST_TAU,
    P_HARD_SPEED,
    P_MASS0,
    P_MOTOR_SPEED_SCALE,
    P_PAYLOAD_M,
    P_PAYLOAD_T,
    P_R_BAT,
    P_R_FC,
    P_R_FLOW,
    P_R_IMU,
    P_R_SONAR,
    P_RATE,
    P_SIDE_FORCE,
    P_WIND,
    P_WMAX,
    P_WMIN,
    S_BAT_GAIN,
    S_BAT_USED_AH,
    S_BAT_V,
    S_CMD,
    S_DIST_EPOCH,
    S_FC_OUT,
    S_GUST,
    S_HARD_SPEED,
    S_MASS,
    S_SPEC_FORCE,
    S_THRUST,
    S_TOUCHDOWN_SPEED,
    X_POS,
    X_Q,
    X_ROTOR,
    X_VEL,
    X_W,
)
from sim_backend.sensors import (
    GROUND_VISIBLE_MIN_COS,
    battery_sample,
    flow_accumulate,
    flow_sample,
    imu_sample,
    next_normal,
    sonar_sample,
)
from sim_backend.vehicle_fc import fc_update

_SCHED_EPS = 1e-9  # keeps floor(k r) exact when k r is an integer up to rounding


def due(k: int, samples_per_step: float) -> bool:
    """A sensor of ``samples_per_step`` samples at the end of step k-1 -> k (k >= 1)."""
    return math.floor(k * samples_per_step + _SCHED_EPS) > math.floor((k - 1) * samples_per_step + _SCHED_EPS)


def force_disturbance(D: np.ndarray, t_s: float) -> tuple[float, float, float]:
    """Sum of the force disturbances (NED, N) at disturbance time ``t_s``."""
    fn = 0.0
    fe = 0.0
    fd = 0.0
    for j in range(D.shape[0]):
        start, end = D[j, 2], D[j, 3]
        if t_s < start or t_s >= end:
            continue
        if D[j, 1] == KIND_STEP:
            v = D[j, 4]
        else:
            v = D[j, 5] * math.sin(2.0 * math.pi * D[j, 6] * (t_s - start) + D[j, 7])
        axis = int(D[j, 0])
        if axis == 0:
            fn += v
        elif axis == 1:
            fe += v
        else:
            fd += v
    return fn, fe, fd


def specific_force_frd(
    S: np.ndarray,
    I: np.ndarray,
    P: np.ndarray,
    work: np.ndarray,
    w_target: np.ndarray,
    fn: float,
    fe: float,
    fd: float,
    wn: float,
    we: float,
    wd: float,
) -> tuple[float, float, float]:
    """What an accelerometer feels (FRD): acceleration minus gravity, rotated into the body."""
    x = S[0:NX]
    c = quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
    g = P[P_G]
    if I[I_ON_GROUND] != 0:
        an, ae, ad = 0.0, 0.0, 0.0
    else:
        xd = work[5]
        derivatives(x, xd, P, S[S_MASS], w_target, fn, fe, fd, wn, we, wd)
        an, ae, ad = xd[X_VEL], xd[X_VEL + 1], xd[X_VEL + 2]
    sn, se, sd = an, ae, ad - g
    return (
        c[0] * sn + c[3] * se + c[6] * sd,
        c[1] * sn + c[4] * se + c[7] * sd,
        c[2] * sn + c[5] * se + c[8] * sd,
    )


def run_steps(
    n_steps: int,
    S: np.ndarray,
    I: np.ndarray,
    P: np.ndarray,
    FP: np.ndarray,
    FS: np.ndarray,
    D: np.ndarray,
    NRM: np.ndarray,
    OUT: np.ndarray,
    work: np.ndarray,
) -> int:
    """Advance ``n_steps`` plant steps. Returns the number of sample rows written to ``OUT``
    (capacity at least ``OUT_ROWS_PER_STEP * n_steps``). ``work``: (7, NX) scratch."""
    dt = P[P_DT]
    rate_hz = P[P_RATE]
    g = P[P_G]
    x = S[0:NX]
    rest = work[6]
    w_target = np.empty(4)
    row = 0
    gust_a = math.exp(-dt / P[P_GUST_TAU])
    gust_b = P[P_GUST_SIGMA] * math.sqrt(max(0.0, 1.0 - gust_a * gust_a))
    for _ in range(n_steps):
        k = I[I_STEP]
        t = k / rate_hz
        armed = I[I_ARMED] != 0
        mass = P[P_MASS0] + (P[P_PAYLOAD_M] if t >= P[P_PAYLOAD_T] else 0.0)
        S[S_MASS] = mass

        if I[I_MODE] == MODE_ATTITUDE and (k == 0 or I[I_FC_FORCE] != 0 or due(k, P[P_R_FC])):
            fc_update(FP, FS, S, armed)
            I[I_FC_FORCE] = 0

        gain = S[S_BAT_GAIN]
        src = S_FC_OUT if I[I_MODE] == MODE_ATTITUDE else S_CMD
        for i in range(4):
            if armed:
                w_target[i] = min(P[P_WMAX], max(P[P_WMIN], S[src + i])) * gain
            else:
                w_target[i] = 0.0
        if I[I_FAULT_MOTOR] != 0:
            # motor_efficiency fault: this rotor reaches only a share of its speed (thrust x scale^2)
            m = int(I[I_FAULT_MOTOR]) - 1
            w_target[m] = w_target[m] * P[P_MOTOR_SPEED_SCALE]

        if gust_b > 0.0:
            for i in range(3):
                S[S_GUST + i] = gust_a * S[S_GUST + i] + gust_b * next_normal(NRM, I)
        elif S[S_GUST] != 0.0 or S[S_GUST + 1] != 0.0 or S[S_GUST + 2] != 0.0:
            # gusts switched off (end of a gusts fault): the last gust decays, no new draws
            for i in range(3):
                S[S_GUST + i] = gust_a * S[S_GUST + i]
        wn = P[P_WIND] + S[S_GUST]
        we = P[P_WIND + 1] + S[S_GUST + 1]
        wd = P[P_WIND + 2] + S[S_GUST + 2]
        fn, fe, fd = force_disturbance(D, t - S[S_DIST_EPOCH])
        if I[I_FAULT_SIDE_FORCE] != 0:
            fn = fn + P[P_SIDE_FORCE]
            fe = fe + P[P_SIDE_FORCE + 1]
            fd = fd + P[P_SIDE_FORCE + 2]

        on_ground = I[I_ON_GROUND] != 0
        if on_ground:
            # Lift off once the thrust (plus any upward push) beats gravity.
            c = quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
            f_down = -c[8] * S[S_THRUST] + mass * g + fd
            if f_down < 0.0:
                on_ground = False
                I[I_ON_GROUND] = 0
            else:
                for i in range(X_ROTOR):
                    rest[i] = x[i]
        thrust = rk4_step(x, work, P, mass, w_target, dt, fn, fe, fd, wn, we, wd)
        S[S_THRUST] = thrust
        if on_ground:
            for i in range(X_ROTOR):
                x[i] = rest[i]
        elif x[X_POS + 2] > 0.0:
            # Touchdown: the gear stops the vehicle and sets it level at its current heading.
            vz = x[X_VEL + 2]
            S[S_TOUCHDOWN_SPEED] = vz
            I[I_TOUCHDOWNS] += 1
            if vz > P[P_HARD_SPEED] and I[I_HARD] == 0:
                I[I_HARD] = 1
                S[S_HARD_SPEED] = vz
            _, _, yaw = quat_to_euler(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
            qw, qx, qy, qz = euler_to_quat(0.0, 0.0, yaw)
            x[X_POS + 2] = 0.0
            for i in range(3):
                x[X_VEL + i] = 0.0
                x[X_W + i] = 0.0
            x[X_Q] = qw
            x[X_Q + 1] = qx
            x[X_Q + 2] = qy
            x[X_Q + 3] = qz
            I[I_ON_GROUND] = 1

        w3 = 0.0
        for i in range(4):
            w3 += abs(x[X_ROTOR + i]) ** 3
        used, volt, gain = battery_update(P, S[S_BAT_USED_AH], w3, armed, dt)
        S[S_BAT_USED_AH] = used
        S[S_BAT_V] = volt
        S[S_BAT_GAIN] = gain

        k1 = k + 1
        I[I_STEP] = k1
        t1 = k1 / rate_hz

        # Sensors see the state at t1.
        c = quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
        height = -x[X_POS + 2]
        cos_tilt = c[8]
        visible = cos_tilt > GROUND_VISIBLE_MIN_COS
        dist = height / cos_tilt if visible else 1e9
        vn, ve, vd = x[X_VEL], x[X_VEL + 1], x[X_VEL + 2]
        vbx = c[0] * vn + c[3] * ve + c[6] * vd
        vby = c[1] * vn + c[4] * ve + c[7] * vd
        p, q, r = x[X_W], x[X_W + 1], x[X_W + 2]
        flow_accumulate(S, P, dt, dist, vbx, vby, p, q, r)

        if due(k1, P[P_R_IMU]):
            sfx, sfy, sfz = specific_force_frd(S, I, P, work, w_target, fn, fe, fd, wn, we, wd)
            S[S_SPEC_FORCE] = sfx
            S[S_SPEC_FORCE + 1] = sfy
            S[S_SPEC_FORCE + 2] = sfz
            roll, pitch, yaw = quat_to_euler(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
            row = imu_sample(
                S, I, P, NRM, OUT, row, t1, dt / P[P_R_IMU], roll, pitch, yaw, p, q, r, sfx, sfy, sfz
            )
        if due(k1, P[P_R_SONAR]):
            row = sonar_sample(S, I, P, NRM, OUT, row, t1, dist, visible)
        if due(k1, P[P_R_FLOW]):
            row = flow_sample(S, I, P, NRM, OUT, row, t1, dist, visible)
        if due(k1, P[P_R_BAT]):
            row = battery_sample(S, I, P, NRM, OUT, row, t1)
    return row
