"""RotorPy as a benchmark peer (``pip install -e ".[bench]"``); never a runtime dependency.

The same 60 s, 1.6 m-diameter circle at 0.7 m, flown by RotorPy's own simulator (its
Hummingbird parameters, aerodynamics on, 100 Hz, scipy integration per step) and its SE3
geometric controller, timed in the same process as ours so the ratio is taken side by side.
"""

from __future__ import annotations

import math
import time
from typing import Any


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
