"""The PX4 backends' online hover-thrust estimate (pure: time passed in).

Split from :mod:`drivers.px4_backend` (which re-exports it); used by the MAVSDK backend and by
:mod:`drivers.px4dds_backend`.
"""

from __future__ import annotations

import math

from flightstack.core.errors import ConfigError

G_M_S2 = 9.80665


class HoverThrustEstimator:
    """Online estimate of the normalised thrust that hovers the vehicle (pure, time passed in).

    PX4 maps normalised thrust linearly to force, and the accelerometer measures that force as
    specific force along body z: ``-acc_z m = thrust_norm T_max``. With the stack's nominal mass
    the hover value is therefore ``h = m g / T_max = g thrust_norm / (-acc_z)``, independent of
    tilt and of vertical acceleration. Both signals are low-passed with ``signal_tau_s`` (to line
    the thrust command up with the motors' response), the ratio is averaged with ``tau_s``, and
    the result is kept within ``bound_frac`` of the prior. Mass or thrust mismatch therefore
    shows up as a hover value that makes the vehicle respond as if it had its nominal mass.

    Only samples taken in free flight count (the caller says ``in_air``); on the ground the
    accelerometer reads gravity whatever the command.
    """

    __slots__ = (
        "airborne_s",
        "prior_norm",
        "value",
        "tau_s",
        "signal_tau_s",
        "bound_frac",
        "samples",
        "_cmd",
        "_acc",
        "_t",
    )

    def __init__(
        self, prior_norm: float, *, tau_s: float = 5.0, signal_tau_s: float = 0.3, bound_frac: float = 0.5
    ):
        if not 0.05 <= prior_norm <= 0.95:
            raise ConfigError(
                f"hover thrust prior must be in [0.05, 0.95], got {prior_norm!r}", "hover_thrust_norm"
            )
        self.prior_norm = prior_norm
        self.value = prior_norm
        self.tau_s = tau_s
        self.signal_tau_s = signal_tau_s
        self.bound_frac = bound_frac
        self.samples = 0
        self.airborne_s = 0.0  # flight time the estimate has learned from
        self._cmd: float | None = None
        self._acc = 0.0
        self._t = 0.0

    def update(self, t_s: float, thrust_norm: float, acc_z_frd_m_s2: float, in_air: bool) -> float:
        """Feed one (command, accelerometer) pair at ``t_s``; returns the current estimate."""
        if not (in_air and math.isfinite(thrust_norm) and math.isfinite(acc_z_frd_m_s2)):
            self._cmd = None  # restart the signal filters after a gap
            return self.value
        if self._cmd is None:
            self._cmd, self._acc, self._t = thrust_norm, acc_z_frd_m_s2, t_s
            return self.value
        dt = t_s - self._t
        if not 0.0 < dt < 0.5:
            self._cmd, self._acc, self._t = thrust_norm, acc_z_frd_m_s2, t_s
            return self.value
        self._t = t_s
        a = dt / (self.signal_tau_s + dt)
        self._cmd += a * (thrust_norm - self._cmd)
        self._acc += a * (acc_z_frd_m_s2 - self._acc)
        f = -self._acc
        if f < 0.25 * G_M_S2 or self._cmd < 0.02:
            return self.value  # near free fall or idle: the ratio means nothing
        meas = G_M_S2 * self._cmd / f
        b = dt / (self.tau_s + dt)
        lo = max(0.05, self.prior_norm * (1.0 - self.bound_frac))
        hi = min(0.95, self.prior_norm * (1.0 + self.bound_frac))
        self.value = min(hi, max(lo, self.value + b * (meas - self.value)))
        self.samples += 1
        self.airborne_s += dt
        return self.value
