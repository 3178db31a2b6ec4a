"""The position loop's ground hold (``ground_hold_depth_m``): level and x, y frozen while the
landing reference is below the ground and the thrust at its floor; off in the paper sets."""

from __future__ import annotations

import math

from flightstack.control.params import NOMINAL_HUMMINGBIRD, PARAM_SETS, get_params
from flightstack.control.position import PositionController
from flightstack.core.types import Reference, StateEstimate

DT = 0.01


def _ref(z: float, vz: float) -> Reference:
    return Reference(x_m=0.0, y_m=0.0, z_m=z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=vz, yaw_rad=0.0)


def _est(x: float, z: float) -> StateEstimate:
    return StateEstimate(timestamp_s=0.0, x_m=x, y_m=0.0, z_m=z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
                         roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0, rate_x_rad_s=0.0, rate_y_rad_s=0.0,
                         rate_z_rad_s=0.0)  # fmt: skip


def _on_the_ground(params_name: str, ticks: int = 300) -> tuple[PositionController, list[float]]:
    """On the floor (z = 0) with the estimate 3 cm off in x and the landing reference 10 cm below
    the ground: the z loop drives the thrust to its floor."""
    pc = PositionController(get_params(params_name), NOMINAL_HUMMINGBIRD, DT)
    pitches = []
    for _ in range(ticks):
        out = pc.step(_ref(0.1, 0.3), _est(0.03, 0.0))
        pitches.append(out.pitch_ref_rad)
    return pc, pitches


def test_the_paper_sets_have_no_ground_hold_and_the_tuned_set_has_one() -> None:
    assert get_params("paper").ground_hold_depth_m == 0.0
    assert get_params("paper_case5").ground_hold_depth_m == 0.0
    if "tuned_hummingbird" in PARAM_SETS:
        assert get_params("tuned_hummingbird").ground_hold_depth_m > 0.0


def test_on_the_ground_the_hold_levels_and_stops_integrating() -> None:
    pc, pitches = _on_the_ground("tuned_hummingbird")
    assert pc.ground_hold
    assert pitches[-1] == 0.0
    # the same set without the hold: the x error through m g / F at the 1 N floor is degrees of
    # tilt against a vehicle that cannot tilt, and it keeps integrating
    pc0 = PositionController(
        get_params("tuned_hummingbird", {"ground_hold_depth_m": 0.0}), NOMINAL_HUMMINGBIRD, DT
    )
    for _ in range(300):
        out = pc0.step(_ref(0.1, 0.3), _est(0.03, 0.0))
    assert not pc0.ground_hold and abs(out.pitch_ref_rad) > math.radians(3.0)


def test_in_the_air_and_above_the_ground_there_is_no_hold() -> None:
    pc = PositionController(get_params("tuned_hummingbird"), NOMINAL_HUMMINGBIRD, DT)
    for _ in range(100):  # hovering at 0.7 m with an x error: tilts, no hold
        out = pc.step(_ref(-0.7, 0.0), _est(0.03, -0.7))
    assert not pc.ground_hold and out.pitch_ref_rad != 0.0
    for _ in range(100):  # descending towards the ground: the reference is still above it
        out = pc.step(_ref(-0.01, 0.3), _est(0.0, -0.05))
    assert not pc.ground_hold


def test_leaving_the_hold_continues_from_level() -> None:
    pc, _ = _on_the_ground("tuned_hummingbird")
    out = pc.step(_ref(-0.5, -0.3), _est(0.03, 0.0))  # the reference climbs again
    assert not pc.ground_hold
    assert abs(out.pitch_ref_rad) < math.radians(2.0)  # no jump to a wound-up tilt
