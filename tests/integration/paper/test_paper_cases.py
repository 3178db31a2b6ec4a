"""The paper's experiments on the simulator, judged from the log's raw columns.

Full cascade (UDE position loop -> roll/pitch/thrust -> UDE attitude loop -> mixer), flying on
the estimate (not truth), default (noisy) sensor profile and the default plant mismatch. All
figures are estimate vs reference, as the paper measured, unless named ``true``.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "missions" / "paper"


def _fly(tmp: Path, name: str, seed: int = 0, **estimator: str) -> dict[str, np.ndarray]:
    path = PAPER / f"{name}.yaml"
    spec = load_mission(path)
    if estimator:
        spec = dataclasses.replace(spec, estimator=dataclasses.replace(spec.estimator, **estimator))
    log = tmp / f"{name}-{seed}-{'-'.join(estimator.values())}.csv"
    res = fly_mission(spec, mission_path=str(path), uri=parse_backend_uri("sim"), flow_url=None,
                      log_path=log, seed=seed, realtime=False)  # fmt: skip
    assert res.outcome.completed, res.message
    with open(log, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for k in rows[0]:
        if k in ("mode", "phase"):
            cols[k] = np.array([r[k] for r in rows])
        else:
            cols[k] = np.array([float(r[k]) if r[k] != "" else math.nan for r in rows])
    return cols


def _window(c: dict[str, np.ndarray], a: float, b: float) -> np.ndarray:
    return (c["t_s"] >= a) & (c["t_s"] <= b)


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_case2_hover_both_estimator_modes(tmp_path: Path) -> None:
    zdot_noise = {}
    for mode in ("paper", "fused"):
        c = _fly(tmp_path, "case2_hover", mode=mode)
        w = _window(c, 5.0, 62.0)
        for ax, paper_rmse in (("x", 0.030), ("y", 0.038), ("z", 0.017)):
            e = c[f"{ax}_ref_m"][w] - c[f"{ax}_m"][w]
            assert _rmse(e) <= paper_rmse, (mode, ax, _rmse(e))
            et = c[f"{ax}_ref_m"][w] - c[f"{ax}_true_m"][w]
            assert _rmse(et) < 0.15, (mode, ax, _rmse(et))
        zdot_noise[mode] = _rmse(c["vz_m_s"][w] - c["vz_true_m_s"][w])
    assert zdot_noise["fused"] <= 0.5 * zdot_noise["paper"], zdot_noise


def test_case3a_regression_peaks_and_recovery(tmp_path: Path) -> None:
    """Regression test, not validation: the x, y ``b`` reading of Table 2 (0.1 degree of tilt per
    m/s^2) was chosen because it gives the paper's Case III(a) peaks. Paper (Sec 5.3.3): |peaks|
    0.566, 0.634 m (x), 0.670, 0.634 m (y), recovery within 5 s; the simulator at seed 0: 0.658,
    0.676 m (x), 0.692, 0.677 m (y), recovery 4.0 s (docs/paper.md)."""
    c = _fly(tmp_path, "case3a_position_disturbance")
    t = c["t_s"]
    ex = c["x_ref_m"] - c["x_m"]
    ey = c["y_ref_m"] - c["y_m"]
    lo, hi = 0.566 * 0.75, 0.670 * 1.25
    for e, edges in ((ex, (10.0, 40.0)), (ey, (25.0, 55.0))):
        for i, edge in enumerate(edges):
            nxt = edges[i + 1] if i + 1 < len(edges) else edge + 15.0
            w = (t >= edge) & (t < nxt)
            peak = float(np.max(np.abs(e[w])))
            assert lo <= peak <= hi, (edge, peak)
            # recovery: 1 s moving average of |error| first back below 0.1 m
            a = np.abs(e)
            n = 100
            ma = np.convolve(a, np.ones(n) / n, mode="full")[: len(a)]
            after = np.nonzero((t >= edge) & (t < nxt))[0]
            exceeded = False
            rec = None
            for k in after:
                if ma[k] >= 0.1:
                    exceeded = True
                elif exceeded:
                    rec = t[k] - edge
                    break
            assert rec is not None and rec <= 5.0, (edge, rec)


def _sine_amp(t: np.ndarray, e: np.ndarray, f_hz: float) -> float:
    a = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(a, e, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


@pytest.mark.slow
def test_case5_ude_cancels_what_pid_cannot(tmp_path: Path) -> None:
    amps = {}
    for name in ("case5_ude", "case5_pid"):
        c = _fly(tmp_path, name)
        assert c["t_s"][-1] >= 130.0
        w = (c["t_s"] >= 60.0) & np.isin(c["mode"], ["mission"])
        amps[name] = max(
            _sine_amp(c["t_s"][w], (c[f"{ax}_ref_m"] - c[f"{ax}_m"])[w], 0.1) for ax in ("x", "y")
        )
    assert amps["case5_pid"] > 0.2, amps  # the disturbance really hurts the PID
    assert amps["case5_ude"] <= 0.1 * amps["case5_pid"], amps
