"""Named variants derived from a tuned set (registered by ``flightstack.control.params``).

``tuned_hummingbird_periodic``
    ``tuned_hummingbird`` with eq 49's internal-model filter in x and y (the paper's own tool for
    a periodic disturbance, Case V): ``G(j omega) = 1``, so a disturbance at ``omega`` leaves no
    steady error at all (eq 42's ``1 - G`` has its zero there), where the first-order filter's
    x, y loop leaves ``|E/D|`` of about 0.09 s^2 at 1-1.6 rad/s. Everything else as tuned (lambda,
    k, T, b; Q 1). The frequency is the disturbance's: set ``x.omega_rad_s`` and
    ``y.omega_rad_s`` in the mission's overrides (a rotating or oscillating wind, a periodic
    trajectory's drag: a circle's frequency on both axes, a figure eight's on x and twice it on
    y). The default, 0.25 Hz (pi/2 rad/s) on both axes, is only a placeholder. Derived here,
    not tuned, so it follows a re-tune of ``tuned_hummingbird``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

PERIODIC_NAME = "tuned_hummingbird_periodic"
PERIODIC_DEFAULT_OMEGA_RAD_S = 0.5 * math.pi
PERIODIC_Q = 1.0


def periodic_variant(tuned: Any) -> Any:
    """``tuned`` (a ``ControlParams``) with the eq 49 filter in x and y at the default frequency."""
    axes = {}
    for a in ("x", "y"):
        ax = getattr(tuned, a)
        ude = dataclasses.replace(
            ax.ude, filter="internal_model", omega_rad_s=PERIODIC_DEFAULT_OMEGA_RAD_S, Q=PERIODIC_Q
        )
        axes[a] = dataclasses.replace(ax, ude=ude)
    return dataclasses.replace(tuned, **axes)


def register(sets: dict[str, Any]) -> None:
    """Add the variants of the sets present in ``sets`` (``PARAM_SETS``)."""
    if "tuned_hummingbird" in sets:
        sets[PERIODIC_NAME] = periodic_variant(sets["tuned_hummingbird"])
