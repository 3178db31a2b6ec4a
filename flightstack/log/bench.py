"""Benchmark of the log writer: cost per ``write_row`` and log size per minute of flight.

``python -m flightstack.log.bench`` prints the figures; ``bench_log_writer`` returns them for
``flightstack bench`` (``log_bytes_per_min``). Timing is measured, never asserted in tests.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from flightstack.log.writer import FlightLog


def bench_log_writer(
    directory: str | Path | None = None,
    *,
    seconds: float = 60.0,
    rate_hz: float = 100.0,
    truth: bool = True,
) -> dict[str, Any]:
    """Write ``seconds`` of flight at ``rate_hz`` rows/s of realistic values and time it.

    Parameters
    ----------
    directory : str | Path, optional
        where to write (a temporary directory by default)
    seconds : float
        flight time to log [s]
    rate_hz : float
        rows per second of flight [Hz]
    truth : bool
        include the truth columns (as on the simulator)

    Returns
    -------
    dict
        ``write_row_us`` (mean), ``write_row_p99_us``, ``log_bytes_per_min``, ``rows``, ``columns``
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(directory or tmp) / "bench.csv"
        log = FlightLog(path, truth=truth)
        n = int(seconds * rate_hz)
        cols = log.columns
        costs: list[float] = []
        for i in range(n):
            t = i / rate_hz
            row: list[float | str | None] = [math.sin(t + k) * 0.123456789 for k in range(len(cols))]
            row[0] = t
            row[log.index("mode")] = "mission"
            if "phase" in cols:
                row[log.index("phase")] = "circle"
            t0 = time.perf_counter()
            log.write_row(row)
            costs.append(time.perf_counter() - t0)
        log.close()
        size = path.stat().st_size
    costs.sort()
    return {
        "write_row_us": statistics.fmean(costs) * 1e6,
        "write_row_p99_us": costs[int(0.99 * (len(costs) - 1))] * 1e6,
        "log_bytes_per_min": size / (seconds / 60.0),
        "rows": n,
        "columns": len(cols),
    }


if __name__ == "__main__":
    for key, value in bench_log_writer().items():
        print(f"{key}: {value:.1f}" if isinstance(value, float) else f"{key}: {value}")
