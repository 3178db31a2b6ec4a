"""PID baseline of Case V (Sec 5.3.5, Table 5): ``u = kP e + kI int(e) - kD xi_dot``.

Derivative on measurement (``ref_rate_weight`` 0, the paper's form): the reference rate does not
enter unless asked for, so a reference step gives no derivative kick. Same two-phase interface
as ``UdeChannel`` (``command``/``commit``), so any loop can fly either law.

Discretisation: rectangular integral (the output uses ``I[n]``, then
``I[n+1] = I[n] + dt e[n]``). Anti-windup: back-calculation, ``I`` gets
``(dt/T_t) (u_applied - u)/kI``, so with the output held at a limit ``I`` relaxes with time
constant ``T_t`` (``sqrt(kD/kI)`` by default, Astrom's rule of thumb; at least one period) and
stays bounded.
"""

from __future__ import annotations

import math

from flightstack.control.params import PidAxisParams
from flightstack.control.ude import _check
from flightstack.core.errors import ConfigError


class PidChannel:
    """One PID channel with its integral state, discretised for loop period ``dt_s`` [s].

    Gains in output units per error unit (see ``PidAxisParams``).
    """

    __slots__ = (
        "kp",
        "ki",
        "kd",
        "dt_s",
        "ref_rate_weight",
        "tracking_time_s",
        "_aw_gain",
        "_i",
        "_pending",
        "_pe",
        "_pu",
        "_committed_u",
    )

    def __init__(
        self,
        *,
        kp: float,
        ki: float,
        kd: float,
        dt_s: float,
        ref_rate_weight: float = 0.0,
        tracking_time_s: float | None = None,
    ) -> None:
        PidAxisParams(kp=kp, ki=ki, kd=kd, ref_rate_weight=ref_rate_weight, tracking_time_s=tracking_time_s)
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"must be a finite number > 0, got {dt_s!r}", where="dt_s")
        self.kp = float(kp)
        self.ki = float(ki)
        self.kd = float(kd)
        self.dt_s = float(dt_s)
        self.ref_rate_weight = float(ref_rate_weight)
        if tracking_time_s is None:
            if ki > 0.0 and kd > 0.0:
                tracking_time_s = math.sqrt(kd / ki)
            elif ki > 0.0:
                tracking_time_s = 0.5 * kp / ki if kp > 0.0 else dt_s
            else:
                tracking_time_s = dt_s
        self.tracking_time_s = max(float(tracking_time_s), self.dt_s)
        # dt/T_t <= 1 keeps the saturated integrator's discrete pole (1 - dt/T_t) in [0, 1).
        self._aw_gain = (self.dt_s / self.tracking_time_s) / self.ki if self.ki > 0.0 else 0.0
        self.reset()

    @classmethod
    def from_params(cls, p: PidAxisParams, dt_s: float) -> PidChannel:
        """A channel for one axis's ``PidAxisParams`` at loop period ``dt_s`` [s]."""
        return cls(
            kp=p.kp,
            ki=p.ki,
            kd=p.kd,
            dt_s=dt_s,
            ref_rate_weight=p.ref_rate_weight,
            tracking_time_s=p.tracking_time_s,
        )

    def reset(self) -> None:
        """Zero integral."""
        self._i = 0.0
        self._pending = False
        self._pe = self._pu = self._committed_u = 0.0

    @property
    def state(self) -> tuple[float, ...]:
        """The integral ``int(e) dt`` [error unit x s]."""
        return (self._i,)

    @property
    def lumped_estimate(self) -> float:
        """A PID has no uncertainty estimate: NaN (logged as such)."""
        return math.nan

    def command(self, e: float, e_dot: float, r_dot: float = 0.0) -> float:
        """Output before limits [output unit]; ``commit`` must follow.

        Parameters
        ----------
        e : float
            ``r - y`` [unit].
        e_dot : float
            ``r_dot - y_dot`` with ``y_dot`` measured [unit/s].
        r_dot : float
            The reference rate contained in ``e_dot`` [unit/s]; with ``ref_rate_weight`` 0 it is
            taken out again (derivative on measurement: ``-kd y_dot``).
        """
        _check("e", e)
        _check("e_dot", e_dot)
        _check("r_dot", r_dot)
        return self._command(e, e_dot, r_dot, 0.0)

    def commit(self, u_applied: float) -> None:
        """Advance the integral, telling it the output actually applied [output unit]."""
        _check("u_applied", u_applied)
        if not self._pending:
            raise RuntimeError("PidChannel.commit() without a preceding command()")
        self._commit(u_applied)

    def step(
        self, e: float, e_dot: float, r_dot: float = 0.0, u_min: float = -math.inf, u_max: float = math.inf
    ) -> float:
        """``command`` + clamp + ``commit``; returns the applied output."""
        u = self.command(e, e_dot, r_dot)
        ua = u_min if u < u_min else (u_max if u > u_max else u)
        self._commit(ua)
        return ua

    def engage(self, u_now: float | None, e: float, e_dot: float, r_dot: float = 0.0) -> None:
        """Bumpless: set the integral so the next ``command`` with these inputs returns ``u_now``
        (``None``: zero integral)."""
        _check("e", e)
        _check("e_dot", e_dot)
        _check("r_dot", r_dot)
        if u_now is not None:
            _check("u_now", u_now)
        self._engage(u_now, e, e_dot, r_dot, 0.0)

    def report_achieved(self, u_achieved: float) -> None:
        """A later stage delivered ``u_achieved`` instead of the committed output."""
        _check("u_achieved", u_achieved)
        self._report(u_achieved)

    # ------------------------------------------------------------------ unchecked (hot path)
    def _command(self, e: float, e_dot: float, r_dot: float, r_ddot: float) -> float:
        u = self.kp * e + self.ki * self._i + self.kd * (e_dot - (1.0 - self.ref_rate_weight) * r_dot)
        self._pe = e
        self._pu = u
        self._pending = True
        return u

    def _commit(self, u_applied: float) -> None:
        aw = 0.0 if u_applied == self._pu else u_applied - self._pu
        self._i += self.dt_s * self._pe + self._aw_gain * aw
        self._committed_u = u_applied
        self._pending = False

    def _report(self, u_achieved: float) -> None:
        self._i += self._aw_gain * (u_achieved - self._committed_u)
        self._committed_u = u_achieved

    def _engage(self, u_now: float | None, e: float, e_dot: float, r_dot: float, r_ddot: float) -> None:
        if u_now is None or self.ki == 0.0:
            self._i = 0.0
        else:
            rest = self.kp * e + self.kd * (e_dot - (1.0 - self.ref_rate_weight) * r_dot)
            self._i = (u_now - rest) / self.ki
        self._pending = False
