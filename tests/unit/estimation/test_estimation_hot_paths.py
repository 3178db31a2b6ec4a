"""on_imu's one-sum finite check (issue 16 item 6) rejects exactly what the per-value check does:
a large but finite sample whose sum overflows is still taken, any NaN or inf is not."""

from __future__ import annotations

import math

import pytest

from flightstack.core.types import ImuSample
from flightstack.estimation import make_estimator

G = 9.80665


@pytest.mark.parametrize("mode", ["paper", "fused"])
def test_overflowing_but_finite_imu_sample_is_accepted(mode: str) -> None:
    est = make_estimator(mode)
    est.on_imu(ImuSample(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -G))
    # every value finite, their sum is inf
    est.on_imu(ImuSample(0.02, 0.0, 0.0, 0.0, 1e308, 1e308, 0.0, 0.0, 0.0, -G))
    st = est.stats()
    assert st["imu_accepted"] == 2 and st["rejected_nonfinite"] == 0


@pytest.mark.parametrize("slot", range(10))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_any_non_finite_imu_value_is_rejected(slot: int, bad: float) -> None:
    est = make_estimator("fused")
    vals = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -G]
    vals[slot] = bad
    est.on_imu(ImuSample(*vals))
    st = est.stats()
    assert st["rejected_nonfinite"] == 1 and st["imu_accepted"] == 0
