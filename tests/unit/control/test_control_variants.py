"""``tuned_hummingbird_periodic``: the tuned set with eq 49's internal model in x and y."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightstack.control.params import PARAM_SETS, get_params
from flightstack.control.ude import filter_for

pytestmark = pytest.mark.skipif("tuned_hummingbird" not in PARAM_SETS, reason="no tuned set written yet")


def _e_over_d(ude, w: float) -> float:
    """eq 42's |E/D| of a channel at w rad/s."""
    tf = filter_for(ude)
    s = 1j * w
    g = sum(c * s ** (len(tf.num) - 1 - i) for i, c in enumerate(tf.num)) / sum(
        c * s ** (len(tf.den) - 1 - i) for i, c in enumerate(tf.den)
    )
    return abs((g - 1.0) / ((s + ude.lambda_per_s) * (s + ude.k_per_s)))


def test_the_variant_is_the_tuned_set_with_the_internal_model_in_x_and_y() -> None:
    t, p = get_params("tuned_hummingbird"), get_params("tuned_hummingbird_periodic")
    for a in ("x", "y"):
        assert p.axis(a).ude.filter == "internal_model"
        assert dataclasses.replace(p.axis(a).ude, filter="first_order", omega_rad_s=0.0) == t.axis(a).ude
    assert (p.z, p.roll, p.pitch, p.yaw) == (t.z, t.roll, t.pitch, t.yaw)
    assert (p.feedforward, p.ground_hold_depth_m) == (t.feedforward, t.ground_hold_depth_m)


def test_a_disturbance_at_its_frequency_leaves_no_steady_error() -> None:
    w = 1.1
    p = get_params("tuned_hummingbird_periodic", {"x.omega_rad_s": w})
    tuned = get_params("tuned_hummingbird")
    assert _e_over_d(p.x.ude, w) < 1e-9
    assert _e_over_d(tuned.x.ude, w) > 0.05  # the first-order filter's x, y loop there
    # and at other frequencies it is no worse than about the first-order loop
    for other in (0.3, 3.0):
        assert _e_over_d(p.x.ude, other) < 1.5 * _e_over_d(tuned.x.ude, other)


def test_the_harness_gives_each_axis_its_disturbance_frequency() -> None:
    from flightstack import bench_peer as bp

    sin = next(c for c in bp.PEER_CASES if c.wind == "sinusoid")
    assert bp.periodic_frequencies_rad_s(sin) == pytest.approx((0.5 * math.pi, 0.35 * math.pi))
    eight = next(c for c in bp.PEER_CASES if c.trajectory.kind == "eight")
    w = 2.0 * math.pi / eight.trajectory.period_s
    assert bp.periodic_frequencies_rad_s(eight) == pytest.approx((w, 2.0 * w))
