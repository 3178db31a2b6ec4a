"""UDE attitude controller (paper Sec 3.1, eqs 9-21; eq 46 with the first-order filter).

Three decoupled channels (eq 9): roll, pitch, yaw, each ``eta_ddot = B u + D`` with
``b = c/B`` in N m per rad/s^2 (Table 2). Errors: ``e = eta_r - eta`` (yaw wrapped into
[-pi, pi)), ``e_dot = eta_r_dot - omega`` with the measured body rate (the paper's small-angle
model: Euler rates = body rates, eqs 3-5). Reference derivatives: zero (the position loop gives
none analytically) or from a critically damped second-order state-variable filter.

Outputs: torques [N m] limited per axis, with the channels' anti-windup told the limited value;
``report_achieved`` lets a mixer that delivered less correct the state too. Inputs are checked:
any non-finite value raises ``ControlInputError`` before any state changes.

Runs at the attitude-loop rate it was built for (500 Hz in the runtime); no clock is read.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np

from flightstack.control.channel import make_channel
from flightstack.control.params import ControlParams, NominalVehicle
from flightstack.control.ude import INPUT_ABS_MAX, UdeChannel
from flightstack.core.errors import ConfigError, ControlInputError
from flightstack.core.rotation import wrap_pi


def _check_torques(tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float) -> None:
    for name, v in (("tau_roll_nm", tau_roll_nm), ("tau_pitch_nm", tau_pitch_nm), ("tau_yaw_nm", tau_yaw_nm)):
        if not math.isfinite(v):
            raise ControlInputError(f"{name} must be finite, got {v!r}")


class AttitudeOutput(NamedTuple):
    """Torques about FRD body axes [N m] and the UDE lumped-uncertainty estimates.

    ``ude_*_rad_s2``: ``D_hat`` of each channel [rad/s^2] (NaN when the axis flies the PID law,
    which has no estimate). ``saturated``: a torque limit was active this tick.
    """

    tau_roll_nm: float
    tau_pitch_nm: float
    tau_yaw_nm: float
    ude_roll_rad_s2: float
    ude_pitch_rad_s2: float
    ude_yaw_rad_s2: float
    saturated: bool


class RefDerivativeFilter:
    """Rate and acceleration of a reference from a critically damped second-order filter.

    ``x1_dot = x2``, ``x2_dot = w^2 (r - x1) - 2 w x2``; outputs ``(x2, x2_dot)``, i.e. the
    transfer functions ``w^2 s/(s + w)^2`` and ``w^2 s^2/(s + w)^2`` from ``r``. Discretised with
    Tustin, which is exact to second order at s = 0: a ramp gives its rate and zero acceleration
    in steady state, with no half-sample bias. ``angle=True`` unwraps ``r`` against the last
    input (yaw across +-pi) and re-centres the state so it stays bounded.
    """

    __slots__ = ("omega_rad_s", "angle", "_m", "_weq", "_w1", "_w2", "_r", "_init")

    def __init__(self, omega_rad_s: float, dt_s: float, *, angle: bool = False) -> None:
        if not (math.isfinite(omega_rad_s) and omega_rad_s > 0.0):
            raise ConfigError(
                f"must be a finite number > 0, got {omega_rad_s!r}", where="attitude_ref_filter_rad_s"
            )
        w = float(omega_rad_s)
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
        b = np.array([0.0, w * w])
        c = a.copy()  # outputs x2 and x2_dot = a[1] x + b[1] r
        c[0] = (0.0, 1.0)
        d = np.array([0.0, w * w])
        eye = np.eye(2)
        m = eye - 0.5 * dt_s * a
        ad = np.linalg.solve(m, eye + 0.5 * dt_s * a)
        bd = np.linalg.solve(m, b * dt_s)
        cd = np.linalg.solve(m.T, c.T).T
        dd = d + 0.5 * (c @ bd)
        self._m = tuple(float(v) for v in (*ad[0], bd[0], *ad[1], bd[1], *cd[0], dd[0], *cd[1], dd[1]))
        self._weq = tuple(float(v) for v in np.linalg.solve(eye - ad, bd))  # state for r = 1
        self.omega_rad_s = w
        self.angle = angle
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next ``update`` starts at rest on its input."""
        self._w1 = self._w2 = self._r = 0.0
        self._init = False

    def update(self, r: float) -> tuple[float, float]:
        """Feed this tick's reference ``r``; returns ``(r_dot, r_ddot)`` [unit/s, unit/s^2]."""
        if self._init:
            if self.angle:
                r = self._r + wrap_pi(r - self._r)
        else:
            self._w1, self._w2 = self._weq[0] * r, self._weq[1] * r
            self._init = True
        a11, a12, b1, a21, a22, b2, c11, c12, d1, c21, c22, d2 = self._m
        w1, w2 = self._w1, self._w2
        rd = c11 * w1 + c12 * w2 + d1 * r
        rdd = c21 * w1 + c22 * w2 + d2 * r
        w1, w2 = a11 * w1 + a12 * w2 + b1 * r, a21 * w1 + a22 * w2 + b2 * r
        if self.angle and not -math.pi <= r < math.pi:
            shift = r - wrap_pi(r)  # a constant offset in r and x1 is an equilibrium shift
            r -= shift
            w1 -= shift * self._weq[0]
            w2 -= shift * self._weq[1]
        self._w1, self._w2, self._r = w1, w2, r
        return rd, rdd


class AttitudeController:
    """Roll, pitch and yaw channels (UDE or PID per ``params.attitude_law``) at period ``dt_s``.

    Parameters
    ----------
    params : ControlParams
        Gains, law, reference-derivative mode and torque limits.
    vehicle : NominalVehicle
        Nominal vehicle (kept for symmetry with the position loop; the attitude law's ``b`` is
        in ``params``).
    dt_s : float
        Attitude-loop period [s] the channels are discretised for.
    """

    __slots__ = (
        "params",
        "vehicle",
        "dt_s",
        "_ch",
        "_filt",
        "_filtered",
        "_lim",
        "_pending",
        "_last",
        "_all_ude",
    )

    def __init__(self, params: ControlParams, vehicle: NominalVehicle, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"must be a finite number > 0, got {dt_s!r}", where="attitude dt_s")
        self.params = params
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        law = params.attitude_law
        self._ch = (
            make_channel(params.roll, law, dt_s),
            make_channel(params.pitch, law, dt_s),
            make_channel(params.yaw, law, dt_s),
        )
        self._filtered = params.attitude_ref_derivative == "filtered"
        w = params.attitude_ref_filter_rad_s
        self._filt = (
            RefDerivativeFilter(w, dt_s),
            RefDerivativeFilter(w, dt_s),
            RefDerivativeFilter(w, dt_s, angle=True),
        )
        self._lim = (params.tau_roll_max_nm, params.tau_pitch_max_nm, params.tau_yaw_max_nm)
        self._pending: tuple[float, float, float] | None = None
        self._last = (0.0, 0.0, 0.0)
        # every axis on the UDE law: step takes the channels' one-call path
        self._all_ude = all(type(c) is UdeChannel for c in self._ch)

    def reset(self) -> None:
        """Zero every channel and filter state (on disarm)."""
        for c in self._ch:
            c.reset()
        for f in self._filt:
            f.reset()
        self._pending = None
        self._last = (0.0, 0.0, 0.0)

    def engage(self, tau_roll_nm: float = 0.0, tau_pitch_nm: float = 0.0, tau_yaw_nm: float = 0.0) -> None:
        """Bumpless start: the next ``step`` outputs these torques [N m] (clamped to the limits)
        whatever its errors, and continues smoothly from there. Reference filters restart."""
        _check_torques(tau_roll_nm, tau_pitch_nm, tau_yaw_nm)
        lr, lp, ly = self._lim
        self._pending = (
            max(-lr, min(lr, tau_roll_nm)),
            max(-lp, min(lp, tau_pitch_nm)),
            max(-ly, min(ly, tau_yaw_nm)),
        )
        for f in self._filt:
            f.reset()

    def step(
        self,
        roll_ref_rad: float,
        pitch_ref_rad: float,
        yaw_ref_rad: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        rate_x_rad_s: float,
        rate_y_rad_s: float,
        rate_z_rad_s: float,
    ) -> AttitudeOutput:
        """One attitude-loop tick.

        Parameters
        ----------
        roll_ref_rad, pitch_ref_rad, yaw_ref_rad : float
            Euler ZYX references [rad].
        roll_rad, pitch_rad, yaw_rad : float
            Measured Euler ZYX attitude [rad].
        rate_x_rad_s, rate_y_rad_s, rate_z_rad_s : float
            Measured body rates, FRD [rad/s].

        Returns
        -------
        AttitudeOutput
            Torques [N m] within ``tau_*_max_nm``.

        Raises
        ------
        ControlInputError
            Any input non-finite (or beyond 1e6); no state changes.
        """
        m = INPUT_ABS_MAX
        if not (
            abs(roll_ref_rad)
            + abs(pitch_ref_rad)
            + abs(yaw_ref_rad)
            + abs(roll_rad)
            + abs(pitch_rad)
            + abs(yaw_rad)
            + abs(rate_x_rad_s)
            + abs(rate_y_rad_s)
            + abs(rate_z_rad_s)
            <= m
        ):
            self._reject(
                roll_ref_rad=roll_ref_rad,
                pitch_ref_rad=pitch_ref_rad,
                yaw_ref_rad=yaw_ref_rad,
                roll_rad=roll_rad,
                pitch_rad=pitch_rad,
                yaw_rad=yaw_rad,
                rate_x_rad_s=rate_x_rad_s,
                rate_y_rad_s=rate_y_rad_s,
                rate_z_rad_s=rate_z_rad_s,
            )
        if self._filtered:
            fr, fp, fy = self._filt
            rd_r, rdd_r = fr.update(roll_ref_rad)
            rd_p, rdd_p = fp.update(pitch_ref_rad)
            rd_y, rdd_y = fy.update(yaw_ref_rad)
        else:
            rd_r = rdd_r = rd_p = rdd_p = rd_y = rdd_y = 0.0
        cr, cp, cy = self._ch
        lr, lp, ly = self._lim
        e_r = roll_ref_rad - roll_rad
        e_p = pitch_ref_rad - pitch_rad
        e_y = wrap_pi(yaw_ref_rad - yaw_rad)
        ed_r = rd_r - rate_x_rad_s
        ed_p = rd_p - rate_y_rad_s
        ed_y = rd_y - rate_z_rad_s
        pend = self._pending
        if pend is not None:
            cr._engage(pend[0], e_r, ed_r, rd_r, rdd_r)
            cp._engage(pend[1], e_p, ed_p, rd_p, rdd_p)
            cy._engage(pend[2], e_y, ed_y, rd_y, rdd_y)
            self._pending = None
        if self._all_ude:
            ur, up, uy = cast("tuple[UdeChannel, UdeChannel, UdeChannel]", self._ch)
            t_r, s_r = ur._step_limited(e_r, ed_r, rd_r, rdd_r, lr)
            t_p, s_p = up._step_limited(e_p, ed_p, rd_p, rdd_p, lp)
            t_y, s_y = uy._step_limited(e_y, ed_y, rd_y, rdd_y, ly)
            self._last = (t_r, t_p, t_y)
            return AttitudeOutput(t_r, t_p, t_y, -ur._ud, -up._ud, -uy._ud, s_r or s_p or s_y)
        sat = False
        t_r = cr._command(e_r, ed_r, rd_r, rdd_r)
        if t_r > lr:
            t_r, sat = lr, True
        elif t_r < -lr:
            t_r, sat = -lr, True
        cr._commit(t_r)
        t_p = cp._command(e_p, ed_p, rd_p, rdd_p)
        if t_p > lp:
            t_p, sat = lp, True
        elif t_p < -lp:
            t_p, sat = -lp, True
        cp._commit(t_p)
        t_y = cy._command(e_y, ed_y, rd_y, rdd_y)
        if t_y > ly:
            t_y, sat = ly, True
        elif t_y < -ly:
            t_y, sat = -ly, True
        cy._commit(t_y)
        self._last = (t_r, t_p, t_y)
        return AttitudeOutput(t_r, t_p, t_y, cr.lumped_estimate, cp.lumped_estimate, cy.lumped_estimate, sat)

    def report_achieved(self, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float) -> None:
        """The mixer delivered these torques [N m] (the controller's part, without injected
        disturbances) instead of the last ``step``'s: the channels' anti-windup is corrected."""
        _check_torques(tau_roll_nm, tau_pitch_nm, tau_yaw_nm)
        cr, cp, cy = self._ch
        lr, tp, ty = self._last
        if tau_roll_nm != lr:
            cr._report(tau_roll_nm)
        if tau_pitch_nm != tp:
            cp._report(tau_pitch_nm)
        if tau_yaw_nm != ty:
            cy._report(tau_yaw_nm)
        self._last = (tau_roll_nm, tau_pitch_nm, tau_yaw_nm)

    @property
    def channels(self) -> tuple[object, object, object]:
        """The roll, pitch and yaw channels (for tests and diagnostics)."""
        return self._ch

    @staticmethod
    def _reject(**values: float) -> None:
        bad = [f"{k}={v!r}" for k, v in values.items() if not (-INPUT_ABS_MAX <= v <= INPUT_ABS_MAX)]
        if bad:
            raise ControlInputError("attitude controller input not finite or beyond 1e6: " + ", ".join(bad))
