"""Fly on PX4's own estimate: ``--backend px4:<url>?position=vehicle``.

:class:`VehicleEstimator` has the estimator interface the runtime drives (``on_imu``, ``on_flow``,
``on_range``, ``on_thrust``, ``set_on_ground``, ``reset_xy``, ``estimate``, ``stats``,
``take_events``), so the runtime needs no change to fly on PX4's EKF2 instead of the companion's
PX4FLOW estimator. Position and velocity come from LOCAL_POSITION_NED (the backend's
``local_position`` mailbox, bound with :meth:`bind`), attitude and body rates from the newest
ATTITUDE sample (``on_imu``), which PX4 streams faster (100 Hz on v1.15 SITL vs 30 Hz).

Frames. The stack's mission frame starts at the take-off point: ``reset_xy`` makes the
current PX4 position x = y = 0, and the PX4 height seen while the runtime says the vehicle is on
the ground (``set_on_ground(True)``) becomes z = 0 (EKF2's origin is wherever it initialised;
its height can sit metres off the floor). Axes are PX4's: north as EKF2's heading has it (on the
v1.15 SITL about 6 degrees off SIH's true north, which rotates the whole mission; nothing here
can see that without truth).

Freshness. LOCAL_POSITION_NED arrives at 30 Hz while the position loop runs at 100 Hz: the
position is carried forward with its own velocity for at most :data:`EXTRAPOLATE_MAX_S`. PX4
sends the message only while its position is valid, so a sample older than ``stale_s`` (0.5 s)
makes the estimate unhealthy (``vehicle_position_lost``), as does an IMU older than ``imu_stale_s``.

Pure: every method takes the time or a sample carrying it; nothing here reads a clock.
"""

from __future__ import annotations

import math
from typing import Any

from flightstack.core.types import FlowSample, ImuSample, RangeSample, StateEstimate

REASON_NO_VEHICLE_POSITION = "no_vehicle_position"
REASON_VEHICLE_POSITION_LOST = "vehicle_position_lost"
REASON_NO_IMU = "no_imu"
REASON_IMU_STALE = "imu_stale"
EXTRAPOLATE_MAX_S = 0.1  # carry a 30 Hz position forward this long at most


class VehicleEstimator:
    """The runtime's estimator, fed by PX4's LOCAL_POSITION_NED (see the module docstring).

    Parameters
    ----------
    stale_s : a vehicle position older than this is lost (unhealthy)
    imu_stale_s : an attitude sample older than this is stale (unhealthy)
    """

    mode = "vehicle"

    def __init__(self, *, stale_s: float = 0.5, imu_stale_s: float = 0.2) -> None:
        self.stale_s = stale_s
        self.imu_stale_s = imu_stale_s
        self._box: Any = None  # a Latest[StateEstimate]
        self._imu: ImuSample | None = None
        self._on_ground = True
        self._x0 = self._y0 = 0.0
        self._z0: float | None = None
        self._was_healthy: bool | None = None
        self._events: list[tuple[str, str]] = []
        self._n: dict[str, int] = dict.fromkeys(
            (
                "imu_accepted",
                "position_samples",
                "flow_ignored",
                "range_ignored",
                "thrust_ignored",
                "xy_resets",
                "ground_references",
                "position_lost",
            ),
            0,
        )
        self._last_seq = -1

    # ------------------------------------------------------------------ wiring
    def bind(self, local_position: Any) -> None:
        """The mailbox with PX4's LOCAL_POSITION_NED (``Px4Backend.local_position``)."""
        self._box = local_position

    def _position(self) -> StateEstimate | None:
        box = self._box
        if box is None:
            return None
        p = box.get()
        seq = getattr(box, "seq", None)
        if p is not None and seq is not None and seq != self._last_seq:
            self._last_seq = seq
            self._n["position_samples"] += 1
        return p  # type: ignore[no-any-return]

    # ------------------------------------------------------------------ inputs
    def on_imu(self, s: ImuSample) -> None:
        if self._imu is not None and s.timestamp_s < self._imu.timestamp_s:
            return  # out of order: keep the newer attitude
        self._imu = s
        self._n["imu_accepted"] += 1

    def on_flow(self, s: FlowSample) -> None:
        self._n["flow_ignored"] += 1  # PX4's EKF2 fuses its own sensors

    def on_range(self, s: RangeSample) -> None:
        self._n["range_ignored"] += 1

    def on_thrust(self, t_s: float, thrust_n: float, mass_kg: float) -> None:
        self._n["thrust_ignored"] += 1

    def set_on_ground(self, t_s: float, on_ground: bool) -> None:
        """On the ground, PX4's current height is the floor (z = 0 of the mission frame)."""
        self._on_ground = bool(on_ground)
        if on_ground:
            p = self._position()
            if p is not None and math.isfinite(p.z_m):
                if self._z0 is None or abs(p.z_m - self._z0) > 1e-6:
                    self._n["ground_references"] += 1
                self._z0 = p.z_m

    def reset_xy(self, t_s: float) -> None:
        """The current PX4 position becomes x = y = 0 (the take-off point)."""
        p = self._position()
        if p is not None:
            self._x0, self._y0 = p.x_m, p.y_m
            self._n["xy_resets"] += 1
            self._events.append(("vehicle_frame", f"origin at PX4 x {p.x_m:.2f} y {p.y_m:.2f} z {self._z0}"))

    # ------------------------------------------------------------------ output
    def estimate(self, t_s: float) -> StateEstimate:
        p = self._position()
        imu = self._imu
        if imu is not None:
            att = (
                imu.roll_rad, imu.pitch_rad, imu.yaw_rad, imu.rate_x_rad_s, imu.rate_y_rad_s, imu.rate_z_rad_s
            )
        elif p is not None:
            att = (p.roll_rad, p.pitch_rad, p.yaw_rad, p.rate_x_rad_s, p.rate_y_rad_s, p.rate_z_rad_s)
        else:
            att = (0.0,) * 6
        healthy, reason = True, ""
        if imu is None:
            healthy, reason = False, REASON_NO_IMU
        elif t_s - imu.timestamp_s > self.imu_stale_s:
            healthy, reason = False, REASON_IMU_STALE
        if p is None:
            est = StateEstimate(t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *att, healthy=False,
                                reason=REASON_NO_VEHICLE_POSITION)
            self._health_edge(False, REASON_NO_VEHICLE_POSITION)
            return est
        age = t_s - p.timestamp_s
        if age > self.stale_s:
            healthy, reason = False, REASON_VEHICLE_POSITION_LOST
        k = min(max(age, 0.0), EXTRAPOLATE_MAX_S)
        z0 = self._z0 if self._z0 is not None else 0.0
        x = p.x_m + p.vx_m_s * k - self._x0
        y = p.y_m + p.vy_m_s * k - self._y0
        z = p.z_m + p.vz_m_s * k - z0
        vx, vy, vz = p.vx_m_s, p.vy_m_s, p.vz_m_s
        if self._on_ground:
            vx = vy = vz = 0.0
            z = 0.0 if self._z0 is not None else z
        self._health_edge(healthy, reason)
        return StateEstimate(t_s, x, y, z, vx, vy, vz, *att, healthy=healthy, reason=reason)

    def _health_edge(self, healthy: bool, reason: str) -> None:
        if self._was_healthy is None or healthy != self._was_healthy:
            if not healthy and self._was_healthy:
                self._n["position_lost"] += 1
            if self._was_healthy is not None or not healthy:
                self._events.append(
                    ("vehicle_estimate", "healthy" if healthy else f"unhealthy: {reason}")
                )
            self._was_healthy = healthy

    def stats(self) -> dict[str, int]:
        return dict(self._n)

    def take_events(self) -> list[tuple[str, str]]:
        """Events since the last call, as ``(kind, detail)``, for the runtime's event log."""
        out, self._events = self._events, []
        return out


__all__ = ["VehicleEstimator"]
