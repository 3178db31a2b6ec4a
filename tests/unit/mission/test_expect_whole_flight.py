"""``expect: whole_flight:`` (issue 20 item 8): limits over every row of the flight, parsed with
FILE:LINE errors and judged on the report's whole-flight section."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from flightstack.core.errors import ConfigError
from flightstack.mission.expect import WHOLE_FLIGHT_FIGURES, evaluate, windows_needed
from flightstack.mission.schema import KEYS, load_mission
from flightstack.mission.spec import Expectations, WholeFlightLimits

HEAD = """name: wf
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 5}
  - land: {}
expect:
  whole_flight:
"""


def _mission(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(HEAD + body)
    return p


def test_every_limit_parses(tmp_path: Path) -> None:
    body = "".join(
        f"    {k}: {v}\n"
        for k, v in zip(KEYS["expect.whole_flight"], (1, 2, 0, 1.5, 0.6, 0.3, 4), strict=True)
    )
    wl = load_mission(_mission(tmp_path, body)).expect.whole_flight
    assert wl == WholeFlightLimits(
        max_excursion_true_m=1.0,
        max_excursion_m=2.0,
        max_outside_fence_true_m=0.0,
        max_altitude_true_m=1.5,
        max_touchdown_speed_m_s=0.6,
        max_divergence_m=0.3,
        min_airborne_s=4.0,
    )
    assert set(KEYS["expect.whole_flight"]) == set(WHOLE_FLIGHT_FIGURES)
    assert windows_needed(Expectations(whole_flight=wl)) == [None]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("    max_excursion_true_m: -1\n", ":8: expect.whole_flight.max_excursion_true_m: must be > 0 m"),
        (
            "    max_outside_fence_true_m: -0.1\n",
            ":8: expect.whole_flight.max_outside_fence_true_m: must be >= 0 m",
        ),
        ("    max_touchdown_speed_m_s: 0\n", ":8: expect.whole_flight.max_touchdown_speed_m_s: must be > 0"),
        ("    min_airborne_s: 400\n", ":8: expect.whole_flight.min_airborne_s: must be <="),
        ("    max_speed_m_s: 1\n", ":8: expect.whole_flight.max_speed_m_s: unknown key"),
        ("    max_altitude_true_m: high\n", ":8: expect.whole_flight.max_altitude_true_m:"),
        ("    {}\n", ":7: expect.whole_flight: give at least one of max_excursion_true_m"),
    ],
)
def test_bad_limits_are_one_line_errors_naming_file_and_line(tmp_path: Path, body: str, message: str) -> None:
    path = _mission(tmp_path, body if body.strip() != "{}" else "")
    if body.strip() == "{}":
        path.write_text(HEAD.replace("  whole_flight:\n", "  whole_flight: {}\n"))
    with pytest.raises(ConfigError) as ei:
        load_mission(path)
    text = str(ei.value)
    assert "\n" not in text and text.startswith(str(path))
    assert message in text, text


def _summary(**wf: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "truth": True,
        "max_excursion_true_m": 0.2,
        "max_excursion_m": 0.25,
        "max_outside_fence_true_m": 0.0,
        "max_altitude_true_m": 0.71,
        "touchdown_speed_true_m_s": 0.31,
        "max_divergence_m": 0.1,
        "time_airborne_true_s": 8.0,
    }
    base.update(wf)
    return {"window_s": [2.0, 8.0], "whole_flight": base}


ALL = WholeFlightLimits(
    max_excursion_true_m=0.5,
    max_excursion_m=0.5,
    max_outside_fence_true_m=0.0,
    max_altitude_true_m=1.0,
    max_touchdown_speed_m_s=0.6,
    max_divergence_m=0.3,
    min_airborne_s=5.0,
)


def test_limits_hold_and_fail_on_the_whole_flight_figures() -> None:
    exp = Expectations(whole_flight=ALL)
    assert evaluate(exp, _summary(), []) == []
    bad = _summary(
        max_excursion_true_m=18.0,
        max_outside_fence_true_m=15.2,
        max_altitude_true_m=68.9,
        touchdown_speed_true_m_s=2.8,
        max_divergence_m=6.3,
        time_airborne_true_s=0.0,
    )
    msgs = evaluate(exp, bad, [])
    assert msgs == [
        "whole_flight.max_excursion_true_m = 18 m > 0.5 m over the whole flight",
        "whole_flight.max_outside_fence_true_m = 15.2 m > 0 m over the whole flight",
        "whole_flight.max_altitude_true_m = 68.9 m > 1 m over the whole flight",
        "whole_flight.max_touchdown_speed_m_s = 2.8 m/s > 0.6 m/s over the whole flight",
        "whole_flight.max_divergence_m = 6.3 m > 0.3 m over the whole flight",
        "whole_flight.min_airborne_s = 0 s < 5 s over the whole flight",
    ]


def test_without_truth_only_the_estimate_limit_is_judged() -> None:
    exp = Expectations(whole_flight=ALL)
    hw = _summary(
        truth=False, max_excursion_m=0.9, **{k: None for k in ("max_excursion_true_m", "max_altitude_true_m")}
    )
    assert evaluate(exp, hw, []) == ["whole_flight.max_excursion_m = 0.9 m > 0.5 m over the whole flight"]


def test_a_missing_figure_fails_the_limit_that_needs_it() -> None:
    exp = Expectations(whole_flight=WholeFlightLimits(max_touchdown_speed_m_s=0.6, max_divergence_m=0.3))
    msgs = evaluate(exp, _summary(touchdown_speed_true_m_s=None, max_divergence_m=float("nan")), [])
    assert msgs == [
        "whole_flight.max_touchdown_speed_m_s: no touchdown in the log (limit 0.6 m/s)",
        "whole_flight.max_divergence_m: not in the report (limit 0.3 m)",
    ]
    assert evaluate(exp, {"window_s": [0.0, 1.0]}, []) == [
        "whole_flight: the report has no whole-flight section"
    ]
