"""Sensor health of the PX4FLOW estimate (both pipelines): which input has gone missing."""

from __future__ import annotations

from flightstack.estimation.interface import (
    REASON_DEAD_ZONE_TIMEOUT,
    REASON_FLOW_LOST,
    REASON_FLOW_LOW_QUALITY,
    REASON_IMU_STALE,
    REASON_NO_HEIGHT,
    REASON_NO_IMU,
    REASON_RANGE_LOST,
)
from flightstack.estimation.params import EstimatorParams


def sensor_health(
    p: EstimatorParams, t: float, *, t_imu: float | None, on_ground: bool, in_dead_zone: bool,
    t_dz_start: float, t_range_ok: float | None, height_known: bool, t_flow_ok: float | None,
    flow_rejected_for_quality: bool,
) -> tuple[bool, str]:
    """``(healthy, reason)`` at ``t`` from the times each input was last good (or not needed).

    On the ground only the IMU is needed. In the air the height needs the sonar, except through
    its dead zone (``in_dead_zone``: bridging below the sonar's minimum, for at most
    ``dead_zone_max_s`` from ``t_dz_start``), and the horizontal estimate needs flow; a flow
    loss whose latest rejected sample was of low quality says so.
    """
    if t_imu is None:
        return False, REASON_NO_IMU
    if t - t_imu > p.imu_timeout_s:
        return False, REASON_IMU_STALE
    if on_ground:
        return True, ""
    if in_dead_zone:
        if t - t_dz_start > p.dead_zone_max_s:
            return False, REASON_DEAD_ZONE_TIMEOUT
    elif t_range_ok is None or not height_known:
        return False, REASON_NO_HEIGHT
    elif t - t_range_ok > p.range_timeout_s:
        return False, REASON_RANGE_LOST
    if t_flow_ok is None or t - t_flow_ok > p.flow_timeout_s:
        return False, REASON_FLOW_LOW_QUALITY if flow_rejected_for_quality else REASON_FLOW_LOST
    return True, ""
