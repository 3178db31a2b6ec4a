"""The PX4 backend's setpoint path: attitude (or body-rate) setpoints through MAVSDK's offboard
plugin, the newton-to-PX4 thrust map and the hover-thrust estimate fed from it (a mixin of
:class:`drivers.px4_backend.Px4Backend`, split from it).
"""

from __future__ import annotations

import logging
import math
import time

from mavsdk.asyncio.plugins.offboard import Attitude, AttitudeRate, OffboardError

from drivers.px4_hover import G_M_S2
from drivers.px4_mavsdk import Px4MavsdkCalls
from drivers.px4_params import PX4_PARAMS
from drivers.px4_watchdog import Gate
from flightstack.core.errors import CommandRejected
from flightstack.core.rotation import wrap_pi
from flightstack.core.types import AttitudeThrustCommand, MotorCommand

log = logging.getLogger("drivers.px4_backend")


RAD_TO_DEG = 180.0 / math.pi
MAV_LANDED_STATE_IN_AIR = 2
HOVER_LOG_STEP_NORM = 0.01  # log the hover-thrust estimate when it moves by this much
SLOW_CALL_MS = 20.0  # a set_attitude await longer than this is counted (it delays the position loop)


class Px4Setpoints(Px4MavsdkCalls):
    """A layer of :class:`drivers.px4_backend.Px4Backend` (see the module docstring)."""

    async def send_motors(self, cmd: MotorCommand) -> None:
        raise CommandRejected(
            "send_motors", "UNSUPPORTED", "PX4 offboard takes attitude setpoints (command_level ATTITUDE)"
        )

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None:
        """One setpoint to PX4 (``offboard.set_attitude`` or ``set_attitude_rate``).

        Dropped and counted, never raised, when the gate is closed (the vehicle left offboard,
        the watchdog tripped, control was released) or the command is not finite.
        """
        link = self._link
        off = self._offboard
        if link is None or off is None or link.gate not in (Gate.PRESTREAM, Gate.ENGAGED):
            self._n["setpoints_gated"] += 1
            return
        vals = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
        if not all(math.isfinite(v) for v in vals) or (
            cmd.yaw_rate_rad_s is not None and not math.isfinite(cmd.yaw_rate_rad_s)
        ):
            self._n["setpoints_invalid"] += 1
            return
        norm = cmd.thrust_n * self._hover_norm() / (self.mass_kg * G_M_S2)
        norm = 0.0 if norm < 0.0 else 1.0 if norm > 1.0 else norm
        now_mono = time.monotonic()
        link.feed(now_mono, now_mono - (self.clock() - cmd.timestamp_s))
        t_call = time.perf_counter()
        try:
            sp: Attitude | AttitudeRate = (
                Attitude(
                    cmd.roll_rad * RAD_TO_DEG, cmd.pitch_rad * RAD_TO_DEG, cmd.yaw_rad * RAD_TO_DEG, norm
                )
                if self.setpoint_type == "attitude"
                else self._rate_setpoint(cmd, norm)
            )
            sync = self._sync_offboard
            if sync is not None:
                # MAVSDK's set_attitude only queues a frame (a few us, never blocks on the vehicle);
                # the asyncio wrapper would send it through the default executor: two thread
                # hand-offs and GIL acquisitions per setpoint, and a rare 50-100 ms wait for a
                # worker on a loaded 2-core machine, which stalls the position loop.
                if isinstance(sp, Attitude):
                    sync.set_attitude(sp)
                else:
                    sync.set_attitude_rate(sp)
            elif isinstance(sp, Attitude):
                await off.set_attitude(sp)
            else:
                await off.set_attitude_rate(sp)
        except OffboardError as exc:
            self._n["setpoint_errors"] += 1
            log.debug("set_attitude failed: %s", exc)
            return
        self._n["setpoints_sent"] += 1
        call_ms = (time.perf_counter() - t_call) * 1e3
        if call_ms > self._call_max_ms:
            self._call_max_ms = call_ms
        if call_ms > SLOW_CALL_MS:
            self._n["setpoint_slow_calls"] += 1
        self._sp_times.append(now_mono)
        self._last_norm = norm
        self._update_hover(norm)

    def _hover_norm(self) -> float:
        if self.hover_thrust_online and self.hover is not None:
            return self.hover.value
        if self.hover_applied_norm is not None:
            return self.hover_applied_norm
        return PX4_PARAMS["MPC_THR_HOVER"].default

    def _rate_setpoint(self, cmd: AttitudeThrustCommand, norm: float) -> AttitudeRate:
        imu = self.imu.get()
        if imu is None:
            return AttitudeRate(0.0, 0.0, 0.0, norm)
        k = self.rate_gain_1_s
        p = k * (cmd.roll_rad - imu.roll_rad)
        q = k * (cmd.pitch_rad - imu.pitch_rad)
        r = k * wrap_pi(cmd.yaw_rad - imu.yaw_rad) + (cmd.yaw_rate_rad_s or 0.0)
        return AttitudeRate(p * RAD_TO_DEG, q * RAD_TO_DEG, r * RAD_TO_DEG, norm)

    def _update_hover(self, norm: float) -> None:
        est = self.hover
        link = self._link
        if est is None or link is None or not self.estimate_hover_thrust:
            return
        imu = self.imu.get()
        st = link.state
        in_air = st.armed and st.landed_state == MAV_LANDED_STATE_IN_AIR and link.gate is Gate.ENGAGED
        if imu is None:
            return
        v = est.update(imu.timestamp_s, norm, imu.acc_z_m_s2, in_air)
        if not abs(v - self._hover_logged) < HOVER_LOG_STEP_NORM:
            self._hover_logged = v
            self._event("px4_hover_thrust", f"{v:.3f} (prior {est.prior_norm:.3f}, {est.samples} samples)")
