"""A small nonlinear quadrotor for model-level closed-loop checks of the control laws.

Not the product simulator (that is ``sim_backend``): a plain rigid body in NED/FRD with the
full thrust projection (eqs 6-8), Euler ZYX kinematics, ``I w_dot = tau - w x I w``, torques
from eq 2 and a first-order rotor lag (20 ms, as the physics checks of docs/paper.md#physics-checks use).
Integrated with semi-implicit Euler at 1 kHz; the rotor lag is discretised exactly.

``fly`` runs the real ``Cascade`` on it: position loop 100 Hz, attitude loop 500 Hz, with the
estimate taken from the true state (optionally the altitude from a 10 Hz sonar with noise and
z_dot by finite difference, as the paper's estimator does).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightstack.control.cascade import Cascade, vehicle_state
from flightstack.control.params import NOMINAL_HUMMINGBIRD, ControlParams, NominalVehicle
from flightstack.core.disturbances import DisturbanceSet
from flightstack.core.types import Reference, StateEstimate

MOTOR_TAU_S = 0.02
PLANT_DT_S = 0.001
ATT_EVERY = 2  # 500 Hz
POS_EVERY = 10  # 100 Hz


class Quad:
    """Rigid-body quadrotor, NED/FRD, state as plain floats."""

    def __init__(self, v: NominalVehicle, *, motor_tau_s: float = MOTOR_TAU_S, z_m: float = -0.7) -> None:
        self.v = v
        self.m = v.mass_kg
        self.ixx, self.iyy, self.izz = v.inertia_xx_kg_m2, v.inertia_yy_kg_m2, v.inertia_zz_kg_m2
        self.kf = v.thrust_coeff_n_s2
        self.km = v.moment_coeff_nm_s2
        self.l = v.arm_length_m
        self.g = v.g
        self.alpha = 1.0 - math.exp(-PLANT_DT_S / motor_tau_s)
        self.x = self.y = 0.0
        self.z = z_m
        self.vx = self.vy = self.vz = 0.0
        self.phi = self.theta = self.psi = 0.0
        self.p = self.q = self.r = 0.0
        w_h = math.sqrt(self.m * self.g / (4.0 * self.kf))
        self.w = [w_h] * 4

    def step(self, w_cmd: tuple[float, float, float, float], tau_ext: tuple[float, float, float]) -> None:
        dt = PLANT_DT_S
        a = self.alpha
        w = self.w
        for i in range(4):
            w[i] += (w_cmd[i] - w[i]) * a
        s1, s2, s3, s4 = (wi * wi for wi in w)
        f = self.kf * (s1 + s2 + s3 + s4)
        tr = self.kf * self.l * (s4 - s2) + tau_ext[0]
        tp = self.kf * self.l * (s1 - s3) + tau_ext[1]
        ty = self.km * (s2 + s4 - s1 - s3) + tau_ext[2]
        p, q, r = self.p, self.q, self.r
        ixx, iyy, izz = self.ixx, self.iyy, self.izz
        self.p = p + dt * (tr - (izz - iyy) * q * r) / ixx
        self.q = q + dt * (tp - (ixx - izz) * p * r) / iyy
        self.r = r + dt * (ty - (iyy - ixx) * p * q) / izz
        p, q, r = self.p, self.q, self.r
        sphi, cphi = math.sin(self.phi), math.cos(self.phi)
        sth, cth = math.sin(self.theta), math.cos(self.theta)
        spsi, cpsi = math.sin(self.psi), math.cos(self.psi)
        self.phi += dt * (p + (q * sphi + r * cphi) * sth / cth)
        self.theta += dt * (q * cphi - r * sphi)
        self.psi += dt * (q * sphi + r * cphi) / cth
        fm = f / self.m
        ax = -fm * (cpsi * sth * cphi + spsi * sphi)
        ay = -fm * (spsi * sth * cphi - cpsi * sphi)
        az = self.g - fm * cth * cphi
        self.vx += dt * ax
        self.vy += dt * ay
        self.vz += dt * az
        self.x += dt * self.vx
        self.y += dt * self.vy
        self.z += dt * self.vz


@dataclass
class Sonar:
    """Altitude from a downward range sensor at ``rate_hz`` with Gaussian noise; z_dot by finite
    difference of consecutive samples (the paper's Sec 5.1.1 pipeline), both held between samples."""

    rate_hz: float = 10.0
    noise_m: float = 0.005
    seed: int = 7
    rng: np.random.Generator = field(init=False)
    z_m: float = field(init=False, default=math.nan)
    vz_m_s: float = field(init=False, default=0.0)
    next_s: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def sample(self, t_s: float, z_true_m: float) -> tuple[float, float]:
        if t_s >= self.next_s - 1e-9:
            z = z_true_m + self.noise_m * float(self.rng.standard_normal())
            if math.isfinite(self.z_m):
                self.vz_m_s = (z - self.z_m) * self.rate_hz
            self.z_m = z
            self.next_s += 1.0 / self.rate_hz
        return self.z_m, self.vz_m_s


@dataclass
class Flight:
    """Errors (estimate - reference, as the paper measured; ``z_true_m`` truth - reference) at
    100 Hz, with the position loop's outputs."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    z_true_m: np.ndarray
    roll_ref_rad: np.ndarray
    pitch_ref_rad: np.ndarray
    thrust_n: np.ndarray
    saturated_frac: float


def fly(
    params: ControlParams,
    t_end_s: float,
    *,
    disturbances: DisturbanceSet | None = None,
    reference: Callable[[float], Reference] | None = None,
    sonar: Sonar | None = None,
    vehicle: NominalVehicle = NOMINAL_HUMMINGBIRD,
    plant_vehicle: NominalVehicle | None = None,
    z0_m: float = -0.7,
) -> Flight:
    """Fly ``Cascade(params)`` on ``Quad`` from hover; estimate vs reference logged at 100 Hz."""
    quad = Quad(plant_vehicle or vehicle, z_m=z0_m)
    casc = Cascade(params, vehicle, POS_EVERY * PLANT_DT_S, ATT_EVERY * PLANT_DT_S)
    dist = disturbances or DisturbanceSet()
    ref_fn = reference or (lambda t: Reference(x_m=0.0, y_m=0.0, z_m=-0.7))
    n = int(round(t_end_s / PLANT_DT_S))
    log: list[tuple[float, ...]] = []
    w_cmd: tuple[float, float, float, float] = (quad.w[0], quad.w[1], quad.w[2], quad.w[3])
    sat_ticks = 0

    def estimate(t: float) -> StateEstimate:
        z, vz = (quad.z, quad.vz) if sonar is None else sonar.sample(t, quad.z)
        return StateEstimate(
            timestamp_s=t,
            x_m=quad.x,
            y_m=quad.y,
            z_m=z,
            vx_m_s=quad.vx,
            vy_m_s=quad.vy,
            vz_m_s=vz,
            roll_rad=quad.phi,
            pitch_rad=quad.theta,
            yaw_rad=quad.psi,
            rate_x_rad_s=quad.p,
            rate_y_rad_s=quad.q,
            rate_z_rad_s=quad.r,
        )

    casc.engage(estimate(0.0), quad.m * quad.g, 0.0, 0.0)
    for i in range(n):
        t = i * PLANT_DT_S
        if i % POS_EVERY == 0:
            est = estimate(t)
            ref = ref_fn(t)
            out = casc.position_step(ref, est, dist.at("roll_ref", t), dist.at("pitch_ref", t))
            sat_ticks += out.saturated
            log.append(
                (
                    t,
                    est.x_m - ref.x_m,
                    est.y_m - ref.y_m,
                    est.z_m - ref.z_m,
                    quad.z - ref.z_m,
                    out.roll_ref_rad,
                    out.pitch_ref_rad,
                    out.thrust_n,
                )
            )
        if i % ATT_EVERY == 0:
            att = vehicle_state(
                euler_rad=(quad.phi, quad.theta, quad.psi), rate_frd_rad_s=(quad.p, quad.q, quad.r)
            )
            a = casc.attitude_step(
                att, (dist.at("tau_roll", t), dist.at("tau_pitch", t), dist.at("tau_yaw", t))
            )
            w_cmd = a.rotor_speed_rad_s
        quad.step(w_cmd, (0.0, 0.0, 0.0))
    arr = np.array(log)
    return Flight(
        t_s=arr[:, 0],
        x_m=arr[:, 1],
        y_m=arr[:, 2],
        z_m=arr[:, 3],
        z_true_m=arr[:, 4],
        roll_ref_rad=arr[:, 5],
        pitch_ref_rad=arr[:, 6],
        thrust_n=arr[:, 7],
        saturated_frac=sat_ticks / max(1, len(log)),
    )


def moving_average_abs(t_s: np.ndarray, err: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """Trailing moving average of |err| over ``window_s`` (uniform samples)."""
    dt = float(t_s[1] - t_s[0])
    k = max(1, int(round(window_s / dt)))
    c = np.cumsum(np.concatenate([[0.0], np.abs(err)]))
    out = np.empty_like(err)
    for i in range(err.size):
        j = max(0, i + 1 - k)
        out[i] = (c[i + 1] - c[j]) / (i + 1 - j)
    return out


def edge_metrics(t_s: np.ndarray, err: np.ndarray, edge_s: float, until_s: float) -> tuple[float, float]:
    """(signed peak [m], recovery time [s]) after a disturbance edge.

    Peak: the largest |err| between the edge and ``until_s``. Recovery: from the edge until the
    1 s moving average of |err|, having risen above 0.1 m, first falls below 0.1 m again
    (``inf`` if it never does before ``until_s``; 0 if it never rose above).
    """
    sel = (t_s >= edge_s) & (t_s < until_s)
    ts, es = t_s[sel], err[sel]
    i_pk = int(np.argmax(np.abs(es)))
    ma = moving_average_abs(t_s, err)[sel]
    above = np.flatnonzero(ma >= 0.1)
    if above.size == 0:
        return float(es[i_pk]), 0.0
    below = np.flatnonzero((ma < 0.1) & (np.arange(ma.size) > above[0]))
    rec = float(ts[below[0]] - edge_s) if below.size else math.inf
    return float(es[i_pk]), rec


def sinusoid_amplitude(t_s: np.ndarray, err: np.ndarray, freq_hz: float, t0_s: float, t1_s: float) -> float:
    """Amplitude of the least-squares ``c + a sin + b cos`` fit at ``freq_hz`` over [t0, t1)."""
    sel = (t_s >= t0_s) & (t_s < t1_s)
    t, e = t_s[sel], err[sel]
    wt = 2.0 * math.pi * freq_hz * t
    basis = np.column_stack([np.ones_like(t), np.sin(wt), np.cos(wt)])
    coef, *_ = np.linalg.lstsq(basis, e, rcond=None)
    return float(math.hypot(coef[1], coef[2]))
