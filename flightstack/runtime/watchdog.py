"""The 50 Hz watchdog, independent of the position loop: the flight's time limit, stop
enforcement, stall handling (the supervisor, and a blind descent where nobody else can fly,
while the position loop is silent), and the switch between autonomy and the pilot (hand over at
once, take back bumplessly)."""

from __future__ import annotations

import asyncio
import contextlib
import math
from typing import TYPE_CHECKING

from flightstack.core.errors import BackendError
from flightstack.core.types import StateEstimate
from flightstack.runtime.timing import (
    POSITION_RATE_HZ,
    POSITION_STALL_END_S,
    STOP_ENFORCE_S,
    WATCHDOG_RATE_HZ,
)

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight


class Watchdog:
    """The watchdog of one :class:`Flight` and its autonomy switch."""

    def __init__(self, f: Flight) -> None:
        self.f = f
        self.was_autonomous = False

    async def watchdog_loop(self) -> None:
        """Independent of the position loop. It owns what must work when that loop is frozen:

        - the flight's time limit (``--max-duration`` or the mission's duration plus a margin);
        - stop requests (signals, the time limit): a loop that has not acted on one within
          ``STOP_ENFORCE_S`` is cancelled, and the director runs the safe path;
        - stalls: a position loop silent for ``POSITION_STALL_END_S`` ends the flight through the
          safe path; a shorter silence runs the supervisor here, so its ``loop_stalled`` rule
          still drops autonomy within the rule's deadline.
        """
        period = 1.0 / WATCHDOG_RATE_HZ
        c = self.f.c
        while True:
            await asyncio.sleep(period)
            now = self.f.now()
            mt = self.f.mission_time(now)
            if self.f._att_thread is not None and self.f._att_thread.error is not None:
                raise RuntimeError(f"attitude thread failed: {self.f._att_thread.error!r}")
            pos = self.f._pos_task
            if pos is None or pos.done():
                if self.f._done:
                    return
                continue
            last = self.f.pos_stats.last_tick_s if self.f.pos_stats.ticks else self.f._t0_s
            age = now - last
            if mt > self.f._deadline_total_s and self.f._end is None:
                msg = f"flight exceeded its time limit ({self.f._deadline_total_s:.0f} s)"
                self.f.event(mt, "error", msg)
                self.f._request_end(msg)
            if self.f._end is not None:
                asked = self.f._stop_asked_s if math.isfinite(self.f._stop_asked_s) else now
                if now - asked > STOP_ENFORCE_S and age > STOP_ENFORCE_S:
                    self.f.event(
                        mt, "watchdog", f"position loop did not stop within {STOP_ENFORCE_S:g} s: cancelled"
                    )
                    pos.cancel()
                continue
            if age > POSITION_STALL_END_S:
                msg = f"position loop stalled ({age:.2f} s silent)"
                self.f.event(mt, "error", f"{msg}: ending the flight through the safe path")
                self.f._request_end(msg)
                pos.cancel()
                continue
            if age <= 1.5 / POSITION_RATE_HZ or self.f.pos_loop.disarm_pending:
                # the position loop is alive and runs the supervisor itself; or it is waiting on
                # a disarm after touchdown, when a hand-over (the supervisor, now disarmed, says
                # not autonomous) would put PX4 into a land mode that refuses the disarm
                continue
            est = c.estimator.estimate(now)
            decision = c.supervisor_update(self.f.sensors.supervisor_inputs(now, est))
            self.f._apply_decision(mt, decision)
            autonomous = bool(decision.autonomous) and self.f._autonomous_allowed()
            await self.set_autonomy(autonomous, mt, est)
            if autonomous and getattr(decision, "blind", False):
                # the position loop is stalled and nobody else can fly: the last setpoint is
                # stale, so the watchdog flies the blind descent until the loop returns or the
                # flight ends
                self.f.sensors.land_update(now, mt, est)
                if not self.f.blind.active:
                    self.f.blind.start(now, self.f.backend.imu.get(), None, self.f.sensors.height_hint())
                    self.f._phase = "blind_descent"
                    self.f.event(mt, "blind_descent", f"start (watchdog): {decision.reason}")
                    if "blind_descent" not in self.f.outcome.safe_actions:
                        self.f.outcome.safe_actions.append("blind_descent")
                with contextlib.suppress(BackendError):
                    await self.f.safe.fly_blind(now)

    async def set_autonomy(self, autonomous: bool, mt: float, est: StateEstimate) -> None:
        """Hand control to the pilot at once, or take it back bumplessly (after the gate)."""
        if autonomous == self.was_autonomous:
            self.f._autonomous = autonomous
            return
        c = self.f.c
        b = self.f.backend
        self.was_autonomous = autonomous
        self.f._autonomous = autonomous
        if not autonomous:
            await b.release_control()
            # the pilot flies: pause the mission clock (the reference is not flown)
            c.runner.hold(mt, est, manual=True)
            c.runner_holding = True
        else:
            if hasattr(b, "resume_control"):
                await b.resume_control()
            self.f._engage(est)
            # re-plan from where the pilot left the vehicle (no jump), then hold/resume as the
            # supervisor's mode says
            c.runner.resume(mt, est)
            c.runner_holding = False
