"""The one safe path (docs/safety.md, "The safe path"): on the ground disarm; in the air never
disarm: hand over, watch the vehicle's own failsafe after a lost link, or fly a bounded blind
descent down to the land detector's ``landed`` and then disarm. Every branch is bounded in time
and logged; the land detector decides, never the simulator's truth."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from typing import TYPE_CHECKING, Any

from flightstack.core.errors import BackendError, CommandRejected
from flightstack.core.types import AttitudeThrustCommand
from flightstack.runtime.timing import (
    BLIND_IMU_FRESH_S,
    DISARM_RETRY_S,
    DISARM_WAIT_S,
    LINK_LOSS_WATCH_S,
    NAN3,
    POSITION_RATE_HZ,
    SAFE_DESCENT_TIMEOUT_S,
    SAFE_STOP_TIMEOUT_S,
)
from flightstack.safety.land_detector import LandState

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight

log = logging.getLogger("flightstack.runtime.app")


class SafePath:
    """The safe path of one :class:`Flight`, inside its task group (``finish``) and after it
    (``safe_path``)."""

    def __init__(self, f: Flight) -> None:
        self.f = f
        self._manual_fallback = bool(getattr(f.c.supervisor_params, "manual_fallback", True))
        self._disarm_refusals = 0
        self._att_restarts = 0

    async def finish(self) -> None:
        """The safe path by state, inside the task group. Bounded; every branch is logged.

        - already disarmed (normal touchdown, the vehicle disarmed itself): nothing;
        - operator kill confirmed (mode emergency): disarm, on purpose;
        - the link to the vehicle is lost: nothing can be commanded; on the simulator the
          vehicle's own link-loss failsafe lands it, and the log keeps running until it disarms;
        - on the ground (land detector ``landed``): disarm;
        - in the air with someone else to fly (hardware: the pilot / the vehicle's own failsafe;
          the simulator with a scripted pilot): hand over, never disarm;
        - in the air with nobody else (simulator without a pilot): blind descent to ``landed``,
          then disarm.
        """
        reason = self.f._end or "flight ended"
        self.f._done = True
        if self.f.outcome.landed_disarmed or (self.f._mode == "disarmed" and not self.f._vehicle_armed()):
            return
        if self.f._mode == "emergency":
            with contextlib.suppress(BackendError, TimeoutError):
                async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                    await self.f.backend.disarm()
            self.f.outcome.safe_actions.append("operator_kill")
            return
        if self.f.outcome.link_lost:
            await self.watch_vehicle_landing(reason)
            return
        if self.f.land.state is LandState.LANDED:
            if await self.disarm_on_ground(reason):
                return
            await self.hand_over(f"{reason}; disarm not confirmed")
            return
        if self.f._backend_kind != "sim" or self._manual_fallback:
            await self.hand_over(reason)
            return
        await self.safe_blind_descent(reason)

    async def disarm_on_ground(self, reason: str) -> bool:
        """Disarm a landed vehicle: wait for the vehicle's own land detector where it has one,
        retry a refusal (PX4: "Disarming denied: not landed") until it disarms, the vehicle
        disarms itself, or ``DISARM_WAIT_S``."""
        mt = self.f._t_rel()
        self.f.event(mt, "safe_path", f"on the ground ({reason}): disarm")
        deadline = self.f.now() + DISARM_WAIT_S
        refusals = 0
        while True:
            if await self.try_disarm():
                self.f.outcome.safe_actions.append("disarm_on_ground")
                self.safe_row()
                return True
            refusals += 1
            if self.f.now() > deadline:
                self.f.event(self.f._t_rel(), "safe_path", f"disarm not confirmed after {DISARM_WAIT_S:g} s")
                return False
            await asyncio.sleep(DISARM_RETRY_S)

    async def try_disarm(self) -> bool:
        """One bounded disarm attempt; True once the vehicle is disarmed (by us or by itself)."""
        b = self.f.backend
        link = b.link.get()
        if link is not None and not link.armed:
            self.disarmed_done()
            return True
        vstate = link.landed_state if link is not None else ""
        if vstate not in ("", "on_ground"):
            return False  # the vehicle's own land detector has not confirmed yet: wait
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                await b.disarm()
        except CommandRejected as exc:
            self._disarm_refusals += 1
            if self._disarm_refusals == 1 or self._disarm_refusals % 10 == 0:
                self.f.event(
                    self.f._t_rel(), "disarm_refused", f"{exc} (attempt {self._disarm_refusals}, retrying)"
                )
            return False
        except (TimeoutError, BackendError, OSError) as exc:
            self.f.event(self.f._t_rel(), "disarm_refused", f"{type(exc).__name__}: {exc}")
            return False
        self.disarmed_done()
        return True

    def disarmed_done(self) -> None:
        mt = self.f._t_rel()
        if self.f._mode != "disarmed":
            now = self.f.now()
            self.f._apply_decision(
                mt,
                self.f.c.supervisor_update(
                    self.f.sensors.supervisor_inputs(now, self.f.c.estimator.estimate(now))
                ),
            )
        if self.f._mode != "disarmed":
            self.f._apply_decision(mt, self.f.c.supervisor_handle(mt, "DISARM"))
            self.f._set_mode_direct("disarmed", "disarmed on the ground")
        self.f.c.estimator.set_on_ground(self.f.now(), True)
        self.f.outcome.landed_disarmed = True
        self.f._autonomous = False

    async def hand_over(self, reason: str) -> None:
        mt = self.f._t_rel()
        self.f._autonomous = False
        if self.f._att_thread is not None:
            self.f._att_thread.stop()
        who = "the vehicle's own failsafe / the pilot" if self.f._backend_kind != "sim" else "the pilot"
        self.f.event(mt, "safe_path", f"in the air ({reason}): never disarm; control handed to {who}")
        self.f.outcome.safe_actions.append("hand_over")
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                await asyncio.shield(self.f.backend.release_control())
        except (TimeoutError, BackendError, OSError) as exc:
            self.f.event(self.f._t_rel(), "safe_path", f"hand-over incomplete: {type(exc).__name__}: {exc}")
        self.f._set_mode_direct("manual", f"safe path: {reason}")
        self.safe_row()

    def safe_row(self) -> None:
        """A log row for the state the safe path left (so the log ends with it)."""
        try:
            now = self.f.now()
        except RuntimeError:
            return
        if math.isnan(self.f._t0_s):
            return
        mt = round(now - self.f._t0_s, 9)
        if self.f.pos_stats.ticks and mt <= round(self.f.pos_stats.last_tick_s - self.f._t0_s, 9):
            mt = round(self.f.pos_stats.last_tick_s - self.f._t0_s + 1.0 / POSITION_RATE_HZ, 9)
        est = self.f.c.estimator.estimate(now)
        truth = self.f.backend.truth()  # for the log only
        self.f.rows.write_log_row(mt, self.f._last_ref, est, truth, math.nan, math.nan, NAN3, False)

    async def watch_vehicle_landing(self, reason: str) -> None:
        """The link is lost: the stack cannot command. On the simulator keep the log running
        (bounded) while the vehicle's own link-loss failsafe lands and disarms it."""
        self.f._autonomous = False
        self.f._set_mode_direct("manual", f"{reason}: the vehicle's own failsafe flies")
        self.f.outcome.safe_actions.append("vehicle_failsafe")
        if self.f._backend_kind != "sim":
            return
        loop = asyncio.get_running_loop()
        t_end = loop.time() + LINK_LOSS_WATCH_S
        period = 1.0 / POSITION_RATE_HZ
        while loop.time() < t_end:
            await asyncio.sleep(period)
            now = loop.time()
            mt = round(now - self.f._t0_s, 9)
            if not self.f._estimator_inline or self.f._att_dead or self.f._att_task is None:
                self.f.sensors.estimator_feed()
            est = self.f.c.estimator.estimate(now)
            self.f.sensors.land_update(now, mt, est)
            truth = self.f.backend.truth()  # for the log only
            self.f.rows.write_log_row(mt, self.f._last_ref, est, truth, math.nan, math.nan, NAN3, False)
            if not self.f._vehicle_armed():
                self.f.event(mt, "safe_path", "the vehicle landed and disarmed itself")
                self.f._set_mode_direct("disarmed", "vehicle disarmed itself")
                self.safe_row()
                return
        self.f.event(self.f._t_rel(), "safe_path", f"vehicle still armed after {LINK_LOSS_WATCH_S:g} s")

    async def safe_blind_descent(self, reason: str) -> None:
        """In the air with nobody else to fly: the blind descent, then disarm. Bounded."""
        loop = asyncio.get_running_loop()
        b = self.f.backend
        mt = self.f._t_rel()
        self.f.event(mt, "safe_path", f"in the air ({reason}), nobody else to fly: blind descent")
        if "blind_descent" not in self.f.outcome.safe_actions:
            self.f.outcome.safe_actions.append("blind_descent")
        if self.f._mode != "land":
            self.f._set_mode_direct("land", f"safe path: blind descent ({reason})")
        if not self.f.blind.active:
            self.f.blind.start(loop.time(), b.imu.get(), None, self.f.sensors.height_hint())
        self.f._phase = "blind_descent"
        self.f._autonomous = True
        if self.f._att_used and not self.f.realtime and (self.f._att_task is None or self.f._att_task.done()):
            if self.f._att_dead and self._att_restarts >= 1:
                await self.hand_over(f"{reason}; the attitude loop cannot run")
                return
            self._att_restarts += 1
            self.f._att_dead = False
            self.f._att_task = self.f._tg.create_task(
                self.f._guard(self.f.att_loop.attitude_loop(), "attitude loop")
            )
        period = 1.0 / POSITION_RATE_HZ
        t_start = loop.time()
        k = 0
        while True:
            k += 1
            delay = t_start + k * period - loop.time()
            await asyncio.sleep(delay if delay > 0 else 0)
            now = loop.time()
            mt = round(now - self.f._t0_s, 9)
            if not self.f._estimator_inline or self.f._att_dead:
                self.f.sensors.estimator_feed()
            est = self.f.c.estimator.estimate(now)
            self.f.sensors.land_update(now, mt, est)
            if self.f.land.state is LandState.LANDED and (
                self.f.land.ever_airborne or self.f.land.on_ground_confirmed(now)
            ):
                self.f.event(mt, "safe_path", "blind descent landed")
                if await self.disarm_on_ground("blind descent landed"):
                    truth = b.truth()  # for the log only
                    self.f.rows.write_log_row(
                        mt, self.f._last_ref, est, truth, math.nan, math.nan, NAN3, False
                    )
                    return
                await self.hand_over("blind descent landed; disarm not confirmed")
                return
            if self.f._att_dead and self.f._att_used:
                await self.hand_over(f"{reason}; the attitude loop failed during the descent")
                return
            try:
                await self.fly_blind(now)
            except BackendError as exc:
                self.f.event(mt, "error", f"safe path: {type(exc).__name__}: {exc}")
                return
            self.f.rows.write_log_row(mt, self.f._last_ref, est, b.truth(), 0.0, 0.0, NAN3, True)
            if now - t_start > SAFE_DESCENT_TIMEOUT_S:
                await self.hand_over(f"blind descent not landed within {SAFE_DESCENT_TIMEOUT_S:g} s")
                return

    async def fly_blind(self, now: float) -> Any:
        """One blind-descent command: level, yaw held, thrust shaped (never zero)."""
        b = self.f.backend
        fs = self.f.flow_source if self.f.flow_source is not None else b
        rng = fs.range.get()
        imu = b.imu.get()
        imu_fresh = imu is not None and now - self.f.sensors.imu_changed_s <= BLIND_IMU_FRESH_S
        cmd = self.f.blind.step(now, imu, rng, self.f.sensors.fresh_range, self.f.hover.value_n, imu_fresh)
        self.f._thrust_n = cmd.thrust_n
        self.f.c.estimator.on_thrust(now, cmd.thrust_n, self.f.c.mass_kg)
        if self.f._att_used:
            self.f.cascade.hold(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
        else:
            await b.send_attitude(
                AttitudeThrustCommand(now, cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
            )
        return cmd

    async def safe_path(self) -> None:
        """After the task group ended (the backend's own I/O task failed, or the director did):
        the backend may no longer be serviced, so only bounded one-shot calls are made. On the
        ground (land detector) disarm; in the air hand over (never a disarm in the air)."""
        self.f._autonomous = False
        if self.f._att_thread is not None:
            self.f._att_thread.stop()
        on_ground = self.f._mode in ("disarmed", "armed") or self.f.land.state is LandState.LANDED
        try:
            async with asyncio.timeout(SAFE_STOP_TIMEOUT_S):
                if on_ground:
                    await asyncio.shield(self.f.backend.disarm())
                    self.f.outcome.safe_actions.append("disarm_on_ground")
                else:
                    await asyncio.shield(self.f.backend.release_control())
                    self.f.outcome.safe_actions.append("hand_over")
                    self.f.event(
                        self.f._t_rel(),
                        "safe_path",
                        "in the air: control handed to the pilot / vehicle failsafe",
                    )
        except (TimeoutError, BackendError, OSError) as exc:
            log.warning("safe path incomplete: %s", exc)
            self.f.event(self.f._t_rel(), "safe_path", f"incomplete: {type(exc).__name__}: {exc}")
        if on_ground:
            self.f._set_mode_direct("disarmed", "safe path: on the ground")
        else:
            self.f._set_mode_direct("manual", "safe path: in the air, handed over")
