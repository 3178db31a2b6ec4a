"""The benchmark helper runs and measures something (timing is reported, never asserted)."""

from __future__ import annotations

import math

import pytest

from flightstack.estimation.bench import estimator_update_us


@pytest.mark.parametrize("mode", ["paper", "fused"])
def test_estimator_update_us_returns_a_positive_time(mode: str) -> None:
    us = estimator_update_us(mode=mode, repeats=1, n=500)
    print(f"\nestimator_update_us[{mode}] = {us:.2f} us per on_imu+on_flow pair (n=500, 1 repeat)")
    assert math.isfinite(us) and us > 0.0
