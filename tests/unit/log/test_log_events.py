"""Event detail format: what the runtime writes is what the report parses."""

from __future__ import annotations

import pytest

from flightstack.core.disturbances import INJECTION_POINTS
from flightstack.log.events import (
    AXIS_BY_POINT,
    disturbance_axis,
    disturbance_detail,
    format_detail,
    parse_detail,
)


def test_format_and_parse_round_trip() -> None:
    detail = format_detail("case3a_x", point="pitch_ref", magnitude=0.13962634015954636, axis=None)
    assert detail == "case3a_x point=pitch_ref magnitude=0.13962634015954636"
    name, fields = parse_detail(detail)
    assert name == "case3a_x"
    assert fields == {"point": "pitch_ref", "magnitude": "0.13962634015954636"}
    assert float(fields["magnitude"]) == 0.13962634015954636


def test_names_and_values_that_would_break_the_format_are_sanitised() -> None:
    detail = format_detail("gust, north=1", note='a "b" c')
    name, fields = parse_detail(detail)
    assert name == "gust_north_1"
    assert fields == {"note": "a_b_c"}
    assert "," not in detail and '"' not in detail


def test_parse_takes_the_first_bare_token_as_name_wherever_it_is() -> None:
    assert parse_detail("axis=y case3a_y point=roll_ref") == ("case3a_y", {"axis": "y", "point": "roll_ref"})
    assert parse_detail("") == ("", {})


# The paper's assignment (Sec 5.3 Case III): the x controller outputs pitch, the y controller roll.
@pytest.mark.parametrize(
    ("point", "axis"),
    [
        ("pitch_ref", "x"),
        ("tau_pitch", "x"),
        ("force_x", "x"),
        ("roll_ref", "y"),
        ("tau_roll", "y"),
        ("force_y", "y"),
        ("force_z", "z"),
        ("tau_yaw", "yaw"),
    ],
)
def test_axis_from_injection_point(point: str, axis: str) -> None:
    _, fields = parse_detail(disturbance_detail("d", point, kind="step"))
    assert fields["axis"] == axis and fields["point"] == point and fields["kind"] == "step"
    assert disturbance_axis({"point": point}) == axis


def test_every_injection_point_has_an_axis() -> None:
    assert set(AXIS_BY_POINT) == set(INJECTION_POINTS)


def test_explicit_axis_wins_and_unknown_falls_back_to_horizontal() -> None:
    assert disturbance_axis({"point": "pitch_ref", "axis": "y"}) == "y"
    assert disturbance_axis({"axis": "sideways"}) == "xy"
    assert disturbance_axis({}) == "xy"
