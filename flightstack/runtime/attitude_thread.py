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

Real-time priority and memory locking (issue 19; docs/deploy.md): when configured
(:func:`configure_realtime`: the standby daemon's ``[realtime]`` section, ``run --rt-priority N
--lock-memory``), the thread asks the kernel for ``SCHED_FIFO`` at that priority for itself
(``os.sched_setscheduler(0, ...)`` from inside the thread: on Linux that is the calling thread
only, so the event loop and the link threads keep normal scheduling). Memory is locked by the
caller **before** a flight (:func:`lock_memory_now`: ``mlockall(MCL_CURRENT)`` through ctypes),
never at its start: locking a daemon's ~200 MB of resident pages takes longer than the IMU
staleness limit, and measured on this machine doing it as the flight began made the stack see a
stale IMU at take-off. Only pages resident at the call are locked, not future allocations
(``MCL_FUTURE``): with a locked-memory limit (systemd ``LimitMEMLOCK``) a future allocation past
the limit would fail in flight; the standby daemon locks again after every flight. Either
request may be refused (no ``CAP_SYS_NICE`` / ``LimitRTPRIO`` below the priority, no
``CAP_IPC_LOCK`` / ``LimitMEMLOCK`` below the resident size): the flight runs as before, and
the outcome is a ``realtime`` event (:func:`take_realtime_events`) and a warning.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from flightstack.core.errors import ConfigError
from flightstack.runtime.stats import LoopStats

log = logging.getLogger(__name__)

SWITCH_INTERVAL_S = 0.0005  # GIL hand-off bound while the fast thread runs
SPIN_GUARD_S = 0.0002  # sleep to this much before the deadline, then spin: sub-100 us wake error


MCL_CURRENT = 1  # <sys/mman.h> on Linux (x86, arm, aarch64)
FIFO_PRIORITY_MAX = 99


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """``priority``: SCHED_FIFO priority (1..99) for the attitude thread, None: normal scheduling;
    ``lock_memory``: the caller locks memory before each flight (:func:`lock_memory_now`)."""

    priority: int | None = None
    lock_memory: bool = False


_config = RealtimeConfig()
_events: list[tuple[str, str]] = []
_events_lock = threading.Lock()


def configure_realtime(priority: int | None = None, lock_memory: bool = False) -> RealtimeConfig:
    """Set what every later :class:`RealtimeLoopThread` requests (process-wide). ConfigError on a
    priority outside 1..99."""
    global _config
    if priority is not None and (
        isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= FIFO_PRIORITY_MAX
    ):
        raise ConfigError(
            f"SCHED_FIFO priority must be 1..{FIFO_PRIORITY_MAX}, got {priority!r}", "realtime.priority"
        )
    _config = RealtimeConfig(priority=priority, lock_memory=bool(lock_memory))
    return _config


def realtime_config() -> RealtimeConfig:
    return _config


def take_realtime_events() -> list[tuple[str, str]]:
    """``(kind, detail)`` outcomes of the real-time requests since the last call (kind
    ``realtime``), for the flight's event log; drained."""
    with _events_lock:
        out = list(_events)
        _events.clear()
    return out


def _record(detail: str, *, refused: bool) -> None:
    with _events_lock:
        _events.append(("realtime", detail))
    (log.warning if refused else log.info)("%s", detail)


def request_fifo(priority: int) -> str | None:
    """Ask for SCHED_FIFO at ``priority`` for the calling thread. None when granted, else why not
    (the thread keeps its scheduling)."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"{exc.strerror or exc} (needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority})"
    return None


def lock_memory() -> str | None:
    """mlockall(MCL_CURRENT) for the process. None when granted, else why not."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.mlockall
    except (OSError, AttributeError) as exc:
        return f"mlockall is not available: {exc}"
    if fn(MCL_CURRENT) != 0:
        err = ctypes.get_errno()
        return f"{os.strerror(err)} (needs CAP_IPC_LOCK or an RLIMIT_MEMLOCK above the resident size)"
    return None


def lock_memory_now() -> bool:
    """mlockall(MCL_CURRENT) now, if configured; the outcome is a ``realtime`` event. Call it
    before a flight (it may take a few hundred ms), never from a loop that must keep time.
    Returns whether memory is locked."""
    if not _config.lock_memory:
        return False
    why = lock_memory()
    if why is None:
        _record(f"mlockall(MCL_CURRENT) granted: {_resident_mb():.0f} MB locked", refused=False)
    else:
        _record(f"mlockall refused: {why}; memory not locked", refused=True)
    return why is None


def _resident_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return float("nan")


class RealtimeLoopThread:
    """Calls ``step(now_s)`` every ``period_s`` on absolute deadlines in its own thread.

    With :func:`configure_realtime` set, the thread requests SCHED_FIFO for itself (see the
    module docstring); ``rt_status`` says what was granted."""

    def __init__(self, name: str, period_s: float, step: Callable[[float], None], stats: LoopStats) -> None:
        self.period_s = period_s
        self._step = step
        self.stats = stats
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._old_switch = sys.getswitchinterval()
        self.rt = _config
        #: ``fifo``: True granted, False refused, None not requested
        self.rt_status: dict[str, bool | None] = {"fifo": None}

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

    def _request_priority(self) -> None:
        prio = self.rt.priority
        if prio is None:
            return
        why = request_fifo(prio)
        self.rt_status["fifo"] = why is None
        name = self._thread.name
        if why is None:
            _record(f"SCHED_FIFO priority {prio} granted to the {name} thread", refused=False)
        else:
            _record(f"SCHED_FIFO priority {prio} refused for the {name} thread: {why}", refused=True)

    def _run(self) -> None:
        self._request_priority()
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
