"""Estimator integrity (issue 14, item 4): lock-out resets, spike rejection, named monitors, events.

A small vertical-and-north kinematic truth drives consistent IMU, flow, sonar and thrust samples
(level attitude: any north acceleration is an external force the thrust cannot produce). Each
test injects one fault and checks the monitor or reset that must catch it; each would fail with
that monitor or reset removed (the nominal flight checks that none trips without a fault).
"""

from __future__ import annotations

import math

import pytest

from flightstack.core.types import FlowSample, ImuSample, RangeSample
from flightstack.estimation import make_estimator
from flightstack.estimation.estimator import EVENT_INTEGRITY, EVENT_RESET, INTEGRITY_REASONS

G = 9.80665
M_KG = 0.675
MODES = ("paper", "fused")
DT_S = 0.005  # IMU 200 Hz; flow every 2nd step (100 Hz), sonar every 20th (10 Hz), thrust every 2nd


class Sim:
    """Truth: height ``h`` (up), north ``x``; ``a_up``/``a_x`` are set by the test."""

    def __init__(self, mode: str, **over: object) -> None:
        self.est = make_estimator(mode, **over)
        self.t = 0.0
        self.k = 0
        self.h = self.vh = self.a_up = 0.0
        self.x = self.vx = self.a_x = 0.0
        self.est.set_on_ground(0.0, True)
        self.run(1.0, airborne=False)
        self.est.reset_xy(self.t)
        self.est.set_on_ground(self.t, False)

    def step(self, *, airborne: bool = True, sonar_m: float | None = None, flow_q: int = 255,
             flow_vx_m_s: float | None = None, flow: bool = True, thrust: bool = True) -> None:
        self.t = round(self.t + DT_S, 9)
        self.k += 1
        if airborne:
            self.vh += self.a_up * DT_S
            self.h = max(self.h + self.vh * DT_S, 0.0)
            self.vx += self.a_x * DT_S
            self.x += self.vx * DT_S
        t, est = self.t, self.est
        est.on_imu(ImuSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.a_x, 0.0, -(G + self.a_up)))
        if airborne and thrust and self.k % 2 == 0:
            est.on_thrust(t, M_KG * (G + self.a_up), M_KG)
        if flow and self.k % 2 == 0:
            d = max(self.h, 0.05)
            vx = self.vx if flow_vx_m_s is None else flow_vx_m_s
            q = flow_q if self.h > 0.1 else 0
            est.on_flow(FlowSample(t, 0.01, 0.0, vx / d * 0.01 if q else 0.0, 0.0, 0.0, 0.0, d, q))
        if self.k % 20 == 0:
            r = self.h if sonar_m is None else sonar_m
            est.on_range(RangeSample(t, r if r >= 0.3 else 0.25))

    def run(self, seconds: float, **kw: object) -> None:
        for _ in range(int(round(seconds / DT_S))):
            self.step(**kw)  # type: ignore[arg-type]

    def take_off(self, h_m: float = 0.8) -> Sim:
        """Climb to ``h_m`` (1 m/s^2 up, then down), then hover 2 s."""
        t_half = math.sqrt(h_m / 1.0)
        self.a_up = 1.0
        self.run(t_half)
        self.a_up = -1.0
        self.run(t_half)
        self.a_up, self.vh = 0.0, 0.0
        self.run(2.0)
        return self


def _names(events: list[tuple[float, str, str]], name: str) -> list[str]:
    return [d for _, n, d in events if n == name]


@pytest.mark.parametrize("mode", MODES)
def test_nominal_flight_keeps_integrity_and_records_no_event(mode: str) -> None:
    # given a take-off, a hover with a climb and a descent (the sonar and flow right)
    s = Sim(mode).take_off()
    for a in (0.8, -0.8, 0.0, -0.8, 0.8, 0.0):
        s.a_up = a
        s.run(0.5)
    s.run(3.0)
    e = s.est.estimate(s.t)
    # then no monitor trips and nothing is reset, and the margins are real numbers below 1
    assert e.integrity == "" and e.healthy, e.reason
    assert s.est.take_events() == []
    peaks = s.est.integrity_peaks()
    assert set(peaks) == set(INTEGRITY_REASONS)
    assert all(0.0 <= v < 0.6 for v in peaks.values()), peaks
    assert peaks["kinematics"] > 0.0 and peaks["sonar_vs_thrust"] > 0.0


@pytest.mark.parametrize("mode", MODES)
def test_a_single_sonar_spike_does_not_capture_height_reproducer_2(mode: str) -> None:
    # given a descent at 0.3 m/s from 1.2 m (reproducer 2: paper mode took one reading 0.1 m
    # high, inside its 0.1 m gate, its z_dot swung to a climb and every true reading after it
    # was rejected: the vehicle fell from 1.2 m)
    s = Sim(mode).take_off(1.2)
    s.a_up = -0.6
    s.run(0.5)
    s.a_up = 0.0
    worst = 0.0
    for i in range(30):  # 0.8 s more at -0.3 m/s, a 0.5 s stop, hover: 30 sonar readings
        if i == 8:
            s.a_up = 0.6
        if i == 13:
            s.a_up, s.vh = 0.0, 0.0
        spike = s.h + 0.09 if i == 3 else None
        for _ in range(20):
            s.step(sonar_m=spike)
            worst = max(worst, abs(-s.est.estimate(s.t).z_m - s.h))
    # then the height never leaves the truth by 0.1 m and the flight keeps its integrity
    assert worst < 0.1, worst
    assert s.est.estimate(s.t).integrity == ""
    assert _names(s.est.take_events(), EVENT_RESET) == []


@pytest.mark.parametrize("mode", MODES)
def test_gate_lockout_resets_height_after_the_fusion_timeout(mode: str) -> None:
    # given readings that all disagree with the filter by 0.4-0.6 m and with each other by 0.2 m
    # (no consistent step the outlier counter would take): without thrust, so only the reset acts
    s = Sim(mode).take_off()
    h0 = s.h
    for i in range(8):
        r = h0 + (0.4 if i % 2 else 0.6)
        for _ in range(20):
            s.step(sonar_m=r, thrust=False)
    # then the gate does not lock the sonar out: after 0.5 s the height is reset to the readings
    ev = s.est.take_events()
    resets = _names(ev, EVENT_RESET)
    assert resets and resets[0].startswith("height: no reading fused for"), ev
    assert s.est.stats()["range_timeout_resets"] >= 1
    assert abs(-s.est.estimate(s.t).z_m - (h0 + 0.5)) < 0.12


@pytest.mark.parametrize("mode", MODES)
def test_innovation_monitor_trips_on_a_sonar_noisier_than_its_model(mode: str) -> None:
    s = Sim(mode).take_off()
    k = 0
    for _ in range(30):
        k += 1
        r = s.h + (0.035 if k % 2 else -0.035)  # about 3 sigma of the innovation, every reading
        for _ in range(20):
            s.step(sonar_m=r, thrust=False)
    e = s.est.estimate(s.t)
    assert e.integrity == "innovation" and not e.healthy and e.reason == "integrity_innovation"
    det = _names(s.est.take_events(), EVENT_INTEGRITY)
    assert len(det) == 1 and det[0].startswith("innovation: sonar mean normalised innovation")


@pytest.mark.parametrize("mode", MODES)
def test_flow_vs_imu_trips_when_flow_accelerates_and_the_imu_does_not(mode: str) -> None:
    s = Sim(mode).take_off()
    v = 0.0
    for _ in range(300):  # 1.5 s of flow saying 1.5 m/s^2 north, IMU and thrust saying hover
        v += 1.5 * DT_S
        s.step(flow_vx_m_s=v)
    assert s.est.estimate(s.t).integrity == "flow_vs_imu"
    assert _names(s.est.take_events(), EVENT_INTEGRITY)[0].startswith("flow_vs_imu:")


@pytest.mark.parametrize("mode", MODES)
def test_sonar_vs_thrust_trips_on_a_height_jump_thrust_cannot_explain(mode: str) -> None:
    s = Sim(mode).take_off()
    h0 = s.h
    s.run(0.6, sonar_m=h0 + 0.5)
    assert s.est.estimate(s.t).integrity == "sonar_vs_thrust"
    ev = _names(s.est.take_events(), EVENT_INTEGRITY)
    assert ev[0].startswith("sonar_vs_thrust: sonar height")


@pytest.mark.parametrize("mode", MODES)
def test_variance_growth_trips_when_flow_stays_away(mode: str) -> None:
    s = Sim(mode).take_off()
    s.run(12.0, flow=False)
    e = s.est.estimate(s.t)
    assert e.integrity == "variance_growth"
    assert "horizontal position 1-sigma" in _names(s.est.take_events(), EVENT_INTEGRITY)[0]


@pytest.mark.parametrize("mode", MODES)
def test_kinematics_trips_within_1s_of_a_push_thrust_and_tilt_cannot_produce_reproducer_4(mode: str) -> None:
    # given 10 N north on the 0.675 kg vehicle, level (reproducer 4), flow lost to its rate limit
    s = Sim(mode).take_off()
    t_push = s.t
    s.a_x = 10.0 / M_KG
    tripped_at = None
    while s.t < t_push + 2.0 and tripped_at is None:
        s.step(flow_q=0)
        if s.est.estimate(s.t).integrity:
            tripped_at = s.t
    assert tripped_at is not None and tripped_at - t_push < 1.0
    assert s.est.estimate(s.t).integrity == "kinematics"


def test_lockout_trips_when_resets_do_not_hold() -> None:
    # given a sonar jumping between two plateaus every 0.6 s (each consistent, so each is taken by a
    # reset after five readings), without thrust so that sonar_vs_thrust does not see it
    s = Sim("fused").take_off()
    h0 = s.h
    s.run(0.5, thrust=False)
    for i in range(4):
        s.run(0.6, sonar_m=h0 + (0.5 if i % 2 == 0 else 0.0), thrust=False)
    ev = s.est.take_events()
    assert len(_names(ev, EVENT_RESET)) >= 3
    assert s.est.estimate(s.t).integrity == "lockout"
    assert _names(ev, EVENT_INTEGRITY)[0].startswith("lockout: 3 resets")


def test_take_events_clears_and_integrity_latches_until_on_ground() -> None:
    s = Sim("paper").take_off()
    s.run(0.6, sonar_m=s.h + 0.5)
    ev = s.est.take_events()
    assert ev and all(isinstance(t, float) and n in (EVENT_RESET, EVENT_INTEGRITY) for t, n, _ in ev)
    assert s.est.take_events() == []
    s.run(2.0)  # the sonar is right again: the failure stays latched for this flight
    assert s.est.estimate(s.t).integrity == "sonar_vs_thrust"
    s.est.set_on_ground(s.t, True)
    assert s.est.estimate(s.t).integrity == ""
