"""What the runtime calls on a position estimator, and the names it reports.

:class:`PositionEstimator` is the interface the runtime flies on: the PX4FLOW pipelines
(``paper`` and ``fused``, :class:`flightstack.estimation.estimator.Estimator`) implement it, and
so does the PX4 ``?position=vehicle`` adapter (``drivers.px4_vehicle_estimate.VehicleEstimator``),
which takes the vehicle's own position instead of flow and sonar.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from flightstack.core.types import FlowSample, ImuSample, RangeSample, StateEstimate

# Health reasons (StateEstimate.reason); "" when healthy.
REASON_NO_IMU = "no_imu"
REASON_IMU_STALE = "imu_stale"
REASON_FLOW_LOST = "flow_lost"
REASON_FLOW_LOW_QUALITY = "flow_low_quality"
REASON_RANGE_LOST = "range_lost"
REASON_NO_HEIGHT = "no_height"
REASON_DEAD_ZONE_TIMEOUT = "dead_zone_timeout"
# ... and "integrity_<name>" once an integrity monitor has failed (StateEstimate.integrity = name)
REASON_INTEGRITY_PREFIX = "integrity_"

# Integrity monitors (StateEstimate.integrity), in the order they are checked (docs/estimation.md):
# innovation: windowed normalised innovation of the sonar (both modes) and flow (fused);
# flow_vs_imu: flow velocity vs the IMU-propagated velocity; sonar_vs_thrust: sonar height vs a
# tracker driven by the commanded-thrust model; variance_growth: 1-sigma confidences beyond limits;
# kinematics: the estimate's velocity vs the IMU, its acceleration vs what thrust and tilt
# produce, its speed vs what the vehicle can fly; lockout: resets that do not hold.
INTEGRITY_REASONS = (
    "innovation", "flow_vs_imu", "sonar_vs_thrust", "variance_growth", "kinematics", "lockout",
)
# Event names (take_events)
EVENT_RESET = "estimator_reset"
EVENT_INTEGRITY = "estimator_integrity"


@runtime_checkable
class PositionEstimator(Protocol):
    """The calls the runtime makes, in flight-clock time (nothing here reads a clock).

    Inputs: every IMU sample (:meth:`on_imu`), every new flow and range sample (:meth:`on_flow`,
    :meth:`on_range`), the commanded collective thrust (:meth:`on_thrust`), whether the vehicle
    is on the ground (:meth:`set_on_ground`) and the take-off re-zeroing of x, y
    (:meth:`reset_xy`). Outputs: :meth:`estimate` (with health and integrity), the events since
    the last call (:meth:`take_events`, rows ending ``(..., name, detail)``) and counters
    (:meth:`stats`).
    """

    def on_imu(self, s: ImuSample) -> None: ...

    def on_flow(self, s: FlowSample) -> None: ...

    def on_range(self, s: RangeSample) -> None: ...

    def on_thrust(self, t_s: float, thrust_n: float, mass_kg: float) -> None: ...

    def set_on_ground(self, t_s: float, on_ground: bool) -> None: ...

    def reset_xy(self, t_s: float) -> None: ...

    def estimate(self, t_s: float) -> StateEstimate: ...

    def take_events(self) -> Sequence[tuple[object, ...]]: ...

    def stats(self) -> dict[str, int]: ...
