"""The 500 Hz attitude loop (motor- and torque-level backends): the cascade's attitude step on the
position loop's setpoint with the torque disturbances, then the '+' mixer (rotor speeds) or the
vehicle's allocator (thrust and torques; its saturation comes back through
``Flight.report_allocation``). Lockstep: a periodic callback on the virtual clock; real time:
``RealtimeLoopThread``; otherwise an asyncio task on absolute deadlines."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from flightstack.core.types import CommandLevel, MotorCommand, ThrustTorqueCommand
from flightstack.runtime.timing import ATTITUDE_RATE_HZ, IMU_HOLD_AGE_S, IMU_HOLD_PERIODS

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight


class AttitudeLoop:
    """The attitude loop of one :class:`Flight`."""

    def __init__(self, f: Flight) -> None:
        self.f = f
        self.last_tau = (math.nan, math.nan, math.nan)
        self.last_att_ude = (math.nan, math.nan, math.nan)
        self._torque_level = f.backend.command_level is CommandLevel.TORQUE
        self._tau_dist = any(self.f.dist.has(k) for k in ("tau_roll", "tau_pitch", "tau_yaw"))

    async def attitude_loop(self) -> None:
        period = 1.0 / ATTITUDE_RATE_HZ
        loop = asyncio.get_running_loop()
        self.f._estimator_inline = True
        if hasattr(self.f.backend, "lockstep_pacing"):
            self.f.backend.lockstep_pacing = False
        clock = getattr(loop, "lockstep_clock", None)
        send_nowait = getattr(
            self.f.backend, "send_thrust_torque_nowait" if self._torque_level else "send_motors_nowait", None
        )
        if clock is not None and send_nowait is not None:
            await self.attitude_lockstep(clock, period, send_nowait)
            return
        t0 = loop.time()
        k = 0
        while not self.f._done:
            k += 1
            deadline = t0 + k * period
            delay = deadline - loop.time()
            await asyncio.sleep(delay if delay > 0 else 0)
            start = loop.time()
            await self.attitude_step(start)
            self.f.att_stats.tick(start, deadline, 0.0)

    async def attitude_lockstep(self, clock: Any, period: float, send_nowait: Callable[[Any], None]) -> None:
        """Lockstep: the attitude loop rides the virtual clock as a periodic callback (a timer
        interrupt): each 2 ms deadline is hit exactly, without an event-loop round trip. This
        task owns it: it lives as long as the loop should, and re-raises its failures."""
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[None] = loop.create_future()
        feed = self.f.sensors.estimator_feed
        compute = self.attitude_compute
        stats = self.f.att_stats

        def tick(t: float) -> None:
            try:
                feed()
                cmd = compute(t)
                if cmd is not None:
                    send_nowait(cmd)
                stats.tick(t, t)
            except BaseException as exc:  # handed to the owning task, which stops the flight
                clock.remove_periodic(handle)
                if not failed.done():
                    failed.set_exception(exc)

        handle = clock.add_periodic(period, loop.time(), tick)
        try:
            await failed
        finally:
            clock.remove_periodic(handle)

    def attitude_compute(self, now_s: float) -> MotorCommand | ThrustTorqueCommand | None:
        if not self.f._autonomous:
            return None
        cas = self.f.cascade
        sp = cas.setpoint  # one snapshot: the position loop replaces it, maybe from another thread
        imu = self.f.backend.imu.get()
        if sp is None or imu is None:
            return None
        if now_s - self.f.sensors.imu_changed_s > max(
            IMU_HOLD_AGE_S, IMU_HOLD_PERIODS * self.f.sensors.imu_dt_s
        ):
            # no attitude feedback: a controller fed a frozen attitude winds up and flips the
            # vehicle; equal torque-free rotor speeds at the commanded thrust keep it as it is
            self.last_tau = (0.0, 0.0, 0.0)
            if self._torque_level:
                return ThrustTorqueCommand(now_s, sp.thrust_n, 0.0, 0.0, 0.0)
            return MotorCommand(now_s, cas.mixer.mix_full(sp.thrust_n, 0.0, 0.0, 0.0).rotor_speed_rad_s)
        off = None
        if self._tau_dist:
            mt = now_s - self.f._t0_s
            d = self.f.dist
            off = (
                d.at("tau_roll", mt) if d.has("tau_roll") else 0.0,
                d.at("tau_pitch", mt) if d.has("tau_pitch") else 0.0,
                d.at("tau_yaw", mt) if d.has("tau_yaw") else 0.0,
            )
        if self._torque_level:
            # the vehicle's allocator turns these into rotor commands; what it achieved comes
            # back through :meth:`report_allocation` (anti-windup), as the mixer's does here
            t = cas.torque_step(imu, off, sp)
            a = t.attitude
            self.last_tau = (t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm)
            self.last_att_ude = (a.ude_roll_rad_s2, a.ude_pitch_rad_s2, a.ude_yaw_rad_s2)
            return ThrustTorqueCommand(now_s, t.thrust_n, t.tau_roll_nm, t.tau_pitch_nm, t.tau_yaw_nm)
        # the mixer's delivered torques go back to the anti-windup inside the cascade
        m = cas.attitude_step(imu, off, sp)
        a = m.attitude
        self.last_tau = (m.tau_roll_nm, m.tau_pitch_nm, m.tau_yaw_nm)
        self.last_att_ude = (a.ude_roll_rad_s2, a.ude_pitch_rad_s2, a.ude_yaw_rad_s2)
        return MotorCommand(now_s, m.rotor_speed_rad_s)

    async def attitude_step(self, now_s: float) -> None:
        if self.f._estimator_inline:
            self.f.sensors.estimator_feed()
        cmd = self.attitude_compute(now_s)
        if cmd is None:
            return
        if isinstance(cmd, ThrustTorqueCommand):
            await self.f.backend.send_thrust_torque(cmd)  # type: ignore[attr-defined]
        else:
            await self.f.backend.send_motors(cmd)

    def attitude_step_threadsafe(self, now_s: float) -> None:
        cmd = self.attitude_compute(now_s)
        if cmd is None:
            return
        if isinstance(cmd, ThrustTorqueCommand):
            self.f.backend.send_thrust_torque_nowait(cmd)  # type: ignore[attr-defined]
        else:
            self.f.backend.send_motors_nowait(cmd)  # type: ignore[attr-defined]
