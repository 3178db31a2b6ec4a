"""RotorPy as a benchmark peer (``pip install -e ".[bench]"``); never a runtime dependency.

Two things live here:

``rotorpy_circle``
    The same 60 s, 1.6 m-diameter circle at 0.7 m flown by RotorPy's own simulator and its SE3
    geometric controller, timed in the same process as ours (``flightstack bench``'s ratio).

The cross-plant harness (``peer_table``, ``make bench-peer``)
    flightstack's cascade flown inside RotorPy 3.0's ``Multirotor`` (its Hummingbird: 0.5 kg,
    x layout, rotor drag and parasitic drag on, first-order motors of 5 ms) through RotorPy's
    collective-thrust-and-body-moments abstraction (``cmd_ctbm``: RotorPy's own allocation turns
    thrust and moments into rotor speeds), beside RotorPy's SE3 controller on the same
    trajectories, winds and vehicle changes, through the same abstraction and the same loop:
    plant step 2 ms (500 Hz, RotorPy's ``solve_ivp`` per step, wind sampled per step),
    attitude loop 500 Hz, position loop 100 Hz (SE3 runs whole at 500 Hz), perfect state.
    The figure is the 3-D truth RMSE over 10 s to the end. Conversions: RotorPy's world is
    x-north, y-west, z-up and its body FLU; ours NED/FRD: ``p_ned = P p``, ``R_ned = P R P``,
    ``omega_frd = P omega``, ``M_flu = P M_frd`` with ``P = diag(1, -1, -1)``.

    flightstack's parameter sets are designed for our Hummingbird (0.675 kg, I_xx 0.007);
    on the peer's airframe they fly *scaled to its nominal model* (``scaled_for_vehicle``: the
    attitude ``b`` by the inertia ratio, ``b_z`` by the mass ratio; x and y are in rad per m/s^2
    and do not change), as a user would re-enter the vehicle's mass and inertia. The heavier
    vehicle is the plant only: both controllers keep the nominal 0.5 kg.

    ``--sensors`` (``sensors=True``): instead of perfect state, the attitude loop flies on
    RotorPy's IMU model (gyro noise and bias random walk, its defaults) for rates and the
    position loop on RotorPy's motion-capture model (``MotionCapture``, its default noise) for
    position, velocity and attitude, both controllers alike. RotorPy has no optical-flow or sonar
    model, so flightstack's PX4FLOW estimator cannot be fed from RotorPy's sensors; that part of
    the comparison stays in our own simulator (docs/control.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flightstack.core.rotation import quat_to_euler

try:  # numpy is a core dependency; RotorPy is optional
    import numpy as np
except ImportError:  # pragma: no cover
    np = None  # type: ignore[assignment]


def rotorpy_circle(
    seconds: float = 60.0, period_s: float = 15.0, diameter_m: float = 1.6
) -> dict[str, Any] | None:
    """Fly RotorPy on the circle; return {rtf, rmse_m, wall_s} or None if RotorPy is absent."""
    try:
        import numpy as np
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
        from rotorpy.world import World
    except ImportError:
        return None
    r = diameter_m / 2.0
    # RotorPy's frame is ENU-like with z up: our 0.7 m altitude is z = +0.7 there.
    traj = ThreeDCircularTraj(
        center=np.array([0.0, 0.0, 0.7]),
        radius=np.array([r, r, 0.0]),
        freq=np.array([1.0 / period_s, 1.0 / period_s, 0.0]),
    )
    x0 = traj.update(0.0)["x"]
    hover = math.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
    init = {
        "x": np.array(x0, dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(4, hover),
    }
    vehicle = Multirotor(quad_params, initial_state=init)
    controller = SE3Control(quad_params)
    world = World.empty([-5, 5, -5, 5, -1, 5])
    env = Environment(vehicle=vehicle, controller=controller, trajectory=traj, world=world, sim_rate=100)
    t0 = time.perf_counter()
    res = env.run(t_final=seconds, plot=False, animate_bool=False, verbose=False)
    wall = time.perf_counter() - t0
    pos = np.asarray(res["state"]["x"])
    ref = np.asarray(res["flat"]["x"])
    sim_s = float(np.asarray(res["time"])[-1])
    err = pos - ref
    rmse = {ax: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, ax in enumerate("xyz")}
    return {"rtf": sim_s / wall, "wall_s": wall, "sim_s": sim_s, "rmse_m": rmse}


# ============================================================================ cross-plant harness

PLANT_DT_S = 0.002  # plant step and attitude loop [s]
POSITION_EVERY = 5  # position loop every 5th plant step: 100 Hz
ALTITUDE_M = 0.7
WINDOW_START_S = 10.0


@dataclass(frozen=True)
class Trajectory:
    """Analytic flat outputs in RotorPy's frame (z up): ``at(t)`` returns the dict SE3 reads
    (``x``, ``x_dot``, ``x_ddot``, ``x_dddot``, ``x_ddddot``, ``yaw``, ``yaw_dot``, ``yaw_ddot``)."""

    name: str
    kind: str  # "circle" or "eight"
    size_m: float  # circle radius; eight half-length (its half-width is size/2)
    period_s: float

    def at(self, t: float) -> dict[str, Any]:
        w = 2.0 * math.pi / self.period_s
        a = self.size_m
        if self.kind == "circle":
            fx = (a, w, 0.5 * math.pi, 0.0)  # x = a cos(w t) = a sin(w t + pi/2)
            fy = (a, w, 0.0, 0.0)
        else:  # figure eight: x = a sin(w t), y = (a/2) sin(2 w t)
            fx = (a, w, 0.0, 0.0)
            fy = (0.5 * a, 2.0 * w, 0.0, 0.0)
        out = [np.zeros(3) for _ in range(5)]
        for i, (amp, om, ph, _) in enumerate((fx, fy)):
            th = om * t + ph
            s, c = math.sin(th), math.cos(th)
            vals = (amp * s, amp * om * c, -amp * om**2 * s, -amp * om**3 * c, amp * om**4 * s)
            for d in range(5):
                out[d][i] = vals[d]
        out[0][2] = ALTITUDE_M
        return {
            "x": out[0],
            "x_dot": out[1],
            "x_ddot": out[2],
            "x_dddot": out[3],
            "x_ddddot": out[4],
            "yaw": 0.0,
            "yaw_dot": 0.0,
            "yaw_ddot": 0.0,
        }

    @property
    def peak_speed_m_s(self) -> float:
        w = 2.0 * math.pi / self.period_s
        if self.kind == "circle":
            return self.size_m * w
        return self.size_m * w * math.sqrt(2.0)  # both terms peak together at t = 0


@dataclass(frozen=True)
class PeerCase:
    """One harness row: a trajectory, a wind (world frame, RotorPy's z up) and a mass scale."""

    name: str
    trajectory: Trajectory
    wind: str = "none"  # "none", "constant", "sinusoid"
    wind_m_s: float = 0.0  # speed (constant) or amplitude (sinusoid), along x and y
    wind_hz: float = 0.0
    mass_scale: float = 1.0
    seconds: float = 40.0  # two laps of the 15 s circle in the 10-40 s window

    def wind_at(self, t: float) -> Any:
        if self.wind == "constant":
            return np.array([self.wind_m_s, 0.0, 0.0])
        if self.wind == "sinusoid":
            s = self.wind_m_s * math.sin(2.0 * math.pi * self.wind_hz * t)
            c = self.wind_m_s * math.cos(2.0 * math.pi * self.wind_hz * 0.7 * t)
            return np.array([s, c, 0.0])
        return np.zeros(3)


CIRCLE_15 = Trajectory("circle 1.6 m, 15 s per lap", "circle", 0.8, 15.0)
CIRCLE_6 = Trajectory("circle 1.6 m, 6 s per lap", "circle", 0.8, 6.0)
EIGHT_10 = Trajectory("figure eight 2.4 x 1.2 m, 10 s per eight", "eight", 1.2, 10.0)

PEER_CASES: tuple[PeerCase, ...] = (
    PeerCase("circle, 15 s per lap", CIRCLE_15),
    PeerCase("circle, 15 s per lap, constant 2 m/s wind", CIRCLE_15, wind="constant", wind_m_s=2.0),
    PeerCase(
        "circle, 15 s per lap, sinusoidal wind 2 m/s at 0.25 Hz",
        CIRCLE_15,
        wind="sinusoid",
        wind_m_s=2.0,
        wind_hz=0.25,
    ),
    PeerCase("circle, 15 s per lap, vehicle 30 % heavier", CIRCLE_15, mass_scale=1.3),
    PeerCase("circle, 6 s per lap (0.84 m/s)", CIRCLE_6),
    PeerCase("figure eight, 10 s (1.07 m/s)", EIGHT_10),
    PeerCase("figure eight, 10 s, constant 2 m/s wind", EIGHT_10, wind="constant", wind_m_s=2.0),
)


def peer_nominal() -> Any:
    """RotorPy's Hummingbird as a flightstack ``NominalVehicle`` (what our controllers assume)."""
    from rotorpy.vehicles.hummingbird_params import quad_params as qp

    from flightstack.control.params import NominalVehicle

    return NominalVehicle(
        mass_kg=qp["mass"],
        inertia_xx_kg_m2=qp["Ixx"],
        inertia_yy_kg_m2=qp["Iyy"],
        inertia_zz_kg_m2=qp["Izz"],
        arm_length_m=0.17,
        thrust_coeff_n_s2=qp["k_eta"],
        moment_coeff_nm_s2=qp["k_m"],
        rotor_speed_min_rad_s=float(qp["rotor_speed_min"]),
        rotor_speed_max_rad_s=float(qp["rotor_speed_max"]),
        motor_tau_up_s=float(qp["tau_m"]),
        motor_tau_down_s=float(qp["tau_m"]),
        g=9.81,
        name="rotorpy_peer",
    )


_NO_ACCEL = {"vdot": np.zeros(3), "wdot": np.zeros(3)} if np is not None else {}


def _to_ned(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), -float(v[1]), -float(v[2]))


def _euler_ned(q: Any) -> tuple[float, float, float]:
    """Euler ZYX (roll, pitch, yaw) of ``R_ned_frd = P R P`` from RotorPy's ``[i, j, k, w]``.

    ``P = diag(1, -1, -1)`` maps FLU/ENU-style axes to FRD/NED; ``P R P`` is the rotation of the
    quaternion ``(w, x, -y, -z)``."""
    x, y, z, w = (float(c) for c in q)
    return quat_to_euler(w, x, -y, -z)


def _reference(flat: dict[str, Any]) -> Any:
    from flightstack.core.types import Reference

    x, v, a = flat["x"], flat["x_dot"], flat["x_ddot"]
    return Reference(
        x_m=float(x[0]),
        y_m=-float(x[1]),
        z_m=-float(x[2]),
        vx_m_s=float(v[0]),
        vy_m_s=-float(v[1]),
        vz_m_s=-float(v[2]),
        ax_m_s2=float(a[0]),
        ay_m_s2=-float(a[1]),
        az_m_s2=-float(a[2]),
        yaw_rad=-float(flat["yaw"]),
        yaw_rate_rad_s=-float(flat["yaw_dot"]),
    )


class _UdeCtbm:
    """flightstack's cascade as a RotorPy ``cmd_ctbm`` controller (position 100 Hz, attitude 500 Hz)."""

    def __init__(self, params: Any, nominal: Any) -> None:
        from flightstack.control.cascade import Cascade

        self.cascade = Cascade(params, nominal, PLANT_DT_S * POSITION_EVERY, PLANT_DT_S)
        self.n = 0
        self.engaged = False
        self.sat_ticks = 0

    def update(self, t: float, pos: Any, att: Any, flat: dict[str, Any]) -> tuple[float, Any]:
        from flightstack.control.cascade import attitude_rate_ff_step
        from flightstack.core.types import StateEstimate

        c = self.cascade
        x, v, q, w = pos["x"], pos["v"], att["q"], att["w"]
        roll, pitch, yaw = _euler_ned(q)
        if self.n % POSITION_EVERY == 0:
            p, vel = _to_ned(x), _to_ned(v)
            est = StateEstimate(
                timestamp_s=t,
                x_m=p[0],
                y_m=p[1],
                z_m=p[2],
                vx_m_s=vel[0],
                vy_m_s=vel[1],
                vz_m_s=vel[2],
                roll_rad=roll,
                pitch_rad=pitch,
                yaw_rad=yaw,
                rate_x_rad_s=0.0,
                rate_y_rad_s=0.0,
                rate_z_rad_s=0.0,
            )
            if not self.engaged:
                c.engage(est, c.position.hover_thrust_n, roll, pitch)
                self.engaged = True
            out = c.position_step(_reference(flat), est)
            if out.saturated:
                self.sat_ticks += 1
        self.n += 1
        rr, pr, yr, thrust = c.references
        wx, wy, wz = _to_ned(w)  # FLU -> FRD is the same sign pattern
        a = attitude_rate_ff_step(c.attitude, (rr, pr, yr), c.rate_feedforward, roll, pitch, yaw, wx, wy, wz)
        return thrust, np.array([a.tau_roll_nm, -a.tau_pitch_nm, -a.tau_yaw_nm])


def fly_peer_case(
    case: PeerCase,
    controller: str | Any,
    *,
    sensors: bool = False,
    seed: int = 0,
    seconds: float | None = None,
    exact: bool = False,
) -> dict[str, Any]:
    """Fly one case on RotorPy's Multirotor; ``controller`` is ``"se3"`` or a ``ControlParams``
    (already scaled to the peer: see ``scaled_for_vehicle``). ``exact``: RotorPy's own
    ``Multirotor.step`` (``solve_ivp`` per step, slower) instead of ``_rk4_step``. Returns
    ``rmse_3d_m`` (truth, 10 s to the end), per-axis RMSE, the peak error and the share of
    position ticks in saturation."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    rng_state = np.random.get_state()
    np.random.seed(seed)
    try:
        t_end = case.seconds if seconds is None else seconds
        plant_params = dict(quad_params)
        plant_params["mass"] = quad_params["mass"] * case.mass_scale
        flat0 = case.trajectory.at(0.0)
        hover = math.sqrt(plant_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
        state = {
            "x": np.array(flat0["x"], dtype=float),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3),
            "wind": case.wind_at(0.0),
            "rotor_speeds": np.full(4, hover),
        }
        vehicle = Multirotor(plant_params, initial_state=state, control_abstraction="cmd_ctbm")
        se3 = SE3Control(quad_params) if controller == "se3" else None
        ude = None if se3 is not None else _UdeCtbm(controller, peer_nominal())
        imu = mocap = None
        if sensors:
            from rotorpy.sensors.external_mocap import MotionCapture
            from rotorpy.sensors.imu import Imu

            imu = Imu(sampling_rate=int(round(1.0 / PLANT_DT_S)))
            mocap = MotionCapture(sampling_rate=100)
        n = int(round(t_end / PLANT_DT_S))
        errs = []
        pos_meas: dict[str, Any] = {}
        for i in range(n):
            t = i * PLANT_DT_S
            flat = case.trajectory.at(t)
            if t >= WINDOW_START_S:
                errs.append(np.asarray(state["x"]) - flat["x"])
            if sensors:
                assert imu is not None and mocap is not None
                if i % POSITION_EVERY == 0 or not pos_meas:
                    m = mocap.measurement(state, with_noise=True, with_artifacts=False)
                    pos_meas = {"x": m["x"], "v": m["v"], "q": m["q"]}
                meas = imu.measurement(state, _NO_ACCEL, with_noise=True)  # only the gyro is used
                att = {"q": pos_meas["q"], "w": meas["gyro"]}
                pos = pos_meas
            else:
                pos = state
                att = state
            if se3 is not None:
                st = {"x": pos["x"], "v": pos["v"], "q": att["q"], "w": att["w"]}
                cmd = se3.update(t, st, flat)
                control = {
                    "cmd_thrust": float(cmd["cmd_thrust"]),
                    "cmd_moment": np.asarray(cmd["cmd_moment"]),
                }
            else:
                assert ude is not None
                thrust, moment = ude.update(t, pos, att, flat)
                control = {"cmd_thrust": thrust, "cmd_moment": moment}
            state["wind"] = case.wind_at(t)
            state = vehicle.step(state, control, PLANT_DT_S) if exact else _rk4_step(vehicle, state, control)
            if not np.all(np.isfinite(state["x"])) or float(np.max(np.abs(state["x"]))) > 100.0:
                return _row(case, controller, errs, diverged=True, sat=None)
        sat = None if ude is None else ude.sat_ticks / max(1, ude.n // POSITION_EVERY)
        return _row(case, controller, errs, diverged=False, sat=sat)
    finally:
        np.random.set_state(rng_state)


def _rk4_step(vehicle: Any, state: dict[str, Any], control: dict[str, Any]) -> dict[str, Any]:
    """RotorPy's own dynamics (``Multirotor._s_dot_fn``, its motor lag, drag and allocation) over
    one plant step with classical RK4 and RotorPy's post-step rules (unit quaternion, rotor-speed
    clip). ``Multirotor.step`` does the same through an adaptive ``solve_ivp`` per 2 ms step,
    which costs about 6 ms a step here; on the 15 s circle the two agree to 0.1 mm RMSE
    (``tests/integration/control/test_peer_harness.py``)."""
    from rotorpy.vehicles.multirotor import Multirotor

    cmd = np.clip(
        vehicle.get_cmd_motor_speeds(state, control), vehicle.rotor_speed_min, vehicle.rotor_speed_max
    )
    h = PLANT_DT_S
    s0 = Multirotor._pack_state(state)
    f = vehicle._s_dot_fn
    k1 = f(0.0, s0, cmd)
    k2 = f(0.5 * h, s0 + 0.5 * h * k1, cmd)
    k3 = f(0.5 * h, s0 + 0.5 * h * k2, cmd)
    k4 = f(h, s0 + h * k3, cmd)
    out: dict[str, Any] = Multirotor._unpack_state(s0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    out["q"] = out["q"] / np.linalg.norm(out["q"])
    out["rotor_speeds"] = np.clip(out["rotor_speeds"], vehicle.rotor_speed_min, vehicle.rotor_speed_max)
    return out


def _row(
    case: PeerCase, controller: Any, errs: list[Any], *, diverged: bool, sat: float | None
) -> dict[str, Any]:
    if diverged or not errs:
        return {"case": case.name, "rmse_3d_m": math.inf, "diverged": True, "saturated_frac": sat}
    e = np.asarray(errs)
    return {
        "case": case.name,
        "rmse_3d_m": float(np.sqrt(np.mean(np.sum(e * e, axis=1)))),
        "rmse_m": {ax: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, ax in enumerate("xyz")},
        "max_error_m": float(np.max(np.linalg.norm(e, axis=1))),
        "diverged": False,
        "saturated_frac": sat,
    }


def scaled_for_vehicle(params: Any, designed_for: Any, target: Any) -> Any:
    """``params`` re-expressed for another airframe's nominal model: the attitude channels' ``b``
    (N m per rad/s^2, i.e. an inertia) by the inertia ratio per axis, ``b_z`` (kg) by the mass
    ratio, the PID gains of those channels likewise. x and y (rad of tilt per m/s^2) stay."""
    from flightstack.control.params import AxisParams

    def scale(ax: AxisParams, f: float) -> AxisParams:
        pid = ax.pid
        return AxisParams(
            ude=dataclasses.replace(ax.ude, b=ax.ude.b * f),
            pid=dataclasses.replace(pid, kp=pid.kp * f, ki=pid.ki * f, kd=pid.kd * f),
        )

    return dataclasses.replace(
        params,
        roll=scale(params.roll, target.inertia_xx_kg_m2 / designed_for.inertia_xx_kg_m2),
        pitch=scale(params.pitch, target.inertia_yy_kg_m2 / designed_for.inertia_yy_kg_m2),
        yaw=scale(params.yaw, target.inertia_zz_kg_m2 / designed_for.inertia_zz_kg_m2),
        z=scale(params.z, target.mass_kg / designed_for.mass_kg),
    )


# ------------------------------------------------------------------------------ the table

#: (column label, parameter-set name, overrides) for flightstack's columns
PEER_COLUMNS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("UDE paper set, paper ff", "paper", {}),
    ("UDE paper set, physical ff", "paper", {"feedforward": "physical"}),
    ("UDE tuned_hummingbird (full ff)", "tuned_hummingbird", {}),
    ("tracking PID (tuned gains)", "tuned_hummingbird", {"position_law": "pid"}),
)


def peer_controllers() -> list[tuple[str, Any]]:
    """``[("RotorPy SE3", "se3"), (label, ControlParams scaled to the peer), ...]``."""
    from flightstack.control.params import NOMINAL_HUMMINGBIRD, PARAM_SETS, get_params

    nominal = peer_nominal()
    out: list[tuple[str, Any]] = [("RotorPy SE3", "se3")]
    for label, name, ov in PEER_COLUMNS:
        if name not in PARAM_SETS:
            continue
        out.append((label, scaled_for_vehicle(get_params(name, ov), NOMINAL_HUMMINGBIRD, nominal)))
    return out


def peer_table(
    cases: tuple[PeerCase, ...] = PEER_CASES,
    *,
    sensors: bool = False,
    seconds: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every case x controller; ``{"columns": [...], "rows": [{"case", "rmse_mm": {col: mm}}]}``."""
    ctrls = peer_controllers()
    rows = []
    t0 = time.perf_counter()
    for case in cases:
        row: dict[str, Any] = {"case": case.name, "rmse_mm": {}, "saturated_frac": {}}
        for label, ctrl in ctrls:
            r = fly_peer_case(case, ctrl, sensors=sensors, seconds=seconds)
            row["rmse_mm"][label] = 1000.0 * r["rmse_3d_m"]
            row["saturated_frac"][label] = r["saturated_frac"]
            if progress is not None:
                progress(f"{case.name} | {label}: {1000.0 * r['rmse_3d_m']:.1f} mm")
        rows.append(row)
    return {
        "columns": [c[0] for c in ctrls],
        "rows": rows,
        "sensors": "RotorPy IMU + motion capture" if sensors else "perfect state",
        "wall_s": time.perf_counter() - t0,
        "seconds": seconds if seconds is not None else cases[0].seconds,
    }


def render_markdown(tables: list[dict[str, Any]], command: str) -> str:
    """The tables as the ``docs/benchmarks.md`` section (between its markers)."""
    lines = [
        PEER_BEGIN,
        "## Cross-plant: flightstack's cascade inside RotorPy beside RotorPy's SE3",
        "",
        f"Generated by `{command}` (flightstack/bench_peer.py explains the set-up: RotorPy 3.0's",
        "Hummingbird, rotor and frame drag on, its own allocation through collective thrust and body",
        "moments, plant and attitude loop 500 Hz, our position loop 100 Hz). 3-D truth RMSE from",
        f"{WINDOW_START_S:g} s to the end of each {tables[0]['seconds']:g} s flight, mm; the parameter",
        "sets fly scaled to RotorPy's nominal mass and inertia. Lower is better; `inf`: diverged.",
        "",
    ]
    for tab in tables:
        cols = tab["columns"]
        lines.append(f"State: **{tab['sensors']}** ({tab['wall_s']:.0f} s to compute).")
        lines.append("")
        lines.append("| case | " + " | ".join(cols) + " |")
        lines.append("|---|" + "---:|" * len(cols))
        for r in tab["rows"]:
            cells = []
            for c in cols:
                v = r["rmse_mm"].get(c, math.nan)
                cells.append("inf" if not math.isfinite(v) else f"{v:.1f}")
            lines.append(f"| {r['case']} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(PEER_END)
    return "\n".join(lines) + "\n"


PEER_BEGIN = "<!-- bench-peer: begin (generated by flightstack/bench_peer.py) -->"
PEER_END = "<!-- bench-peer: end -->"


def write_section(path: str, section: str) -> None:
    """Replace the bench-peer section of ``path`` (between its markers), or append it."""
    from pathlib import Path

    p = Path(path)
    text = p.read_text(encoding="utf-8") if p.exists() else ""
    if PEER_BEGIN in text and PEER_END in text:
        a = text.index(PEER_BEGIN)
        b = text.index(PEER_END) + len(PEER_END)
        rest = text[b:]
        if rest.startswith("\n"):
            rest = rest[1:]
        text = text[:a] + section + rest
    else:
        text = text.rstrip("\n") + "\n\n" + section
    p.write_text(text, encoding="utf-8")


def with_kept_section(path: str, new_text: str) -> str:
    """``new_text`` with the bench-peer section of the file at ``path`` (if it has one) appended,
    so ``flightstack bench --markdown`` does not drop the cross-plant table."""
    from pathlib import Path

    p = Path(path)
    old = p.read_text(encoding="utf-8") if p.exists() else ""
    if PEER_BEGIN not in old or PEER_END not in old or PEER_BEGIN in new_text:
        return new_text
    sec = old[old.index(PEER_BEGIN) : old.index(PEER_END) + len(PEER_END)]
    return new_text.rstrip("\n") + "\n\n" + sec + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m flightstack.bench_peer [--markdown PATH] [--sensors] [--seconds S] [--quick]``."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m flightstack.bench_peer", description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", help="write the table into this file's bench-peer section")
    ap.add_argument(
        "--sensors", action="store_true", help="also fly on RotorPy's IMU + motion-capture models"
    )
    ap.add_argument("--seconds", type=float, default=None, help="flight length (default 40 s)")
    ap.add_argument("--quick", action="store_true", help="first two cases, 20 s (a smoke run)")
    args = ap.parse_args(argv)
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        print('bench-peer: RotorPy is not installed (pip install -e ".[bench]")', file=sys.stderr)
        return 2
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > WINDOW_START_S + 1.0):
        print(
            f"bench-peer: --seconds must be above {WINDOW_START_S + 1.0:g}, got {args.seconds}",
            file=sys.stderr,
        )
        return 2
    cases = PEER_CASES[:2] if args.quick else PEER_CASES
    seconds = 20.0 if args.quick else args.seconds

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    tables = [peer_table(cases, seconds=seconds, progress=say)]
    if args.sensors:
        tables.append(peer_table(cases, sensors=True, seconds=seconds, progress=say))
    cmd = "make bench-peer" if not args.quick else "python -m flightstack.bench_peer --quick"
    section = render_markdown(tables, cmd)
    print(section)
    if args.markdown:
        write_section(args.markdown, section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
