"""Report figures (PNG, matplotlib Agg, no pyplot state) in the style of the paper's Sec 5.3.

- ``positions.png``: x, y, z and their references over time (paper Fig 6a, 9a, 13a)
- ``velocities.png``: vx, vy, vz (and references when logged) (Fig 6b, 13b)
- ``attitude.png``: roll, pitch, yaw and their references in degrees (Fig 5a, 6c, 13c)
- ``controls.png``: thrust and the three torques (Fig 7, 10, 12, 14)
- ``track.png``: the horizontal track with its reference, top view (Fig 8, 15)
- ``ude.png``: the UDE lumped-uncertainty estimates (not in the paper; for tuning T)
- ``compare(log_a, log_b, out)``: positions of two logs side by side on shared axes (Fig 16)

Estimates are solid, references dashed, simulator truth thin; every injected disturbance is
shaded between its on and off events. Positions are NED as logged (z negative up).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightstack.report.metrics import DisturbanceWindow, LogData, Window, disturbance_windows

DPI = 110
EST_STYLE: dict[str, Any] = {"color": "tab:blue", "lw": 1.3, "zorder": 2.0}
REF_STYLE: dict[str, Any] = {"color": "tab:red", "lw": 1.2, "ls": "--", "zorder": 3.0}
TRUTH_STYLE: dict[str, Any] = {"color": "0.35", "lw": 0.8, "alpha": 0.8, "zorder": 1.5}
SHADE_COLORS = ("tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
RAD_TO_DEG = math.degrees(1.0)

FIGURE_NAMES = ("positions", "velocities", "attitude", "controls", "track", "ude")


def _new_figure(
    rows: int, cols: int = 1, *, width_in: float = 10.0, row_h_in: float = 2.2
) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width_in, 0.9 + row_h_in * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex="col", squeeze=False)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _col(log: LogData, name: str) -> np.ndarray | None:
    if name not in log.columns:
        return None
    v = log[name]
    return v if np.isfinite(v).any() else None


def _shade(ax: Axes, windows: Sequence[DisturbanceWindow], t_end: float, *, label: bool) -> None:
    names = sorted({w.name for w in windows})
    for w in windows:
        color = SHADE_COLORS[names.index(w.name) % len(SHADE_COLORS)]
        end = t_end if w.end_s is None else w.end_s
        first = label and w is next(o for o in windows if o.name == w.name)
        ax.axvspan(
            w.start_s,
            end,
            color=color,
            alpha=0.15,
            lw=0,
            label=f"disturbance {w.name} ({w.axis})" if first else None,
        )


def _xlim(ax: Axes, log: LogData, window_s: Window) -> None:
    t = log.t_s
    lo, hi = float(t[0]), float(t[-1])
    if window_s is not None:
        lo = lo if window_s[0] is None else window_s[0]
        hi = hi if window_s[1] is None else window_s[1]
    if hi > lo:
        ax.set_xlim(lo, hi)


def _time_panels(
    log: LogData,
    panels: Sequence[tuple[str, Sequence[tuple[str, str, dict]], float]],
    title: str,
    path: Path,
    window_s: Window,
) -> Path:
    """One stacked time plot: ``panels`` = (y label, [(column, legend label, style)], scale).

    Legends sit outside the data: one figure legend on top when every panel shows the same
    series (estimate/reference/truth), else one legend right of each multi-series panel; the
    disturbance shading is always in the top legend.
    """
    fig, axes = _new_figure(len(panels))
    t = log.t_s
    windows, _ = disturbance_windows(log)
    drawn_labels: list[tuple[str, ...]] = []
    for i, (ylabel, series, scale) in enumerate(panels):
        ax = axes[i, 0]
        labels: list[str] = []
        for column, label, style in series:
            v = _col(log, column)
            if v is None:
                continue
            ax.plot(t, v * scale, label=label, **style)
            labels.append(label)
        drawn_labels.append(tuple(labels))
        if not labels:
            ax.text(
                0.5,
                0.5,
                "not logged by this backend",
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="0.4",
            )
        _shade(ax, windows, float(t[-1]), label=(i == 0))
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        _xlim(ax, log, window_s)
    uniform = len(set(drawn_labels)) == 1
    handles, names = axes[0, 0].get_legend_handles_labels()
    keep = [(h, n) for h, n in zip(handles, names, strict=True) if uniform or n.startswith("disturbance ")]
    if keep:
        fig.legend(
            [h for h, _ in keep],
            [n for _, n in keep],
            loc="outside lower center",
            ncols=min(len(keep), 6),
            fontsize="small",
            frameon=False,
        )
    if not uniform:
        for i, panel_labels in enumerate(drawn_labels):
            if len(panel_labels) > 1:
                h, n = axes[i, 0].get_legend_handles_labels()
                pairs = [(a, b) for a, b in zip(h, n, strict=True) if not b.startswith("disturbance ")]
                axes[i, 0].legend(
                    [a for a, _ in pairs],
                    [b for _, b in pairs],
                    loc="upper left",
                    bbox_to_anchor=(1.005, 1.0),
                    fontsize="small",
                )
    axes[-1, 0].set_xlabel("time t [s] (mission time)")
    fig.suptitle(title)
    return _save(fig, path)


def _name(log: LogData) -> str:
    return log.path.name


def _triplet(
    quantity: str,
    unit: str,
    est: str,
    ref: str | None,
    truth: str | None,
    scale: float = 1.0,
    est_label: str = "estimate",
) -> tuple[str, list[tuple[str, str, dict]], float]:
    series: list[tuple[str, str, dict]] = [(est, est_label, EST_STYLE)]
    if ref is not None:
        series.append((ref, "reference", REF_STYLE))
    if truth is not None:
        series.append((truth, "truth (sim)", TRUTH_STYLE))
    return (f"{quantity} [{unit}]", series, scale)


def plot_positions(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """Positions x, y, z (NED) [m] with references and truth over time (Fig 6a/13a)."""
    panels = [_triplet(a, "m", f"{a}_m", f"{a}_ref_m", f"{a}_true_m") for a in ("x", "y", "z")]
    return _time_panels(log, panels, f"Position, NED (z negative up): {_name(log)}", Path(path), window_s)


def plot_velocities(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """Velocities vx, vy, vz (NED) [m/s] with references (if logged) and truth (Fig 6b/13b)."""
    panels = [
        _triplet(f"v{a}", "m/s", f"v{a}_m_s", f"v{a}_ref_m_s", f"v{a}_true_m_s") for a in ("x", "y", "z")
    ]
    return _time_panels(log, panels, f"Velocity, NED: {_name(log)}", Path(path), window_s)


def plot_attitude(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """Roll, pitch, yaw [deg] with their references and truth (Fig 5a/6c/13c)."""
    panels = [
        _triplet("roll", "deg", "roll_rad", "roll_ref_rad", "roll_true_rad", RAD_TO_DEG),
        _triplet("pitch", "deg", "pitch_rad", "pitch_ref_rad", "pitch_true_rad", RAD_TO_DEG),
        _triplet("yaw", "deg", "yaw_rad", "yaw_ref_rad", "yaw_true_rad", RAD_TO_DEG),
    ]
    return _time_panels(log, panels, f"Attitude (FRD body, Euler ZYX): {_name(log)}", Path(path), window_s)


def plot_controls(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """Control inputs: collective thrust [N] and torques [N m] (Fig 7/14)."""
    style = {"color": "k", "lw": 1.0}
    panels = [
        ("thrust [N]", [("thrust_n", "thrust command", style)], 1.0),
        ("roll torque [N m]", [("tau_roll_nm", "tau roll", style)], 1.0),
        ("pitch torque [N m]", [("tau_pitch_nm", "tau pitch", style)], 1.0),
        ("yaw torque [N m]", [("tau_yaw_nm", "tau yaw", style)], 1.0),
    ]
    return _time_panels(log, panels, f"Control inputs: {_name(log)}", Path(path), window_s)


def plot_ude(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """UDE lumped uncertainty/disturbance estimates: translational [m/s^2], rotational [rad/s^2]."""
    colors = ("tab:blue", "tab:orange", "tab:green")
    trans = [(f"ude_{a}_m_s2", f"{a}", {"color": c, "lw": 1.1}) for a, c in zip("xyz", colors, strict=True)]
    rot = [
        (f"ude_{a}_rad_s2", a, {"color": c, "lw": 1.1})
        for a, c in zip(("roll", "pitch", "yaw"), colors, strict=True)
    ]
    panels = [
        ("position loops [m/s²]", trans, 1.0),
        ("attitude loops [rad/s²]", rot, 1.0),
    ]
    return _time_panels(log, panels, f"UDE disturbance estimates: {_name(log)}", Path(path), window_s)


def plot_track(log: LogData, path: str | Path, *, window_s: Window = None) -> Path:
    """Horizontal track, top view (north x up, east y right) [m], with its reference (Fig 8/15)."""
    fig = Figure(figsize=(7.0, 7.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    t = log.t_s
    sel = np.ones(t.size, dtype=bool)
    if window_s is not None:
        if window_s[0] is not None:
            sel &= t >= window_s[0]
        if window_s[1] is not None:
            sel &= t <= window_s[1]
    else:
        mission = log["mode"] == "mission"
        if mission.any():
            sel = mission
    ax.plot(log["y_ref_m"][sel], log["x_ref_m"][sel], label="reference", **REF_STYLE)
    ax.plot(log["y_m"][sel], log["x_m"][sel], label="estimate", **EST_STYLE)
    if log.has_truth:
        ax.plot(log["y_true_m"][sel], log["x_true_m"][sel], label="truth (sim)", **TRUTH_STYLE)
    xs, ys = log["y_m"][sel], log["x_m"][sel]
    if xs.size:
        ax.plot(xs[0], ys[0], "o", color="tab:green", label=f"start (t={t[sel][0]:.2f} s)")
        ax.plot(xs[-1], ys[-1], "s", color="k", label=f"end (t={t[sel][-1]:.2f} s)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncols=3, fontsize="small", frameon=False)
    what = "mission rows" if window_s is None else "window"
    ax.set_title(f"Horizontal track, top view ({what}): {_name(log)}")
    return _save(fig, Path(path))


def render_all(log: LogData, out_dir: str | Path, *, window_s: Window = None) -> list[Path]:
    """Write every figure (FIGURE_NAMES) as ``out_dir/<name>.png``; returns the paths."""
    out = Path(out_dir)
    plots = (plot_positions, plot_velocities, plot_attitude, plot_controls, plot_track, plot_ude)
    return [
        fn(log, out / f"{name}.png", window_s=window_s) for name, fn in zip(FIGURE_NAMES, plots, strict=True)
    ]


def compare(
    log_a: LogData,
    log_b: LogData,
    out: str | Path,
    *,
    labels: tuple[str, str] | None = None,
    window_s: Window = None,
) -> Path:
    """Positions of two flights side by side, same axes per row (paper Fig 16: UDE vs PID).

    Parameters
    ----------
    log_a, log_b : LogData
        the two flights (left, right)
    out : str | Path
        PNG to write; if it is an existing directory, ``out/compare.png``
    labels : tuple[str, str], optional
        column titles; default: the log file names
    window_s : tuple, optional
        time range to show [s]
    """
    path = Path(out)
    if path.is_dir():
        path = path / "compare.png"
    names = labels or (_name(log_a), _name(log_b))
    fig, axes = _new_figure(3, 2, width_in=13.0, row_h_in=2.4)
    for j, log in enumerate((log_a, log_b)):
        t = log.t_s
        windows, _ = disturbance_windows(log)
        for i, a in enumerate(("x", "y", "z")):
            ax = axes[i, j]
            ax.plot(t, log[f"{a}_m"], label="estimate", **EST_STYLE)
            ax.plot(t, log[f"{a}_ref_m"], label="reference", **REF_STYLE)
            if log.has_truth:
                ax.plot(t, log[f"{a}_true_m"], label="truth (sim)", **TRUTH_STYLE)
            _shade(ax, windows, float(t[-1]), label=(i == 0))
            ax.set_ylabel(f"{a} [m]")
            ax.grid(True, alpha=0.3)
            if i == 0:
                ax.set_title(names[j])
            _xlim(ax, log, window_s)
        axes[-1, j].set_xlabel("time t [s] (mission time)")
    for i in range(3):  # same y range per row so the two flights compare by eye
        lo = min(axes[i, 0].get_ylim()[0], axes[i, 1].get_ylim()[0])
        hi = max(axes[i, 0].get_ylim()[1], axes[i, 1].get_ylim()[1])
        axes[i, 0].set_ylim(lo, hi)
        axes[i, 1].set_ylim(lo, hi)
    seen: dict[str, Any] = {}
    for ax in axes[0]:
        for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(n, h)
    fig.legend(
        list(seen.values()),
        list(seen.keys()),
        loc="outside lower center",
        ncols=min(len(seen), 6),
        fontsize="small",
        frameon=False,
    )
    fig.suptitle(f"Position, NED: {names[0]} vs {names[1]}")
    return _save(fig, path)
