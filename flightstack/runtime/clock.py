"""Flight clocks.

The flight clock is the event loop's own clock (``loop.time()``), so ``asyncio.sleep``,
``asyncio.timeout`` and our deadlines all agree:

- real time: the default loop, ``loop.time()`` is ``time.monotonic()``;
- lockstep: :class:`LockstepEventLoop`, whose clock is virtual. When every task is waiting, the
  selector does not block: it jumps virtual time to the next timer and calls the registered
  advance hooks first (the simulator steps its plant up to that instant). Simulated time
  therefore advances only as fast as the flight stack's loops consume it: a 60 s flight takes as
  long as its computation. Real I/O (sockets, signals' self-pipe) is still polled without
  blocking on every iteration, so a lockstep run can talk to real sockets too.

This is the approach of aiotools' VirtualClock and looptime, done through the public
``SelectorEventLoop(selector=...)`` seam rather than by patching a running loop.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Callable, Mapping
from typing import Any

AdvanceHook = Callable[[float], None]
REAL_POLL_EVERY = 16  # lockstep iterations between polls of the self-pipe alone


class LockstepDeadlock(RuntimeError):
    """Every task waits on something that no timer will ever deliver."""


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector; a blocking ``select`` becomes a jump of virtual time."""

    def __init__(self, clock: LockstepClock) -> None:
        self._real = selectors.DefaultSelector()
        self._clock = clock
        self._n = 0

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        # Poll real I/O without blocking. When only the loop's own self-pipe (signals,
        # call_soon_threadsafe) is registered, polling every REAL_POLL_EVERY-th iteration is
        # enough and saves a syscall per lockstep tick.
        self._n += 1
        if len(self._real.get_map()) > 1 or self._n % REAL_POLL_EVERY == 0 or timeout is None:
            ready = self._real.select(0)
        else:
            ready = []
        if ready or timeout is not None and timeout <= 0:
            return ready
        if timeout is None and self._clock.has_periodic():
            self._clock.advance_to_next_periodic()
            return []
        if timeout is None:
            # Nothing scheduled in virtual time: only real I/O could wake us. Wait a bounded
            # real time for it, then declare a deadlock rather than hang forever.
            ready = self._real.select(self._clock.deadlock_timeout_s)
            if not ready:
                self._clock.deadlocked = True
            return ready
        self._clock.advance_by(timeout)
        return []


class _Periodic:
    __slots__ = ("period_s", "t0_s", "k", "fn", "next_s")

    def __init__(self, period_s: float, t0_s: float, fn: Callable[[float], None]) -> None:
        self.period_s = period_s
        self.t0_s = t0_s
        self.k = 1
        self.fn = fn
        self.next_s = t0_s + period_s


class LockstepClock:
    """Virtual flight time; ``advance_by`` runs the hooks (plant stepping) before time moves.

    Periodic callbacks (``add_periodic``) are the lockstep form of a hardware timer interrupt:
    while virtual time moves, each of their deadlines is stopped at exactly (plant stepped up to
    it, then the callback run), without an event-loop round trip. The runtime uses one for the
    500 Hz attitude loop, owned by a task of the flight's TaskGroup that re-raises anything the
    callback raises.
    """

    def __init__(self, start_s: float = 0.0, deadlock_timeout_s: float = 5.0) -> None:
        self.now_s = start_s
        self.deadlock_timeout_s = deadlock_timeout_s
        self.deadlocked = False
        self._hooks: list[AdvanceHook] = []
        self._periodic: list[_Periodic] = []

    def add_advance_hook(self, hook: AdvanceHook) -> None:
        self._hooks.append(hook)

    def add_periodic(self, period_s: float, t0_s: float, fn: Callable[[float], None]) -> object:
        """Call ``fn(t)`` at t = t0 + k period (k = 1, 2, ...); returns a handle."""
        p = _Periodic(period_s, t0_s, fn)
        self._periodic.append(p)
        return p

    def remove_periodic(self, handle: object) -> None:
        if handle in self._periodic:
            self._periodic.remove(handle)  # type: ignore[arg-type]

    def has_periodic(self) -> bool:
        return bool(self._periodic)

    def _run_hooks(self, t_s: float) -> None:
        for hook in self._hooks:
            hook(t_s)

    def advance_by(self, dt_s: float) -> None:
        target = self.now_s + dt_s
        periodic = self._periodic
        if periodic:
            hooks = self._hooks
            limit = target + 1e-9
            while True:
                p = min(periodic, key=_next_s) if len(periodic) > 1 else periodic[0]
                t = p.next_s
                if t > limit:
                    break
                for hook in hooks:
                    hook(t)
                self.now_s = t
                p.k += 1
                p.next_s = p.t0_s + p.k * p.period_s
                p.fn(t)
                if not periodic:
                    break
                periodic = self._periodic
            if target < self.now_s:
                target = self.now_s
        self._run_hooks(target)
        self.now_s = target

    def advance_to_next_periodic(self) -> None:
        nxt = min(p.next_s for p in self._periodic)
        self.advance_by(max(nxt - self.now_s, 0.0))


def _next_s(p: _Periodic) -> float:
    return p.next_s


class LockstepEventLoop(asyncio.SelectorEventLoop):
    """An event loop whose ``time()`` is a :class:`LockstepClock`."""

    def __init__(self, clock: LockstepClock | None = None) -> None:
        self.lockstep_clock = clock or LockstepClock()
        super().__init__(selector=_VirtualSelector(self.lockstep_clock))
        # Timers are exact in virtual time: no need for the real clock's resolution slack.
        self._clock_resolution = 1e-9

    def time(self) -> float:
        return self.lockstep_clock.now_s


def now_s() -> float:
    """The flight clock (the running loop's time)."""
    return asyncio.get_running_loop().time()


async def sleep_until(t_s: float) -> None:
    """Sleep until the flight clock reaches ``t_s`` (absolute deadline, no drift)."""
    loop = asyncio.get_running_loop()
    delay = t_s - loop.time()
    if delay > 0:
        await asyncio.sleep(delay)
    else:
        await asyncio.sleep(0)
