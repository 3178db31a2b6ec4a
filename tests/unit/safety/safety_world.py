"""Scripted-timeline helpers for the safety supervisor tests (simulated time, no clock)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from flightstack.core.types import LinkStatus, RcSample, StateEstimate
from flightstack.safety import Decision, Event, Mode, Supervisor, SupervisorInputs, SupervisorParams

DT_S = 0.01  # the runtime's 100 Hz position-loop tick


def estimate(now_s: float, **kw: Any) -> StateEstimate:
    """A healthy estimate at ``now_s``; hovering at 0.7 m (z = -0.7 NED) unless overridden."""
    base: dict[str, Any] = dict(
        timestamp_s=now_s,
        x_m=0.0,
        y_m=0.0,
        z_m=-0.7,
        vx_m_s=0.0,
        vy_m_s=0.0,
        vz_m_s=0.0,
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=0.0,
        rate_x_rad_s=0.0,
        rate_y_rad_s=0.0,
        rate_z_rad_s=0.0,
        flow_quality=200,
        range_m=0.7,
    )
    base.update(kw)
    return StateEstimate(**base)


@dataclass
class World:
    """What the runtime would measure; tests mutate it and call :meth:`tick`.

    Ages are given as "sensor alive" flags plus explicit overrides, so a timeline reads as
    "flow stops at t=3" rather than as arithmetic on ages.
    """

    sup: Supervisor
    now_s: float = 0.0
    est_kw: dict[str, Any] = field(default_factory=dict)
    estimate_present: bool = True
    estimate_frozen_at_s: float | None = None
    flow_quality: float = 200.0
    flow_stopped_at_s: float | None = None
    range_stopped_at_s: float | None = None
    imu_stopped_at_s: float | None = None
    link_present: bool = True
    link_connected: bool = True
    link_stopped_at_s: float | None = None
    autonomy_accepted: bool = True
    vehicle_mode: str = "OFFBOARD"
    emergency: bool = False
    rc_present: bool = True
    rc_has_pilot: bool = True
    rc_override: bool = False
    sticks: tuple[float, float, float] = (0.0, 0.0, 0.0)
    battery_v: float | None = 12.0
    attitude_loop_age_s: float | None = 0.002
    position_loop_stopped_at_s: float | None = None
    armed: bool = False
    on_ground: bool = True

    def inputs(self) -> SupervisorInputs:
        t = self.now_s
        est = None
        if self.estimate_present:
            ts = t if self.estimate_frozen_at_s is None else self.estimate_frozen_at_s
            kw: dict[str, Any] = {"z_m": 0.0, "range_m": 0.1} if self.on_ground else {}
            kw.update(self.est_kw)
            est = estimate(ts, **kw)

        def age(stopped: float | None) -> float:
            return 0.005 if stopped is None else t - stopped

        link = None
        if self.link_present:
            link_ts = t if self.link_stopped_at_s is None else self.link_stopped_at_s
            link = LinkStatus(
                timestamp_s=link_ts,
                connected=self.link_connected,
                armed=self.armed,
                autonomy_accepted=self.autonomy_accepted,
                vehicle_mode=self.vehicle_mode,
                emergency=self.emergency,
            )
        rc = None
        if self.rc_has_pilot:
            rc = RcSample(
                timestamp_s=t,
                roll_norm=self.sticks[0],
                pitch_norm=self.sticks[1],
                yaw_norm=self.sticks[2],
                throttle_norm=0.5,
                override=self.rc_override,
                present=self.rc_present,
            )
        return SupervisorInputs(
            now_s=t,
            estimate=est,
            flow_age_s=age(self.flow_stopped_at_s),
            range_age_s=age(self.range_stopped_at_s),
            imu_age_s=age(self.imu_stopped_at_s),
            flow_quality=self.flow_quality,
            link=link,
            rc=rc,
            battery_v=self.battery_v,
            attitude_loop_age_s=self.attitude_loop_age_s,
            position_loop_age_s=age(self.position_loop_stopped_at_s),
            armed=self.armed,
            on_ground=self.on_ground,
        )

    def tick(self) -> Decision:
        """One 100 Hz supervisor update at the current time, then advance the clock."""
        d = self.sup.update(self.inputs())
        self.log.extend((self.now_s, e, v) for e, v in d.events)
        self.now_s = round(self.now_s + DT_S, 9)
        return d

    def run_for(self, seconds: float) -> Decision:
        """Tick for ``seconds`` of simulated time; return the last decision."""
        n = max(1, round(seconds / DT_S))
        d = self.tick()
        for _ in range(n - 1):
            d = self.tick()
        return d

    def run_until(self, pred: Any, limit_s: float) -> tuple[float, Decision]:
        """Tick until ``pred(decision)``; return (time of that tick, decision). Fails past the limit."""
        end = self.now_s + limit_s
        while self.now_s <= end + 1e-9:
            t = self.now_s
            d = self.tick()
            if pred(d):
                return t, d
        raise AssertionError(f"condition not reached within {limit_s} s (mode {self.sup.mode})")

    def handle(self, event: Event, detail: str = "") -> Decision:
        d = self.sup.handle(self.now_s, event, detail)
        self.log.extend((self.now_s, e, v) for e, v in d.events)
        return d

    def __post_init__(self) -> None:
        self.log: list[tuple[float, str, str]] = []

    def events(self, kind: str) -> list[str]:
        return [v for _, e, v in self.log if e == kind]


def make_world(**params: Any) -> World:
    return World(sup=Supervisor(SupervisorParams(**params)))


def fly_to_mission(w: World) -> Decision:
    """Pre-arm, arm, take off and reach MISSION at 0.7 m, as the runtime would."""
    w.tick()
    fails = w.sup.prearm_check(w.inputs(), mission_ok=True, mission_inside_fence=True, backend_has_rc=True)
    assert fails == [], fails
    assert w.handle(Event.ARM).mode is Mode.ARMED
    w.armed = True
    w.tick()
    assert w.handle(Event.TAKEOFF_START).mode is Mode.TAKEOFF
    w.on_ground = False
    w.run_for(0.5)
    d = w.handle(Event.TAKEOFF_DONE)
    assert d.mode is Mode.MISSION, d
    d = w.tick()
    assert d.mode is Mode.MISSION and d.autonomous
    return d
