"""The land detector's stages and the hover-thrust estimator on synthetic samples."""

from __future__ import annotations

import math

from flightstack.core.types import ImuSample, RangeSample
from flightstack.safety.land_detector import G_M_S2, HoverThrustEstimator, LandDetector, LandState

HOVER_N = 8.0
DT = 0.01


def imu(t: float, f_up: float, rate: float = 0.0) -> ImuSample:
    # level: the FRD accelerometer reads -f_up on z
    return ImuSample(t, 0.0, 0.0, 0.0, rate, 0.0, 0.0, 0.0, 0.0, -f_up)


def rng(t: float, d: float) -> RangeSample:
    return RangeSample(t, d)


def run(ld: LandDetector, t0: float, dur: float, *, thrust: float, f_up: float, d: float, vz: float | None = 0.0,
        vehicle: str = "", rate: float = 0.0) -> float:  # fmt: skip
    t = t0
    while t < t0 + dur - 1e-9:
        t += DT
        ld.update(t, imu=imu(t, f_up, rate), thrust_n=thrust, hover_thrust_n=HOVER_N, vz_m_s=vz, z_m=None,
                  rng=rng(t, d), range_fresh=True, vehicle_landed=vehicle)  # fmt: skip
    return t


def test_starts_landed_and_needs_thrust_and_a_rising_sonar_to_be_airborne() -> None:
    ld = LandDetector()
    assert ld.state is LandState.LANDED
    # thrust up but the sonar still at its minimum: not airborne
    t = run(ld, 0.0, 1.0, thrust=1.2 * HOVER_N, f_up=G_M_S2, d=0.25)
    assert ld.state is LandState.LANDED and not ld.ever_airborne
    # the sonar rises: airborne after the 0.15 s hysteresis, not before
    t = run(ld, t, 0.1, thrust=1.2 * HOVER_N, f_up=1.2 * G_M_S2, d=0.6)
    assert ld.state is LandState.LANDED
    run(ld, t, 0.1, thrust=1.2 * HOVER_N, f_up=1.2 * G_M_S2, d=0.6)
    assert ld.state is LandState.AIRBORNE and ld.ever_airborne


def _airborne() -> tuple[LandDetector, float]:
    ld = LandDetector()
    t = run(ld, 0.0, 0.5, thrust=1.2 * HOVER_N, f_up=1.2 * G_M_S2, d=0.8)
    assert ld.airborne_since_s is not None
    return ld, t


def test_touchdown_walks_ground_contact_maybe_landed_landed() -> None:
    ld, t = _airborne()
    # on the floor, thrust down to 0.6 hover: the floor carries the rest (f_up stays g)
    seen = []
    t_land = None
    while t < 3.0:
        t += DT
        ld.update(t, imu=imu(t, G_M_S2), thrust_n=0.6 * HOVER_N, hover_thrust_n=HOVER_N, vz_m_s=0.0, z_m=None,
                  rng=rng(t, 0.25), range_fresh=True)  # fmt: skip
        if not seen or seen[-1] is not ld.state:
            seen.append(ld.state)
        if ld.state is LandState.LANDED and t_land is None:
            t_land = t
    assert seen == [LandState.AIRBORNE, LandState.GROUND_CONTACT, LandState.MAYBE_LANDED, LandState.LANDED]
    assert t_land is not None and 0.69 <= t_land - 0.5 <= 0.8  # 0.2 + 0.2 + 0.3 s of hysteresis


def test_low_thrust_in_the_air_is_not_a_landing() -> None:
    # falling with thrust 0.6 hover: f_up is what the thrust gives (0.6 g), no reaction force
    ld, t = _airborne()
    run(ld, t, 2.0, thrust=0.6 * HOVER_N, f_up=0.6 * G_M_S2, d=0.25, vz=None)
    assert ld.state is not LandState.LANDED


def test_the_vehicles_own_in_air_blocks_landed_only_when_the_pilot_flies() -> None:
    # the stack commands thrust: the floor's measured push decides (PX4's detector lags: it needs
    # the idle thrust that comes after our touchdown)
    ld, t = _airborne()
    run(ld, t, 2.0, thrust=0.6 * HOVER_N, f_up=G_M_S2, d=0.25, vehicle="in_air")
    assert ld.state is LandState.LANDED
    # the pilot flies (no thrust known): the vehicle's own in_air keeps it from landed
    ld2, t2 = _airborne()
    run(ld2, t2, 2.0, thrust=math.nan, f_up=G_M_S2, d=0.25, vehicle="in_air")
    assert ld2.state is not LandState.LANDED
    run(ld2, t2 + 2.0, 1.0, thrust=math.nan, f_up=G_M_S2, d=0.25, vehicle="on_ground")
    assert ld2.state is LandState.LANDED


def test_spinning_on_the_floor_is_not_landed() -> None:
    ld, t = _airborne()
    run(ld, t, 2.0, thrust=0.6 * HOVER_N, f_up=G_M_S2, d=0.25, rate=1.0)
    assert ld.state is not LandState.LANDED


def test_ground_evidence_is_fresh_for_a_vehicle_that_never_lifted() -> None:
    ld = LandDetector()
    # initial landed state is no evidence; high thrust on the floor gives none either
    run(ld, 0.0, 2.0, thrust=1.5 * HOVER_N, f_up=G_M_S2, d=0.25)
    assert ld.state is LandState.LANDED and not ld.on_ground_confirmed(2.0)
    t = run(ld, 2.0, 1.0, thrust=0.5 * HOVER_N, f_up=G_M_S2, d=0.25)
    assert ld.on_ground_confirmed(t)


def test_hover_thrust_is_learnt_from_the_accelerometer() -> None:
    est = HoverThrustEstimator(7.0)
    # the true vehicle needs 8.5 N: with 9 N commanded it accelerates up, f_up = 9/8.5 g
    t = 0.0
    for _ in range(600):
        t += DT
        est.update(t, 9.0, imu(t, 9.0 / 8.5 * G_M_S2))
    assert math.isclose(est.value_n, 8.5, rel_tol=0.01)
    # free fall or tumbling says nothing about the thrust: skipped
    v = est.value_n
    est.update(t + DT, 9.0, imu(t + DT, 0.2 * G_M_S2))
    assert est.value_n == v
    # seeded from the lift-off thrust, bounded to 0.5-2 x nominal
    assert HoverThrustEstimator(7.0).seed(8.1) == 8.1
    assert HoverThrustEstimator(7.0).seed(100.0) == 14.0
    assert HoverThrustEstimator(7.0).seed(3.3) == 7.0  # too low to have lifted the vehicle
