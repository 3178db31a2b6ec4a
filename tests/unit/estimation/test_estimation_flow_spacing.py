"""Flow samples that do not tile time (issue 15 item 7).

On a PX4 SITL the paper estimator's position grew 0.72 x its own velocity. A PX4FLOW's
integration time is the time since its previous message, but a sample lost on the way, one
overwritten in the runtime's newest-value mailbox (the PX4 backend's IMU, from ATTITUDE at about
99 Hz, clocks the estimator feed, while the flow comes at 100 Hz), or a source whose integration
covers only part of the interval leaves time that no sample accounts for. The paper estimator
now advances its position by the flow velocity over the time since the previous sample it saw.
"""

from __future__ import annotations

import pytest

from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import make_estimator

G = 9.80665
H_M = 0.7
V_M_S = 0.5  # forward


def _fly(mode: str, *, coverage: float = 1.0, drop_every: int = 0, gap: tuple[float, float] | None = None,
         seconds: float = 4.0) -> tuple[float, float, float]:
    """Hover at 0.7 m, then move forward at 0.5 m/s for ``seconds``; returns (moved x, vx, time)."""
    est = make_estimator(mode)
    t = 0.0
    est.on_imu(ImuSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -G))
    est.set_on_ground(t, False)
    k = 0
    x0 = None
    t_move = 1.0
    while t < t_move + seconds - 1e-9:
        k += 1
        t = round(k * 0.005, 9)
        est.on_imu(ImuSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -G))
        if k % 20 == 0:
            est.on_range(RangeSample(t, H_M))
        if k % 2:
            continue
        v = V_M_S if t > t_move else 0.0
        if x0 is None and t > t_move:
            x0 = est.estimate(t).x_m
        n = k // 2
        if drop_every and n % drop_every == 0:
            continue  # lost between the camera and the estimator
        if gap is not None and gap[0] <= t < gap[1]:
            continue
        dt = 0.01 * coverage
        est.on_flow(FlowSample(t, dt, 0.0, v / H_M * dt, 0.0, 0.0, 0.0, H_M, 255))
    e = est.estimate(t)
    assert x0 is not None
    return e.x_m - x0, e.vx_m_s, seconds


@pytest.mark.parametrize(("coverage", "drop_every"), [(1.0, 0), (0.72, 0), (1.0, 4), (1.0, 3)])
def test_paper_position_follows_its_velocity_whatever_the_sample_coverage(coverage: float, drop_every: int) -> None:
    moved, vx, s = _fly("paper", coverage=coverage, drop_every=drop_every)
    # before the fix: 0.72 x with coverage 0.72, 0.75 x with every 4th sample lost
    assert vx == pytest.approx(V_M_S, rel=0.02)
    assert moved == pytest.approx(V_M_S * s, rel=0.02), (coverage, drop_every, moved)


def test_fused_position_follows_its_velocity_whatever_the_sample_coverage() -> None:
    full, _, s = _fly("fused")
    for kw in ({"coverage": 0.72}, {"drop_every": 4}):
        moved, vx, _ = _fly("fused", **kw)  # type: ignore[arg-type]
        assert moved == pytest.approx(full, rel=0.03), kw


def test_paper_does_not_extrapolate_across_a_flow_outage() -> None:
    # 0.8 s without flow (longer than flow_max_interval_s): the first sample after it counts for
    # its own integration time only, not for the outage
    moved, _, s = _fly("paper", gap=(2.0, 2.8))
    assert moved == pytest.approx(V_M_S * (s - 0.8), abs=0.03)
