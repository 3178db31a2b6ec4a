"""Figures render from any log the writer produces, including sparse ones (no truth, no torques)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg

from flightstack.log.writer import FlightLog
from flightstack.report.figures import FIGURE_NAMES, compare, render_all
from flightstack.report.metrics import load_log


def _sparse_log(path: Path) -> Path:
    # an attitude-level backend on hardware: no truth, no extras, torques and UDE columns empty
    with FlightLog(path, truth=False, extra=False) as log:
        for i in range(500):
            t = i / 100
            row: dict[str, float | str | None] = {c: None for c in log.columns}
            row.update(
                t_s=t,
                mode="mission",
                x_ref_m=0.0,
                y_ref_m=0.0,
                z_ref_m=-0.7,
                yaw_ref_rad=0.0,
                x_m=0.01 * t,
                y_m=-0.01 * t,
                z_m=-0.7,
                vx_m_s=0.01,
                vy_m_s=-0.01,
                vz_m_s=0.0,
                roll_rad=0.0,
                pitch_rad=0.0,
                yaw_rad=0.0,
                roll_ref_rad=0.0,
                pitch_ref_rad=0.0,
                thrust_n=6.6,
            )
            log.write_mapping(row)
    return path


def test_every_figure_renders_from_a_sparse_log(tmp_path: Path) -> None:
    log = load_log(_sparse_log(tmp_path / "hw.csv"))
    paths = render_all(log, tmp_path / "fig", window_s=(1.0, None))
    assert [p.name for p in paths] == [f"{n}.png" for n in FIGURE_NAMES]
    for p in paths:
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300, p.name
        assert img.std() > 0.01, f"{p.name} is blank"


def test_compare_into_a_directory(tmp_path: Path) -> None:
    a = load_log(_sparse_log(tmp_path / "a.csv"))
    b = load_log(_sparse_log(tmp_path / "b.csv"))
    (tmp_path / "out").mkdir()
    p = compare(a, b, tmp_path / "out", labels=("UDE", "PID"))
    assert p == tmp_path / "out" / "compare.png"
    img = mpimg.imread(p)
    assert img.shape[1] > img.shape[0]  # side by side: wider than tall
