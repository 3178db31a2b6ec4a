"""Synthetic truth -> sensor samples for the estimator tests (independent of the simulator).

A smooth trajectory (position and heading as functions of time) is turned into the full
quadrotor kinematics on a 1 kHz grid: the attitude that points the thrust along the required
specific force, body rates from R^T dR/dt, body velocity. Samples follow the issue's sensor
model and default noise profile:

- flow (100 Hz, 10 ms latency): ``integrated_x = int (w_x - v_y/d) dt``,
  ``integrated_y = int (w_y + v_x/d) dt`` (d = height / cos(roll)cos(pitch)), flow-rate noise
  0.05 rad/s per sample, gyro integral ``w dt`` + a turn-on bias (sigma 0.002 rad/s) + noise;
- sonar (10 Hz, 20 ms latency): distance along the body axis, sigma 5 mm, ~1 % spikes at 0 or
  5 m, the true (below-minimum) distance inside the 0.3 m dead zone;
- IMU (250 Hz): attitude noise 0.1 deg, rate noise 0.005 rad/s, accelerometer noise and a
  turn-on bias in FRD.

Everything is drawn from one seeded numpy Generator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import Estimator

G = 9.80665
MASS_KG = 0.675  # paper: Hummingbird with sensors


@dataclass
class Profile:
    flow_rate_hz: float = 100.0
    flow_noise_rad_s: float = 0.05
    flow_gyro_bias_rad_s: float = 0.002
    flow_gyro_noise_rad_s: float = 0.005
    flow_latency_s: float = 0.010
    flow_quality: int = 255
    ground_quality: int = 0  # the lens is out of focus on the ground (docs/protocols.md#px4flow-field-reports)
    sonar_rate_hz: float = 10.0
    sonar_noise_m: float = 0.005
    sonar_spike_prob: float = 0.01
    sonar_latency_s: float = 0.020
    imu_rate_hz: float = 250.0
    imu_latency_s: float = 0.002
    att_noise_rad: float = math.radians(0.1)
    rate_noise_rad_s: float = 0.005
    acc_noise_m_s2: float = 0.05
    acc_bias_m_s2: float = 0.05  # 1 sigma turn-on bias per axis, FRD
    thrust_scale: float = 1.0  # commanded / true thrust (model mismatch for paper's dead-zone model)
    # after touchdown, until the runtime's landed call, a landing controller keeps asking to go
    # down: commanded thrust as a fraction of the hover thrust (truth alone would say m g)
    touchdown_thrust_frac: float = 0.8
    # (start, end) windows of flow quality 0 (flow zeroed, as the camera does)
    quality_zero_windows: list[tuple[float, float]] = field(default_factory=list)
    # extra single sonar readings (time, distance): deterministic spikes
    sonar_spikes: list[tuple[float, float]] = field(default_factory=list)


def hover_wander(t: np.ndarray, t_takeoff: float, t_climb: float, t_land: float, t_descend: float,
                 h_m: float = 0.7) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Take-off to ``h_m``, a closed-loop-like wander around the hover point, landing.

    Returns x, y, z (NED) and yaw arrays.
    """
    def smooth(u: np.ndarray) -> np.ndarray:
        u = np.clip(u, 0.0, 1.0)
        return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)  # minimum-jerk-like step

    up = smooth((t - t_takeoff) / t_climb)
    down = smooth((t - t_land) / t_descend)
    h = h_m * (up - down)
    airborne = up * (1.0 - down)
    x = airborne * (0.04 * np.sin(0.4 * t) + 0.02 * np.sin(1.3 * t + 1.0))
    y = airborne * (0.03 * np.sin(0.5 * t + 0.3) + 0.02 * np.sin(1.1 * t))
    z = -(h + airborne * 0.01 * np.sin(0.8 * t))
    yaw = 0.05 + 0.1 * np.sin(0.07 * t)
    return x, y, z, yaw


@dataclass
class Truth:
    t: np.ndarray
    pos: np.ndarray  # (N, 3) NED
    vel: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    rates: np.ndarray  # (N, 3) FRD
    v_body: np.ndarray
    f_body: np.ndarray
    thrust_n: np.ndarray
    on_ground: np.ndarray

    def at(self, t_s: float) -> int:
        return int(min(max(round((t_s - self.t[0]) / (self.t[1] - self.t[0])), 0), len(self.t) - 1))


def make_truth(traj: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
               t_end_s: float, dt_s: float = 0.001) -> Truth:
    t = np.arange(0.0, t_end_s + dt_s / 2, dt_s)
    x, y, z, yaw_ref = traj(t)
    pos = np.stack([x, y, z], axis=1)
    vel = np.gradient(pos, dt_s, axis=0)
    acc = np.gradient(vel, dt_s, axis=0)
    f = acc - np.array([0.0, 0.0, G])  # specific force, NED
    fn = np.linalg.norm(f, axis=1)
    zb = -f / fn[:, None]
    xc = np.stack([np.cos(yaw_ref), np.sin(yaw_ref), np.zeros_like(t)], axis=1)
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1)[:, None]
    xb = np.cross(yb, zb)
    rot = np.stack([xb, yb, zb], axis=2)  # columns: body axes in NED (R_ned_frd)
    pitch = -np.arcsin(np.clip(rot[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    rdot = np.gradient(rot, dt_s, axis=0)
    w_skew = np.einsum("nji,njk->nik", rot, rdot)
    rates = np.stack([w_skew[:, 2, 1], w_skew[:, 0, 2], w_skew[:, 1, 0]], axis=1)
    v_body = np.einsum("nji,nj->ni", rot, vel)
    f_body = np.einsum("nji,nj->ni", rot, f)
    on_ground = -z < 1e-4
    return Truth(t, pos, vel, roll, pitch, yaw, rates, v_body, f_body, MASS_KG * fn, on_ground)


@dataclass
class Events:
    """Samples in delivery order: (t_deliver_s, kind, sample)."""

    items: list[tuple[float, str, object]]
    flow_bias_rad_s: tuple[float, float]


def make_samples(tr: Truth, prof: Profile, seed: int) -> Events:
    rng = np.random.default_rng(seed)
    dt = tr.t[1] - tr.t[0]
    n = len(tr.t)
    items: list[tuple[float, str, object]] = []

    # ---- IMU
    step = int(round(1.0 / prof.imu_rate_hz / dt))
    idx = np.arange(0, n, step)
    k = len(idx)
    att_n = rng.normal(0.0, prof.att_noise_rad, (k, 3))
    rate_n = rng.normal(0.0, prof.rate_noise_rad_s, (k, 3))
    acc_b = rng.normal(0.0, prof.acc_bias_m_s2, 3)
    acc_n = rng.normal(0.0, prof.acc_noise_m_s2, (k, 3))
    for j, ii in enumerate(idx.tolist()):
        ts = float(tr.t[ii])
        fb = tr.f_body[ii] + acc_b + acc_n[j]
        w = tr.rates[ii] + rate_n[j]
        imu = ImuSample(ts, float(tr.roll[ii] + att_n[j, 0]), float(tr.pitch[ii] + att_n[j, 1]),
                        float(tr.yaw[ii] + att_n[j, 2]), float(w[0]), float(w[1]), float(w[2]),
                        float(fb[0]), float(fb[1]), float(fb[2]))
        items.append((ts + prof.imu_latency_s, "imu", imu))

    # ---- sonar truth: distance along the body z axis over a flat floor
    h = -tr.pos[:, 2]
    r33 = np.cos(tr.roll) * np.cos(tr.pitch)
    d_axis = np.maximum(h, 0.0) / r33

    # ---- flow
    d_safe = np.maximum(d_axis, 0.05)
    fx_rate = tr.rates[:, 0] - tr.v_body[:, 1] / d_safe
    fy_rate = tr.rates[:, 1] + tr.v_body[:, 0] / d_safe
    cfx = np.concatenate([[0.0], np.cumsum(fx_rate[:-1] * dt)])
    cfy = np.concatenate([[0.0], np.cumsum(fy_rate[:-1] * dt)])
    cgx = np.concatenate([[0.0], np.cumsum(tr.rates[:-1, 0] * dt)])
    cgy = np.concatenate([[0.0], np.cumsum(tr.rates[:-1, 1] * dt)])
    cgz = np.concatenate([[0.0], np.cumsum(tr.rates[:-1, 2] * dt)])
    bias = rng.normal(0.0, prof.flow_gyro_bias_rad_s, 3)
    fstep = int(round(1.0 / prof.flow_rate_hz / dt))
    fdt = fstep * dt
    for i in range(fstep, n, fstep):
        ts = float(tr.t[i])
        i0 = i - fstep
        q = prof.flow_quality if d_axis[i] > 0.05 else prof.ground_quality
        if any(a <= ts < b for a, b in prof.quality_zero_windows):
            q = 0
        nx, ny = rng.normal(0.0, prof.flow_noise_rad_s * fdt, 2)
        gnx, gny, gnz = rng.normal(0.0, prof.flow_gyro_noise_rad_s * fdt, 3)
        gx = cgx[i] - cgx[i0] + bias[0] * fdt + gnx
        gy = cgy[i] - cgy[i0] + bias[1] * fdt + gny
        gz = cgz[i] - cgz[i0] + bias[2] * fdt + gnz
        if q == 0:
            ix = iy = 0.0  # the camera zeroes flow it cannot match
        else:
            ix = cfx[i] - cfx[i0] + nx
            iy = cfy[i] - cfy[i0] + ny
        fs = FlowSample(ts, fdt, float(ix), float(iy), float(gx), float(gy), float(gz),
                        float(d_axis[i]), int(q))
        items.append((ts + prof.flow_latency_s, "flow", fs))

    # ---- sonar
    sstep = int(round(1.0 / prof.sonar_rate_hz / dt))
    for i in range(sstep // 2, n, sstep):
        ts = float(tr.t[i])
        r = float(d_axis[i] + rng.normal(0.0, prof.sonar_noise_m))
        if rng.random() < prof.sonar_spike_prob:
            r = 0.0 if rng.random() < 0.5 else 5.0
        items.append((ts + prof.sonar_latency_s, "range", RangeSample(ts, max(r, 0.0))))
    for ts, r in prof.sonar_spikes:
        items.append((ts + prof.sonar_latency_s, "range", RangeSample(ts, r)))

    items.sort(key=lambda e: e[0])
    return Events(items, (float(bias[0]), float(bias[1])))


@dataclass
class Run:
    t: np.ndarray
    est_pos: np.ndarray
    est_vel: np.ndarray
    true_pos: np.ndarray
    true_vel: np.ndarray
    healthy: np.ndarray
    reasons: list[str]
    pos_std: np.ndarray
    airborne: np.ndarray

    def err(self) -> np.ndarray:
        return self.est_pos - self.true_pos

    def verr(self) -> np.ndarray:
        return self.est_vel - self.true_vel


def fly(est: Estimator, tr: Truth, ev: Events, prof: Profile, t_takeoff: float, t_touchdown: float,
        tick_hz: float = 100.0) -> Run:
    """Feed the samples in delivery order, with the runtime's calls, reading the estimate at 100 Hz."""
    items = ev.items
    j = 0
    t_end = float(tr.t[-1])
    ticks = np.arange(0.0, t_end, 1.0 / tick_hz)
    est.set_on_ground(0.0, True)
    taken_off = False
    landed = False
    out_pos, out_vel, tp, tv, hl, rs, ps, air = [], [], [], [], [], [], [], []
    for tk in ticks:
        tk = float(tk)
        if not taken_off and tk >= t_takeoff:
            est.reset_xy(tk)
            est.set_on_ground(tk, False)
            taken_off = True
        if taken_off and not landed and tk >= t_touchdown:
            est.set_on_ground(tk, True)
            landed = True
        while j < len(items) and items[j][0] <= tk:
            _, kind, s = items[j]
            if kind == "imu":
                est.on_imu(s)  # type: ignore[arg-type]
            elif kind == "flow":
                est.on_flow(s)  # type: ignore[arg-type]
            else:
                est.on_range(s)  # type: ignore[arg-type]
            j += 1
        i = tr.at(tk)
        if taken_off and not landed:
            thrust = float(tr.thrust_n[i]) * prof.thrust_scale
            if tk > t_takeoff + 0.5 and tr.on_ground[i]:
                thrust = prof.touchdown_thrust_frac * MASS_KG * G * prof.thrust_scale
            est.on_thrust(tk, thrust, MASS_KG)
        e = est.estimate(tk)
        out_pos.append((e.x_m, e.y_m, e.z_m))
        out_vel.append((e.vx_m_s, e.vy_m_s, e.vz_m_s))
        tp.append(tr.pos[i])
        tv.append(tr.vel[i])
        hl.append(e.healthy)
        rs.append(e.reason)
        ps.append(e.pos_std_m)
        air.append(taken_off and not landed)
    return Run(ticks, np.array(out_pos), np.array(out_vel), np.array(tp), np.array(tv), np.array(hl), rs,
               np.array(ps), np.array(air))


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))
