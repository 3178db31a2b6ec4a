"""The fault campaign in make test: every fault kind x phase (take-off, hover, manoeuvre,
landing) x estimator (paper, fused) x position law (ude, pid), 224 lockstep flights
(fault_campaign.py). Each must end on the ground disarmed, keep its truth within the fence plus
1 m, touch down at <= 1 m/s (a motor fault may exceed it, then it is recorded), never disarm in
the air, end in bounded time and leave a complete log. docs/safety.md has the measured matrix."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.safety.fault_campaign import Case, all_cases, fly


@pytest.mark.parametrize("case", all_cases(), ids=lambda c: c.name)
def test_fault_campaign_flight_is_not_lost(case: Case, tmp_path: Path) -> None:
    r = fly(case, tmp_path)
    assert not r.disarmed_in_air, r.message
    assert r.survived, f"{case.name}: {'; '.join(r.problems)} ({r.message})"
    # a fault must never pass unnoticed as a clean mission when it hurt the flight
    if r.exit_code == 0:
        assert r.max_outside_fence_m == 0.0 and r.touchdown_m_s <= 1.0
