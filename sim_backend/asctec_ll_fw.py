"""Rules of the emulated AscTec LL processor that do not need the plant (pure, time passed in).

- :class:`MotorToggle`: the motors start and stop by the stick sequence, thrust at minimum and
  full yaw held ``hold_s`` (one toggle per hold: the yaw stick must come back first);
- :func:`heading_setpoint`: the LL integrates the yaw-rate stick into a heading, held within
  0.5 rad of the measured yaw (anti-windup).

The emulator (:class:`sim_backend.asctec_vehicle.AsctecVehicle`) applies them to the plant.
"""

from __future__ import annotations

import math

from flightstack.core.rotation import wrap_pi

TOGGLE_HOLD_S = 0.3  # thrust 0 + full yaw held this long toggles the motors (emulator's choice)
TOGGLE_YAW_MIN = 2000  # |yaw stick| counted as full deflection
TOGGLE_YAW_RELEASE = 1000  # below this the stick counts as released (one toggle per hold)
TOGGLE_THRUST_MAX = 50  # "thrust stick at minimum"
HEADING_LEAD_MAX_RAD = 0.5  # how far the integrated heading may run ahead of the measured yaw


class MotorToggle:
    """Detects the motor start/stop stick sequence (see the module doc)."""

    def __init__(self, hold_s: float = TOGGLE_HOLD_S) -> None:
        self.hold_s = hold_s
        self._since_s: float | None = None
        self._released = True

    def update(self, yaw_cmd: int, thrust_cmd: int, now: float, *, emergency: bool) -> bool:
        """True when the held sequence toggles the motors now."""
        full = abs(yaw_cmd) >= TOGGLE_YAW_MIN and thrust_cmd <= TOGGLE_THRUST_MAX
        if abs(yaw_cmd) < TOGGLE_YAW_RELEASE:
            self._released = True
            self._since_s = None
        if not full or not self._released or emergency:
            if not full:
                self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now
        if now - self._since_s >= self.hold_s:
            self._released = False
            self._since_s = None
            return True
        return False


def heading_setpoint(yaw_sp_rad: float, yaw_rate_rad_s: float, dt_s: float, yaw_meas_rad: float) -> float:
    """The LL's heading setpoint after ``dt_s`` of the yaw-rate stick (wrapped to [-pi, pi))."""
    sp = yaw_sp_rad + yaw_rate_rad_s * dt_s
    err = wrap_pi(sp - yaw_meas_rad)
    if abs(err) > HEADING_LEAD_MAX_RAD:
        sp = yaw_meas_rad + math.copysign(HEADING_LEAD_MAX_RAD, err)
    return wrap_pi(sp)
