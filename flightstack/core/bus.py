"""Latest-value mailboxes between loops (uORB style): a reader always gets the newest sample,
never a backlog. Safe to publish from another thread via ``publish_threadsafe``."""

from __future__ import annotations

import asyncio
from typing import Generic, TypeVar

T = TypeVar("T")


class Latest(Generic[T]):
    __slots__ = ("_value", "seq", "_waiters", "_loop")

    def __init__(self) -> None:
        self._value: T | None = None
        self.seq = 0
        self._waiters: list[asyncio.Future[None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None

    def publish(self, value: T) -> None:
        self._value = value
        self.seq += 1
        if self._waiters:
            waiters, self._waiters = self._waiters, []
            for w in waiters:
                if not w.done():
                    w.set_result(None)

    def publish_threadsafe(self, value: T) -> None:
        """Publish from a non-event-loop thread (e.g. the real-time attitude thread)."""
        loop = self._loop
        if loop is None or not self._waiters:
            # nobody awaits: plain assignment is atomic under the GIL
            self._value = value
            self.seq += 1
            return
        loop.call_soon_threadsafe(self.publish, value)

    def get(self) -> T | None:
        return self._value

    async def wait_newer(self, seq: int) -> T:
        """Wait until a value newer than ``seq`` is published and return it."""
        while self.seq <= seq or self._value is None:
            loop = asyncio.get_running_loop()
            self._loop = loop
            fut: asyncio.Future[None] = loop.create_future()
            self._waiters.append(fut)
            await fut
        assert self._value is not None
        return self._value
