"""Property-based state-machine test of the safety supervisor (hypothesis RuleBasedStateMachine).

Random sequences of world changes (pilot, link, estimate, sensors, battery, loops, vehicle),
time passing at the 100 Hz tick or in jumps, runtime/operator events (including ones callers
must not send), pre-arm + arm attempts and task crashes. After every call:

- nothing raises, the mode is a Mode, no input is counted as unreadable (all are well typed);
- ``autonomous`` only in TAKEOFF/MISSION/HOLD/LAND, never while the pilot's override switch is
  on or the vehicle reports emergency (an oracle computed here from the raw inputs);
- MANUAL never goes to MISSION; MANUAL goes to HOLD only on an update after an independent
  oracle of the gate (pilot cycled the switch, sticks centred, estimate healthy and fresh, inside
  the fence, tilt and speed within limits) has held for the whole dwell time;
- EMERGENCY is never left; every mode row is a real change.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from flightstack.core.types import LinkStatus, RcSample, StateEstimate
from flightstack.safety import Decision, Event, Mode, Supervisor, SupervisorInputs, SupervisorParams
from flightstack.safety.modes import AUTONOMOUS_MODES
from flightstack.safety.rules import BACKEND_KINDS

DT_S = 0.01
EPS = 1e-9

ESTIMATES = ["good"] * 6 + ["unhealthy", "none", "outside", "tilted", "fast", "flipped", "nan", "frozen"]
STICKS = [(0.0, 0.0, 0.0), (0.05, -0.05, 0.02), (0.5, 0.0, 0.0), (0.0, -1.0, 1.0)]


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.p = SupervisorParams()
        self.sup = Supervisor(self.p)
        self.now = 0.0
        # the world the runtime would measure
        self.est_kind = "good"
        self.frozen_at = 0.0
        self.flow_quality = 200.0
        self.flow_age = 0.01
        self.range_age = 0.02
        self.imu_age = 0.002
        self.rc_state = "ok"
        self.override = False
        self.sticks = STICKS[0]
        self.link_state = "ok"
        self.accepted = True
        self.emergency = False
        self.battery: float | None = 12.0
        self.att_age: float | None = 0.002
        self.pos_age = 0.0
        self.armed = False
        self.on_ground = True
        # oracle state
        self.last_inputs: SupervisorInputs | None = None
        self.last_override = False
        self.ov_seen_in_manual = False
        self.gate_good_since: float | None = None
        self.was_emergency = False
        self.gate_openings = 0

    @initialize(kind=st.sampled_from(sorted(BACKEND_KINDS)), dwell_s=st.sampled_from([0.3, 1.0]))
    def setup(self, kind: str, dwell_s: float) -> None:
        self.p = SupervisorParams(backend_kind=kind, gate_dwell_s=dwell_s)
        self.sup = Supervisor(self.p)

    @precondition(lambda self: self.sup.mode is Mode.EMERGENCY)
    @rule()
    def next_flight(self) -> None:
        """EMERGENCY ends a flight for good; the next flight gets a new supervisor."""
        self.sup = Supervisor(self.p)
        self.was_emergency = False
        self.ov_seen_in_manual = False
        self.gate_good_since = None

    # ------------------------------------------------------------------ world

    def inputs(self) -> SupervisorInputs:
        t = self.now
        est: StateEstimate | None = None
        if self.est_kind != "none":
            z = 0.0 if self.on_ground else -0.7
            kw: dict[str, object] = {}
            if self.est_kind == "unhealthy":
                kw = {"healthy": False, "reason": "test"}
            elif self.est_kind == "outside":
                kw = {"x_m": self.p.fence_x_max_m + 1.0}
            elif self.est_kind == "tilted":
                kw = {"roll_rad": 0.5}
            elif self.est_kind == "flipped":
                kw = {"pitch_rad": 2.0}
            elif self.est_kind == "fast":
                kw = {"vx_m_s": 2.0}
            elif self.est_kind == "nan":
                kw = {"y_m": math.nan}
            base: dict[str, object] = dict(
                timestamp_s=self.frozen_at if self.est_kind == "frozen" else t,
                x_m=0.0,
                y_m=0.0,
                z_m=z,
                vx_m_s=0.0,
                vy_m_s=0.0,
                vz_m_s=0.0,
                roll_rad=0.0,
                pitch_rad=0.0,
                yaw_rad=0.0,
                rate_x_rad_s=0.0,
                rate_y_rad_s=0.0,
                rate_z_rad_s=0.0,
            )
            base.update(kw)
            est = StateEstimate(**base)  # type: ignore[arg-type]
        link = None
        if self.link_state != "none":
            link = LinkStatus(
                timestamp_s=t - 10.0 if self.link_state == "stale" else t,
                connected=self.link_state != "down",
                armed=self.armed,
                autonomy_accepted=self.accepted,
                emergency=self.emergency,
            )
        rc = None
        if self.rc_state != "absent":
            rc = RcSample(
                timestamp_s=t,
                roll_norm=self.sticks[0],
                pitch_norm=self.sticks[1],
                yaw_norm=self.sticks[2],
                throttle_norm=0.5,
                override=self.override,
                present=self.rc_state == "ok",
            )
        return SupervisorInputs(
            now_s=t,
            estimate=est,
            flow_age_s=self.flow_age,
            range_age_s=self.range_age,
            imu_age_s=self.imu_age,
            flow_quality=self.flow_quality,
            link=link,
            rc=rc,
            battery_v=self.battery,
            attitude_loop_age_s=self.att_age,
            position_loop_age_s=self.pos_age,
            armed=self.armed,
            on_ground=self.on_ground,
        )

    @rule(
        override=st.sampled_from([False, False, False, True]),
        sticks=st.sampled_from(STICKS),
        rc_state=st.sampled_from(["ok", "ok", "ok", "absent", "lost"]),
    )
    def pilot(self, override: bool, sticks: tuple[float, float, float], rc_state: str) -> None:
        self.override, self.sticks, self.rc_state = override, sticks, rc_state

    @rule()
    def pilot_releases_centred(self) -> None:
        self.override, self.sticks, self.rc_state = False, STICKS[0], "ok"

    @rule(
        state=st.sampled_from(["ok"] * 5 + ["down", "stale", "none"]),
        accepted=st.booleans(),
        emergency=st.sampled_from([False, False, False, True]),
    )
    def link(self, state: str, accepted: bool, emergency: bool) -> None:
        self.link_state, self.accepted, self.emergency = state, accepted, emergency

    @rule(kind=st.sampled_from(ESTIMATES))
    def estimate(self, kind: str) -> None:
        if kind == "frozen" and self.est_kind != "frozen":
            self.frozen_at = self.now
        self.est_kind = kind

    @rule(
        quality=st.sampled_from([200.0, 200.0, 120.0, 0.0, math.nan]),
        flow_age=st.sampled_from([0.01, 0.01, 2.0, math.nan]),
        range_age=st.sampled_from([0.02, 0.02, 2.0]),
        imu_age=st.sampled_from([0.002] * 5 + [1.0]),
    )
    def sensors(self, quality: float, flow_age: float, range_age: float, imu_age: float) -> None:
        self.flow_quality, self.flow_age, self.range_age, self.imu_age = quality, flow_age, range_age, imu_age

    @rule(
        battery=st.sampled_from([12.0, 12.0, 10.0, None, math.nan]),
        att=st.sampled_from([0.002] * 3 + [None, None, 0.5, math.nan]),
        pos=st.sampled_from([0.0] * 5 + [0.5]),
    )
    def power_and_loops(self, battery: float | None, att: float | None, pos: float) -> None:
        self.battery, self.att_age, self.pos_age = battery, att, pos

    @rule(armed=st.sampled_from([True, True, True, False]), on_ground=st.sampled_from([False, False, True]))
    def vehicle(self, armed: bool, on_ground: bool) -> None:
        self.armed, self.on_ground = armed, on_ground

    @rule()
    def all_healthy_in_the_air(self) -> None:
        self.est_kind, self.flow_quality, self.flow_age, self.range_age, self.imu_age = (
            "good",
            200.0,
            0.01,
            0.02,
            0.002,
        )
        self.link_state, self.accepted, self.emergency = "ok", True, False
        self.battery, self.att_age, self.pos_age = 12.0, 0.002, 0.0
        self.armed, self.on_ground = True, False

    @rule(sticks=st.sampled_from(STICKS[2:]))
    def pilot_takes_over(self, sticks: tuple[float, float, float]) -> None:
        self.override, self.sticks, self.rc_state = True, sticks, "ok"

    @rule(
        fly_ticks=st.sampled_from([1, 50, 200]),
        where=st.sampled_from(["good", "good", "outside", "tilted", "fast", "unhealthy"]),
        sticks=st.sampled_from([STICKS[0], STICKS[0], STICKS[1], STICKS[2]]),
    )
    def pilot_flies_and_releases(
        self, fly_ticks: int, where: str, sticks: tuple[float, float, float]
    ) -> None:
        """Take over, fly, release the switch; the vehicle and sticks end up ``where``/``sticks``."""
        self.pilot_takes_over(STICKS[2])
        self.tick(fly_ticks)
        self.estimate(where)
        self.override, self.sticks, self.rc_state = False, sticks, "ok"

    # ------------------------------------------------------------------ calls

    @precondition(lambda self: self.sup.mode is Mode.DISARMED)
    @rule()
    def fly_to_mission(self) -> None:
        self._fly_to_mission()

    def _fly_to_mission(self) -> None:
        """The runtime's nominal start, so random sequences spend their time in the air."""
        self.all_healthy_in_the_air()
        self.override, self.sticks, self.rc_state = False, STICKS[0], "ok"
        self.armed, self.on_ground = False, True
        self._update()
        self.try_arm()
        self.armed = True
        self._update()
        for event in (Event.TAKEOFF_START, Event.TAKEOFF_DONE):
            before = self.sup.mode
            self._check(self.sup.handle(self.now, event), before, from_update=False)
            self.on_ground = False
            self.now = round(self.now + DT_S, 9)
            self._update()

    # hypothesis picks rules uniformly: a second entry makes a new flight likelier, so sequences
    # spend their time in the air rather than on the ground
    @precondition(lambda self: self.sup.mode is Mode.DISARMED)
    @rule()
    def fly_again(self) -> None:
        self._fly_to_mission()

    @rule(n=st.sampled_from([1, 3, 10, 40, 120, 150]))
    def tick(self, n: int) -> None:
        for _ in range(n):
            self._update()
            self.now = round(self.now + DT_S, 9)

    @rule(jump_s=st.sampled_from([0.3, 1.0, 3.0]))
    def time_jump(self, jump_s: float) -> None:
        self.now = round(self.now + jump_s, 9)
        self._update()

    @rule(event=st.sampled_from(list(Event)), detail=st.sampled_from(["", "operator key"]))
    def event(self, event: Event, detail: str) -> None:
        before = self.sup.mode
        d = self.sup.handle(self.now, event, detail)
        self._check(d, before, from_update=False)

    @rule(event=st.sampled_from([Event.OPERATOR_HAND_OVER, Event.OPERATOR_LAND, Event.MISSION_DONE]))
    def operator_or_mission(self, event: Event) -> None:
        """The events that matter most for the gate, likelier than in ``event``."""
        self.event(event, "")

    @rule()
    def try_arm(self) -> None:
        before = self.sup.mode
        fails = self.sup.prearm_check(self.inputs(), True, True, True)
        assert all(isinstance(f, str) and f for f in fails)
        d = self.sup.handle(self.now, Event.ARM)
        self._check(d, before, from_update=False)
        if fails:
            assert d.mode is before

    @precondition(lambda self: self.now > 30.0)
    @rule()
    def kill_and_confirm(self) -> None:
        before = self.sup.mode
        d = self.sup.handle(self.now, Event.OPERATOR_KILL)
        self._check(d, before, from_update=False)
        d = self.sup.handle(self.now, Event.OPERATOR_KILL_CONFIRM)
        self._check(d, d.mode if d.mode is Mode.EMERGENCY else before, from_update=False)

    @precondition(lambda self: self.now > 40.0)
    @rule()
    def crash(self) -> None:
        before = self.sup.mode
        d = self.sup.on_crash(self.now, "task died")
        self._check(d, before, from_update=False)
        assert not d.autonomous
        assert not [v for e, v in d.events if e == "refused"]

    # ------------------------------------------------------------------ oracle

    def _update(self) -> None:
        i = self.inputs()
        before = self.sup.mode
        d = self.sup.update(i)
        self.last_inputs = i
        rc = i.rc
        self.last_override = rc is not None and rc.present and rc.override
        link_ok = (
            i.link is not None and i.link.connected and i.now_s - i.link.timestamp_s <= self.p.link_timeout_s
        )
        emergency = link_ok and i.link is not None and i.link.emergency
        # gate oracle on the raw inputs
        if self._gate_ok(i, link_ok, emergency):
            if self.gate_good_since is None:
                self.gate_good_since = i.now_s
        else:
            self.gate_good_since = None
        self._check(d, before, from_update=True)
        assert not [v for e, v in d.events if e == "refused"], "the supervisor refused its own event"
        if self.last_override or emergency:
            assert not d.autonomous, (d, "autonomous while the pilot overrides")
            if before in (Mode.ARMED, Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND):
                assert d.mode in (Mode.MANUAL, Mode.EMERGENCY, Mode.DISARMED), "override did not hand over"
        if d.mode is Mode.MANUAL and self.last_override:
            self.ov_seen_in_manual = True

    def _gate_ok(self, i: SupervisorInputs, link_ok: bool, emergency: bool) -> bool:
        p = self.p
        rc, est = i.rc, i.estimate
        if rc is None or not rc.present or rc.override:
            return False
        c = p.gate_stick_centre_norm
        if max(abs(rc.roll_norm), abs(rc.pitch_norm), abs(rc.yaw_norm)) > c:
            return False
        if est is None or not est.healthy or i.now_s - est.timestamp_s > p.estimate_timeout_s:
            return False
        vals = (est.x_m, est.y_m, est.z_m, est.vx_m_s, est.vy_m_s, est.vz_m_s, est.roll_rad, est.pitch_rad)
        if not all(math.isfinite(v) for v in vals):
            return False
        if not (
            p.fence_x_min_m <= est.x_m <= p.fence_x_max_m and p.fence_y_min_m <= est.y_m <= p.fence_y_max_m
        ):
            return False
        if -est.z_m > p.fence_alt_max_m:
            return False
        if max(abs(est.roll_rad), abs(est.pitch_rad)) > p.gate_max_tilt_rad:
            return False
        if math.hypot(est.vx_m_s, est.vy_m_s) > p.gate_max_speed_m_s or abs(est.vz_m_s) > p.gate_max_vz_m_s:
            return False
        if not (i.flow_age_s <= p.flow_timeout_s and i.range_age_s <= p.range_timeout_s):
            return False
        return i.armed and not i.on_ground and link_ok and not emergency

    def _check(self, d: Decision, before: Mode, *, from_update: bool) -> None:
        assert isinstance(d, Decision) and isinstance(d.mode, Mode)
        assert d.mode is self.sup.mode
        if d.autonomous:
            assert d.mode in AUTONOMOUS_MODES
            assert not self.last_override, "autonomous while the pilot's switch is on"
        if self.was_emergency:
            assert d.mode is Mode.EMERGENCY, "left EMERGENCY"
        self.was_emergency = d.mode is Mode.EMERGENCY
        for kind, detail in d.events:
            assert isinstance(kind, str) and isinstance(detail, str)
            if kind != "mode":
                continue
            old, new = detail.split(":", 1)[0].split("->")
            assert old != new, detail
            if old == "manual":
                assert new not in ("mission", "takeoff", "land"), detail
                if new == "hold":
                    assert from_update, f"gate opened outside an update: {detail}"
                    assert self.ov_seen_in_manual, "re-engaged without the pilot cycling the switch"
                    assert self.gate_good_since is not None, "re-engaged while a gate condition failed"
                    assert self.now - self.gate_good_since >= self.p.gate_dwell_s - EPS, (
                        "gate dwell too short"
                    )
                    self.gate_openings += 1
            if new == "manual":
                # entering MANUAL: the pilot must cycle from here on
                self.ov_seen_in_manual = self.last_override
        if before is not Mode.MANUAL and d.mode is Mode.MANUAL and not any(e == "mode" for e, _ in d.events):
            raise AssertionError("entered MANUAL without a mode row")

    @invariant()
    def no_unreadable_inputs(self) -> None:
        assert self.sup.input_errors == 0


TestSupervisorStateMachine = SupervisorMachine.TestCase
TestSupervisorStateMachine.settings = settings(
    max_examples=300,
    stateful_step_count=80,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
