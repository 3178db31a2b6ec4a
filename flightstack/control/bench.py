"""Benchmark of one full cascade tick (position step + attitude step + mixer; no estimator).

Uses ``timeit`` (the standard benchmark timer); control laws themselves never read a clock.
"""

from __future__ import annotations

import math
import statistics
import timeit

from flightstack.control.attitude import AttitudeController
from flightstack.control.mixer import Mixer
from flightstack.control.params import NOMINAL_HUMMINGBIRD, get_params
from flightstack.control.position import PositionController
from flightstack.core.types import Reference, StateEstimate

POSITION_DT_S = 0.01  # runtime position loop, 100 Hz
ATTITUDE_DT_S = 0.002  # runtime attitude loop, 500 Hz
_N_STATES = 64  # distinct estimates cycled through so the branch pattern is realistic


def _estimates() -> list[StateEstimate]:
    out = []
    for i in range(_N_STATES):
        a = 2.0 * math.pi * i / _N_STATES
        out.append(
            StateEstimate(
                timestamp_s=0.01 * i,
                x_m=0.05 * math.sin(a),
                y_m=0.04 * math.cos(a),
                z_m=-0.7 + 0.01 * math.sin(3 * a),
                vx_m_s=0.02 * math.cos(a),
                vy_m_s=-0.02 * math.sin(a),
                vz_m_s=0.01 * math.cos(3 * a),
                roll_rad=0.01 * math.sin(2 * a),
                pitch_rad=0.01 * math.cos(2 * a),
                yaw_rad=0.02 * math.sin(a),
                rate_x_rad_s=0.05 * math.cos(2 * a),
                rate_y_rad_s=-0.05 * math.sin(2 * a),
                rate_z_rad_s=0.01 * math.cos(a),
            )
        )
    return out


def cascade_tick_us(repeats: int = 5, n: int = 20000, param_set: str = "paper") -> float:
    """Median time of one cascade tick [microseconds] over ``repeats`` runs of ``n`` ticks.

    One tick: ``PositionController.step`` + ``AttitudeController.step`` + ``Mixer.mix``, with
    the parameter set ``param_set`` ("paper": first-order filters; "paper_case5": eq 49 on x, y).
    """
    params = get_params(param_set)
    pos = PositionController(params, NOMINAL_HUMMINGBIRD, POSITION_DT_S)
    att = AttitudeController(params, NOMINAL_HUMMINGBIRD, ATTITUDE_DT_S)
    mixer = Mixer(NOMINAL_HUMMINGBIRD)
    ref = Reference(x_m=0.0, y_m=0.0, z_m=-0.7)
    ests = _estimates()
    mask = _N_STATES - 1
    counter = [0]

    def tick() -> None:
        i = counter[0] = (counter[0] + 1) & mask
        est = ests[i]
        p = pos.step(ref, est)
        a = att.step(
            p.roll_ref_rad,
            p.pitch_ref_rad,
            p.yaw_ref_rad,
            est.roll_rad,
            est.pitch_rad,
            est.yaw_rad,
            est.rate_x_rad_s,
            est.rate_y_rad_s,
            est.rate_z_rad_s,
        )
        mixer.mix(p.thrust_n, a.tau_roll_nm, a.tau_pitch_nm, a.tau_yaw_nm)

    timer = timeit.Timer(tick)
    runs = timer.repeat(repeat=repeats, number=n)
    return statistics.median(runs) / n * 1e6


if __name__ == "__main__":
    for name in ("paper", "paper_case5"):
        print(f"cascade_tick_us[{name}] = {cascade_tick_us(param_set=name):.2f}")
