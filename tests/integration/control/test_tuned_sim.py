"""The tuned set in the in-process simulator with the default sensors (issue 18 targets), flown
exactly as ``flightstack tune`` flies its cost flights (the campaign engine's flight function)."""

from __future__ import annotations

import pytest

from flightstack.control.params import PARAM_SETS, params_from_values
from flightstack.tune import flights

pytestmark = pytest.mark.skipif("tuned_hummingbird" not in PARAM_SETS, reason="no tuned set written yet")


def _values() -> dict:
    from flightstack.control.tuned_sets import TUNED_SETS

    vals = dict(TUNED_SETS["tuned_hummingbird"]["values"])
    assert params_from_values(vals) == PARAM_SETS["tuned_hummingbird"]
    return vals


def _flight(name: str) -> flights.CostFlight:
    return next(f for f in flights.cost_flights(_values()) if f.name == name)


def test_figure_eight_at_1_8_m_s_below_5_cm_per_axis() -> None:
    r = flights.fly(_flight("eight_1.8m_s"), seed=3)  # not the tuning seed
    assert not r["failed"], r
    assert max(r["rmse_m"].values()) < 0.05, r["rmse_m"]


def test_payload_drop_climbs_less_than_15_cm() -> None:
    r = flights.fly(_flight("payload_drop"), seed=3)
    assert not r["failed"], r
    assert r["drop_peak_m"] < 0.15, r


def test_tracking_pid_tracks_the_fast_eight_like_the_ude() -> None:
    f = next(f for f in flights.cost_flights(_values(), position_law="pid") if f.name == "eight_1.8m_s")
    r = flights.fly(f, seed=3)
    assert not r["failed"], r
    assert max(r["rmse_m"].values()) < 0.05, r["rmse_m"]


@pytest.mark.long
def test_paper_set_and_paper_pid_miss_the_targets() -> None:
    """The same flights with the paper set (physical feed-forward) and the paper's PID: what the
    tuning and the tracking PID fixed."""
    paper = {"feedforward": "physical"}
    eight = flights.fly(next(f for f in flights.cost_flights(paper) if f.name == "eight_1.8m_s"), seed=3)
    drop = flights.fly(next(f for f in flights.cost_flights(paper) if f.name == "payload_drop"), seed=3)
    assert max(eight["rmse_m"].values()) > 0.08
    assert drop["drop_peak_m"] > 0.25
    # the paper set's PID entries (derivative on measurement, no reference velocity): it lags
    pid = next(f for f in flights.cost_flights(paper, position_law="ude") if f.name == "eight_1.8m_s")
    pid = flights.CostFlight(pid.name, pid.yaml.replace("position: ude", "position: pid"), pid.kind, 60.0)
    lag = flights.fly(pid, seed=3)
    assert max(lag["rmse_m"].values()) > 0.3
