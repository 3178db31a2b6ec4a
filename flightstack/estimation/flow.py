"""PX4FLOW measurement model (both pipelines): a flow sample's body velocity and its noise.

Conventions (docs/protocols.md#px4flow-mavlink, core/types.py FlowSample)
-------------------------------------------------------------------------
For body velocity (v_x, v_y) FRD, body rates (w_x, w_y), distance along the optical axis d and
integration time dt, the camera reports ``integrated_x = (w_x - v_y/d) dt``,
``integrated_y = (w_y + v_x/d) dt`` and ``integrated_*gyro = w dt`` (+ its gyro bias). So the
gyro-compensated flow rates give the body velocity

    v_x = +(integrated_y - integrated_ygyro)/dt * d,   v_y = -(integrated_x - integrated_xgyro)/dt * d,

with ``d = h / (cos(roll) cos(pitch))`` for height h over a flat floor (EKF2's
``range = hagl / R(2,2)`` tilt compensation). The sonar measures along the same axis, so the
height is ``h = range * cos(roll) cos(pitch)``. NED world: ``z = -h``, the floor at z = 0.
"""

from __future__ import annotations

import math

from flightstack.estimation.params import EstimatorParams

_sqrt = math.sqrt


def body_velocity(ix: float, iy: float, gx: float, gy: float, inv_dt: float, d: float) -> tuple[float, float]:
    """Body velocity (v_x, v_y) FRD, m/s, from the flow and gyro integrals (rad), ``1/dt`` and
    the distance ``d`` along the optical axis (module docstring)."""
    fxr = (ix - gx) * inv_dt
    fyr = (iy - gy) * inv_dt
    return fyr * d, -fxr * d


def velocity_std(p: EstimatorParams, quality: int, inv_dt: float, d: float) -> float:
    """1-sigma noise of :func:`body_velocity`, m/s (EKF2 ``calcOptFlowMeasVar``,
    docs/protocols.md#px4flow-in-px4-ekf2).

    The flow-rate noise is linear in quality between ``flow_noise_best_rad_s`` (255) and
    ``flow_noise_worst_rad_s`` (``min_flow_quality``), white-noise scaled from
    ``flow_noise_ref_interval_s`` to the sample's interval, times the distance.
    """
    span = float(255 - p.min_flow_quality)
    w = (quality - p.min_flow_quality) / span if span >= 1.0 else 0.0
    if w > 1.0:
        w = 1.0
    elif w < 0.0:
        w = 0.0
    sig_rate = (p.flow_noise_best_rad_s * w + p.flow_noise_worst_rad_s * (1.0 - w)) * _sqrt(
        p.flow_noise_ref_interval_s * inv_dt
    )
    return sig_rate * d
