"""Eq 42 frequency responses of a parameter set, and their plot.

For one channel (``y_ddot = a + D``, ``e = r - y``), eq 42 of the paper gives the tracking error
a lumped disturbance ``D`` leaves:

    E(s)/D(s) = (G(s) - 1) / ((s + lambda)(s + k))          (disturbance rejection)

and the law turns a measurement error ``n`` (noise on ``y`` and ``y_dot``) into channel
acceleration through ``C(s) = (lambda + k) s + lambda k + H1(s)(s + lambda)(s + k)/s`` with
``H1 = s G/(1 - G)`` (``flightstack.control.ude``); times ``b`` that is the command [output unit
per error unit] the noise becomes (noise amplification). For the first-order filter ``C`` is the
PID ``(lambda + k + 1/T) s + lambda k + (lambda + k)/T + lambda k/(T s)``. Both are evaluated
on ``s = j omega``; a low |E/D| is good rejection, a low |b C| at high frequency is low noise.

Eq 42 assumes the channel's ``b`` is the plant's. On a plant whose input gain is ``b_plant``
(x, y: ``1/g`` rad per m/s^2; z: the mass; roll, pitch: the inertia) the same loop gives
``E/D = -1 / (s^2 + (b / b_plant) C(s))``, which is eq 42 exactly when ``b = b_plant``. The
paper's x, y and z gains sit far below the physical ones (58x for x, y:
docs/paper.md#table-2-in-si), so its sets are compared on the physical plant this way
(``responses(..., b_plant=...)``, the plot).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flightstack.control.params import ControlParams, UdeAxisParams
from flightstack.control.ude import filter_for


def responses(
    p: UdeAxisParams, omega_rad_s: np.ndarray, b_plant: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(|E/D|, |b C|) of one channel at ``omega_rad_s``; eq 42 itself, or on a plant of input
    gain ``b_plant`` when given."""
    f = filter_for(p)
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    g = np.polyval(f.num, s) / np.polyval(f.den, s)
    lam, k = p.lambda_per_s, p.k_per_s
    e_over_d = (g - 1.0) / ((s + lam) * (s + k))
    h1 = s * g / (1.0 - g)
    c = (lam + k) * s + lam * k + h1 * (s + lam) * (s + k) / s
    if b_plant is not None:
        e_over_d = -1.0 / (s * s + (p.b / b_plant) * c)
    return np.abs(e_over_d), np.abs(p.b * c)


def plant_gain(axis: str) -> float:
    """The nominal Hummingbird's physical input gain of a channel (``b`` that makes eq 42 exact)."""
    from flightstack.control.params import NOMINAL_HUMMINGBIRD as v

    return {
        "x": 1.0 / v.g,
        "y": 1.0 / v.g,
        "z": v.mass_kg,
        "roll": v.inertia_xx_kg_m2,
        "pitch": v.inertia_yy_kg_m2,
        "yaw": v.inertia_zz_kg_m2,
    }[axis]


AXES_PLOTTED = (
    ("x", "x, y (rad of tilt per m)"),
    ("z", "z (N per m)"),
    ("roll", "roll, pitch (N m per rad)"),
)


def plot(sets: dict[str, ControlParams], path: str) -> str:
    """Eq 42 |E/D| and the noise gain |b C| for x/y, z and roll/pitch of each set; a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = np.logspace(-2, 3, 400)
    fig, axs = plt.subplots(2, len(AXES_PLOTTED), figsize=(13, 7), sharex=True)
    for col, (axis, label) in enumerate(AXES_PLOTTED):
        for name, ps in sets.items():
            ed, nc = responses(ps.axis(axis).ude, w, b_plant=plant_gain(axis))
            axs[0, col].loglog(w, ed, label=name)
            axs[1, col].loglog(w, nc, label=name)
        axs[0, col].set_title(f"{label}")
        axs[0, col].set_ylabel("|E/D| on the nominal plant [s^2]")
        axs[1, col].set_ylabel("noise gain |b C(jw)|")
        axs[1, col].set_xlabel("omega [rad/s]")
        for r in (0, 1):
            axs[r, col].grid(True, which="both", alpha=0.3)
            axs[r, col].legend(fontsize=8)
    fig.suptitle(
        "Eq 42 on the nominal Hummingbird: disturbance to error (top), measurement noise to command (bottom)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def summary(p: UdeAxisParams, b_plant: float | None = None) -> dict[str, Any]:
    """A few numbers of one channel: |E/D| at 0.1 and 1 rad/s, noise gain at 100 rad/s."""
    ed, nc = responses(p, np.array([0.1, 1.0, 100.0]), b_plant)
    return {"e_over_d_0p1": float(ed[0]), "e_over_d_1": float(ed[1]), "noise_gain_100": float(nc[2])}
