"""Take-off through the sonar dead zone with a controller flying on the estimate (1-D, vertical).

The open-loop synthetic flights cannot show what matters for ``paper`` mode's thrust-model
bridge: the controller flies on the model, so a mass mismatch makes the real vehicle and the
model part ways until the sonar sees the vehicle at 0.3 m. Here a small vertical plant (true mass
off the nominal by +-15 %, ground contact) is flown by a PID on the estimate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import make_estimator

G = 9.80665
M_NOM_KG = 0.675
PLANT_DT_S = 0.001
T_TAKEOFF_S = 1.0
T_CLIMB_S = 3.0
H_REF_M = 0.7
T_END_S = 12.0


def _ref(t: float) -> tuple[float, float, float]:
    """Minimum-jerk climb to H_REF_M: z, vz, az (NED)."""
    u = min(max((t - T_TAKEOFF_S) / T_CLIMB_S, 0.0), 1.0)
    s = u * u * u * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2 / T_CLIMB_S if 0 < u < 1 else 0.0
    dds = 60 * u * (1 - 3 * u + 2 * u * u) / T_CLIMB_S**2 if 0 < u < 1 else 0.0
    return -H_REF_M * s, -H_REF_M * ds, -H_REF_M * dds


def _fly(mode: str, mass_ratio: float, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    est = make_estimator(mode)
    m_true = M_NOM_KG * mass_ratio
    z = vz = 0.0
    thrust = 0.0
    integ = 0.0
    kp, kd, ki = 6.0, 4.0, 3.0
    est.set_on_ground(0.0, True)
    healthy_all = True
    reasons: set[str] = set()
    worst_dz_err = 0.0
    n_steps = int(T_END_S / PLANT_DT_S)
    pending: list[tuple[float, str, object]] = []
    for k in range(n_steps + 1):
        t = k * PLANT_DT_S
        # ---- plant (1 kHz), ground contact
        a = G - thrust / m_true
        on_ground = z >= 0.0 and a >= 0.0
        if on_ground:
            z, vz = 0.0, 0.0
        else:
            vz += a * PLANT_DT_S
            z += vz * PLANT_DT_S
            if z > 0.0:
                z, vz = 0.0, 0.0
        # ---- sensors, delivered with latency
        if k % 4 == 0:  # IMU 250 Hz
            fz = -G if on_ground else -thrust / m_true
            att = rng.normal(0.0, math.radians(0.1), 3)
            w = rng.normal(0.0, 0.005, 3)
            acc = rng.normal(0.0, 0.05, 3)
            pending.append((t + 0.002, "imu", ImuSample(t, att[0], att[1], att[2], w[0], w[1], w[2],
                                                         acc[0], acc[1], fz + acc[2])))
        if k % 10 == 0 and k > 0:  # flow 100 Hz, hovering in place: noise only
            q = 255 if -z > 0.05 else 0
            nx, ny = rng.normal(0.0, 0.05 * 0.01, 2)
            pending.append((t + 0.01, "flow", FlowSample(t, 0.01, nx if q else 0.0, ny if q else 0.0,
                                                          0.0, 0.0, 0.0, -z, q)))
        if k % 100 == 50:  # sonar 10 Hz
            pending.append((t + 0.02, "range", RangeSample(t, max(-z + rng.normal(0.0, 0.005), 0.0))))
        # ---- runtime: deliver, estimate, control at 100 Hz
        if k % 10 == 0:
            pending.sort(key=lambda e: e[0])
            while pending and pending[0][0] <= t:
                _, kind, smp = pending.pop(0)
                if kind == "imu":
                    est.on_imu(smp)  # type: ignore[arg-type]
                elif kind == "flow":
                    est.on_flow(smp)  # type: ignore[arg-type]
                else:
                    est.on_range(smp)  # type: ignore[arg-type]
            if abs(t - T_TAKEOFF_S) < PLANT_DT_S / 2:
                est.reset_xy(t)
                est.set_on_ground(t, False)
            e = est.estimate(t)
            if t > 0.05:
                healthy_all &= e.healthy
                if not e.healthy:
                    reasons.add(e.reason)
            if t >= T_TAKEOFF_S:
                zr, vzr, azr = _ref(t)
                err = zr - e.z_m
                integ += err * 0.01
                a_cmd = azr + kp * err + kd * (vzr - e.vz_m_s) + ki * integ
                thrust = min(max(M_NOM_KG * (G - a_cmd), 0.0), 2.5 * M_NOM_KG * G)
                est.on_thrust(t, thrust, M_NOM_KG)
                if -z < 0.45:
                    worst_dz_err = max(worst_dz_err, abs(e.z_m - z))
    final = est.estimate(T_END_S)
    return {"healthy": healthy_all, "reasons": ",".join(sorted(reasons)), "z_true": z, "z_est": final.z_m,
            "worst_dz_err": worst_dz_err}


@pytest.mark.parametrize("mode", ["paper", "fused"])
@pytest.mark.parametrize("mass_ratio", [0.85, 1.0, 1.15])
def test_closed_loop_take_off_through_dead_zone_with_mass_mismatch(mode: str, mass_ratio: float) -> None:
    # given a controller flying on the estimate and a true mass off the nominal one
    r = _fly(mode, mass_ratio, seed=1)
    print(f"\n[{mode}, m_true/m_nom {mass_ratio}] take-off: worst |z_est - z_true| below 0.45 m "
          f"{r['worst_dz_err']:.3f} m, final z true {r['z_true']:.3f} est {r['z_est']:.3f}")
    # then the estimate stays healthy through the dead zone and the vehicle reaches the hover
    assert r["healthy"], r["reasons"]
    assert r["z_true"] == pytest.approx(-H_REF_M, abs=0.03)
    assert r["z_est"] == pytest.approx(float(r["z_true"]), abs=0.02)
    # and the bridge error is bounded by the sonar's minimum (the model is held below it)
    assert r["worst_dz_err"] < (0.03 if mode == "fused" else 0.35)
