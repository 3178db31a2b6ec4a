"""The AscTec backend's serial I/O threads and its rate meter (split from
:mod:`drivers.asctec_backend`): a reader thread does the blocking reads and parses, a writer
thread does the blocking writes, so the event loop never touches the port.
"""

from __future__ import annotations

import asyncio
import collections
import threading
import time
from collections.abc import Callable
from typing import Any

import serial

RATE_WINDOW_S = 2.0
SERIAL_READ_TIMEOUT_S = 0.02
THREAD_JOIN_TIMEOUT_S = 1.0


class _RateMeter:
    """Events per second over the last ``RATE_WINDOW_S`` (for link_stats, not hot paths)."""

    __slots__ = ("_t", "total")

    def __init__(self) -> None:
        self._t: collections.deque[float] = collections.deque()
        self.total = 0

    def tick(self, t_s: float) -> None:
        self._t.append(t_s)
        self.total += 1
        cut = t_s - RATE_WINDOW_S
        while self._t and self._t[0] < cut:
            self._t.popleft()

    def rate_hz(self, now_s: float) -> float:
        cut = now_s - RATE_WINDOW_S
        while self._t and self._t[0] < cut:
            self._t.popleft()
        n = len(self._t)
        if n < 2:
            return 0.0
        span = max(now_s - self._t[0], self._t[-1] - self._t[0])
        return (n - 1) / span if span > 0 else 0.0


class _Writer(threading.Thread):
    """Blocking writes off the event loop. ``send`` queues control-plane bytes (all delivered, in
    order); ``send_latest`` sets the periodic cycle bytes, replacing any not yet written (a stale
    command is worth nothing; replacements are counted)."""

    def __init__(self, ser: Any, on_error: Callable[[str], None]) -> None:
        super().__init__(name="asctec-writer", daemon=True)
        self._ser = ser
        self._on_error = on_error
        self._cv = threading.Condition()
        self._fifo: collections.deque[bytes] = collections.deque()
        self._latest: bytes | None = None
        self._halt = False
        self.replaced = 0
        self.bytes_written = 0

    def send(self, data: bytes) -> None:
        with self._cv:
            self._fifo.append(data)
            self._cv.notify()

    def send_latest(self, data: bytes) -> None:
        with self._cv:
            if self._latest is not None:
                self.replaced += 1
            self._latest = data
            self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._halt = True
            self._cv.notify()

    def run(self) -> None:
        while True:
            with self._cv:
                while not (self._halt or self._fifo or self._latest is not None):
                    self._cv.wait()
                if self._halt and not self._fifo:
                    return
                chunks = list(self._fifo)
                self._fifo.clear()
                if self._latest is not None:
                    chunks.append(self._latest)
                    self._latest = None
            try:
                data = b"".join(chunks)
                self._ser.write(data)
                self.bytes_written += len(data)
            except (serial.SerialException, OSError, ValueError, TypeError) as exc:
                # TypeError/ValueError: pyserial raises these when the port was closed under us
                self._on_error(f"serial write failed: {exc}")
                return


class _Reader(threading.Thread):
    """Blocking reads off the event loop; parses and hands messages over with call_soon_threadsafe."""

    def __init__(
        self,
        ser: Any,
        parse: Callable[[bytes], list[Any]],
        loop: asyncio.AbstractEventLoop,
        on_messages: Callable[[list[Any], float, int], None],
        on_error: Callable[[str], None],
    ) -> None:
        super().__init__(name="asctec-reader", daemon=True)
        self._ser = ser
        self._parse = parse
        self._loop = loop
        self._on_messages = on_messages
        self._on_error = on_error
        self._halt = threading.Event()
        self.bytes_read = 0

    def stop(self) -> None:
        self._halt.set()

    def _post(self, fn: Callable[..., None], *args: Any) -> bool:
        try:
            self._loop.call_soon_threadsafe(fn, *args)
            return True
        except RuntimeError:  # the loop closed: nobody to tell
            return False

    def run(self) -> None:
        ser = self._ser
        while not self._halt.is_set():
            try:
                n = ser.in_waiting
                data = ser.read(n if n > 0 else 1)
            except (serial.SerialException, OSError, TypeError, ValueError, AttributeError) as exc:
                if not self._halt.is_set():
                    self._post(self._on_error, f"serial read failed: {exc}")
                return
            if not data:
                continue
            t = time.monotonic()
            self.bytes_read += len(data)
            msgs = self._parse(data)
            if msgs and not self._post(self._on_messages, msgs, t, len(data)):
                return
