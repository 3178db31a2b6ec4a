"""Benchmark of the estimator's per-sample cost (what ``flightstack bench`` reports as
``estimator_update_us``).

This is the one module of the package that measures wall time, through ``timeit``'s default
timer (a benchmark harness, not a clock the estimator reads). The estimator itself stays pure.
"""

from __future__ import annotations

import math
import random
import statistics
from timeit import default_timer

from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation.estimator import make_estimator

_G = 9.80665
_DT_S = 0.01
_HOVER_M = 0.7


def _samples(n: int, seed: int) -> tuple[list[ImuSample], list[FlowSample], list[RangeSample]]:
    """A noisy 100 Hz hover stream at 0.7 m (default noise profile), built before timing."""
    rng = random.Random(seed)
    att = math.radians(0.1)
    imu, flow, rng_s = [], [], []
    for k in range(1, n + 1):
        t = k * _DT_S
        imu.append(ImuSample(t, rng.gauss(0.0, att), rng.gauss(0.0, att), rng.gauss(0.0, att),
                             rng.gauss(0.0, 0.005), rng.gauss(0.0, 0.005), rng.gauss(0.0, 0.005),
                             rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05), -_G + rng.gauss(0.0, 0.05)))
        flow.append(FlowSample(t - 0.005, _DT_S, rng.gauss(0.0, 5e-4), rng.gauss(0.0, 5e-4), 2e-5, -2e-5, 0.0,
                               _HOVER_M, 255))
        rng_s.append(RangeSample(t - 0.005, _HOVER_M + rng.gauss(0.0, 0.005)))
    return imu, flow, rng_s


def estimator_update_us(mode: str = "fused", repeats: int = 5, n: int = 20000) -> float:
    """Median wall time of one estimator update pair, in microseconds.

    One *update pair* is ``on_imu`` followed by ``on_flow`` (the runtime's estimator loop at a
    100 Hz flow rate), plus an ``on_range`` on every 10th pair (the 10 Hz sonar), on a noisy
    airborne hover at 0.7 m. ``estimate()`` is not included (a read, about 4 us here). Each repeat
    uses a fresh estimator and ``n`` pairs; the median over ``repeats`` is returned.

    Parameters
    ----------
    mode : str
        ``"paper"`` or ``"fused"``.
    repeats : int
        Number of timed runs.
    n : int
        Update pairs per run.

    Returns
    -------
    float
        Median microseconds per update pair.
    """
    imu, flow, rng_s = _samples(n, seed=1)
    results = []
    for _ in range(max(1, repeats)):
        est = make_estimator(mode, initially_on_ground=False)  # already hovering
        est.on_imu(ImuSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -_G))
        est.on_range(RangeSample(0.0, _HOVER_M))
        on_imu, on_flow, on_range = est.on_imu, est.on_flow, est.on_range
        t0 = default_timer()
        for k in range(n):
            on_imu(imu[k])
            on_flow(flow[k])
            if k % 10 == 0:
                on_range(rng_s[k])
        results.append((default_timer() - t0) / n * 1e6)
    return float(statistics.median(results))
