"""The simulated Hummingbird: plant, motors, ground, battery, wind, sensors and vehicle firmware.

:class:`Simulation` is synchronous and owns no clock: time moves only through
:meth:`Simulation.advance_to`, in fixed ``plant_dt_s`` steps (RK4, see
:mod:`sim_backend.dynamics`). The async :mod:`sim_backend.backend` and the MAVLink / AscTec
vehicle emulators drive it.

Determinism: all randomness comes from the one ``numpy.random.Generator`` passed in: first the
turn-on biases, then standard normals drawn in fixed-size blocks that the kernel consumes in
order. Same seed, same config and same sequence of calls -> bit-identical samples; and because
the blocks are fixed-size, how a span of time is split into ``advance_to`` calls does not
change the result either.

Sample timestamps are sim time (0 at construction), the instant the sample was taken; a sample is
handed out by :meth:`take_samples` once its sensor's latency has elapsed.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from flightstack.core.rotation import euler_to_quat, quat_to_euler
from flightstack.core.types import BatterySample, FlowSample, ImuSample, RangeSample, TruthSample
from sim_backend.config import GroundParams, SimConfig
from sim_backend.dynamics import battery_update
from sim_backend.layout import (
    I_ARMED,
    I_DROPPED_NRM,
    I_FAULT_FLOW,
    I_FAULT_FLOW_DEGRADE,
    I_FAULT_IMU,
    I_FAULT_IMU_BIAS,
    I_FAULT_IMU_FROZEN,
    I_FAULT_MOTOR,
    I_FAULT_SIDE_FORCE,
    I_FAULT_SONAR,
    I_FAULT_SONAR_SPIKE,
    I_FAULT_SONAR_STUCK,
    I_FC_FORCE,
    I_HARD,
    I_MODE,
    I_NRM,
    I_ON_GROUND,
    I_STEP,
    I_TOUCHDOWNS,
    KIND_SIN,
    KIND_STEP,
    MODE_ATTITUDE,
    MODE_MOTOR,
    ND,
    NI,
    NP,
    NRM_PER_STEP,
    NS,
    NX,
    OUT_BATTERY,
    OUT_FLOW,
    OUT_IMU,
    OUT_ROWS_PER_STEP,
    OUT_WIDTH,
    P_ACC_JUMP,
    P_ACC_NOISE,
    P_ACC_WALK,
    P_ARM,
    P_ATT_NOISE,
    P_ATT_TAU,
    P_ATT_WALK,
    P_BAT_CAP_AH,
    P_BAT_CELLS,
    P_BAT_ENABLED,
    P_BAT_EXP,
    P_BAT_I_HOVER,
    P_BAT_I_IDLE,
    P_BAT_NOISE,
    P_BAT_R,
    P_BAT_USED0_AH,
    P_BAT_W3_HOVER,
    P_CD_XY,
    P_CD_Z,
    P_DT,
    P_FLOW_GYRO_NOISE,
    P_FLOW_HGAIN,
    P_FLOW_MIN_D,
    P_FLOW_NOISE,
    P_FLOW_QGAIN,
    P_FLOW_QRATE,
    P_G,
    P_GUST_SIGMA,
    P_GUST_TAU,
    P_GYRO_JUMP,
    P_HARD_SPEED,
    P_HEADING,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JROT,
    P_KF,
    P_KM,
    P_LIGHTING,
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
    P_RATE_NOISE,
    P_RATE_WALK,
    P_ROTOR_DRAG,
    P_SIDE_FORCE,
    P_SONAR_BELOW,
    P_SONAR_MAX,
    P_SONAR_MIN,
    P_SONAR_NOISE,
    P_SONAR_SPIKE,
    P_SPIKE_BURST_PROB,
    P_TAU_DOWN,
    P_TAU_UP,
    P_TEXTURE,
    P_WIND,
    P_WMAX,
    P_WMIN,
    S_ACC_BIAS,
    S_ATT_BIAS,
    S_BAT_GAIN,
    S_BAT_USED_AH,
    S_BAT_V,
    S_CMD,
    S_DIST_EPOCH,
    S_FLOW_GYRO_BIAS,
    S_FLOW_T_LAST,
    S_GYRO_BIAS,
    S_HARD_SPEED,
    S_MASS,
    S_SONAR_LAST,
    S_SP,
    S_SPEC_FORCE,
    S_THRUST,
    S_TOUCHDOWN_SPEED,
    X_POS,
    X_Q,
    X_ROTOR,
    X_VEL,
    X_W,
)
from sim_backend.native import resolve as resolve_kernel
from sim_backend.sensors import SensorBatch
from sim_backend.vehicle_fc import NFS, fc_params

__all__ = ["FAULTS", "FAULT_DEFAULTS", "G_M_S2", "SensorBatch", "Simulation"]

G_M_S2 = 9.80665  # standard gravity
FAULTS = (
    "flow_loss",
    "sonar_loss",
    "imu_loss",
    "sonar_stuck",
    "sonar_spike",
    "flow_quality_collapse",
    "imu_frozen",
    "imu_bias_jump",
    "motor_efficiency",
    "side_force",
    "gusts",
)
# Magnitudes a fault takes when its window names none (see Simulation.set_fault).
FAULT_DEFAULTS: dict[str, dict[str, float]] = {
    "sonar_spike": {"value": 3.0},  # spikes per second
    "imu_bias_jump": {"gyro_rad_s": 0.05, "accel_m_s2": 0.5},  # on every axis (both, if neither given)
    "motor_efficiency": {"value": 0.7, "motor": 1.0},  # thrust fraction of rotor `motor`
    "side_force": {"value": 2.0},  # N, towards east (NED +y)
    "gusts": {"value": 1.0},  # gust sigma, m/s
}
_FLAG_FAULTS = {
    "flow_loss": I_FAULT_FLOW,
    "sonar_loss": I_FAULT_SONAR,
    "imu_loss": I_FAULT_IMU,
    "sonar_stuck": I_FAULT_SONAR_STUCK,
    "flow_quality_collapse": I_FAULT_FLOW_DEGRADE,
    "imu_frozen": I_FAULT_IMU_FROZEN,
}
MAX_BATCH_STEPS = 4096  # plant steps per kernel call (bounds the output buffer)
NOISE_BLOCK = 1 << 17  # normals drawn per refill; fixed, so the stream is independent of call pattern
_T_EPS_S = 1e-9
_STEP_EPS = 1e-6  # fraction of a step: t_s = 0.003 is step 3, not 4 (0.003 * 1000 = 3.0000000000000004)

_FORCE_AXES = {"force_x": 0, "force_y": 1, "force_z": 2}
_isfinite = math.isfinite
_ceil = math.ceil


class Simulation:
    """One simulated flight. See the module docstring; ``config.vehicle`` is nominal, the plant is
    ``config.true_vehicle()`` (+ payload)."""

    def __init__(self, config: SimConfig, rng: np.random.Generator, *, kernel: str | None = None) -> None:
        """``kernel``: ``"c"``, ``"python"`` or ``"auto"`` (default: ``$FLIGHTSTACK_SIM_KERNEL``,
        else auto); see :mod:`sim_backend.native`."""
        if not isinstance(config, SimConfig):
            raise TypeError("config must be a SimConfig")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        self.kernel, self._run_steps = resolve_kernel(kernel)
        self.config = config
        self._rng = rng
        self._dt = config.plant_dt_s
        self._rate_hz = 1.0 / self._dt
        true = config.true_vehicle()
        self._true = true
        sp = config.sensors

        P = np.zeros(NP)
        P[P_DT] = self._dt
        P[P_RATE] = self._rate_hz
        P[P_G] = G_M_S2
        P[P_MASS0] = true.mass_kg
        P[P_IXX] = true.inertia_xx_kg_m2
        P[P_IYY] = true.inertia_yy_kg_m2
        P[P_IZZ] = true.inertia_zz_kg_m2
        P[P_KF] = true.thrust_coeff_n_s2
        P[P_KM] = true.moment_coeff_nm_s2
        P[P_ARM] = true.arm_length_m
        P[P_JROT] = true.rotor_inertia_kg_m2
        P[P_TAU_UP] = true.motor_tau_up_s
        P[P_TAU_DOWN] = true.motor_tau_down_s
        P[P_WMIN] = true.rotor_speed_min_rad_s
        P[P_WMAX] = true.rotor_speed_max_rad_s
        P[P_ROTOR_DRAG] = true.rotor_drag_coeff
        P[P_CD_XY] = true.body_drag_xy_n_s2_m2
        P[P_CD_Z] = true.body_drag_z_n_s2_m2
        P[P_HARD_SPEED] = true.hard_landing_speed_m_s
        if config.payload is None:
            P[P_PAYLOAD_T] = math.inf
            P[P_PAYLOAD_M] = 0.0
        else:
            P[P_PAYLOAD_T] = config.payload.t_s
            P[P_PAYLOAD_M] = config.payload.mass_kg
        P[P_WIND : P_WIND + 3] = config.wind.steady_ned_m_s
        P[P_GUST_SIGMA] = config.wind.gust_sigma_m_s
        P[P_GUST_TAU] = config.wind.gust_tau_s
        bat = config.battery
        P[P_BAT_ENABLED] = 1.0 if bat.enabled else 0.0
        P[P_BAT_CELLS] = bat.cells
        P[P_BAT_CAP_AH] = bat.capacity_mah / 1000.0
        P[P_BAT_R] = bat.internal_resistance_ohm
        P[P_BAT_I_HOVER] = bat.hover_current_a
        P[P_BAT_I_IDLE] = bat.idle_current_a
        w_hover = math.sqrt(true.mass_kg * G_M_S2 / (4.0 * true.thrust_coeff_n_s2))
        P[P_BAT_W3_HOVER] = 4.0 * w_hover**3
        P[P_BAT_EXP] = bat.speed_voltage_exponent
        P[P_BAT_USED0_AH] = (1.0 - bat.initial_charge_frac) * P[P_BAT_CAP_AH]
        P[P_R_IMU] = sp.imu_rate_hz * self._dt
        P[P_R_FLOW] = sp.flow_rate_hz * self._dt
        P[P_R_SONAR] = sp.sonar_rate_hz * self._dt
        P[P_R_BAT] = sp.battery_rate_hz * self._dt
        P[P_R_FC] = config.attitude_fc_rate_hz * self._dt
        P[P_ATT_NOISE] = sp.attitude_noise_rad
        P[P_ATT_WALK] = sp.attitude_walk_rad_s_sqrt_s
        P[P_ATT_TAU] = sp.attitude_walk_tau_s
        P[P_RATE_NOISE] = sp.rate_noise_rad_s
        P[P_RATE_WALK] = sp.rate_bias_walk_rad_s_sqrt_s
        P[P_ACC_NOISE] = sp.accel_noise_m_s2
        P[P_ACC_WALK] = sp.accel_bias_walk_m_s2_sqrt_s
        P[P_HEADING] = 1.0 if sp.heading_source else 0.0
        P[P_FLOW_NOISE] = sp.flow_noise_rad_s
        P[P_FLOW_HGAIN] = sp.flow_noise_height_gain_per_m
        P[P_FLOW_QGAIN] = sp.flow_noise_quality_gain
        P[P_FLOW_GYRO_NOISE] = sp.flow_gyro_noise_rad_s
        P[P_FLOW_MIN_D] = sp.flow_min_distance_m
        P[P_FLOW_QRATE] = sp.flow_quality_rate_scale_rad_s
        P[P_TEXTURE] = config.ground.texture
        P[P_LIGHTING] = config.ground.lighting
        P[P_SONAR_NOISE] = sp.sonar_noise_m
        P[P_SONAR_SPIKE] = sp.sonar_spike_prob
        P[P_SONAR_MIN] = sp.sonar_min_m
        P[P_SONAR_MAX] = sp.sonar_max_m
        P[P_SONAR_BELOW] = sp.sonar_below_min_reading_m
        P[P_BAT_NOISE] = sp.battery_noise_v
        P[P_MOTOR_SPEED_SCALE] = 1.0
        self._P = P
        self._wmin = float(true.rotor_speed_min_rad_s)  # plain floats: command_motors is per tick
        self._wmax = float(true.rotor_speed_max_rad_s)

        nom = config.vehicle
        self._FP = fc_params(
            config.fc_gains,
            inertia_kg_m2=(nom.inertia_xx_kg_m2, nom.inertia_yy_kg_m2, nom.inertia_zz_kg_m2),
            thrust_coeff_n_s2=nom.thrust_coeff_n_s2,
            moment_coeff_nm_s2=nom.moment_coeff_nm_s2,
            arm_length_m=nom.arm_length_m,
            rotor_speed_min_rad_s=nom.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s=nom.rotor_speed_max_rad_s,
            mass_kg=nom.mass_kg,
            rate_hz=config.attitude_fc_rate_hz,
            g_m_s2=G_M_S2,
        )
        self._FS = np.zeros(NFS)
        self._S = np.zeros(NS)
        self._I = np.zeros(NI, dtype=np.int64)
        # memoryviews of the same buffers: the per-tick reads and writes below go through these
        # (a Python int/float per element, no numpy scalar boxing); the arrays stay the kernel's
        self._Iv: Any = memoryview(self._I)  # type: ignore[arg-type]
        self._Sv: Any = memoryview(self._S)  # type: ignore[arg-type]
        S = self._S
        S[S_MASS] = true.mass_kg
        S[S_SONAR_LAST] = -1.0
        S[S_TOUCHDOWN_SPEED] = math.nan
        S[S_HARD_SPEED] = math.nan
        S[S_BAT_USED_AH] = P[P_BAT_USED0_AH]
        _, v0, g0 = battery_update(P, S[S_BAT_USED_AH], 0.0, False, 0.0)
        S[S_BAT_V] = v0
        S[S_BAT_GAIN] = g0
        S[S_FLOW_T_LAST] = 0.0
        self._place(
            config.initial_pos_ned_m,
            (0.0, 0.0, 0.0),
            tuple(euler_to_quat(0.0, 0.0, config.yaw0_rad)),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 0.0),
        )

        # Turn-on biases (always drawn, so the noise stream does not depend on the profile).
        z = rng.standard_normal(12)
        S[S_GYRO_BIAS : S_GYRO_BIAS + 3] = sp.rate_bias_sigma_rad_s * z[0:3]
        S[S_ACC_BIAS : S_ACC_BIAS + 3] = sp.accel_bias_sigma_m_s2 * z[3:6]
        S[S_ATT_BIAS : S_ATT_BIAS + 3] = sp.attitude_bias_sigma_rad * z[6:9]
        S[S_FLOW_GYRO_BIAS : S_FLOW_GYRO_BIAS + 3] = sp.flow_gyro_bias_sigma_rad_s * z[9:12]

        self._D = self._disturbance_table(config)
        self._nrm = rng.standard_normal(NOISE_BLOCK)
        self._out = np.zeros((OUT_ROWS_PER_STEP * MAX_BATCH_STEPS, OUT_WIDTH))
        self._work = np.zeros((7, NX))
        self._lat = (sp.imu_latency_s, sp.flow_latency_s, sp.sonar_latency_s, sp.battery_latency_s)
        self._pending: tuple[deque[tuple[float, object]], ...] = (deque(), deque(), deque(), deque())
        self._sonar_min_m = sp.sonar_min_m
        self._sonar_max_m = sp.sonar_max_m
        self._rejected = 0
        self._faults_on: set[str] = set()

    # ------------------------------------------------------------------ set-up helpers
    @staticmethod
    def _disturbance_table(config: SimConfig) -> np.ndarray:
        rows = []
        for d in config.forces.items:
            axis = _FORCE_AXES.get(d.point)
            if axis is None:
                continue  # roll/pitch references and torques are the runtime's
            rows.append(
                [
                    axis,
                    KIND_STEP if d.kind == "step" else KIND_SIN,
                    d.start_s,
                    d.end_s,
                    d.magnitude,
                    d.amplitude,
                    d.frequency_hz,
                    d.phase_rad,
                ]
            )
        return np.array(rows, dtype=np.float64).reshape(len(rows), ND)

    def _place(
        self,
        pos: Sequence[float],
        vel: Sequence[float],
        q: Sequence[float],
        rate: Sequence[float],
        rotors: Sequence[float],
    ) -> None:
        S = self._S
        n = math.sqrt(sum(c * c for c in q))
        if not n > 0.0:
            raise ValueError("quaternion must be non-zero")
        S[X_POS : X_POS + 3] = pos
        S[X_VEL : X_VEL + 3] = vel
        S[X_Q : X_Q + 4] = [c / n for c in q]
        S[X_W : X_W + 3] = rate
        S[X_ROTOR : X_ROTOR + 4] = rotors
        if S[X_POS + 2] >= 0.0:
            # On (or below) the ground: resting on it, level, at the given heading.
            _, _, yaw = quat_to_euler(S[X_Q], S[X_Q + 1], S[X_Q + 2], S[X_Q + 3])
            S[X_POS + 2] = 0.0
            S[X_VEL : X_VEL + 3] = 0.0
            S[X_W : X_W + 3] = 0.0
            S[X_Q : X_Q + 4] = euler_to_quat(0.0, 0.0, yaw)
            self._I[I_ON_GROUND] = 1
        else:
            self._I[I_ON_GROUND] = 0
        S[S_THRUST] = self._P[P_KF] * float(np.sum(S[X_ROTOR : X_ROTOR + 4] ** 2))

    # ------------------------------------------------------------------ time
    @property
    def t_s(self) -> float:
        """Sim time, s (0 at construction)."""
        return self._Iv[I_STEP] / self._rate_hz

    def advance_to(self, t_s: float) -> None:
        """Step the plant (fixed ``plant_dt_s`` steps) up to the first step at or after ``t_s``.
        Times in the past are a no-op."""
        if not _isfinite(t_s):
            raise ValueError(f"advance_to needs a finite time, got {t_s!r}")
        target = _ceil(t_s * self._rate_hz - _STEP_EPS)
        Iv = self._Iv
        step = Iv[I_STEP]
        if step >= target:
            return
        I = self._I
        while step < target:
            n = min(target - step, MAX_BATCH_STEPS)
            if self._nrm.shape[0] - Iv[I_NRM] < n * NRM_PER_STEP:
                self._nrm = np.concatenate(
                    (self._nrm[Iv[I_NRM] :], self._rng.standard_normal(NOISE_BLOCK))
                )
                Iv[I_NRM] = 0
            rows = self._run_steps(
                n, self._S, I, self._P, self._FP, self._FS, self._D, self._nrm, self._out, self._work
            )
            if rows:
                self._queue(self._out[:rows].tolist())
            step = Iv[I_STEP]
        if Iv[I_DROPPED_NRM]:
            raise RuntimeError("simulator noise buffer ran dry (NRM_PER_STEP too small)")

    def _queue(self, rows: list[list[float]]) -> None:
        imu_q, flow_q, range_q, bat_q = self._pending
        lat_imu, lat_flow, lat_range, lat_bat = self._lat
        lo, hi = self._sonar_min_m, self._sonar_max_m
        for r in rows:
            kind = r[0]
            t = r[1]
            if kind == OUT_IMU:
                imu_q.append(
                    (t + lat_imu, ImuSample(t, r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10]))
                )
            elif kind == OUT_FLOW:
                flow_q.append(
                    (t + lat_flow, FlowSample(t, r[2], r[3], r[4], r[5], r[6], r[7], r[8], int(r[9])))
                )
            elif kind == OUT_BATTERY:
                bat_q.append((t + lat_bat, BatterySample(t, r[2], r[3])))
            else:
                range_q.append((t + lat_range, RangeSample(t, r[2], lo, hi)))

    def take_samples(self) -> SensorBatch:
        """Samples whose latency has elapsed by now and that were not handed out before."""
        imu, flow, rng, bat = self.take_sample_lists()
        return SensorBatch(imu, flow, rng, bat)

    def take_sample_lists(
        self,
    ) -> tuple[list[ImuSample], list[FlowSample], list[RangeSample], list[BatterySample]]:
        """:meth:`take_samples` as a plain tuple ``(imu, flow, range, battery)`` (the lockstep
        backend's per-tick form: no batch object)."""
        now = self._Iv[I_STEP] / self._rate_hz + _T_EPS_S
        q_imu, q_flow, q_range, q_bat = self._pending
        imu: list[object] = []
        while q_imu and q_imu[0][0] <= now:
            imu.append(q_imu.popleft()[1])
        flow: list[object] = []
        while q_flow and q_flow[0][0] <= now:
            flow.append(q_flow.popleft()[1])
        rng: list[object] = []
        while q_range and q_range[0][0] <= now:
            rng.append(q_range.popleft()[1])
        bat: list[object] = []
        while q_bat and q_bat[0][0] <= now:
            bat.append(q_bat.popleft()[1])
        return imu, flow, rng, bat  # type: ignore[return-value]

    # ------------------------------------------------------------------ commands
    def command_motors(self, rotor_speed_rad_s: tuple[float, float, float, float]) -> None:
        """Rotor speed commands (rotors 1 front, 2 right, 3 rear, 4 left), rad/s, clamped to the
        rotor limits; switches to motor mode. Ignored while disarmed; a malformed or non-finite
        command is dropped and counted (:attr:`rejected_commands`)."""
        Iv = self._Iv
        if not Iv[I_ARMED]:
            return
        w = rotor_speed_rad_s
        if not (
            w.__class__ is tuple and len(w) == 4 and w[0].__class__ is float and w[1].__class__ is float
            and w[2].__class__ is float and w[3].__class__ is float
        ):  # the hot path (every attitude tick) is a tuple of four exact floats
            w = self._rotor_floats(rotor_speed_rad_s)  # type: ignore[assignment]
            if w is None:
                return
        w1, w2, w3, w4 = w
        if not (_isfinite(w1) and _isfinite(w2) and _isfinite(w3) and _isfinite(w4)):
            self._rejected += 1
            return
        lo, hi = self._wmin, self._wmax
        # min(hi, max(lo, c)), written out
        Sv = self._Sv
        c = w1 if w1 > lo else lo
        Sv[S_CMD] = c if c < hi else hi
        c = w2 if w2 > lo else lo
        Sv[S_CMD + 1] = c if c < hi else hi
        c = w3 if w3 > lo else lo
        Sv[S_CMD + 2] = c if c < hi else hi
        c = w4 if w4 > lo else lo
        Sv[S_CMD + 3] = c if c < hi else hi
        Iv[I_MODE] = MODE_MOTOR

    def _rotor_floats(self, rotor_speed_rad_s: object) -> list[float] | None:
        """Four rotor speeds as floats, or None (counted as rejected) if they are not that."""
        try:
            w = [float(c) for c in rotor_speed_rad_s]  # type: ignore[attr-defined]
        except (TypeError, ValueError):
            self._rejected += 1
            return None
        if len(w) != 4:
            self._rejected += 1
            return None
        return w

    def command_attitude(
        self,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        thrust_n: float,
        yaw_rate_rad_s: float | None = None,
    ) -> None:
        """Attitude (ZYX Euler, NED/FRD) + collective thrust setpoint for the vehicle firmware
        (:mod:`sim_backend.vehicle_fc`); switches to attitude mode. ``yaw_rate_rad_s`` is a
        feed-forward about the world z axis. Non-finite setpoints are dropped and counted."""
        vals = (roll_rad, pitch_rad, yaw_rad, thrust_n, 0.0 if yaw_rate_rad_s is None else yaw_rate_rad_s)
        try:
            fv = [float(v) for v in vals]
        except (TypeError, ValueError):
            self._rejected += 1
            return
        if not all(math.isfinite(v) for v in fv):
            self._rejected += 1
            return
        S = self._S
        S[S_SP : S_SP + 4] = (fv[0], fv[1], fv[2], max(0.0, fv[3]))
        S[S_SP + 4] = fv[4]
        S[S_SP + 5] = 0.0 if yaw_rate_rad_s is None else 1.0
        if self._I[I_MODE] != MODE_ATTITUDE:
            self._FS[:] = 0.0
            self._I[I_MODE] = MODE_ATTITUDE
            self._I[I_FC_FORCE] = 1

    def set_armed(self, armed: bool) -> None:
        """Arm (rotors to idle, ``rotor_speed_min_rad_s``) or disarm (commands ignored, rotors
        spin down with ``motor_tau_down_s``)."""
        was = bool(self._I[I_ARMED])
        if armed and not was:
            self._S[S_CMD : S_CMD + 4] = self._P[P_WMIN]
            self._S[S_SP : S_SP + 6] = 0.0
            self._FS[:] = 0.0
            self._I[I_FC_FORCE] = 1
        self._I[I_ARMED] = 1 if armed else 0

    def set_fault(
        self,
        name: str,
        active: bool,
        *,
        value: float | None = None,
        motor: int | None = None,
        gyro_rad_s: float | None = None,
        accel_m_s2: float | None = None,
    ) -> None:
        """Switch an injected fault on or off (from the next plant step).

        Sensor faults (what the stack receives; the vehicle firmware keeps its own IMU):
        ``flow_loss``: flow quality 0 (zero flow); ``sonar_loss``: sonar reads 0 (invalid);
        ``imu_loss``: no IMU samples are delivered; ``sonar_stuck``: the sonar repeats its last
        reading; ``sonar_spike``: ``value`` spikes per second (default 3) while in range, each at
        least ``SONAR_SPIKE_MIN_OFFSET_M`` from the true distance; ``flow_quality_collapse``:
        quality 0..50 (matched blocks x 2), flow noise x ``FLOW_DEGRADE_NOISE_GAIN`` on top of the
        quality term; ``imu_frozen``: every IMU sample repeats the last one delivered before the
        fault (fresh timestamps); ``imu_bias_jump``: a bias step of ``gyro_rad_s`` on every gyro
        axis and ``accel_m_s2`` on every accelerometer axis (both default when neither is given;
        an unnamed one is 0), felt by the vehicle firmware too.

        Plant faults: ``motor_efficiency``: rotor ``motor`` (1..4, default 1) gives ``value``
        (default 0.7) of its thrust (its speed scaled by sqrt(value)); ``side_force``: ``value`` N
        (default 2) towards east; ``gusts``: gust sigma ``value`` m/s (default 1) in place of the
        configured one (afterwards the gust decays back to the configured sigma's process).
        """
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}; one of {', '.join(FAULTS)}")
        on = bool(active)
        d = FAULT_DEFAULTS.get(name, {})
        v = float(d["value"]) if value is None and "value" in d else value
        if v is not None and not math.isfinite(v):
            raise ValueError(f"{name}: value must be finite, got {v!r}")
        I, P = self._I, self._P
        idx = _FLAG_FAULTS.get(name)
        if idx is not None:
            I[idx] = 1 if on else 0
        elif name == "sonar_spike":
            assert v is not None
            if not v > 0.0:
                raise ValueError(f"sonar_spike: value (spikes per second) must be > 0, got {v!r}")
            P[P_SPIKE_BURST_PROB] = min(1.0, v / self.config.sensors.sonar_rate_hz) if on else 0.0
            I[I_FAULT_SONAR_SPIKE] = 1 if on else 0
        elif name == "imu_bias_jump":
            if gyro_rad_s is None and accel_m_s2 is None:
                g, a = d["gyro_rad_s"], d["accel_m_s2"]
            else:
                g = 0.0 if gyro_rad_s is None else float(gyro_rad_s)
                a = 0.0 if accel_m_s2 is None else float(accel_m_s2)
            if not (math.isfinite(g) and math.isfinite(a)):
                raise ValueError("imu_bias_jump: gyro_rad_s and accel_m_s2 must be finite")
            P[P_GYRO_JUMP : P_GYRO_JUMP + 3] = g if on else 0.0
            P[P_ACC_JUMP : P_ACC_JUMP + 3] = a if on else 0.0
            I[I_FAULT_IMU_BIAS] = 1 if on else 0
        elif name == "motor_efficiency":
            assert v is not None
            k = int(d["motor"]) if motor is None else motor
            if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 4:
                raise ValueError(f"motor_efficiency: motor must be 1..4, got {k!r}")
            if not 0.0 < v <= 1.0:
                raise ValueError(f"motor_efficiency: value (thrust fraction) must be in (0, 1], got {v!r}")
            P[P_MOTOR_SPEED_SCALE] = math.sqrt(v) if on else 1.0
            I[I_FAULT_MOTOR] = k if on else 0
        elif name == "side_force":
            assert v is not None
            P[P_SIDE_FORCE : P_SIDE_FORCE + 3] = (0.0, v, 0.0) if on else 0.0
            I[I_FAULT_SIDE_FORCE] = 1 if on else 0
        else:  # gusts
            assert v is not None
            if not v >= 0.0:
                raise ValueError(f"gusts: value (gust sigma, m/s) must be >= 0, got {v!r}")
            P[P_GUST_SIGMA] = v if on else self.config.wind.gust_sigma_m_s
        if on:
            self._faults_on.add(name)
        else:
            self._faults_on.discard(name)

    def fault_on(self, name: str) -> bool:
        """Whether fault ``name`` is switched on."""
        return name in self._faults_on

    def set_ground(self, ground: GroundParams) -> None:
        """Change what the flow camera sees from now on (e.g. fly over a blank floor)."""
        if not isinstance(ground, GroundParams):
            raise TypeError("ground must be a GroundParams")
        self._P[P_TEXTURE] = ground.texture
        self._P[P_LIGHTING] = ground.lighting

    def set_disturbance_epoch(self, t_s: float) -> None:
        """Sim time that the force disturbances' ``start_s``/``end_s`` count from (mission start)."""
        if not math.isfinite(t_s):
            raise ValueError("epoch must be finite")
        self._S[S_DIST_EPOCH] = t_s

    def set_state(
        self,
        pos_ned_m: tuple[float, float, float],
        vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        q_ned_frd: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
        rate_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rotor_speed_rad_s: tuple[float, float, float, float] | None = None,
    ) -> None:
        """Place the vehicle (tests, benchmarks, scenario set-up). z >= 0 puts it on the ground."""
        vals = (*pos_ned_m, *vel_ned_m_s, *q_ned_frd, *rate_frd_rad_s)
        if len(vals) != 13 or not all(math.isfinite(v) for v in vals):
            raise ValueError("set_state needs finite pos (3), vel (3), quaternion (4) and rates (3)")
        rotors = (
            tuple(self._S[X_ROTOR : X_ROTOR + 4]) if rotor_speed_rad_s is None else tuple(rotor_speed_rad_s)
        )
        if len(rotors) != 4 or not all(math.isfinite(v) and v >= 0.0 for v in rotors):
            raise ValueError("rotor speeds must be 4 finite non-negative values")
        self._place(pos_ned_m, vel_ned_m_s, q_ned_frd, rate_frd_rad_s, rotors)

    # ------------------------------------------------------------------ truth and status
    def truth(self) -> TruthSample:
        S = self._Sv  # plain floats
        Iv = self._Iv
        roll, pitch, yaw = quat_to_euler(S[X_Q], S[X_Q + 1], S[X_Q + 2], S[X_Q + 3])
        return TruthSample(
            Iv[I_STEP] / self._rate_hz,
            (S[X_POS], S[X_POS + 1], S[X_POS + 2]),
            (S[X_VEL], S[X_VEL + 1], S[X_VEL + 2]),
            roll,
            pitch,
            yaw,
            (S[X_W], S[X_W + 1], S[X_W + 2]),
            Iv[I_ON_GROUND] != 0,
            Iv[I_HARD] != 0,
        )

    @property
    def q_ned_frd(self) -> tuple[float, float, float, float]:
        S = self._S
        return (float(S[X_Q]), float(S[X_Q + 1]), float(S[X_Q + 2]), float(S[X_Q + 3]))

    @property
    def battery_voltage_v(self) -> float:
        """Pack terminal voltage now, V (no sensor noise)."""
        return float(self._S[S_BAT_V])

    @property
    def hard_landing(self) -> bool:
        """Latched: some touchdown was faster than ``hard_landing_speed_m_s``."""
        return self._Iv[I_HARD] != 0

    @property
    def hard_landing_touchdown_speed_m_s(self) -> float:
        """Vertical speed of the first hard touchdown, m/s (nan if none)."""
        return float(self._S[S_HARD_SPEED])

    @property
    def touchdown_speed_m_s(self) -> float:
        """Vertical speed of the latest touchdown, m/s (nan before the first)."""
        return float(self._S[S_TOUCHDOWN_SPEED])

    @property
    def touchdowns(self) -> int:
        return int(self._I[I_TOUCHDOWNS])

    @property
    def on_ground(self) -> bool:
        return self._Iv[I_ON_GROUND] != 0

    @property
    def armed(self) -> bool:
        return self._Iv[I_ARMED] != 0

    @property
    def attitude_mode(self) -> bool:
        """True while the vehicle firmware flies attitude setpoints."""
        return self._Iv[I_MODE] == MODE_ATTITUDE

    @property
    def rotor_speed_rad_s(self) -> tuple[float, float, float, float]:
        """True rotor speeds now, rad/s."""
        w = self._S[X_ROTOR : X_ROTOR + 4]
        return (float(w[0]), float(w[1]), float(w[2]), float(w[3]))

    @property
    def total_thrust_n(self) -> float:
        """True total rotor thrust now, N."""
        return float(self._S[S_THRUST])

    @property
    def mass_kg(self) -> float:
        """True mass now (incl. any payload change), kg."""
        return float(self._S[S_MASS])

    @property
    def specific_force_frd_m_s2(self) -> tuple[float, float, float]:
        """True specific force at the last IMU sample, FRD, m/s^2."""
        f = self._S[S_SPEC_FORCE : S_SPEC_FORCE + 3]
        return (float(f[0]), float(f[1]), float(f[2]))

    @property
    def rejected_commands(self) -> int:
        """Commands dropped as malformed or non-finite."""
        return self._rejected

    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed command that makes the TRUE plant hover now (true mass incl. payload, true
        h_F, current battery speed gain), rad/s."""
        m = self._P[P_MASS0] + (self._P[P_PAYLOAD_M] if self.t_s >= self._P[P_PAYLOAD_T] else 0.0)
        w = math.sqrt(m * G_M_S2 / (4.0 * self._P[P_KF]))
        return w / float(self._S[S_BAT_GAIN])
