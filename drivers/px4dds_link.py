"""The DDS side of the ``px4dds`` backend: PX4's uXRCE-DDS topics through cyclonedds (no ROS 2).

PX4 v1.15's ``uxrce_dds_client`` talks to a Micro XRCE-DDS Agent, which puts PX4's uORB topics on
DDS as ``rt/[<ns>/]fmu/out/<topic>`` (PX4 -> companion) and ``rt/[<ns>/]fmu/in/<topic>``
(companion -> PX4), type ``px4_msgs::msg::dds_::<Msg>_`` (types: :mod:`drivers.px4dds_msgs`).
PX4's writers are BEST_EFFORT / TRANSIENT_LOCAL / KEEP_LAST, its readers BEST_EFFORT / VOLATILE;
ours are BEST_EFFORT / VOLATILE / KEEP_LAST(1) both ways (a reader keeps the newest sample only).

:class:`DdsLink` owns the participant, the readers (taken by one thread on a wait set, newest
sample per topic, callbacks on that thread) and the writers (thread-safe: the attitude thread
writes setpoints, the watchdog thread mode commands).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from drivers import px4dds_msgs as m

#: PX4 -> companion topics the backend reads; those a stock v1.15 build does not export stay silent
OUT_TOPICS: dict[str, type] = {
    "vehicle_status": m.VehicleStatus,
    "vehicle_attitude": m.VehicleAttitude,
    "vehicle_odometry": m.VehicleOdometry,
    "vehicle_angular_velocity": m.VehicleAngularVelocity,  # exported only with the build change
    "sensor_combined": m.SensorCombined,
    "vehicle_land_detected": m.VehicleLandDetected,
    "vehicle_command_ack": m.VehicleCommandAck,
    "vehicle_local_position": m.VehicleLocalPosition,
    "battery_status": m.BatteryStatus,
    "vehicle_torque_setpoint": m.VehicleTorqueSetpoint,  # the latency echo (measurement builds only)
}
IN_TOPICS: dict[str, type] = {
    "offboard_control_mode": m.OffboardControlMode,
    "vehicle_thrust_setpoint": m.VehicleThrustSetpoint,
    "vehicle_torque_setpoint": m.VehicleTorqueSetpoint,
    "vehicle_command": m.VehicleCommand,
}
WAIT_S = 0.05


def topic_name(namespace: str, direction: str, name: str) -> str:
    ns = namespace.strip("/")
    return f"rt/{ns}/fmu/{direction}/{name}" if ns else f"rt/fmu/{direction}/{name}"


def qos() -> Qos:
    return Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(1))


class DdsLink:
    """Participant, readers and writers for one PX4 (``namespace`` e.g. ``px4_7``, or "")."""

    def __init__(
        self,
        domain_id: int,
        namespace: str,
        on_sample: Callable[[str, Any, float], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.domain_id = domain_id
        self.namespace = namespace
        self._on_sample = on_sample
        self._clock = clock
        self.dp = DomainParticipant(domain_id)
        q = qos()
        self.readers: dict[str, DataReader] = {}
        for name, typ in OUT_TOPICS.items():
            self.readers[name] = DataReader(
                self.dp, Topic(self.dp, topic_name(namespace, "out", name), typ), qos=q
            )
        self.writers: dict[str, DataWriter] = {}
        for name, typ in IN_TOPICS.items():
            self.writers[name] = DataWriter(
                self.dp, Topic(self.dp, topic_name(namespace, "in", name), typ), qos=q
            )
        self._ws = WaitSet(self.dp)
        self._conds: list[tuple[str, ReadCondition]] = []
        mask = SampleState.NotRead | ViewState.Any | InstanceState.Any
        for name, r in self.readers.items():
            c = ReadCondition(r, mask)
            self._ws.attach(c)
            self._conds.append((name, c))
        self.counts: dict[str, int] = {name: 0 for name in OUT_TOPICS}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="px4dds-rx", daemon=True)
        self.error: BaseException | None = None
        self._wlock = threading.Lock()

    def start(self) -> None:
        self._thread.start()

    def write(self, name: str, sample: Any) -> None:
        with self._wlock:
            self.writers[name].write(sample)

    def write_many(self, samples: tuple[tuple[str, Any], ...]) -> None:
        """Several writes in order under one lock (thrust before torque: PX4's allocator runs on
        the torque update)."""
        with self._wlock:
            for name, s in samples:
                self.writers[name].write(s)

    def _run(self) -> None:
        wait = duration(seconds=WAIT_S)
        try:
            while not self._stop.is_set():
                self._ws.wait(wait)
                for name, cond in self._conds:
                    if not cond.triggered:  # only the readers with news (a take costs ~10 us)
                        continue
                    samples = self.readers[name].take(N=8)
                    if not samples:
                        continue
                    now = self._clock()
                    self.counts[name] += len(samples)
                    self._on_sample(name, samples[-1], now)
        except BaseException as exc:  # reported by the backend's run()
            self.error = exc

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
