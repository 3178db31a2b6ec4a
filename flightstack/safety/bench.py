"""Benchmark of the supervisor's per-update cost (for ``flightstack bench``; not a test).

The supervisor runs every position-loop tick (100 Hz) beside the controllers; its budget is
about 20 us per update on the companion. This measures the mean cost of
:meth:`Supervisor.update` on prepared inputs, so input construction is not counted.

It uses :func:`timeit.default_timer`, the standard library's benchmark clock; the supervisor
itself never reads a clock.
"""

from __future__ import annotations

from dataclasses import replace
from timeit import default_timer

from flightstack.core.types import LinkStatus, RcSample, StateEstimate
from flightstack.safety.modes import Event, Mode
from flightstack.safety.supervisor import Supervisor, SupervisorInputs, SupervisorParams

_DT_S = 0.01
SCENARIOS = ("mission", "manual_gate", "faults")


def _inputs(now_s: float, k: int, *, override: bool, fault: bool) -> SupervisorInputs:
    wobble = 0.001 * (k % 7)
    est = StateEstimate(
        timestamp_s=now_s,
        x_m=0.1 + wobble,
        y_m=-0.1,
        z_m=-0.7 - wobble,
        vx_m_s=0.05,
        vy_m_s=0.0,
        vz_m_s=0.0,
        roll_rad=0.01,
        pitch_rad=-0.02,
        yaw_rad=0.1,
        rate_x_rad_s=0.0,
        rate_y_rad_s=0.0,
        rate_z_rad_s=0.0,
        healthy=not fault,
        reason="bench fault" if fault else "",
    )
    link = LinkStatus(timestamp_s=now_s, connected=True, armed=True, autonomy_accepted=not override)
    rc = RcSample(
        timestamp_s=now_s,
        roll_norm=0.0,
        pitch_norm=0.2 if override else 0.0,
        yaw_norm=0.0,
        throttle_norm=0.5,
        override=override,
    )
    return SupervisorInputs(
        now_s=now_s,
        estimate=est,
        flow_age_s=0.01,
        range_age_s=0.02,
        imu_age_s=0.002,
        flow_quality=0.0 if fault else 200.0,
        link=link,
        rc=rc,
        battery_v=10.0 if fault else 12.0,
        attitude_loop_age_s=0.002,
        position_loop_age_s=0.0,
        armed=True,
        on_ground=False,
    )


def _flying_supervisor(params: SupervisorParams) -> tuple[Supervisor, float]:
    sup = Supervisor(params)
    t = 0.0
    ground = replace(_inputs(t, 0, override=False, fault=False), armed=False, on_ground=True)
    ground = replace(ground, estimate=replace(ground.estimate, z_m=0.0) if ground.estimate else None)
    sup.update(ground)
    if sup.prearm_check(ground, True, True, True):
        raise RuntimeError("bench set-up: pre-arm failed")
    sup.handle(t, Event.ARM)
    t += _DT_S
    sup.update(replace(ground, now_s=t, armed=True))
    sup.handle(t, Event.TAKEOFF_START)
    sup.handle(t, Event.TAKEOFF_DONE)
    if sup.mode is not Mode.MISSION:
        raise RuntimeError(f"bench set-up: mode {sup.mode}")
    return sup, t


def supervisor_update_us(n: int = 20000, scenario: str = "mission") -> float:
    """Mean wall time of one ``Supervisor.update`` [us].

    Parameters
    ----------
    n : int
        Number of updates timed (100 Hz simulated ticks).
    scenario : str
        ``mission`` (steady flight, nothing wrong: the common case), ``manual_gate`` (pilot
        holding the override, the gate evaluated every tick) or ``faults`` (estimator,
        battery failsafes active: detail strings formatted every tick, the worst case).
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {SCENARIOS}")
    sup, t = _flying_supervisor(SupervisorParams())
    override = scenario == "manual_gate"
    fault = scenario == "faults"
    warm = 300
    inputs = [_inputs(t + (k + 1) * _DT_S, k, override=override, fault=fault) for k in range(warm + n)]
    update = sup.update
    for i in inputs[:warm]:
        update(i)
    start = default_timer()
    for i in inputs[warm:]:
        update(i)
    elapsed = default_timer() - start
    return elapsed / n * 1e6


def main() -> None:
    """Print the figure for each scenario."""
    for s in SCENARIOS:
        print(f"supervisor_update_us[{s}] = {supervisor_update_us(scenario=s):.2f}")


if __name__ == "__main__":
    main()
