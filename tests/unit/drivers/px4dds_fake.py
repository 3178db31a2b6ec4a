"""A PX4 stand-in on DDS for the px4dds unit tests: real cyclonedds participants on a domain of
their own, PX4's topic names and types; it answers mode and arm commands the way PX4 v1.15's
commander does for thrust-and-torque offboard (offboard only while offboard_control_mode is
fresh) and records every setpoint it receives. Not a flight model: attitude and rates are what
the test sets."""

from __future__ import annotations

import threading
import time
from typing import Any

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from drivers import px4dds_msgs as m
from drivers.px4dds_link import IN_TOPICS, OUT_TOPICS, topic_name

M: Any = m


class FakePx4:
    def __init__(self, domain_id: int, namespace: str = "px4_3", of_loss_s: float = 1.0) -> None:
        self.dp = DomainParticipant(domain_id)
        q = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(64))
        self.w = {n: DataWriter(self.dp, Topic(self.dp, topic_name(namespace, "out", n), t), qos=q)
                  for n, t in OUT_TOPICS.items()}
        self.r = {n: DataReader(self.dp, Topic(self.dp, topic_name(namespace, "in", n), t), qos=q)
                  for n, t in IN_TOPICS.items()}
        self.of_loss_s = of_loss_s
        self.nav = m.NAVIGATION_STATE_AUTO_LOITER
        self.armed = False
        self.landed = True
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.rates = [0.0, 0.0, 0.0]
        self.commands: list[tuple[float, Any]] = []
        self.setpoints: list[tuple[float, str, Any]] = []
        self.last_ocm_s = -1e9
        self.silent = False
        self.refuse_arm = False
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            for name, rd in self.r.items():
                for s in rd.take(N=64):
                    if name == "vehicle_command":
                        self.commands.append((now, s))
                        self._command(s)
                    else:
                        self.setpoints.append((now, name, s))
                        if name == "offboard_control_mode" and s.thrust_and_torque:
                            self.last_ocm_s = now
            if self.nav == m.NAVIGATION_STATE_OFFBOARD and now - self.last_ocm_s > self.of_loss_s:
                self.nav = m.NAVIGATION_STATE_DESCEND  # PX4's offboard-loss failsafe without a position
            if not self.silent:
                if k % 5 == 0:
                    self.w["vehicle_status"].write(M.VehicleStatus(
                        timestamp=1, arming_state=m.ARMING_STATE_ARMED if self.armed else m.ARMING_STATE_DISARMED,
                        nav_state=self.nav, system_id=4, component_id=1))
                    self.w["vehicle_land_detected"].write(M.VehicleLandDetected(timestamp=1, landed=self.landed))
                self.w["vehicle_attitude"].write(M.VehicleAttitude(1, 1, list(self.q), [0.0] * 4, 0))
                self.w["vehicle_odometry"].write(M.VehicleOdometry(
                    timestamp=1, q=list(self.q), angular_velocity=list(self.rates)))
                self.w["sensor_combined"].write(M.SensorCombined(timestamp=1, accelerometer_m_s2=[0.0, 0.0, -9.8]))
            k += 1
            time.sleep(0.004)

    def _ack(self, cmd: int, result: int) -> None:
        self.w["vehicle_command_ack"].write(M.VehicleCommandAck(timestamp=1, command=cmd, result=result))

    def _command(self, s: Any) -> None:
        if s.command == m.VEHICLE_CMD_DO_SET_MODE:
            main, sub = int(s.param2), int(s.param3)
            if (main, sub) == (6, 0):
                if time.monotonic() - self.last_ocm_s < self.of_loss_s:
                    self.nav = m.NAVIGATION_STATE_OFFBOARD
                    self._ack(s.command, m.VEHICLE_CMD_RESULT_ACCEPTED)
                else:
                    self._ack(s.command, m.VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED)
            elif (main, sub) == (2, 0):  # ALTCTL: refused without manual control input (no RC here)
                self._ack(s.command, m.VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED)
            elif (main, sub) == (4, 6):
                self.nav = m.NAVIGATION_STATE_AUTO_LAND if not self.landed else self.nav
                self._ack(s.command, m.VEHICLE_CMD_RESULT_ACCEPTED)
        elif s.command == m.VEHICLE_CMD_COMPONENT_ARM_DISARM:
            if s.param1 > 0.5:
                if self.refuse_arm:
                    self._ack(s.command, m.VEHICLE_CMD_RESULT_DENIED)
                    return
                self.armed = True
            elif self.landed:
                self.armed = False
            else:
                self._ack(s.command, m.VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED)
                return
            self._ack(s.command, m.VEHICLE_CMD_RESULT_ACCEPTED)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
