"""Loop timing statistics: period, overruns, missed deadlines, data age. Bounded memory."""

from __future__ import annotations

import math
from array import array


class LoopStats:
    """Per-loop counters. Period errors are kept in a bounded ring for percentiles.

    A tick is *missed* when it starts after the next tick's deadline (it started more than one
    period late).
    """

    __slots__ = (
        "name",
        "period_s",
        "ticks",
        "missed",
        "overruns",
        "max_age_s",
        "last_tick_s",
        "_ring",
        "_ring_n",
        "_idx",
        "max_exec_s",
        "_first_s",
    )

    def __init__(self, name: str, period_s: float, ring_size: int = 65536) -> None:
        self.name = name
        self.period_s = period_s
        self.ticks = 0
        self.missed = 0
        self.overruns = 0
        self.max_age_s = 0.0
        self.max_exec_s = 0.0
        self.last_tick_s = -math.inf
        self._first_s = math.nan
        self._ring = array("d", bytes(8 * ring_size))
        self._ring_n = ring_size
        self._idx = 0

    def tick(self, start_s: float, deadline_s: float, exec_s: float = 0.0, age_s: float = 0.0) -> None:
        period = self.period_s
        if start_s - deadline_s > period:
            self.missed += 1
        if exec_s > period:
            self.overruns += 1
        ticks = self.ticks
        if ticks == 0:
            self._first_s = start_s
        else:
            idx = self._idx
            self._ring[idx % self._ring_n] = (start_s - self.last_tick_s) - period
            self._idx = idx + 1
        self.ticks = ticks + 1
        self.last_tick_s = start_s
        if age_s > self.max_age_s:
            self.max_age_s = age_s
        if exec_s > self.max_exec_s:
            self.max_exec_s = exec_s

    def rate_hz(self) -> float:
        if self.ticks < 2:
            return 0.0
        return (self.ticks - 1) / max(self.last_tick_s - self._first_s, 1e-9)

    def period_errors_s(self) -> list[float]:
        n = min(self._idx, self._ring_n)
        return list(self._ring[:n])

    def summary(self) -> dict[str, float]:
        errs = sorted(map(abs, self.period_errors_s()))

        def pct(p: float) -> float:
            if not errs:
                return 0.0
            return errs[min(len(errs) - 1, int(p * len(errs)))]

        return {
            "ticks": float(self.ticks),
            "rate_hz": self.rate_hz(),
            "missed": float(self.missed),
            "missed_pct": 100.0 * self.missed / max(self.ticks, 1),
            "overruns": float(self.overruns),
            "period_err_p50_ms": 1e3 * pct(0.50),
            "period_err_p99_ms": 1e3 * pct(0.99),
            "period_err_max_ms": 1e3 * (errs[-1] if errs else 0.0),
            "max_age_ms": 1e3 * self.max_age_s,
            "max_exec_ms": 1e3 * self.max_exec_s,
        }
