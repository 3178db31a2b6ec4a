"""The blind descent on a vertical point-mass plant: it comes down at its target speed, touches
down softly, never commands zero thrust, and then lets the land detector see the floor."""

from __future__ import annotations

from flightstack.control.blind_descent import BlindDescent
from flightstack.core.types import ImuSample, RangeSample
from flightstack.safety.land_detector import G_M_S2

MASS_KG = 0.8
HOVER_N = MASS_KG * G_M_S2
DT = 0.01


def _imu(t: float, f_up: float, yaw: float = 0.3) -> ImuSample:
    return ImuSample(t, 0.0, 0.0, yaw, 0.0, 0.0, 0.0, 0.0, 0.0, -f_up)


def _fly(h0: float, *, hover_error: float = 1.0, sonar: bool = True, stuck_at: float | None = None,
         t_max: float = 30.0) -> dict[str, float]:  # fmt: skip
    """Fly a blind descent from h0 m (at rest) down to the floor and 3 s on it."""
    bd = BlindDescent()
    h, v, t = h0, 0.0, 0.0  # v: NED, down positive
    bd.start(t, _imu(t, G_M_S2), 0.0, h0)
    touchdown_v = None
    min_thrust = 1e9
    on_ground_t = None
    last_d = None
    f_up = G_M_S2
    thrust = HOVER_N
    while t < t_max:
        t += DT
        d = h if h > 0.3 else 0.25  # below its minimum the sonar reads 0.25 m
        if stuck_at is not None and t > stuck_at:
            d = last_d if last_d is not None else d
        last_d = d
        rng = RangeSample(round(t, 1), d) if sonar else None  # a new reading every 0.1 s
        thrust = bd.step(t, _imu(t, f_up), rng, True, HOVER_N * hover_error).thrust_n if t > DT else HOVER_N
        min_thrust = min(min_thrust, thrust)
        a_down = G_M_S2 - thrust / MASS_KG
        if h <= 0.0:
            f_up = G_M_S2  # resting: the floor carries the rest
            if a_down < 0.0:  # lifting off again
                h, v = 1e-6, 0.0
            else:
                on_ground_t = on_ground_t if on_ground_t is not None else t
                if t - on_ground_t > 3.0:
                    break
                continue
        v += a_down * DT
        h -= v * DT
        f_up = thrust / MASS_KG
        if h <= 0.0:
            touchdown_v = v if touchdown_v is None else touchdown_v
            h, v = 0.0, 0.0
    return {"touchdown_m_s": touchdown_v or 0.0, "min_thrust_n": min_thrust, "last_thrust_n": thrust,
            "t_s": t, "yaw": bd.yaw_hold_rad}  # fmt: skip


def test_descends_and_touches_down_softly_with_the_sonar() -> None:
    r = _fly(2.0)
    assert 0.15 <= r["touchdown_m_s"] <= 0.6
    assert r["min_thrust_n"] > 0.4 * HOVER_N  # never zero, never a drop
    # on the floor the ground push takes the thrust well below hover: the land detector's cue
    assert r["last_thrust_n"] < 0.85 * HOVER_N
    assert r["yaw"] == 0.3  # yaw held


def test_a_hover_estimate_10_percent_off_still_lands_softly() -> None:
    for err in (0.9, 1.1):
        r = _fly(1.5, hover_error=err)
        assert r["touchdown_m_s"] <= 1.0, err
        assert r["last_thrust_n"] < 0.85 * HOVER_N * err


def test_without_any_sonar_it_still_comes_down_and_is_pushed_down_in_bounded_time() -> None:
    r = _fly(1.0, sonar=False)
    assert 0.0 < r["touchdown_m_s"] <= 1.0
    assert r["last_thrust_n"] < 0.85 * HOVER_N and r["t_s"] < 20.0


def test_a_stuck_sonar_is_not_believed() -> None:
    # stuck at ~1.5 m while the vehicle descends: it must not "stop" on the frozen reading
    r = _fly(2.0, stuck_at=1.5)
    assert r["touchdown_m_s"] <= 1.0 and r["t_s"] < 25.0


def test_trim_attitude_from_the_commanded_tilt_and_level_on_request() -> None:
    bd = BlindDescent()
    for k in range(400):  # 4 s of a steady 0.1 rad roll against a side push
        bd.observe_command(k * DT, 0.1, -0.05)
    bd.start(4.0, _imu(4.0, G_M_S2))
    cmd = bd.step(4.01, _imu(4.01, G_M_S2), None, False, HOVER_N)
    assert abs(cmd.roll_rad - 0.1) < 0.01 and abs(cmd.pitch_rad + 0.05) < 0.01
    bd2 = BlindDescent()
    for k in range(400):
        bd2.observe_command(k * DT, 0.1, -0.05)
    bd2.start(4.0, _imu(4.0, G_M_S2), level=True)
    cmd2 = bd2.step(4.01, _imu(4.01, G_M_S2), None, False, HOVER_N)
    assert cmd2.roll_rad == 0.0 and cmd2.pitch_rad == 0.0


def test_no_imu_and_no_sonar_holds_the_hover_thrust() -> None:
    bd = BlindDescent()
    bd.start(0.0, _imu(0.0, G_M_S2))
    cmd = None
    for k in range(1, 50):
        cmd = bd.step(k * DT, _imu(0.0, G_M_S2), None, False, HOVER_N, imu_fresh=False)
    assert cmd is not None and abs(cmd.thrust_n - HOVER_N) < 1e-9


def test_the_trim_fades_to_level_once_the_vehicle_must_be_down() -> None:
    """A held tilt on the ground is an attitude error the attitude loop winds into its torque
    limit (the vehicle rocks, the land detector never confirms): once the ground push starts
    the trim fades to level, and comes back if the vehicle moves down again."""
    bd = BlindDescent()
    for k in range(400):
        bd.observe_command(k * DT, 0.1, -0.05)
    bd.start(4.0, _imu(4.0, G_M_S2), 0.0, 0.2)
    t, rolls = 4.0, []
    for _ in range(400):  # on the floor at rest: 1 g, the sonar at its minimum
        t += DT
        rolls.append(bd.step(t, _imu(t, G_M_S2), RangeSample(round(t, 1), 0.25), True, HOVER_N).roll_rad)
    assert abs(rolls[0] - 0.1) < 0.01  # flying the trim while it may still be in the air
    assert rolls[-1] == 0.0  # level on the ground
    assert max(abs(a - b) for a, b in zip(rolls, rolls[1:], strict=False)) < 0.02  # faded, no step
