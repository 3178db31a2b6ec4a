"""Mission runner: phases, touchdown detection, and continuity through hold, resume, land now."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.types import Reference, StateEstimate
from flightstack.mission import limits as L
from flightstack.mission.runner import MissionRunner, MissionStep
from flightstack.mission.schema import load_mission
from flightstack.mission.spec import MissionSpec
from flightstack.mission.trajectory import ground_contact_time

ROOT = Path(__file__).resolve().parents[3]
G = 9.80665
MASS_KG = 0.675
HOVER_N = MASS_KG * G
DT_S = 0.01  # the position loop's 100 Hz


def _spec(rel: str) -> MissionSpec:
    return load_mission(ROOT / rel)


def est_at(
    t: float,
    x: float = 0.0,
    y: float = 0.0,
    z: float = 0.0,
    vx: float = 0.0,
    vy: float = 0.0,
    vz: float = 0.0,
    yaw: float = 0.0,
) -> StateEstimate:
    return StateEstimate(
        timestamp_s=t,
        x_m=x,
        y_m=y,
        z_m=z,
        vx_m_s=vx,
        vy_m_s=vy,
        vz_m_s=vz,
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=yaw,
        rate_x_rad_s=0.0,
        rate_y_rad_s=0.0,
        rate_z_rad_s=0.0,
    )


def est_on(t: float, r: Reference) -> StateEstimate:
    """A vehicle exactly on the reference."""
    return est_at(t, r.x_m, r.y_m, r.z_m, r.vx_m_s, r.vy_m_s, r.vz_m_s, r.yaw_rad)


def vec(r: Reference) -> np.ndarray:
    return np.array([r.x_m, r.y_m, r.z_m, r.vx_m_s, r.vy_m_s, r.vz_m_s, r.ax_m_s2, r.ay_m_s2, r.az_m_s2])


class VerticalPlant:
    """A point mass on a PID altitude loop over a hard ground at z = 0 (NED), for touchdown tests."""

    def __init__(self) -> None:
        self.z = self.vz = self.integ = 0.0
        self.thrust = HOVER_N

    def est(self, t: float) -> StateEstimate:
        return est_at(t, z=self.z, vz=self.vz)

    def step(self, ref: Reference) -> None:
        e, ed = self.z - ref.z_m, self.vz - ref.vz_m_s
        self.integ += e * DT_S
        self.thrust = max(0.0, MASS_KG * (G - ref.az_m_s2 + 4.0 * e + 3.0 * ed + 1.0 * self.integ))
        self.vz += (G - self.thrust / MASS_KG) * DT_S
        self.z += self.vz * DT_S
        if self.z >= 0.0:  # the ground
            self.z, self.vz = 0.0, min(self.vz, 0.0)


def fly(runner: MissionRunner, plant: VerticalPlant, t_end: float) -> list[tuple[float, MissionStep]]:
    out = []
    for k in range(int(round(t_end / DT_S)) + 1):
        t = k * DT_S
        ms = runner.step(t, plant.est(t), plant.thrust, HOVER_N)
        out.append((t, ms))
        if ms.phase == "done":
            break
        plant.step(ms.ref)
    return out


# ----------------------------------------------------------------------------- phases and touchdown


def test_phases_takeoff_mission_land_done_with_closed_loop_touchdown() -> None:
    spec = _spec("missions/examples/takeoff_land.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    steps = fly(r, VerticalPlant(), 40.0)
    phases = [ms.phase for _, ms in steps]
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["takeoff", "mission", "land", "done"]
    t_done = next(t for t, ms in steps if ms.phase == "done")
    contact = ground_contact_time(r.trajectory)
    # touchdown after the reference reaches the ground plus the dwell, and promptly
    assert contact + L.TOUCHDOWN_DWELL_S <= t_done <= contact + 4.0
    assert steps[-1][1].touchdown and not any(ms.touchdown for _, ms in steps[:-1])
    assert r.duration_s() == pytest.approx(contact + L.TOUCHDOWN_DWELL_S)
    # done is final: the same answer afterwards
    later = r.step(t_done + 5.0, est_at(t_done + 5.0), 0.0, HOVER_N)
    assert later.phase == "done" and later.touchdown and later.ref == steps[-1][1].ref
    assert r.hold(t_done + 5.0, est_at(t_done + 5.0)) is False
    assert r.resume(t_done + 5.0, est_at(t_done + 5.0)) is False
    assert r.land_now(t_done + 5.0, est_at(t_done + 5.0)) is False


def test_segment_labels_follow_the_mission() -> None:
    spec = _spec("missions/default.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    labels: list[str] = []
    for k in range(0, 2800):
        ms = r.step(k * DT_S, est_at(k * DT_S, z=-0.7), HOVER_N, HOVER_N)
        if not labels or labels[-1] != ms.segment:
            labels.append(ms.segment)
    assert labels[:3] == ["0:takeoff", "1:hover", "square.0"]
    assert "square.3" in labels and labels[-1] == "4:land"


def test_touchdown_on_a_synthetic_descent_needs_the_full_dwell() -> None:
    # given: a scripted vehicle that follows the landing reference down to the ground and stays
    # there while the commanded thrust falls from hover to 40% over 2 s
    spec = _spec("missions/examples/takeoff_land.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    contact = ground_contact_time(r.trajectory)
    t_low = None
    t = 0.0
    ms = None
    while t < contact + 10.0:
        ref = r.trajectory.sample(t)
        z, vz = (ref[2], ref[5]) if ref[2] < 0.0 else (0.0, 0.0)
        thrust = HOVER_N if t < contact else HOVER_N * max(0.4, 1.0 - 0.3 * (t - contact))
        if t_low is None and thrust < L.TOUCHDOWN_THRUST_FRAC * HOVER_N:
            t_low = t
        ms = r.step(t, est_at(t, z=z, vz=vz), thrust, HOVER_N)
        if ms.phase == "done":
            break
        t = round(t + DT_S, 9)
    # then: done exactly one dwell after every condition first held
    assert ms is not None and ms.phase == "done" and t_low is not None
    assert t - t_low == pytest.approx(L.TOUCHDOWN_DWELL_S, abs=1.5 * DT_S)


def test_no_touchdown_while_flying_or_falling() -> None:
    spec = _spec("missions/examples/takeoff_land.yaml")
    end = MissionRunner(spec, 0.0, 0.0, 0.0).trajectory.duration_s
    # hovering at 0.5 m with hover thrust although the reference is at its floor
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    for k in range(int((end + 20.0) / DT_S)):
        ms = r.step(k * DT_S, est_at(k * DT_S, z=-0.5), HOVER_N, HOVER_N)
    assert ms.phase == "land" and not ms.touchdown
    # falling fast with low thrust
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    for k in range(int((end + 20.0) / DT_S)):
        ms = r.step(k * DT_S, est_at(k * DT_S, z=-0.2, vz=1.0), 0.2 * HOVER_N, HOVER_N)
    assert ms.phase == "land"
    # thrust reading absent (NaN, e.g. not autonomous)
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    for k in range(int((end + 20.0) / DT_S)):
        ms = r.step(k * DT_S, est_at(k * DT_S), math.nan, HOVER_N)
    assert ms.phase == "land"
    # low thrust on the ground, but before the landing: no touchdown during the hover
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    for k in range(int(6.0 / DT_S)):
        ms = r.step(k * DT_S, est_at(k * DT_S), 0.1 * HOVER_N, HOVER_N)
    assert ms.phase == "mission"


def test_take_off_point_offsets_the_mission() -> None:
    spec = _spec("missions/default.yaml")
    r = MissionRunner(spec, 10.0, -5.0, 0.5)
    first = r.step(0.0, est_at(0.0, x=10.0, y=-5.0, yaw=0.5), HOVER_N, HOVER_N)
    assert (first.ref.x_m, first.ref.y_m, first.ref.z_m) == (10.0, -5.0, 0.0)
    assert first.ref.yaw_rad == pytest.approx(0.5) and first.phase == "takeoff"
    corner = r.trajectory.sample(r.trajectory.timing(2).start_s + 4.0)  # after the first leg
    assert corner[0] == pytest.approx(11.0) and corner[1] == pytest.approx(-5.0)
    with pytest.raises(ValueError):
        MissionRunner(spec, math.nan, 0.0, 0.0)


# ----------------------------------------------------------------------------- hold / resume / land now


def _run_to(r: MissionRunner, t_end: float, t0: float = 0.0) -> list[tuple[float, MissionStep]]:
    """Step at 100 Hz with the vehicle exactly on the reference."""
    out = []
    est = est_at(t0)
    for k in range(int(round((t_end - t0) / DT_S)) + 1):
        t = round(t0 + k * DT_S, 9)
        ms = r.step(t, est, HOVER_N, HOVER_N)
        est = est_on(t, ms.ref)
        out.append((t, ms))
    return out


def assert_smooth(
    steps: list[tuple[float, MissionStep]], a_max: float = L.RESUME_MAX_ACCEL_M_S2 * 1.5
) -> None:
    """No jump in position, velocity or acceleration between 100 Hz steps."""
    v = np.array([vec(ms.ref) for _, ms in steps])
    dt = np.diff([t for t, _ in steps])
    assert (np.linalg.norm(np.diff(v[:, 0:3], axis=0), axis=1) <= 3.2 * dt + 1e-9).all()
    assert (np.linalg.norm(np.diff(v[:, 3:6], axis=0), axis=1) <= a_max * dt + 1e-9).all()
    assert (np.linalg.norm(np.diff(v[:, 6:9], axis=0), axis=1) <= 60.0 * dt).all()


def test_hold_freezes_smoothly_and_pauses_the_mission_clock() -> None:
    spec = _spec("missions/safety/override_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    before = _run_to(r, 20.0)
    t_hold, last = before[-1]
    assert last.phase == "mission" and math.hypot(last.ref.vx_m_s, last.ref.vy_m_s) > 0.3  # mid-circle
    # when: hold, with the vehicle on the reference
    assert r.hold(t_hold, est_on(t_hold, last.ref)) is True
    assert r.hold(t_hold, est_on(t_hold, last.ref)) is False  # idempotent
    during = _run_to(r, t_hold + 6.0, t_hold)
    # then: the reference is continuous at the hold (same instant, same state) and smooth after
    assert vec(during[0][1].ref) == pytest.approx(vec(last.ref), abs=1e-9)
    assert_smooth(before[-50:] + during[1:], a_max=3.0)
    # it comes to rest near where the vehicle was heading and stays; the mission clock waits
    rest = during[-1][1].ref
    assert math.hypot(rest.vx_m_s, rest.vy_m_s) == pytest.approx(0.0, abs=1e-9)
    assert math.hypot(rest.x_m - last.ref.x_m, rest.y_m - last.ref.y_m) < 0.5
    assert all(ms.holding for _, ms in during)
    assert len({round(ms.mission_time_s, 9) for _, ms in during}) == 1
    assert during[-1][1].phase == "mission" and during[-1][1].segment == "circle"


def test_resume_blends_back_onto_the_mission_without_skipping_it() -> None:
    spec = _spec("missions/safety/override_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    before = _run_to(r, 20.0)
    t_hold, last = before[-1]
    # given: the pilot takes over at 20 s (the runtime holds the runner, flagged manual)
    r.hold(t_hold, est_on(t_hold, last.ref), manual=True)
    during = _run_to(r, 25.0, t_hold)
    paused_tau = during[-1][1].mission_time_s
    # when: the pilot flew the vehicle 0.6 m away and hands back at 25 s, drifting at 0.1 m/s
    rest = during[-1][1].ref
    est = est_at(25.0, rest.x_m + 0.6, rest.y_m - 0.3, -0.8, 0.1, 0.0, 0.0, 0.2)
    assert r.resume(25.0, est) is True
    after: list[tuple[float, MissionStep]] = []
    e = est
    for k in range(int(30.0 / DT_S)):
        t = round(25.0 + k * DT_S, 9)
        ms = r.step(t, e, HOVER_N, HOVER_N)
        e = est_on(t, ms.ref)
        after.append((t, ms))
    # then: the reference starts where the vehicle is (bumpless), moving as it moves
    first = after[0][1].ref
    assert (first.x_m, first.y_m, first.z_m) == pytest.approx((est.x_m, est.y_m, est.z_m), abs=1e-9)
    assert (first.vx_m_s, first.vy_m_s, first.vz_m_s) == pytest.approx((0.1, 0.0, 0.0), abs=1e-9)
    assert first.yaw_rad == pytest.approx(0.2)
    assert not after[0][1].holding
    assert_smooth(after)
    # and ends on the mission trajectory, which then continues from where it paused
    tau_join = after[0][1].mission_time_s  # where the blend joins: the pause, or as far as the hold coasted
    assert paused_tau <= tau_join <= paused_tau + 3.0
    t_join = next(t for t, ms in after if ms.mission_time_s > tau_join + 1e-9) - DT_S
    for t, ms in after:
        if t > t_join + 0.1:
            tau = ms.mission_time_s
            assert vec(ms.ref) == pytest.approx(np.array(r.trajectory.sample(tau)[:9]), abs=1e-9)
    assert L.RESUME_BLEND_MIN_S <= t_join - 25.0 <= 15.0
    assert 0.0 <= after[-1][1].mission_time_s - paused_tau <= 30.0
    # the blend respects its acceleration budget
    acc = max(
        math.sqrt(ms.ref.ax_m_s2**2 + ms.ref.ay_m_s2**2 + ms.ref.az_m_s2**2) for t, ms in after if t < t_join
    )
    assert acc <= L.RESUME_MAX_ACCEL_M_S2 + 1e-9


def test_resume_after_an_autonomous_hold_keeps_the_reference_continuous() -> None:
    spec = _spec("missions/paper/case4_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    last = _run_to(r, 20.0)[-1][1]
    r.hold(20.0, est_on(20.0, last.ref))
    held = _run_to(r, 24.0, 20.0)
    # the vehicle sits 5 cm off the hold reference (tracking error): resume must not jump to it
    ref = held[-1][1].ref
    off = est_at(24.0, ref.x_m + 0.05, ref.y_m, ref.z_m)
    r.resume(24.0, off)
    after = [(24.0, r.step(24.0, off, HOVER_N, HOVER_N))] + _run_to(r, 40.0, 24.01)
    assert vec(after[0][1].ref) == pytest.approx(vec(ref), abs=1e-9)
    assert_smooth(held + after)
    # asked explicitly, it starts from the estimate instead
    r2 = MissionRunner(spec, 0.0, 0.0, 0.0)
    _run_to(r2, 20.0)
    r2.hold(20.0, est_on(20.0, last.ref))
    _run_to(r2, 24.0, 20.0)
    r2.resume(24.0, off, from_estimate=True)
    assert r2.step(24.0, off, HOVER_N, HOVER_N).ref.x_m == pytest.approx(ref.x_m + 0.05)


def test_resume_without_hold_replans_from_the_estimate() -> None:
    spec = _spec("missions/paper/case4_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    _run_to(r, 15.0)
    est = est_at(15.0, 0.1, 0.1, -0.6)
    r.resume(15.0, est)
    ms = r.step(15.0, est, HOVER_N, HOVER_N)
    assert (ms.ref.x_m, ms.ref.y_m, ms.ref.z_m) == pytest.approx((0.1, 0.1, -0.6))
    assert ms.ref.vx_m_s == 0.0 and ms.phase == "mission"


def test_hold_from_estimate_after_manual_flight() -> None:
    spec = _spec("missions/paper/case4_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    _run_to(r, 15.0)
    est = est_at(15.0, 1.5, 0.0, -1.0, 0.0, 0.0, 0.0)
    r.hold(15.0, est, from_estimate=True)
    ms = r.step(15.0, est, HOVER_N, HOVER_N)
    assert (ms.ref.x_m, ms.ref.y_m, ms.ref.z_m) == pytest.approx((1.5, 0.0, -1.0))
    end = r.step(20.0, est, HOVER_N, HOVER_N).ref
    assert (end.x_m, end.y_m, end.z_m) == pytest.approx((1.5, 0.0, -1.0))


def test_land_now_stops_smoothly_then_lands_and_detects_touchdown() -> None:
    spec = _spec("missions/paper/case4_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    before = _run_to(r, 20.0)
    t0, last = before[-1]
    assert r.land_now(t0, est_on(t0, last.ref)) is True
    assert r.land_now(t0, est_on(t0, last.ref)) is False  # already landing
    plant = VerticalPlant()
    plant.z, plant.vz = last.ref.z_m, 0.0
    steps: list[tuple[float, MissionStep]] = []
    t = t0
    while t < t0 + 30.0:
        ms = r.step(t, plant.est(t), plant.thrust, HOVER_N)
        steps.append((t, ms))
        if ms.phase == "done":
            break
        plant.step(ms.ref)
        t = round(t + DT_S, 9)
    assert vec(steps[0][1].ref) == pytest.approx(vec(last.ref), abs=1e-9)
    assert_smooth(before[-50:] + steps[1:-1], a_max=3.0)
    assert all(ms.phase == "land" for _, ms in steps[:-1]) and steps[-1][1].phase == "done"
    assert steps[0][1].segment == "land_now"
    # it landed near where it was, not back at the take-off point
    final = steps[-1][1].ref
    assert math.hypot(final.x_m - last.ref.x_m, final.y_m - last.ref.y_m) < 0.5
    assert steps[-1][0] - t0 < 15.0


def test_land_now_during_the_missions_own_landing_is_a_no_op() -> None:
    spec = _spec("missions/examples/takeoff_land.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    steps = _run_to(r, 8.0)
    assert steps[-1][1].phase == "land"
    assert r.land_now(8.0, est_on(8.0, steps[-1][1].ref)) is False


def test_hold_then_resume_after_land_now_keeps_landing() -> None:
    spec = _spec("missions/paper/case4_circle.yaml")
    r = MissionRunner(spec, 0.0, 0.0, 0.0)
    last = _run_to(r, 20.0)[-1][1]
    r.land_now(20.0, est_on(20.0, last.ref))
    mid = _run_to(r, 21.0, 20.0)[-1][1]
    assert r.hold(21.0, est_on(21.0, mid.ref)) is True
    held = _run_to(r, 23.0, 21.0)
    assert held[-1][1].holding and held[-1][1].phase == "land"
    assert r.resume(23.0, est_on(23.0, held[-1][1].ref)) is True
    after = _run_to(r, 30.0, 23.0)
    assert all(ms.phase == "land" and ms.segment == "land_now" for _, ms in after)
    assert after[-1][1].ref.z_m > held[-1][1].ref.z_m  # descending again
