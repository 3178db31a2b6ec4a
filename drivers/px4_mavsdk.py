"""The PX4 backend's MAVSDK calls: bounded awaits, parameter reads, refusals with the vehicle's own
answer, and shutdown (a mixin of :class:`drivers.px4_backend.Px4Backend`, split from it).

MAVSDK 4.x runs each call on the event loop's default executor; see ``_mavsdk_call`` for why
every call is a task kept until ``close()``.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from mavsdk import LogLevel, log_subscribe
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.param import ParamError

from drivers.px4_base import Px4BackendBase
from drivers.px4_params import PX4_PARAMS
from drivers.px4_watchdog import mavlink2
from flightstack.core.errors import CommandRejected

log = logging.getLogger("drivers.px4_backend")

STATE_POLL_S = 0.005  # heartbeat-confirmation polling
MAVSDK_DRAIN_S = 4.0  # close() waits this long for MAVSDK calls in flight (its retries take ~3 s)
STATUSTEXT_WAIT_S = 0.05  # how long a refusal waits for the vehicle's reason text


def _result_name(result: int) -> str:
    enum = mavlink2.enums["MAV_RESULT"].get(result)
    return enum.name.removeprefix("MAV_RESULT_") if enum is not None else f"MAV_RESULT({result})"


def _mavsdk_log(level: LogLevel, message: str, file: str | None, line: int) -> bool:
    py_level = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO}.get(
        level, logging.WARNING
    )
    logging.getLogger("mavsdk").log(py_level, "%s", message)
    return True  # MAVSDK's own printing off: its output goes through logging


_mavsdk_log_routed = False


def route_mavsdk_log() -> None:
    """Send MAVSDK's own log output through :mod:`logging` (once per process)."""
    global _mavsdk_log_routed
    if not _mavsdk_log_routed:
        log_subscribe(_mavsdk_log)
        _mavsdk_log_routed = True


def _retrieve(task: asyncio.Future[Any]) -> None:
    if not task.cancelled():
        task.exception()  # consumed: an abandoned call's error is not worth a warning at exit


class Px4MavsdkCalls(Px4BackendBase):
    """A layer of :class:`drivers.px4_backend.Px4Backend` (see the module docstring)."""

    async def _teardown(self) -> None:
        if self._inflight:  # let MAVSDK finish what it is doing (its own timeouts bound it)
            _, pending = await asyncio.wait(set(self._inflight), timeout=MAVSDK_DRAIN_S)
            for task in pending:
                task.add_done_callback(_retrieve)
            if pending:
                log.warning("%d MAVSDK call(s) still running at close", len(pending))
        for plugin in (self._action, self._offboard, self._param):
            if plugin is not None:
                plugin.destroy()
        self._action = self._offboard = self._param = None
        self._sync_offboard = None
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            loop = asyncio.get_running_loop()
            try:
                async with asyncio.timeout(2.0):
                    await loop.run_in_executor(None, m.destroy)
            except TimeoutError:
                log.warning("MAVSDK did not shut down within 2 s")
        link, self._link = self._link, None
        if link is not None:
            link.stop()
            self._last_link_stats = link.stats()  # link_stats() after close still reports the link

    async def _rejected(
        self, command: str, mav_cmd: int, since_s: float, mavsdk_result: str, extra: str = ""
    ) -> CommandRejected:
        """The error for a refused command: the vehicle's own MAV_RESULT and STATUSTEXT."""
        link = self._link
        raw = link.ack_since(mav_cmd, since_s) if link is not None else None
        result = _result_name(raw) if raw is not None else mavsdk_result
        texts = link.statustexts_since(since_s) if link is not None else []
        deadline = time.monotonic() + STATUSTEXT_WAIT_S
        while link is not None and raw is not None and not texts and time.monotonic() < deadline:
            await asyncio.sleep(STATE_POLL_S)  # PX4 may send its reason just after the ACK
            texts = link.statustexts_since(since_s)
        parts = [f"mavsdk {mavsdk_result}"] + ([extra] if extra else []) + texts
        return CommandRejected(command, result, "; ".join(parts))

    async def _arm_disarm_call(self, command: str, coro: Any) -> float:
        """Run MAVSDK's arm or disarm; a refusal or timeout raises CommandRejected with the
        vehicle's own answer. Returns the time the command went out (for later refusals)."""
        since = time.monotonic()
        mav_cmd = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        try:
            await self._mavsdk_call(coro)
        except ActionError as exc:
            raise await self._rejected(command, mav_cmd, since, exc.result.name) from exc
        except TimeoutError as exc:
            raise await self._rejected(command, mav_cmd, since, "TIMEOUT") from exc
        return since

    async def _mavsdk_call(self, coro: Any) -> Any:
        """Await one blocking MAVSDK call, giving up after ``command_timeout_s``.

        MAVSDK runs each call on the event loop's default executor; a call we stop waiting for
        keeps its thread until MAVSDK's own timeout ends it, and after ``Mavsdk.destroy()`` it
        would never return (the process would then hang at exit). So the call runs as a task
        kept in ``_inflight``, and ``close()`` waits for those before destroying MAVSDK.
        """
        task = asyncio.ensure_future(coro)  # bounded by MAVSDK's own timeouts; drained in close()
        self._inflight.add(task)
        task.add_done_callback(self._inflight.discard)
        done, _ = await asyncio.wait({task}, timeout=self.command_timeout_s)
        if not done:
            task.add_done_callback(_retrieve)
            raise TimeoutError(f"MAVSDK call did not return within {self.command_timeout_s:g} s")
        return task.result()

    async def _read_param(self, name: str) -> float:
        assert self._param is not None
        spec = PX4_PARAMS[name]
        if spec.is_int:
            return float(await self._mavsdk_call(self._param.get_param_int(name)))
        return float(await self._mavsdk_call(self._param.get_param_float(name)))

    async def _read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        out: dict[str, float] = {}
        for name in names:
            try:
                out[name] = await self._read_param(name)
            except (ParamError, TimeoutError) as exc:
                result = getattr(exc, "result", None)
                self._event(
                    "px4_param_unreadable", f"{name}: {result.name if result is not None else 'TIMEOUT'}"
                )
                if result is None or result.name == "TIMEOUT":
                    break  # the vehicle does not answer: the rest would time out too, one by one
        self.param_values.update(out)
        return out
