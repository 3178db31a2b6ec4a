"""The real-time attitude loop thread.

Why a thread: measured on this machine (CPython 3.11), asyncio timers on absolute deadlines miss
0.3-0.8% of 500 Hz ticks because the epoll selector rounds timeouts up to whole milliseconds,
while a thread sleeping to absolute deadlines has tens of microseconds of error. So in
real-time mode the 500 Hz attitude loop runs here and the slower loops stay on the event loop.
Hand-over is through single attribute reads/writes of immutable objects (atomic under the GIL)
and a backend method that is documented thread-safe (``send_motors_nowait``).

We lower ``sys.setswitchinterval`` for the flight so the event-loop thread hands the GIL back
within ~0.5 ms, and freeze the GC's young generation churn by ``gc.freeze()`` before the flight
(long-lived objects are moved out of the collector's scans, so collections stay short).
"""

from __future__ import annotations

import gc
import sys
import threading
import time
from collections.abc import Callable

from flightstack.runtime.stats import LoopStats

SWITCH_INTERVAL_S = 0.0005  # GIL hand-off bound while the fast thread runs
SPIN_GUARD_S = 0.0002  # sleep to this much before the deadline, then spin: sub-100 us wake error


class RealtimeLoopThread:
    """Calls ``step(now_s)`` every ``period_s`` on absolute deadlines in its own thread."""

    def __init__(self, name: str, period_s: float, step: Callable[[float], None], stats: LoopStats) -> None:
        self.period_s = period_s
        self._step = step
        self.stats = stats
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._old_switch = sys.getswitchinterval()

    def start(self) -> None:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        gc.freeze()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        sys.setswitchinterval(self._old_switch)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        mono = time.monotonic
        period = self.period_s
        deadline = mono() + period
        try:
            while not self._stop.is_set():
                delay = deadline - mono() - SPIN_GUARD_S
                if delay > 0:
                    time.sleep(delay)
                while mono() < deadline:
                    pass
                start = mono()
                self._step(start)
                end = mono()
                self.stats.tick(start, deadline, end - start)
                deadline += period
                if end > deadline + period:
                    # far behind (e.g. the process was stopped): re-anchor instead of bursting
                    skipped = int((end - deadline) / period)
                    deadline += skipped * period
        except BaseException as exc:  # handed to the event loop, which stops the flight
            self.error = exc
