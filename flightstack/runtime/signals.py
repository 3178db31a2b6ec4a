"""The flight's process signals: SIGINT lands now (a second one stops through the safe path),
SIGTERM stops, SIGUSR1 hands over to the pilot, SIGUSR2 asks to kill (a second one confirms).

``Flight(install_signals=False)`` installs none of them (the standby daemon owns the signals and
forwards them through ``Flight.operator`` / ``Flight.request_stop``)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight

log = logging.getLogger("flightstack.runtime.app")


class FlightSignals:
    """Signal handlers of one flight (installed for the flight's run, removed after it)."""

    __slots__ = ("flight", "stop_requests", "kill_signals", "_installed")

    def __init__(self, flight: Flight) -> None:
        self.flight = flight
        self.stop_requests = 0
        self.kill_signals = 0
        self._installed: list[signal.Signals] = []

    def install(self, loop: asyncio.AbstractEventLoop) -> None:
        """Install the handlers on ``loop``: POSIX event loops only (the stack targets Linux
        companion computers); a loop run off the main thread cannot take signal handlers
        (RuntimeError/ValueError): they are skipped then."""
        f = self.flight
        handlers: list[tuple[signal.Signals, Callable[[], None]]] = [
            (signal.SIGINT, self.on_sigint),
            (signal.SIGTERM, self.on_sigterm),
            (signal.SIGUSR1, lambda: f.operator("OPERATOR_HAND_OVER")),
            (signal.SIGUSR2, self.on_sigusr2),
        ]
        for sig, handler in handlers if sys.platform != "win32" and f.install_signals else []:
            with contextlib.suppress(RuntimeError, ValueError):
                loop.add_signal_handler(sig, handler)
                self._installed.append(sig)

    def remove(self, loop: asyncio.AbstractEventLoop) -> None:
        for sig in self._installed:
            loop.remove_signal_handler(sig)
        self._installed.clear()

    def on_sigusr2(self) -> None:
        # SIGUSR2 once asks to kill, a second time (within the supervisor's window) confirms
        self.kill_signals += 1
        self.flight.operator("OPERATOR_KILL" if self.kill_signals % 2 == 1 else "OPERATOR_KILL_CONFIRM")

    def on_sigterm(self) -> None:
        self.flight._request_end("stopped by signal", operator="stop")

    def on_sigint(self) -> None:
        f = self.flight
        self.stop_requests += 1
        if self.stop_requests == 1 and f._autonomous and not f._done and f._end is None:
            f._land_requested = True
            f.outcome.operator_stop = "land_now"
            log.warning("SIGINT: landing now (send it again to stop at once through the safe path)")
        else:
            f._request_end("stopped by signal", operator="stop")
