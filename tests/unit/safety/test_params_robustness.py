"""Parameter validation, rule-table validation, and odd inputs that must never raise."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightstack.core.errors import ConfigError
from flightstack.safety import (
    DEFAULT_RULES,
    Action,
    Event,
    Mode,
    Rule,
    Supervisor,
    SupervisorInputs,
    SupervisorParams,
)
from flightstack.safety.bench import supervisor_update_us
from flightstack.safety.rules import BACKEND_KINDS, LINK_LOSS_ACTION
from tests.unit.safety.safety_world import fly_to_mission, make_world


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"backend_kind": "px5"}, "backend_kind"),
        ({"flow_timeout_s": -1.0}, "flow_timeout_s"),
        ({"flow_timeout_s": 0.0}, "flow_timeout_s"),
        ({"link_timeout_s": math.nan}, "link_timeout_s"),
        ({"gate_dwell_s": math.inf}, "gate_dwell_s"),
        ({"battery_low_v": "10"}, "battery_low_v"),
        ({"fence_x_min_m": 5.0, "fence_x_max_m": 5.0}, "fence_x"),
        ({"fence_action": Action.MANUAL}, "fence_action"),
        ({"rc_loss_action": Action.EMERGENCY}, "rc_loss_action"),
        ({"max_tilt_rad": 2.0}, "max_tilt_rad"),
        ({"gate_max_tilt_rad": 1.2}, "gate_max_tilt_rad"),
        ({"gate_stick_centre_norm": 1.0}, "gate_stick_centre_norm"),
        ({"prearm_battery_min_v": 10.0}, "prearm_battery_min_v"),
        ({"min_flow_quality": 300}, "min_flow_quality"),
        ({"estimator_set_s": True}, "estimator_set_s"),
    ],
)
def test_bad_parameters_raise_config_error_naming_the_field(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        SupervisorParams(**kw)  # type: ignore[arg-type]


def test_default_parameters_are_valid_and_frozen() -> None:
    p = SupervisorParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.gate_dwell_s = 0.0  # type: ignore[misc]
    assert set(LINK_LOSS_ACTION) == BACKEND_KINDS


def test_every_backend_kind_resolves_the_default_rules() -> None:
    for kind in BACKEND_KINDS:
        sup = Supervisor(SupervisorParams(backend_kind=kind))
        assert sup.mode is Mode.DISARMED


def test_rule_table_rejects_bad_rows() -> None:
    base = DEFAULT_RULES[0]
    with pytest.raises(ConfigError, match="escalate_to"):
        Supervisor(SupervisorParams(), (dataclasses.replace(base, escalate_to=Action.WARN),))
    with pytest.raises(ConfigError, match="set_s"):
        Supervisor(SupervisorParams(), (dataclasses.replace(base, set_s=-1.0),))
    with pytest.raises(ConfigError, match="duplicate"):
        Supervisor(SupervisorParams(), (base, base))


def test_a_custom_rule_row_works_like_the_defaults() -> None:
    # given a table with one extra row: warn when the flow quality is marginal
    def marginal(i: SupervisorInputs, p: SupervisorParams) -> str | None:
        return "marginal flow" if i.flow_quality < 150 else None

    extra = Rule(
        name="flow_marginal", text="flow quality marginal", cond=marginal, action=Action.WARN, set_s=0.1
    )
    w = make_world()
    w.sup = Supervisor(SupervisorParams(), (*DEFAULT_RULES, extra))
    fly_to_mission(w)
    # when the quality is marginal
    w.flow_quality = 120
    d = w.run_for(0.5)
    # then a warning, the mission goes on
    assert d.action is Action.WARN and d.mode is Mode.MISSION and "flow_marginal" in d.failsafes


@pytest.mark.parametrize(
    "field",
    [
        "flow_age_s",
        "range_age_s",
        "imu_age_s",
        "flow_quality",
        "battery_v",
        "position_loop_age_s",
        "attitude_loop_age_s",
    ],
)
def test_nan_inputs_fail_closed_without_raising(field: str) -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when one input is NaN for a while
    d = None
    for _ in range(300):
        i = dataclasses.replace(w.inputs(), **{field: math.nan})  # type: ignore[arg-type]
        d = w.sup.update(i)
        w.now_s += 0.01
    # then no exception, the supervisor leaves the mission (NaN is never "healthy")
    assert d is not None and isinstance(d.mode, Mode)
    assert d.mode is not Mode.MISSION and d.action >= Action.HOLD
    assert w.sup.input_errors == 0


def test_wrong_type_input_is_counted_and_leaves_autonomy() -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when the runtime passes None for a float (a bug upstream)
    i = dataclasses.replace(w.inputs(), position_loop_age_s=None)  # type: ignore[arg-type]
    d = w.sup.update(i)
    # then no exception: counted, autonomy left, logged once
    assert w.sup.input_errors == 1
    assert d.mode is Mode.MANUAL and not d.autonomous
    assert ("failsafe", "supervisor_input_invalid: TypeError") in d.events
    d = w.sup.update(i)
    assert w.sup.input_errors == 2 and not [e for e in d.events if e[0] == "failsafe"]


@pytest.mark.parametrize("now_s", [math.nan, math.inf, None, "1.0"])
def test_bad_time_never_raises(now_s: object) -> None:
    # given a vehicle flying its mission
    w = make_world()
    fly_to_mission(w)
    # when an event carries a bad time, then it is refused (not acted on) and counted
    d = w.sup.handle(now_s, Event.OPERATOR_LAND)  # type: ignore[arg-type]
    assert d.mode is Mode.MISSION and [e for e, _ in d.events] == ["refused"]
    # when an update carries a bad time, then autonomy is left (fail closed)
    d = w.sup.update(dataclasses.replace(w.inputs(), now_s=now_s))  # type: ignore[arg-type]
    assert d.mode is Mode.MANUAL and not d.autonomous
    # when a crash report carries a bad time, then the crash is still taken
    d = w.sup.on_crash(now_s, "x")  # type: ignore[arg-type]
    assert ("crash", "x") in d.events
    assert w.sup.input_errors == 3


def test_clock_stepping_back_freezes_timers_instead_of_breaking_them() -> None:
    # given a flow-quality fault 0.3 s old (HOLD after 0.5 s)
    w = make_world()
    fly_to_mission(w)
    w.flow_quality = 0
    w.run_for(0.3)
    # when the clock steps back 10 s
    w.now_s -= 10.0
    d = w.run_for(5.0)
    # then the timers resume from the latest time seen: no early trigger, no crash
    assert d.mode is Mode.MISSION
    d = w.run_for(5.6)
    assert d.mode in (Mode.HOLD, Mode.LAND)


def test_decision_is_reused_when_nothing_changes() -> None:
    # given a steady mission
    w = make_world()
    fly_to_mission(w)
    w.tick()
    # when two quiet ticks pass
    d1 = w.tick()
    d2 = w.tick()
    # then the same (frozen) object comes back: no allocation per tick
    assert d1 is d2 and d1.events == ()


def test_bench_helper_returns_a_positive_figure() -> None:
    us = supervisor_update_us(n=2000)
    assert us > 0.0 and math.isfinite(us)
