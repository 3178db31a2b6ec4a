"""Synthetic flight logs written by the real FlightLog from known signals.

The flight: armed from -2 s, take-off 0-3 s, mission 3-80 s (hover at z = -0.7 m on a slow
circle of radius 0.2 m), land 80-85 s, disarmed to 88 s; 100 Hz rows. Errors are known shapes
plus seeded noise: a Case III(a)-like response to a pitch_ref step on x (10-40 s) and a
roll_ref step on y (25-55 s), a yaw reference near +pi with yaw near -pi (tests wrapping),
truth = estimate plus a slow drift, and the torque columns empty for part of the flight.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from flightstack.log.events import disturbance_detail, format_detail
from flightstack.log.writer import FlightLog

RATE_HZ = 100
T_START_S = -2.0
T_END_S = 88.0


def _mode(t: float) -> str:
    if t < 0.0:
        return "armed"
    if t < 3.0:
        return "takeoff"
    if t < 80.0:
        return "mission"
    if t < 85.0:
        return "land"
    return "disarmed"


def _bump(t: float, t0: float, peak: float, tau_s: float) -> float:
    """Response shaped like a disturbance rejection: 0 before t0, extremum `peak` at t0 + tau."""
    if t < t0:
        return 0.0
    u = (t - t0) / tau_s
    return peak * u * math.exp(1.0 - u)


def write_synthetic(
    path: Path,
    *,
    seed: int = 7,
    truth: bool = True,
    extra: bool = True,
    scale: float = 1.0,
    with_yaw_disturbance: bool = False,
) -> Path:
    """Write the synthetic flight (module docstring) to ``path`` with FlightLog; returns path."""
    rng = np.random.default_rng(seed)
    n = int(round((T_END_S - T_START_S) * RATE_HZ)) + 1
    log = FlightLog(path, truth=truth, extra=extra)
    log.write_meta(
        {
            "backend": "sim",
            "seed": seed,
            "mission_sha256": "0" * 64,
            "parameters": {"ude_x": {"lambda": 1.0, "T_s": 0.013, "k": 1.0}},
        }
    )
    cols = log.columns
    noise = rng.normal(0.0, 0.01, size=(n, 12))
    last_mode = None
    for i in range(n):
        t = T_START_S + i / RATE_HZ
        mode = _mode(t)
        if mode != last_mode:
            log.event(t, "mode", format_detail(mode, reason="synthetic"))
            last_mode = mode
        if abs(t - 10.0) < 1e-9:
            log.event(t, "disturbance_on", disturbance_detail("case3a_x", "pitch_ref", kind="step"))
        if abs(t - 40.0) < 1e-9:
            log.event(t, "disturbance_off", disturbance_detail("case3a_x", "pitch_ref", kind="step"))
        if abs(t - 25.0) < 1e-9:
            log.event(t, "disturbance_on", "case3a_y axis=y point=roll_ref")
        if abs(t - 55.0) < 1e-9:
            log.event(t, "disturbance_off", "case3a_y axis=y point=roll_ref")
        if with_yaw_disturbance and abs(t - 60.0) < 1e-9:
            log.event(t, "disturbance_on", disturbance_detail("yaw_kick", "tau_yaw"))
        if with_yaw_disturbance and abs(t - 65.0) < 1e-9:
            log.event(t, "disturbance_off", disturbance_detail("yaw_kick", "tau_yaw"))
        airborne = mode in ("takeoff", "mission", "land")
        w = 2.0 * math.pi / 20.0
        x_ref = 0.2 * math.cos(w * t) if mode == "mission" else 0.2
        y_ref = 0.2 * math.sin(w * t) if mode == "mission" else 0.0
        z_ref = (
            -0.7
            if mode == "mission"
            else (-0.7 * min(max(t / 3.0, 0.0), 1.0) if t < 3 else -0.7 * max(0.0, (85.0 - t) / 5.0))
        )
        ex = scale * (_bump(t, 10.0, -0.566, 1.2) + _bump(t, 40.0, 0.634, 1.2)) + noise[i, 0]
        ey = scale * (_bump(t, 25.0, 0.670, 1.5) + _bump(t, 55.0, -0.634, 1.5)) + noise[i, 1]
        ez = 0.5 * noise[i, 2]
        yaw_ref = 3.1
        yaw = -3.1 + 0.01 * noise[i, 3]  # true error: 2 pi - 6.2 = 0.0832 rad
        if with_yaw_disturbance:
            yaw += 0.2 * math.exp(-max(t - 60.0, 0.0)) if t >= 60.0 else 0.0
        roll_ref = 0.02 * math.sin(0.3 * t)
        pitch_ref = -0.02 * math.cos(0.3 * t)
        values = {
            "t_s": t,
            "mode": mode,
            "x_ref_m": x_ref,
            "y_ref_m": y_ref,
            "z_ref_m": z_ref,
            "yaw_ref_rad": yaw_ref,
            "x_m": x_ref + ex,
            "y_m": y_ref + ey,
            "z_m": z_ref + ez,
            "vx_m_s": -0.2 * w * math.sin(w * t) + noise[i, 4],
            "vy_m_s": 0.2 * w * math.cos(w * t) + noise[i, 5],
            "vz_m_s": noise[i, 6],
            "roll_rad": roll_ref + 0.1 * noise[i, 7],
            "pitch_rad": pitch_ref + 0.1 * noise[i, 8],
            "yaw_rad": yaw,
            "roll_ref_rad": roll_ref,
            "pitch_ref_rad": pitch_ref,
            "thrust_n": 6.62 + noise[i, 9] if airborne else 0.0,
            # an ATTITUDE-level stretch: torques not used, empty fields
            "tau_roll_nm": None if 30.0 <= t < 35.0 else 0.01 * noise[i, 10],
            "tau_pitch_nm": None if 30.0 <= t < 35.0 else 0.01 * noise[i, 11],
            "tau_yaw_nm": None if 30.0 <= t < 35.0 else 0.0,
            "ude_x_m_s2": 1.37 if 10.0 <= t < 40.0 else 0.0,
            "ude_y_m_s2": -1.37 if 25.0 <= t < 55.0 else 0.0,
            "ude_z_m_s2": 0.1,
            "ude_roll_rad_s2": 0.0,
            "ude_pitch_rad_s2": 0.0,
            "ude_yaw_rad_s2": 0.0,
            "flow_quality": 200,
            "range_m": -z_ref + 0.05,
        }
        if truth:
            drift = 0.001 * max(t, 0.0)
            values.update(
                {
                    "x_true_m": values["x_m"] + drift,
                    "y_true_m": values["y_m"] - drift,
                    "z_true_m": values["z_m"] + 0.003,
                    "vx_true_m_s": values["vx_m_s"],
                    "vy_true_m_s": values["vy_m_s"],
                    "vz_true_m_s": values["vz_m_s"],
                    "roll_true_rad": values["roll_rad"] + 0.001,
                    "pitch_true_rad": values["pitch_rad"] - 0.001,
                    "yaw_true_rad": values["yaw_rad"],
                }
            )
        if extra:
            values.update(
                {
                    "vx_ref_m_s": -0.2 * w * math.sin(w * t),
                    "vy_ref_m_s": 0.2 * w * math.cos(w * t),
                    "vz_ref_m_s": 0.0,
                    "phase": "hover" if mode == "mission" else "",
                    "est_healthy": True,
                    "dist_pitch_ref_rad": math.radians(8.0) if 10.0 <= t < 40.0 else 0.0,
                    "dist_roll_ref_rad": math.radians(8.0) if 25.0 <= t < 55.0 else 0.0,
                    "battery_v": 12.3,
                }
            )
        log.write_row([values.get(c) for c in cols])
    log.close()
    return path


@pytest.fixture(scope="session")
def synthetic_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One shared synthetic flight; tests must not modify it (use make_log for that)."""
    return write_synthetic(tmp_path_factory.mktemp("shared") / "runs" / "flight.csv")


@pytest.fixture
def make_log(tmp_path: Path) -> Callable[..., Path]:
    def make(name: str = "flight.csv", **kw: object) -> Path:
        return write_synthetic(tmp_path / name, **kw)  # type: ignore[arg-type]

    return make
