"""The PX4 backend's mode control: arming in OFFBOARD, the setpoint pre-stream, spool-up, and the
hand-over out of and back into OFFBOARD (a mixin of :class:`drivers.px4_backend.Px4Backend`,
split from it; the rules are in that module's docstring and docs/px4.md).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from mavsdk.asyncio.plugins.offboard import Attitude, OffboardError

from drivers.px4_hover import HoverThrustEstimator
from drivers.px4_mavsdk import STATE_POLL_S
from drivers.px4_params import OFFBOARD_CHECK_PARAMS, PX4_PARAMS, Px4Mode, check_offboard_params
from drivers.px4_setpoints import RAD_TO_DEG, Px4Setpoints
from drivers.px4_watchdog import Gate, VehicleLink, mavlink2
from flightstack.core.errors import CommandRejected, LinkLost, PreArmCheckFailed

log = logging.getLogger("drivers.px4_backend")


PRESTREAM_RATE_HZ = 50.0  # setpoints before OFFBOARD (PX4 needs > 2 Hz; observed scripts used 50)
RESUME_STREAM_RATE_HZ = 100.0  # the position loop's own rate
MAX_SPOOLUP_WAIT_S = 5.0  # COM_SPOOLUP_TIME's own maximum
SILENT_LINK_S = 0.2  # a vehicle streaming 250 Hz telemetry that says nothing this long is gone
MIN_HOVER_LEARN_S = 3.0  # flight time the estimate needs before it is applied at an arming


class Px4ModeControl(Px4Setpoints):
    """A layer of :class:`drivers.px4_backend.Px4Backend` (see the module docstring)."""

    async def _wait_state(
        self, link: VehicleLink, pred: Callable[[Any], bool], timeout_s: float
    ) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            if pred(link.state):
                return True
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(STATE_POLL_S)

    def _idle_attitude(self, thrust_norm: float) -> Attitude:
        imu = self.imu.get()
        yaw = imu.yaw_rad if imu is not None else 0.0
        return Attitude(0.0, 0.0, yaw * RAD_TO_DEG, thrust_norm)

    async def _prestream(
        self, att: Attitude, seconds: float | None = None, rate_hz: float = PRESTREAM_RATE_HZ
    ) -> None:
        assert self._offboard is not None
        n = max(1, int(round((self.offboard_prestream_s if seconds is None else seconds) * rate_hz)))
        for i in range(n):
            await self._offboard.set_attitude(att)
            if i + 1 < n:
                await asyncio.sleep(1.0 / rate_hz)

    async def _start_offboard(self, link: VehicleLink) -> None:
        assert self._offboard is not None
        since = time.monotonic()
        try:
            await self._mavsdk_call(self._offboard.start())
        except OffboardError as exc:
            raise await self._rejected(
                "offboard", mavlink2.MAV_CMD_DO_SET_MODE, since, exc.result.name
            ) from exc
        except TimeoutError as exc:
            raise await self._rejected("offboard", mavlink2.MAV_CMD_DO_SET_MODE, since, "TIMEOUT") from exc
        if not await self._wait_state(link, lambda s: s.mode is Px4Mode.OFFBOARD, self.confirm_timeout_s):
            raise await self._rejected(
                "offboard",
                mavlink2.MAV_CMD_DO_SET_MODE,
                since,
                "ACCEPTED",
                f"heartbeat still {link.state.mode_name} after {self.confirm_timeout_s:g} s",
            )

    async def _spool_up(self, link: VehicleLink, spoolup_s: float) -> None:
        """Stream idle until PX4's COM_SPOOLUP_TIME has passed since arming.

        PX4 ignores the setpoints for that long after arming
        (docs/px4.md#px4-v115-offboard-behaviour); waiting here means the stack's take-off (and its
        mission clock) starts when PX4 flies them.
        """
        assert self._offboard is not None
        idle = self._idle_attitude(0.0)
        end = time.monotonic() + max(0.0, min(spoolup_s, MAX_SPOOLUP_WAIT_S))
        while time.monotonic() < end:
            s = link.state
            if not (s.armed and s.mode is Px4Mode.OFFBOARD):
                raise CommandRejected(
                    "arm",
                    "NOT_CONFIRMED",
                    f"vehicle {s.mode_name}, {'armed' if s.armed else 'disarmed'} during spool-up",
                )
            await self._offboard.set_attitude(idle)
            await asyncio.sleep(max(0.0, min(1.0 / PRESTREAM_RATE_HZ, end - time.monotonic())))

    async def arm(self) -> None:
        """Check PX4's parameters, stream setpoints, enter OFFBOARD, arm: each confirmed on the heartbeat.

        Raises
        ------
        PreArmCheckFailed
            A parameter would not give the loss/override behaviour this stack assumes, or the
            hover thrust is unknown.
        CommandRejected
            OFFBOARD or arming was refused or timed out (``result`` is the vehicle's MAV_RESULT).
        LinkLost
            No link to the vehicle.
        """
        link = self._require()
        assert self._action is not None
        st = link.state
        if st.armed and st.mode is Px4Mode.OFFBOARD and link.gate is Gate.ENGAGED:
            return
        names: tuple[str, ...] = OFFBOARD_CHECK_PARAMS if self.check_params else ()
        if self._hover_prior is None:
            names = names + ("MPC_THR_HOVER",)
        if self.wait_spoolup:
            names = names + ("COM_SPOOLUP_TIME",)
        values = await self._read_params(names)
        if self.check_params:
            self.param_findings = check_offboard_params(
                values, position_source=self.position_source, strict=self.strict_params
            )
            refused = [f for f in self.param_findings if f.verdict == "refuse"]
            for f in self.param_findings:
                if f.verdict == "warn":
                    self._event("px4_param_warning", f"{f.name}={f.value:g}: {f.reason}")
            if refused:
                detail = "; ".join(f"{f.name}={f.value}: {f.reason}" for f in refused)
                self._event("px4_param_refused", detail)
                raise PreArmCheckFailed("px4_params", detail)
        if self._hover_prior is None:
            h = values.get("MPC_THR_HOVER")
            if h is None or not 0.05 <= h <= 0.95:
                raise PreArmCheckFailed("px4_hover_thrust", f"MPC_THR_HOVER unreadable or implausible ({h})")
            self._hover_prior = h
            self.hover = HoverThrustEstimator(h)
            self.hover_applied_norm = h
            self._event("px4_hover_thrust", f"prior {h:.3f} from MPC_THR_HOVER")
        est = self.hover
        if est is not None and not self.hover_thrust_online and est.airborne_s >= MIN_HOVER_LEARN_S:
            if self.hover_applied_norm is None or abs(est.value - self.hover_applied_norm) >= 1e-4:
                self._event(
                    "px4_hover_thrust",
                    f"applying {est.value:.3f} learned in flight (was {self.hover_applied_norm})",
                )
            self.hover_applied_norm = est.value
        link.prestream()
        try:
            await self._prestream(self._idle_attitude(0.0))
            if link.state.mode is not Px4Mode.OFFBOARD:
                await self._start_offboard(link)
            since = await self._arm_disarm_call("arm", self._action.arm())
            ok = await self._wait_state(
                link, lambda s: s.armed and s.mode is Px4Mode.OFFBOARD, self.confirm_timeout_s
            )
            if not ok:
                s = link.state
                raise await self._rejected(
                    "arm",
                    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                    since,
                    "ACCEPTED",
                    f"heartbeat shows {'armed' if s.armed else 'disarmed'} {s.mode_name} "
                    f"after {self.confirm_timeout_s:g} s",
                )
            if self.wait_spoolup:
                await self._spool_up(
                    link, values.get("COM_SPOOLUP_TIME", PX4_PARAMS["COM_SPOOLUP_TIME"].default)
                )
        except BaseException:
            link.close_gate("arming failed")
            raise
        link.engage(time.monotonic())
        self._event(
            "px4_engaged", f"armed in OFFBOARD, flying our setpoints ({self.position_source} position source)"
        )

    async def disarm(self) -> None:
        """Disarm (PX4 refuses in the air: CommandRejected with its TEMPORARILY_REJECTED)."""
        link = self._link
        if link is None or self._action is None:
            return
        if not link.state.connected:
            link.close_gate("link lost")
            raise LinkLost(f"PX4 link lost ({self.url}): cannot disarm")
        if not link.state.armed:
            link.close_gate("disarmed")
            return
        since = await self._arm_disarm_call("disarm", self._action.disarm())
        if not await self._wait_state(link, lambda s: not s.armed, self.confirm_timeout_s):
            raise await self._rejected(
                "disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, since, "ACCEPTED", "heartbeat still armed"
            )
        link.close_gate("disarmed")
        self._event("px4_disarmed", link.state.mode_name)

    async def release_control(self) -> None:
        """Stop commanding at once and take the vehicle out of OFFBOARD down the fallback chain.

        Bounded by ``confirm_timeout_s``. Raises CommandRejected when the vehicle answers but no
        fallback mode was accepted, LinkLost when it does not answer because it went silent.
        """
        link = self._link
        if link is None:
            return
        link.close_gate("released")
        st = link.state
        if not st.connected or not st.armed or st.mode is not Px4Mode.OFFBOARD:
            return
        fut = link.request_modes(self.fallback_chain, "release_control")
        deadline = time.monotonic() + self.confirm_timeout_s
        while not fut.done():
            silent_s = time.monotonic() - link.state.rx_s
            if silent_s > SILENT_LINK_S:
                raise LinkLost(f"PX4 link lost ({self.url}): no frame for {silent_s * 1e3:.0f} ms")
            if time.monotonic() > deadline:
                raise CommandRejected("release_control", "TIMEOUT", f"vehicle still {link.state.mode_name}")
            await asyncio.sleep(STATE_POLL_S)
        try:
            mode = fut.result()
        except RuntimeError as exc:
            raise CommandRejected("release_control", "REFUSED", str(exc)) from exc
        self._event("px4_released", f"vehicle now {mode}")

    async def resume_control(self) -> None:
        """Re-enter OFFBOARD after a release, or after a pilot takeover once the pilot has flipped
        the offboard switch back (PILOT_HAS_CONTROL while they have not)."""
        link = self._require()
        st = link.state
        if link.gate is Gate.ENGAGED and st.mode is Px4Mode.OFFBOARD:
            return
        if not st.armed:
            raise CommandRejected("resume_control", "NOT_ARMED", st.mode_name)
        if link.pilot_override:
            raise CommandRejected("resume_control", "PILOT_HAS_CONTROL", st.mode_name)
        hover = self._hover_norm()
        imu = self.imu.get()
        att = (
            Attitude(imu.roll_rad * RAD_TO_DEG, imu.pitch_rad * RAD_TO_DEG, imu.yaw_rad * RAD_TO_DEG, hover)
            if imu
            else self._idle_attitude(hover)
        )
        link.prestream()
        try:
            # short and fast: the runtime awaits this inside its position loop (0.1 s stall limit)
            await self._prestream(att, self.resume_prestream_s, RESUME_STREAM_RATE_HZ)
            await self._start_offboard(link)
        except BaseException:
            link.close_gate("resume failed")
            raise
        link.engage(time.monotonic())
        self._event("px4_resumed", "OFFBOARD")
