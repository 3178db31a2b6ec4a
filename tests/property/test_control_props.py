"""Property tests of the control laws (hypothesis, derandomised so runs are reproducible).

- Outputs stay within their limits for any finite input (or the input is refused with
  ``ControlInputError``, never NaN/inf out), for both laws and both shipped parameter sets.
- Anti-windup: with the output refused, the channel states do not grow with time, including the
  undamped internal-model poles of eq 49.
- Yaw errors wrap across +-pi: adding turns to the reference or the heading changes nothing.
- The heading rotation of eq 48: the same situation seen from any heading gives the same tilt.
- Mixer: speeds always in range; exact round trip inside the range.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightstack.control.attitude import AttitudeController, wrap_pi
from flightstack.control.mixer import Mixer
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.control.position import PositionController
from flightstack.control.ude import INPUT_ABS_MAX, UdeChannel
from flightstack.core.errors import ControlInputError
from flightstack.core.types import Reference, StateEstimate

V = NOMINAL_HUMMINGBIRD
SETTINGS = settings(
    max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
PARAMS = {
    (name, law): get_params(name, {"position_law": law, "attitude_law": law})
    for name in ("paper", "paper_case5")
    for law in ("ude", "pid")
}

# Mostly flight-like magnitudes, sometimes anything finite (including beyond the 1e6 range).
any_finite = st.floats(allow_nan=False, allow_infinity=False)
value = st.one_of(st.floats(-5.0, 5.0), st.floats(-1e4, 1e4), any_finite)
param_key = st.sampled_from(sorted(PARAMS))


def _estimate(v: list[float]) -> StateEstimate:
    return StateEstimate(
        timestamp_s=0.0,
        x_m=v[0],
        y_m=v[1],
        z_m=v[2],
        vx_m_s=v[3],
        vy_m_s=v[4],
        vz_m_s=v[5],
        roll_rad=v[6],
        pitch_rad=v[7],
        yaw_rad=v[8],
        rate_x_rad_s=0.0,
        rate_y_rad_s=0.0,
        rate_z_rad_s=0.0,
    )


def _reference(v: list[float]) -> Reference:
    return Reference(
        x_m=v[0],
        y_m=v[1],
        z_m=v[2],
        vx_m_s=v[3],
        vy_m_s=v[4],
        vz_m_s=v[5],
        ax_m_s2=v[6],
        ay_m_s2=v[7],
        az_m_s2=v[8],
        yaw_rad=v[9],
    )


@SETTINGS
@given(
    key=param_key,
    ticks=st.lists(
        st.tuples(st.lists(value, min_size=10, max_size=10), st.lists(value, min_size=9, max_size=9)),
        min_size=1,
        max_size=8,
    ),
)
def test_position_outputs_stay_within_limits(key, ticks) -> None:
    p = PARAMS[key]
    pc = PositionController(p, V, 0.01)
    for ref_v, est_v in ticks:
        try:
            out = pc.step(_reference(ref_v), _estimate(est_v))
        except ControlInputError:
            assert any(abs(x) > INPUT_ABS_MAX for x in (*ref_v, *est_v))
            continue
        assert math.isfinite(out.roll_ref_rad) and math.isfinite(out.pitch_ref_rad)
        assert math.hypot(out.roll_ref_rad, out.pitch_ref_rad) <= p.max_tilt_rad * (1.0 + 1e-12)
        assert p.thrust_min_n <= out.thrust_n <= p.thrust_max_n
        assert -math.pi <= out.yaw_ref_rad < math.pi


@SETTINGS
@given(key=param_key, ticks=st.lists(st.lists(value, min_size=9, max_size=9), min_size=1, max_size=8))
def test_attitude_torques_stay_within_limits(key, ticks) -> None:
    p = PARAMS[key]
    ac = AttitudeController(p, V, 0.002)
    for v in ticks:
        try:
            out = ac.step(*v)
        except ControlInputError:
            assert any(abs(x) > INPUT_ABS_MAX for x in v)
            continue
        assert abs(out.tau_roll_nm) <= p.tau_roll_max_nm
        assert abs(out.tau_pitch_nm) <= p.tau_pitch_max_nm
        assert abs(out.tau_yaw_nm) <= p.tau_yaw_max_nm


@SETTINGS
@given(
    axis=st.sampled_from([("paper", "roll"), ("paper", "z"), ("paper", "x"), ("paper_case5", "x")]),
    seq=st.lists(
        st.tuples(st.floats(0.1, 100.0), st.booleans(), st.floats(-100.0, 100.0)), min_size=5, max_size=60
    ),
    limit=st.floats(1e-7, 1e-4),
)
def test_refused_output_never_winds_up(axis, seq, limit) -> None:
    # given a channel whose output is (nearly) always refused, fed a repeating error sequence
    name, ax = axis
    ch = UdeChannel.from_params(get_params(name).axis(ax).ude, 0.01)
    errors = [(m if pos else -m, ed) for m, pos, ed in seq]
    peaks = []
    for _ in range(6):
        peak = 0.0
        for _ in range(20):
            for e, ed in errors:
                u = ch.step(e, ed, 0.0, -limit, limit)
                assert -limit <= u <= limit
                peak = max(peak, max(abs(w) for w in ch.state))
        peaks.append(peak)
    # then the state does not grow from one repetition to the next (a wound-up integrator would
    # grow linearly with time)
    assert peaks[-1] <= 1.05 * peaks[1] + 1e-9


@SETTINGS
@given(
    yaw_ref=st.floats(-math.pi, math.pi),
    yaw=st.floats(-math.pi, math.pi),
    k_ref=st.integers(-3, 3),
    k_yaw=st.integers(-3, 3),
)
def test_yaw_error_wraps(yaw_ref, yaw, k_ref, k_yaw) -> None:
    p = PARAMS["paper", "ude"]
    base = AttitudeController(p, V, 0.002).step(0.0, 0.0, yaw_ref, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
    turned = AttitudeController(p, V, 0.002).step(
        0.0, 0.0, yaw_ref + 2 * math.pi * k_ref, 0.0, 0.0, yaw + 2 * math.pi * k_yaw, 0.0, 0.0, 0.0
    )
    err = wrap_pi(yaw_ref - yaw)
    assert -math.pi <= err < math.pi
    if math.pi - abs(err) > 1e-6:  # away from the +-pi tie, where either way is correct
        assert turned.tau_yaw_nm == pytest.approx(base.tau_yaw_nm, rel=1e-9, abs=1e-12)
        # and the short way round: the torque has the sign of the wrapped error
        if abs(base.tau_yaw_nm) > 1e-12:
            assert math.copysign(1.0, base.tau_yaw_nm) == math.copysign(1.0, err)


@SETTINGS
@given(
    psi=st.floats(-10.0, 10.0),
    ex=st.floats(-2.0, 2.0),
    ey=st.floats(-2.0, 2.0),
    vx=st.floats(-1.0, 1.0),
    vy=st.floats(-1.0, 1.0),
)
def test_heading_only_rotates_the_tilt_demand(psi, ex, ey, vx, vy) -> None:
    p = PARAMS["paper_case5", "ude"]
    c, s = math.cos(psi), math.sin(psi)
    a = PositionController(p, V, 0.01).step(
        Reference(x_m=ex, y_m=ey, z_m=-0.7), _estimate([0.0, 0.0, -0.7, vx, vy, 0.0, 0.0, 0.0, psi])
    )
    b = PositionController(p, V, 0.01).step(
        Reference(x_m=c * ex + s * ey, y_m=-s * ex + c * ey, z_m=-0.7),
        _estimate([0.0, 0.0, -0.7, c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, 0.0]),
    )
    assert a.pitch_ref_rad == pytest.approx(b.pitch_ref_rad, rel=1e-9, abs=1e-12)
    assert a.roll_ref_rad == pytest.approx(b.roll_ref_rad, rel=1e-9, abs=1e-12)


MIX = Mixer(V)


@SETTINGS
@given(f=any_finite, tr=any_finite, tp=any_finite, ty=any_finite)
def test_mixer_speeds_always_in_range(f, tr, tp, ty) -> None:
    try:
        out = MIX.mix_full(f, tr, tp, ty)
    except ControlInputError:  # finite values whose sum overflows
        assert not math.isfinite(f + tr + tp + ty)
        return
    for w in out.rotor_speed_rad_s:
        assert V.rotor_speed_min_rad_s <= w <= V.rotor_speed_max_rad_s


@SETTINGS
@given(f=st.floats(6.0, 16.0), tr=st.floats(-0.2, 0.2), tp=st.floats(-0.2, 0.2), ty=st.floats(-0.02, 0.02))
def test_mixer_round_trip_inside_the_range(f, tr, tp, ty) -> None:
    out = MIX.mix_full(f, tr, tp, ty)
    assert not out.saturated
    assert (out.thrust_n, out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm) == pytest.approx(
        (f, tr, tp, ty), rel=1e-9, abs=1e-12
    )
