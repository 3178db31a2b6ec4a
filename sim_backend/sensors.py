"""Simulated sensors: IMU (AHRS attitude, gyro, accelerometer), PX4FLOW (flow + its gyro), sonar,
battery monitor. Reference kernels called by :mod:`sim_backend.kernel` once per plant step (flights
run their C port, :mod:`sim_backend._cplant`), plus the
pure-Python formulas they share with tests.

Every sample is stamped with the time it was *taken* (the plant step it was sampled at); the
simulator releases it ``latency`` later (:meth:`sim_backend.sim.Simulation.take_samples`).

PX4FLOW (PX4-Flow firmware and MAVLink common.xml), MAVLink ``OPTICAL_FLOW_RAD`` conventions,
sensor axes = body FRD axes, over one integration interval ``dt``:

    integrated_x = integral(w_x - v_y / d) dt       integrated_y = integral(w_y + v_x / d) dt
    integrated_{x,y,z}gyro = integral(w) dt + flow-gyro bias * dt

with ``v`` the body-frame velocity over ground, ``w`` the body rates and ``d = h / cos(tilt)``
the distance along the optical axis (floored at ``flow_min_distance_m``). So forward motion
gives +Y flow, rightward motion -X flow, and a pure rotation gives flow equal to the gyro.
Quality mimics the firmware's block matcher: each of 25 blocks matches with probability
``texture * lighting / (1 + (rate_rms / flow_quality_rate_scale_rad_s)^2)``; quality is
``matches * 255 / 25`` and 0 (with zero flow) when 10 or fewer match. The timestamp is the end
of the integration interval (PX4 moves it to the middle: ``timestamp - integration_time / 2``);
``distance_m`` is the latest sonar reading as reported (-1 before the first one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightstack.core.rotation import wrap_pi
from flightstack.core.types import BatterySample, FlowSample, ImuSample, RangeSample
from sim_backend.config import SensorProfile
from sim_backend.layout import (
    I_DROPPED_NRM,
    I_FAULT_FLOW,
    I_FAULT_FLOW_DEGRADE,
    I_FAULT_IMU,
    I_FAULT_IMU_BIAS,
    I_FAULT_IMU_FROZEN,
    I_FAULT_SONAR,
    I_FAULT_SONAR_SPIKE,
    I_FAULT_SONAR_STUCK,
    I_NRM,
    OUT_BATTERY,
    OUT_FLOW,
    OUT_IMU,
    OUT_RANGE,
    P_ACC_JUMP,
    P_ACC_NOISE,
    P_ACC_WALK,
    P_ATT_NOISE,
    P_ATT_TAU,
    P_ATT_WALK,
    P_BAT_CAP_AH,
    P_BAT_ENABLED,
    P_BAT_NOISE,
    P_FLOW_GYRO_NOISE,
    P_FLOW_HGAIN,
    P_FLOW_MIN_D,
    P_FLOW_NOISE,
    P_FLOW_QGAIN,
    P_FLOW_QRATE,
    P_GYRO_JUMP,
    P_HEADING,
    P_LIGHTING,
    P_RATE_NOISE,
    P_RATE_WALK,
    P_SONAR_BELOW,
    P_SONAR_MAX,
    P_SONAR_MIN,
    P_SONAR_NOISE,
    P_SONAR_SPIKE,
    P_SPIKE_BURST_PROB,
    P_TEXTURE,
    S_ACC_BIAS,
    S_ATT_BIAS,
    S_ATT_ERR,
    S_BAT_USED_AH,
    S_BAT_V,
    S_FLOW_ACC,
    S_FLOW_GYRO_BIAS,
    S_FLOW_T_LAST,
    S_FLOW_W2DT,
    S_GYRO_BIAS,
    S_IMU,
    S_IMU_OUT,
    S_SONAR_LAST,
)

FLOW_BLOCKS = 25  # PX4FLOW flow.c: NUM_BLOCKS 5 x 5
FLOW_MIN_MATCHED_BLOCKS = 11  # flow.c "if (meancount > 10)", else flow = 0 and quality = 0
# Beyond ~60 deg of tilt neither the camera nor the sonar sees the floor under the vehicle.
GROUND_VISIBLE_MIN_COS = 0.5
FLOW_NOISE_MAX_DISTANCE_M = 10.0  # caps the height term when the ground is nearly out of view
# Faults (sim_backend.sim.Simulation.set_fault):
SONAR_SPIKE_MIN_OFFSET_M = 1.0  # sonar_spike: a spike reads at least this far from the true distance
FLOW_DEGRADE_MAX_QUALITY = 50  # flow_quality_collapse: quality = matched blocks x 50 / 25
FLOW_DEGRADE_NOISE_GAIN = 4.0  # flow_quality_collapse: flow noise x this on top of the quality term
SQRT1_2 = 1.0 / math.sqrt(2.0)


@dataclass(slots=True)
class SensorBatch:
    """Samples released since the previous :meth:`Simulation.take_samples`, oldest first."""

    imu: list[ImuSample] = field(default_factory=list)
    flow: list[FlowSample] = field(default_factory=list)
    range: list[RangeSample] = field(default_factory=list)
    battery: list[BatterySample] = field(default_factory=list)


# ----------------------------------------------------------------------------- shared formulas


def flow_match_probability(
    texture: float, lighting: float, rate_rms_rad_s: float, rate_scale_rad_s: float
) -> float:
    """Probability that one PX4FLOW block finds its match (0..1)."""
    a = rate_rms_rad_s / rate_scale_rad_s
    return min(1.0, max(0.0, texture * lighting / (1.0 + a * a)))


def flow_quality_from_blocks(n_matched: int) -> int:
    """Firmware quality: 0 when 10 or fewer of 25 blocks match, else ``n * 255 / 25``."""
    if n_matched < FLOW_MIN_MATCHED_BLOCKS:
        return 0
    return (min(n_matched, FLOW_BLOCKS) * 255) // FLOW_BLOCKS


def flow_noise_sigma(
    base_rad_s: float, height_gain_per_m: float, quality_gain: float, distance_m: float, quality: int
) -> float:
    """1-sigma noise of the mean flow rate over one sample, rad/s."""
    d = min(max(distance_m, 0.0), FLOW_NOISE_MAX_DISTANCE_M)
    return base_rad_s * (1.0 + height_gain_per_m * d) * (1.0 + quality_gain * (1.0 - quality / 255.0))


def flow_noise_sigma_rad_s(profile: SensorProfile, distance_m: float, quality: int) -> float:
    """Flow-rate noise (rad/s, 1 sigma per sample) of ``profile`` at ``distance_m`` along the optical
    axis and ``quality`` (0..255)."""
    return float(
        flow_noise_sigma(
            profile.flow_noise_rad_s,
            profile.flow_noise_height_gain_per_m,
            profile.flow_noise_quality_gain,
            float(distance_m),
            int(quality),
        )
    )


# ----------------------------------------------------------------------------- noise stream


def next_normal(NRM: np.ndarray, I: np.ndarray) -> float:
    """Next standard normal from the pre-drawn buffer (the caller keeps it long enough)."""
    k = I[I_NRM]
    if k >= NRM.shape[0]:
        I[I_DROPPED_NRM] += 1
        return 0.0
    I[I_NRM] = k + 1
    return NRM[k]


def next_uniform(NRM: np.ndarray, I: np.ndarray) -> float:
    """Uniform(0, 1) from the same stream (probability integral transform of a normal)."""
    return 0.5 * math.erfc(-next_normal(NRM, I) * SQRT1_2)


# ----------------------------------------------------------------------------- kernels


def imu_sample(
    S: np.ndarray,
    I: np.ndarray,
    P: np.ndarray,
    NRM: np.ndarray,
    OUT: np.ndarray,
    row: int,
    t: float,
    dt_s: float,
    roll: float,
    pitch: float,
    yaw: float,
    p: float,
    q: float,
    r: float,
    fx: float,
    fy: float,
    fz: float,
) -> int:
    """Take one IMU sample at ``t`` (``dt_s`` since the previous one) from the true attitude, body
    rates and specific force (FRD). Updates the firmware's IMU registers in ``S``; writes an
    output row unless the IMU link is faulted. Returns the next free output row."""
    sq = math.sqrt(dt_s)
    rw = P[P_RATE_WALK] * sq
    aw = P[P_ACC_WALK] * sq
    for i in range(3):
        S[S_GYRO_BIAS + i] += rw * next_normal(NRM, I)
    for i in range(3):
        S[S_ACC_BIAS + i] += aw * next_normal(NRM, I)
    # AHRS error: leaky random walk (gravity / heading aiding pulls it back); without a heading
    # source the yaw error instead integrates the z-gyro bias.
    leak = math.exp(-dt_s / P[P_ATT_TAU])
    ew = P[P_ATT_WALK] * sq
    S[S_ATT_ERR] = leak * S[S_ATT_ERR] + ew * next_normal(NRM, I)
    S[S_ATT_ERR + 1] = leak * S[S_ATT_ERR + 1] + ew * next_normal(NRM, I)
    n_yaw = next_normal(NRM, I)
    if P[P_HEADING] != 0.0:
        S[S_ATT_ERR + 2] = leak * S[S_ATT_ERR + 2] + ew * n_yaw
    else:
        S[S_ATT_ERR + 2] += S[S_GYRO_BIAS + 2] * dt_s

    an = P[P_ATT_NOISE]
    rn = P[P_RATE_NOISE]
    cn = P[P_ACC_NOISE]
    m_roll = wrap_pi(roll + S[S_ATT_BIAS] + S[S_ATT_ERR] + an * next_normal(NRM, I))
    m_pitch = pitch + S[S_ATT_BIAS + 1] + S[S_ATT_ERR + 1] + an * next_normal(NRM, I)
    m_pitch = min(0.5 * math.pi, max(-0.5 * math.pi, m_pitch))
    m_yaw = wrap_pi(yaw + S[S_ATT_BIAS + 2] + S[S_ATT_ERR + 2] + an * next_normal(NRM, I))
    m_p = p + S[S_GYRO_BIAS] + rn * next_normal(NRM, I)
    m_q = q + S[S_GYRO_BIAS + 1] + rn * next_normal(NRM, I)
    m_r = r + S[S_GYRO_BIAS + 2] + rn * next_normal(NRM, I)
    m_ax = fx + S[S_ACC_BIAS] + cn * next_normal(NRM, I)
    m_ay = fy + S[S_ACC_BIAS + 1] + cn * next_normal(NRM, I)
    m_az = fz + S[S_ACC_BIAS + 2] + cn * next_normal(NRM, I)
    if I[I_FAULT_IMU_BIAS] != 0:
        m_p = m_p + P[P_GYRO_JUMP]
        m_q = m_q + P[P_GYRO_JUMP + 1]
        m_r = m_r + P[P_GYRO_JUMP + 2]
        m_ax = m_ax + P[P_ACC_JUMP]
        m_ay = m_ay + P[P_ACC_JUMP + 1]
        m_az = m_az + P[P_ACC_JUMP + 2]
    S[S_IMU] = m_roll
    S[S_IMU + 1] = m_pitch
    S[S_IMU + 2] = m_yaw
    S[S_IMU + 3] = m_p
    S[S_IMU + 4] = m_q
    S[S_IMU + 5] = m_r
    S[S_IMU + 6] = m_ax
    S[S_IMU + 7] = m_ay
    S[S_IMU + 8] = m_az
    if I[I_FAULT_IMU] != 0:
        return row
    o = OUT[row]
    o[0] = OUT_IMU
    o[1] = t
    if I[I_FAULT_IMU_FROZEN] != 0:
        # the stack's stream repeats the last sample it was given (the firmware's registers live on)
        for i in range(9):
            o[2 + i] = S[S_IMU_OUT + i]
    else:
        for i in range(9):
            o[2 + i] = S[S_IMU + i]
            S[S_IMU_OUT + i] = S[S_IMU + i]
    return row + 1


def flow_accumulate(
    S: np.ndarray,
    P: np.ndarray,
    dt: float,
    distance_m: float,
    vbx: float,
    vby: float,
    p: float,
    q: float,
    r: float,
) -> None:
    """Integrate the true optical flow and gyro over one plant step (state at the step's end)."""
    d = max(distance_m, P[P_FLOW_MIN_D])
    S[S_FLOW_ACC] += (p - vby / d) * dt
    S[S_FLOW_ACC + 1] += (q + vbx / d) * dt
    S[S_FLOW_ACC + 2] += p * dt
    S[S_FLOW_ACC + 3] += q * dt
    S[S_FLOW_ACC + 4] += r * dt
    S[S_FLOW_W2DT] += (p * p + q * q) * dt


def flow_sample(
    S: np.ndarray,
    I: np.ndarray,
    P: np.ndarray,
    NRM: np.ndarray,
    OUT: np.ndarray,
    row: int,
    t: float,
    distance_m: float,
    ground_visible: bool,
) -> int:
    """Emit one PX4FLOW integral sample covering (last sample, t]. Returns the next free row."""
    T = t - S[S_FLOW_T_LAST]
    if T <= 0.0:
        return row
    rate_rms = math.sqrt(max(S[S_FLOW_W2DT], 0.0) / T)
    pm = flow_match_probability(P[P_TEXTURE], P[P_LIGHTING], rate_rms, P[P_FLOW_QRATE])
    mean = FLOW_BLOCKS * pm
    n_blk = int(round(mean + math.sqrt(mean * (1.0 - pm)) * next_normal(NRM, I)))
    n_blk = min(FLOW_BLOCKS, max(0, n_blk))
    if I[I_FAULT_FLOW] != 0 or not ground_visible:
        n_blk = 0
    quality = flow_quality_from_blocks(n_blk)
    if I[I_FAULT_FLOW_DEGRADE] != 0:
        quality = (n_blk * FLOW_DEGRADE_MAX_QUALITY) // FLOW_BLOCKS
    d_eff = max(distance_m, P[P_FLOW_MIN_D])
    sigma = flow_noise_sigma(P[P_FLOW_NOISE], P[P_FLOW_HGAIN], P[P_FLOW_QGAIN], d_eff, quality)
    if I[I_FAULT_FLOW_DEGRADE] != 0:
        sigma = sigma * FLOW_DEGRADE_NOISE_GAIN
    nx = next_normal(NRM, I)
    ny = next_normal(NRM, I)
    if quality > 0:
        ix = S[S_FLOW_ACC] + sigma * T * nx
        iy = S[S_FLOW_ACC + 1] + sigma * T * ny
    else:
        ix = 0.0
        iy = 0.0
    gn = P[P_FLOW_GYRO_NOISE]
    gx = S[S_FLOW_ACC + 2] + (S[S_FLOW_GYRO_BIAS] + gn * next_normal(NRM, I)) * T
    gy = S[S_FLOW_ACC + 3] + (S[S_FLOW_GYRO_BIAS + 1] + gn * next_normal(NRM, I)) * T
    gz = S[S_FLOW_ACC + 4] + (S[S_FLOW_GYRO_BIAS + 2] + gn * next_normal(NRM, I)) * T
    for i in range(5):
        S[S_FLOW_ACC + i] = 0.0
    S[S_FLOW_W2DT] = 0.0
    S[S_FLOW_T_LAST] = t
    o = OUT[row]
    o[0] = OUT_FLOW
    o[1] = t
    o[2] = T
    o[3] = ix
    o[4] = iy
    o[5] = gx
    o[6] = gy
    o[7] = gz
    o[8] = S[S_SONAR_LAST]
    o[9] = quality
    o[10] = 0.0
    return row + 1


def spike_far_from(distance_m: float, lo: float, hi: float, u: float) -> float:
    """A spike reading uniform over [lo, hi] minus the band of +-SONAR_SPIKE_MIN_OFFSET_M around
    ``distance_m`` (``u`` uniform in [0, 1]); the farther end when that band covers the range."""
    off = SONAR_SPIKE_MIN_OFFSET_M
    below = max(0.0, distance_m - off - lo)
    above = max(0.0, hi - (distance_m + off))
    total = below + above
    if not total > 0.0:
        return lo if distance_m - lo > hi - distance_m else hi
    x = u * total
    if x < below:
        return lo + x
    return distance_m + off + (x - below)


def sonar_sample(
    S: np.ndarray,
    I: np.ndarray,
    P: np.ndarray,
    NRM: np.ndarray,
    OUT: np.ndarray,
    row: int,
    t: float,
    distance_m: float,
    ground_visible: bool,
) -> int:
    """One sonar reading of the true ``distance_m`` along the sensor axis. Returns the next row."""
    n = next_normal(NRM, I)
    u_spike = next_uniform(NRM, I)
    u_val = next_uniform(NRM, I)
    lo, hi = P[P_SONAR_MIN], P[P_SONAR_MAX]
    if I[I_FAULT_SONAR] != 0:
        reading = 0.0  # the PX4FLOW sonar's reported failure: 0 instead of "out of range"
    elif I[I_FAULT_SONAR_STUCK] != 0:
        reading = max(0.0, S[S_SONAR_LAST])  # stuck: the last reading again (0 before the first)
    elif not ground_visible or distance_m > hi:
        reading = 0.0
    elif distance_m < lo:
        reading = P[P_SONAR_BELOW]
    elif I[I_FAULT_SONAR_SPIKE] != 0 and u_spike < P[P_SPIKE_BURST_PROB]:
        reading = spike_far_from(distance_m, lo, hi, u_val)
    elif u_spike < P[P_SONAR_SPIKE]:
        reading = lo + (hi - lo) * u_val
    else:
        reading = max(0.0, distance_m + P[P_SONAR_NOISE] * n)
    S[S_SONAR_LAST] = reading
    o = OUT[row]
    o[0] = OUT_RANGE
    o[1] = t
    o[2] = reading
    return row + 1


def battery_sample(
    S: np.ndarray, I: np.ndarray, P: np.ndarray, NRM: np.ndarray, OUT: np.ndarray, row: int, t: float
) -> int:
    v = S[S_BAT_V] + P[P_BAT_NOISE] * next_normal(NRM, I)
    if P[P_BAT_ENABLED] != 0.0:
        remaining = max(0.0, 1.0 - S[S_BAT_USED_AH] / P[P_BAT_CAP_AH])
    else:
        remaining = 1.0
    o = OUT[row]
    o[0] = OUT_BATTERY
    o[1] = t
    o[2] = v
    o[3] = remaining
    return row + 1
