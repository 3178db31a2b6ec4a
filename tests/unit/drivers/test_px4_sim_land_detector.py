"""The simulated PX4 vehicle's land detector: PX4 v1.15 MulticopterLandDetector timing (pure)."""

from __future__ import annotations

import math

from sim_backend.mavlink_vehicle import LNDMC_TRIG_TIME_S, Px4LandDetector

HOVER = 0.5


def run(ld: Px4LandDetector, t0: float, seconds: float, **kw: float) -> float | None:
    """Step at 100 Hz; the time ``landed`` first became true (None if not)."""
    t = t0
    first = None
    while t < t0 + seconds:
        t = round(t + 0.01, 6)
        ld.update(t, armed=True, hover_norm=HOVER, **kw)
        if ld.landed and first is None:
            first = t
    return first


def test_armed_on_the_ground_is_landed_and_take_off_thrust_releases_it_at_once() -> None:
    ld = Px4LandDetector()
    ld.update(0.0, armed=False, thrust_norm=0.0, hover_norm=HOVER, vz_m_s=0.0, rate_rad_s=0.0)
    assert run(ld, 0.0, 0.5, thrust_norm=0.0, vz_m_s=0.0, rate_rad_s=0.0) is not None
    ld.update(0.6, armed=True, thrust_norm=0.6, hover_norm=HOVER, vz_m_s=0.0, rate_rad_s=0.0)
    assert not ld.landed and not ld.ground_contact


def test_touchdown_needs_about_a_second_of_idle_thrust_and_no_vertical_motion() -> None:
    ld = Px4LandDetector()
    ld.update(0.0, armed=True, thrust_norm=0.5, hover_norm=HOVER, vz_m_s=0.0, rate_rad_s=0.0)
    # on the floor at hover-ish thrust: never landed
    assert run(ld, 0.0, 3.0, thrust_norm=0.45, vz_m_s=0.0, rate_rad_s=0.0) is None
    # below the ground-contact thrust (0.08 + 0.6 (0.5 - 0.08) = 0.332) but above idle: contact only
    assert run(ld, 3.0, 3.0, thrust_norm=0.3, vz_m_s=0.0, rate_rad_s=0.0) is None
    assert ld.ground_contact and not ld.maybe_landed
    # idle (<= MPC_MANTHR_MIN + 0.01): landed after two more thirds of LNDMC_TRIG_TIME
    t = run(ld, 6.0, 3.0, thrust_norm=0.075, vz_m_s=0.0, rate_rad_s=0.0)
    assert t is not None and math.isclose(t - 6.0, 2 * LNDMC_TRIG_TIME_S / 3, abs_tol=0.03)


def test_from_the_air_to_landed_takes_the_whole_trigger_time() -> None:
    ld = Px4LandDetector()
    ld.update(0.0, armed=True, thrust_norm=0.5, hover_norm=HOVER, vz_m_s=0.0, rate_rad_s=0.0)
    t = run(ld, 0.0, 3.0, thrust_norm=0.05, vz_m_s=0.0, rate_rad_s=0.0)
    assert t is not None and math.isclose(t, LNDMC_TRIG_TIME_S, abs_tol=0.05)  # three 10 ms steps of latency


def test_vertical_speed_or_rotation_blocks_landing() -> None:
    ld = Px4LandDetector()
    ld.update(0.0, armed=True, thrust_norm=0.5, hover_norm=HOVER, vz_m_s=0.0, rate_rad_s=0.0)
    assert run(ld, 0.0, 3.0, thrust_norm=0.05, vz_m_s=0.3, rate_rad_s=0.0) is None  # falling
    assert run(ld, 3.0, 3.0, thrust_norm=0.05, vz_m_s=0.0, rate_rad_s=math.radians(30)) is None
    assert ld.ground_contact and not ld.maybe_landed
