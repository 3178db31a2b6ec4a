"""The one-line status the flight prints to stderr (``run --status``), at most every
``STATUS_PERIOD_S`` of wall time."""

from __future__ import annotations

import math
import sys
import time

from flightstack.core.types import Reference, StateEstimate
from flightstack.runtime.stats import LoopStats
from flightstack.runtime.timing import STATUS_PERIOD_S


class StatusLine:
    """Mode, position, tracking error, loop rates and flow quality, rewritten in place."""

    __slots__ = ("att_stats", "pos_stats", "_last_wall")

    def __init__(self, att_stats: LoopStats, pos_stats: LoopStats) -> None:
        self.att_stats = att_stats
        self.pos_stats = pos_stats
        self._last_wall = 0.0

    def show(self, mt: float, mode: str, ref: Reference, est: StateEstimate) -> None:
        """Rewrite the line unless it was written less than ``STATUS_PERIOD_S`` ago."""
        wall = time.monotonic()
        if wall - self._last_wall < STATUS_PERIOD_S:
            return
        self._last_wall = wall
        ex = ref.x_m - est.x_m
        ey = ref.y_m - est.y_m
        ez = ref.z_m - est.z_m
        sys.stderr.write(
            f"\r t={mt:6.1f}s {mode:<9} pos=({est.x_m:+.2f},{est.y_m:+.2f},{est.z_m:+.2f}) m "
            f"err={math.sqrt(ex * ex + ey * ey + ez * ez):.3f} m att={self.att_stats.rate_hz():4.0f}Hz "
            f"pos={self.pos_stats.rate_hz():4.0f}Hz q={est.flow_quality:3d}  "
        )
        sys.stderr.flush()

    @staticmethod
    def end() -> None:
        """End the line (the flight is over)."""
        sys.stderr.write("\n")
