"""Mixer: collective thrust and body torques to rotor speeds, the inverse of eq 2.

Rotors (paper Fig 1, "+" layout, FRD): 1 front, 2 right, 3 rear, 4 left; 1 and 3 clockwise.
With ``f_i = k_f w_i^2`` and ``c = h_M / k_f`` (yaw torque per newton of rotor thrust)::

    F = f1 + f2 + f3 + f4,  tau_roll = l (f4 - f2),  tau_pitch = l (f1 - f3),
    tau_yaw = c (f2 + f4 - f1 - f3)

so ``f1,3 = F/4 +- tau_pitch/(2 l) - tau_yaw/(4 c)`` and
``f2,4 = F/4 -+ tau_roll/(2 l) + tau_yaw/(4 c)``.

Saturation, when the rotor-thrust range ``[k_f w_min^2, k_f w_max^2]`` cannot hold the demand
(priorities as PX4's multirotor mixer without air-mode): roll and pitch are kept first (scaled
down together only if they alone do not fit), then the collective is moved as little as needed
to fit them, and yaw is given up first (scaled down to what is left).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightstack.core.errors import ConfigError, ControlInputError
from flightstack.vehicle.model import VehicleModel

_sqrt = math.sqrt
_isfinite = math.isfinite


class MixerOutput(NamedTuple):
    """Rotor speeds [rad/s] (rotors 1..4) and what they deliver (eq 2)."""

    rotor_speed_rad_s: tuple[float, float, float, float]
    thrust_n: float
    tau_roll_nm: float
    tau_pitch_nm: float
    tau_yaw_nm: float
    saturated: bool


class Mixer:
    """Thrust/torque allocation for the nominal "+" quadrotor (inverse of eq 2).

    Parameters
    ----------
    vehicle : VehicleModel
        Arm length, thrust and moment coefficients, the rotor speed range and the layout (this
        mixer allocates for the "+" layout only).
    """

    __slots__ = (
        "vehicle",
        "_kf",
        "_inv_kf",
        "_inv_2l",
        "_inv_4c",
        "_l",
        "_c",
        "_fmin",
        "_fmax",
        "_wmin",
        "_wmax",
    )

    def __init__(self, vehicle: VehicleModel) -> None:
        if vehicle.layout != "+":
            raise ConfigError(f"the mixer allocates for the '+' layout, not {vehicle.layout!r}", "layout")
        self.vehicle = vehicle
        self._kf = vehicle.thrust_coeff_n_s2
        self._inv_kf = 1.0 / vehicle.thrust_coeff_n_s2
        self._l = vehicle.arm_length_m
        self._c = vehicle.moment_coeff_nm_s2 / vehicle.thrust_coeff_n_s2
        self._inv_2l = 0.5 / self._l
        self._inv_4c = 0.25 / self._c
        self._wmin = vehicle.rotor_speed_min_rad_s
        self._wmax = vehicle.rotor_speed_max_rad_s
        self._fmin = self._kf * self._wmin**2
        self._fmax = self._kf * self._wmax**2

    def mix(
        self, thrust_n: float, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float
    ) -> tuple[float, float, float, float]:
        """Rotor speeds [rad/s] for rotors 1 (front), 2 (right), 3 (rear), 4 (left).

        Parameters
        ----------
        thrust_n : float
            Collective thrust along -z_body [N].
        tau_roll_nm, tau_pitch_nm, tau_yaw_nm : float
            Body torques, FRD [N m].

        Raises
        ------
        ControlInputError
            Any input non-finite.
        """
        return self._mix(thrust_n, tau_roll_nm, tau_pitch_nm, tau_yaw_nm)[0]

    def mix_full(
        self, thrust_n: float, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float
    ) -> MixerOutput:
        """As ``mix``, plus the thrust and torques the speeds deliver and a saturation flag."""
        w, sat = self._mix(thrust_n, tau_roll_nm, tau_pitch_nm, tau_yaw_nm)
        # forward(w), inline (this runs on every attitude tick)
        w1, w2, w3, w4 = w
        kf = self._kf
        f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        return MixerOutput(
            w, f1 + f2 + f3 + f4, self._l * (f4 - f2), self._l * (f1 - f3), self._c * (f2 + f4 - f1 - f3), sat
        )

    def forward(
        self, rotor_speed_rad_s: tuple[float, float, float, float]
    ) -> tuple[float, float, float, float]:
        """Eq 2: ``(F [N], tau_roll, tau_pitch, tau_yaw [N m])`` from rotor speeds [rad/s]."""
        w1, w2, w3, w4 = rotor_speed_rad_s
        kf = self._kf
        f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        return (f1 + f2 + f3 + f4, self._l * (f4 - f2), self._l * (f1 - f3), self._c * (f2 + f4 - f1 - f3))

    def _mix(
        self, thrust_n: float, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float
    ) -> tuple[tuple[float, float, float, float], bool]:
        if not _isfinite(thrust_n + tau_roll_nm + tau_pitch_nm + tau_yaw_nm):
            bad = [
                f"{n}={v!r}"
                for n, v in (
                    ("thrust_n", thrust_n),
                    ("tau_roll_nm", tau_roll_nm),
                    ("tau_pitch_nm", tau_pitch_nm),
                    ("tau_yaw_nm", tau_yaw_nm),
                )
                if not math.isfinite(v)
            ]
            raise ControlInputError("mixer input not finite: " + (", ".join(bad) or "sum overflows"))
        fmin, fmax = self._fmin, self._fmax
        rp = tau_pitch_nm * self._inv_2l  # +rotor 1, -rotor 3
        rr = tau_roll_nm * self._inv_2l  # +rotor 4, -rotor 2
        yq = tau_yaw_nm * self._inv_4c  # +rotors 2, 4; -rotors 1, 3
        t = 0.25 * thrust_n
        arp, arr = abs(rp), abs(rr)
        h = arp if arp > arr else arr
        sat = False
        span = fmax - fmin
        if 2.0 * h > span:
            # roll/pitch alone exceed the range: keep their ratio, centre the collective, no yaw
            s = span / (2.0 * h)
            rp *= s
            rr *= s
            arp *= s
            arr *= s
            t = 0.5 * (fmin + fmax)
            yq = 0.0
            sat = True
        else:
            lo, hi = fmin + h, fmax - h
            if t < lo:
                t, sat = lo, True
            elif t > hi:
                t, sat = hi, True
            # yaw takes what is left: rotors 1, 3 carry -yq, rotors 2, 4 carry +yq
            if yq > 0.0:
                room = min(t - arp - fmin, fmax - t - arr)
                if yq > room:
                    yq, sat = room, True
            elif yq < 0.0:
                room = min(fmax - t - arp, t - arr - fmin)
                if -yq > room:
                    yq, sat = -room, True
        f1 = t + rp - yq
        f3 = t - rp - yq
        f2 = t - rr + yq
        f4 = t + rr + yq
        ikf = self._inv_kf
        wmin, wmax = self._wmin, self._wmax
        # per rotor: sqrt(f / kf) clamped to [wmin, wmax] (unrolled)
        w1 = _sqrt(f1 * ikf) if f1 > 0.0 else 0.0
        w1 = wmin if w1 < wmin else (wmax if w1 > wmax else w1)
        w2 = _sqrt(f2 * ikf) if f2 > 0.0 else 0.0
        w2 = wmin if w2 < wmin else (wmax if w2 > wmax else w2)
        w3 = _sqrt(f3 * ikf) if f3 > 0.0 else 0.0
        w3 = wmin if w3 < wmin else (wmax if w3 > wmax else w3)
        w4 = _sqrt(f4 * ikf) if f4 > 0.0 else 0.0
        w4 = wmin if w4 < wmin else (wmax if w4 > wmax else w4)
        return (w1, w2, w3, w4), sat
