"""The setpoint benchmark runs end to end and reports sane figures (numbers printed, not targets)."""

from __future__ import annotations

import json
import math

import pytest

from drivers.px4_bench import setpoint_rate_and_latency


@pytest.mark.timeout(90)
def test_setpoint_benchmark_reports_rate_and_latency() -> None:
    r = setpoint_rate_and_latency(1.0)
    print(json.dumps(r))
    assert r["latency_samples"] >= 40 and r["lost_paced"] == 0  # every paced setpoint arrived
    assert 0.0 < r["latency_ms_p50"] <= r["latency_ms_p99"] <= r["latency_ms_max"]
    assert math.isfinite(r["latency_ms_max"])
    assert r["paced_rate_hz"] == pytest.approx(100.0, rel=0.1)
    assert r["setpoint_rate_hz"] > r["paced_rate_hz"]  # back to back beats the position loop's rate
    assert r["rx_attitude_hz"] > 150
