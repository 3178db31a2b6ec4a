"""The attitude loop's one-call channel path equals the general command / clamp / commit path
bit for bit (issue 16 item 6: faster lockstep without changing what a flight computes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightstack.control.attitude import AttitudeController
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.control.ude import UdeChannel

PAPER = get_params("paper")
CASE5 = get_params("paper_case5")


def _slots(ch: UdeChannel) -> dict[str, object]:
    out = {}
    for cls in type(ch).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if hasattr(ch, name):
                out[name] = getattr(ch, name)
    return out


@pytest.mark.parametrize("params", [PAPER.roll.ude, CASE5.x.ude], ids=["first_order", "internal_model"])
def test_step_limited_equals_command_clamp_commit(params) -> None:
    # given two channels fed the same random inputs, a limit that clamps about half the ticks
    fast = UdeChannel.from_params(params, 0.002)
    slow = UdeChannel.from_params(params, 0.002)
    inputs = np.random.default_rng(7).normal(scale=[1.0, 3.0, 0.5, 2.0], size=(3000, 4))
    dry = UdeChannel.from_params(params, 0.002)
    lim = float(np.median([abs(dry.step(float(e), float(ed), float(rdd))) for e, ed, _, rdd in inputs]))
    clamped = 0
    for e, ed, rd, rdd in inputs:
        e, ed, rd, rdd = float(e), float(ed), float(rd), float(rdd)
        # when one takes the one-call path and the other the three calls
        ua, sat = fast._step_limited(e, ed, rd, rdd, lim)
        u = slow._command(e, ed, rd, rdd)
        want = lim if u > lim else (-lim if u < -lim else u)
        slow._commit(want)
        # then outputs, flags and every state slot are identical (not just close)
        assert ua == want and sat == (want != u)
        clamped += sat
        assert _slots(fast) == _slots(slow)
    assert 300 < clamped < 2700  # both branches exercised


def test_attitude_step_fast_path_equals_general_path() -> None:
    vehicle = NOMINAL_HUMMINGBIRD
    # the filtered reference derivative feeds non-zero r_dot / r_ddot into the channels
    params = dataclasses.replace(PAPER, attitude_ref_derivative="filtered")
    fast = AttitudeController(params, vehicle, 0.002)
    slow = AttitudeController(params, vehicle, 0.002)
    assert fast._all_ude
    slow._all_ude = False  # the per-call path (what a PID axis takes)
    rng = np.random.default_rng(11)
    fast.engage(0.01, -0.02, 0.003)
    slow.engage(0.01, -0.02, 0.003)
    sat_seen = 0
    for row in rng.normal(scale=[0.3, 0.3, 1.0, 0.3, 0.3, 1.0, 2.0, 2.0, 1.0], size=(3000, 9)):
        args = [float(v) for v in row]
        a, b = fast.step(*args), slow.step(*args)
        assert a == b
        sat_seen += a.saturated
        if a.saturated:
            fast.report_achieved(0.5 * a.tau_roll_nm, a.tau_pitch_nm, a.tau_yaw_nm)
            slow.report_achieved(0.5 * b.tau_roll_nm, b.tau_pitch_nm, b.tau_yaw_nm)
    assert sat_seen > 100
    for cf, cs in zip(fast.channels, slow.channels, strict=True):
        assert _slots(cf) == _slots(cs)  # type: ignore[arg-type]
