"""The simulator's per-tick fast paths (issue 16 item 6) behave as the general ones: a rotor
command given as four exact floats, as numpy floats or as a list lands in the same state."""

from __future__ import annotations

import math

import numpy as np
import pytest


@pytest.mark.parametrize(
    "form",
    [tuple, list, lambda w: tuple(np.float64(v) for v in w), lambda w: np.array(w)],
    ids=["tuple", "list", "numpy_floats", "ndarray"],
)
def test_rotor_command_forms_give_identical_flights(analytic_config, hovering, form) -> None:
    # given two identical hovering vehicles
    a = hovering(analytic_config())
    b = hovering(analytic_config())
    rng = np.random.default_rng(5)
    for k in range(200):
        # speeds around hover, some beyond the rotor limits (clamped)
        w = [float(v) for v in rng.uniform(50.0, 900.0, size=4)]
        # when one gets plain tuples (the fast path) and the other another form
        a.command_motors(tuple(w))
        b.command_motors(form(w))
        a.advance_to(0.002 * (k + 1))
        b.advance_to(0.002 * (k + 1))
        # then the plants agree exactly
        assert a.rotor_speed_rad_s == b.rotor_speed_rad_s
        assert a.truth() == b.truth()
    assert a.rejected_commands == b.rejected_commands == 0


def test_malformed_and_non_finite_rotor_commands_are_dropped(analytic_config, hovering) -> None:
    sim = hovering(analytic_config())
    w = sim.rotor_speed_rad_s
    for bad in ((math.nan, 1.0, 1.0, 1.0), (1.0, 2.0, 3.0, math.inf), (1.0, 2.0), (1, 2, 3, "x"),
                (1.0, 2.0, 3.0, 4.0, 5.0), None):
        sim.command_motors(bad)  # type: ignore[arg-type]
    assert sim.rejected_commands == 6
    sim.advance_to(0.5)
    assert sim.rotor_speed_rad_s == pytest.approx(w)


def test_truth_is_plain_python_values(analytic_config, hovering) -> None:
    tr = hovering(analytic_config()).truth()
    assert type(tr.timestamp_s) is float and type(tr.roll_rad) is float and type(tr.on_ground) is bool
    assert all(type(v) is float for v in (*tr.pos_ned_m, *tr.vel_ned_m_s, *tr.rate_frd_rad_s))
