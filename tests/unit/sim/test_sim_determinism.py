"""Same seed -> bit-identical flight; different seeds differ; how time is split into
``advance_to`` calls does not matter."""

from __future__ import annotations

import math

import numpy as np

from flightstack.core.disturbances import Disturbance, DisturbanceSet
from flightstack.core.types import TruthSample
from sim_backend.config import Wind, default_sim_config
from sim_backend.sim import Simulation

COMMAND_PERIOD_S = 0.004


def _fly(seed: int, n_commands: int, substeps: int = 1) -> dict[str, list[object]]:
    """A scripted flight in attitude mode with gusts and a force disturbance, commanded every
    4 ms; ``advance_to`` is called ``substeps`` times per command period. Every sample and the
    truth at each command instant are logged, per kind."""
    cfg = default_sim_config(
        wind=Wind(steady_ned_m_s=(0.5, 0.0, 0.0), gust_sigma_m_s=0.5),
        forces=DisturbanceSet(
            (
                Disturbance(
                    name="f", point="force_x", kind="sinusoid", start_s=1.0, amplitude=0.3, frequency_hz=0.5
                ),
            )
        ),
    )
    sim = Simulation(cfg, np.random.default_rng(seed))
    sim.set_armed(True)
    log: dict[str, list[object]] = {"imu": [], "flow": [], "range": [], "battery": [], "truth": []}
    thrust = 1.3 * cfg.vehicle.mass_kg * 9.80665
    for i in range(n_commands):
        t0 = i * COMMAND_PERIOD_S
        sim.command_attitude(0.05 * math.sin(t0), 0.0, 0.1, thrust if t0 < 1.5 else 0.8 * thrust)
        for j in range(1, substeps + 1):
            sim.advance_to(t0 + COMMAND_PERIOD_S * j / substeps)
            b = sim.take_samples()
            for kind in ("imu", "flow", "range", "battery"):
                log[kind] += getattr(b, kind)
        log["truth"].append(sim.truth())
    return log


def test_same_seed_bit_identical():
    a, b = _fly(7, 1000), _fly(7, 1000)
    assert len(a["imu"]) > 1900 and len(a["flow"]) > 390 and len(a["range"]) > 38
    assert min(t.pos_ned_m[2] for t in a["truth"] if isinstance(t, TruthSample)) < -0.1  # it flew
    assert a == b  # dataclass equality: every float identical


def test_different_seeds_differ():
    a, b = _fly(7, 250), _fly(8, 250)
    assert a["imu"] != b["imu"] and a["flow"] != b["flow"] and a["truth"] != b["truth"]


def test_splitting_time_differently_changes_nothing():
    # given: the same command instants; once one advance_to per period, once four
    a = _fly(3, 500, substeps=1)
    b = _fly(3, 500, substeps=4)
    # then: identical samples and truth
    assert a == b
