"""Benchmark of the simulator alone: real-time factor of plant + sensors at 1 kHz.

``plant_rtf`` hovers the default Hummingbird (default sensors, mismatch and battery: every
sensor on) for ``seconds`` of sim time and returns simulated seconds per wall-clock second.
A short warm-up run (imports, first allocations) is excluded. Issue 2 target: >= 50 on one core.

Run: ``python -m sim_backend.bench [seconds]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from sim_backend.config import default_sim_config
from sim_backend.sim import G_M_S2, Simulation

HOVER_Z_M = -1.0
COMMAND_PERIOD_S = 0.02  # 50 Hz: how often the benchmark's stand-in flight stack commands
# Altitude hold for attitude mode (PID on the truth, per unit nominal mass): keeps the vehicle
# airborne over the whole run so that flow and sonar see a real height.
_KP_1_S2 = 6.0
_KD_1_S = 4.0
_KI_1_S3 = 2.0


def _warm_up() -> None:
    sim = Simulation(default_sim_config(), np.random.default_rng(0))
    sim.set_armed(True)
    sim.command_attitude(0.0, 0.0, 0.0, 1.0)
    sim.advance_to(0.05)
    sim.take_samples()


def plant_rtf(seconds: float = 60.0, seed: int = 0, mode: str = "motor") -> float:
    """Simulated seconds per wall second for a ``seconds`` hover at 1 kHz with all sensors on.

    ``mode="motor"``: the exact true-plant hover speed is commanded every 20 ms (plant and
    sensors alone). ``mode="attitude"``: the vehicle firmware flies a level attitude with a 50 Hz
    altitude hold on the truth (adds the firmware's cost).
    """
    if mode not in ("motor", "attitude"):
        raise ValueError("mode must be 'motor' or 'attitude'")
    _warm_up()
    cfg = default_sim_config()
    sim = Simulation(cfg, np.random.default_rng(seed))
    sim.set_armed(True)
    w = sim.hover_rotor_speed_rad_s()
    sim.set_state((0.0, 0.0, HOVER_Z_M), rotor_speed_rad_s=(w, w, w, w))
    m_nom = cfg.vehicle.mass_kg
    integ = 0.0
    n = int(round(seconds / COMMAND_PERIOD_S))
    start = time.perf_counter()
    for i in range(n):
        if mode == "motor":
            w = sim.hover_rotor_speed_rad_s()
            sim.command_motors((w, w, w, w))
        else:
            tr = sim.truth()
            e = tr.pos_ned_m[2] - HOVER_Z_M
            integ += e * COMMAND_PERIOD_S
            thrust = m_nom * (G_M_S2 + _KP_1_S2 * e + _KD_1_S * tr.vel_ned_m_s[2] + _KI_1_S3 * integ)
            sim.command_attitude(0.0, 0.0, 0.0, thrust)
        sim.advance_to((i + 1) * COMMAND_PERIOD_S)
        sim.take_samples()
    wall = time.perf_counter() - start
    return sim.t_s / wall


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    seconds = float(args[0]) if args else 60.0
    for mode in ("motor", "attitude"):
        print(f"plant_rtf[{mode}] = {plant_rtf(seconds, mode=mode):.1f} (60 s hover, 1 kHz, all sensors)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
