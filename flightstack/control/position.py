"""UDE position controller (paper Sec 3.2, eqs 22-28; eq 47 with the first-order filter; eq 48).

Channels x, y, z, each ``xi_ddot = a + D`` after eq 24's signs (``e = xi_r - xi``, NED, z down):

- z: thrust ``F = F_ff - b_z a_z`` (eq 47, j = 3), ``F_ff = m g`` ("mg is compensated by a
  constant thrust command"), limited to ``[thrust_min_n, thrust_max_n]``.
- x, y: ``u_j = b_j a_j`` is a tilt demand [rad] (eq 47, j = 1, 2 with ``b = 1/(K g)``). Eq 48
  for a heading ``psi``: rotate the world demand into the heading frame,
  ``w_f = cos(psi) u_x + sin(psi) u_y``, ``w_r = -sin(psi) u_x + cos(psi) u_y``, then
  ``theta_r = -(m g/F) w_f / cos(phi)`` and ``phi_r = (m g/F) w_r`` (at ``psi = 0`` exactly
  eq 48). It is linear in the angles, as eqs 22-23 are built to be, so there is no inverse sine
  and no singularity; ``cos(phi)`` is floored at ``cos(max_tilt_rad)``.
- Tilt limit: the vector ``(theta_r, phi_r)`` is scaled into a disc of radius
  ``max_tilt_rad``; scaling commutes with the rotation, so each channel is told the value it
  actually got (anti-windup).

Feed-forward (``params.feedforward``): ``"paper"`` puts ``xi_r_ddot`` inside the braces as eq 47
prints (so it is scaled by the small b: weak); ``"physical"`` adds the tilt ``a_ref/g`` (and
``F_ff = m (g - a_z,ref)/(cos(phi) cos(theta))``) instead, taking it out of the braces (the
nonaffine inverse of the thrust-vector map, to first order in the tilt). ``"full"`` is
``"physical"`` plus the derivative of that tilt feed-forward: the reference jerk (the backward
difference of ``a_ref`` over one position period, limited to ``JERK_ABS_MAX_M_S3`` per axis so a
step in acceleration cannot command a huge rate) through the same tilt map gives roll and pitch
*rate* references, and the reference yaw rate passes through; the attitude loop flies them as
its reference rates (``Cascade`` shows how). Without it the attitude loop sees a ramping angle
reference with zero reference rate and lags it by its own velocity error.

Every input used is checked; a non-finite one raises ``ControlInputError`` before any state
changes. Runs at the position-loop rate it was built for (100 Hz in the runtime).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightstack.control.channel import make_channel
from flightstack.control.params import ControlParams, NominalVehicle
from flightstack.control.ude import INPUT_ABS_MAX
from flightstack.core.errors import ConfigError, ControlInputError
from flightstack.core.rotation import wrap_pi
from flightstack.core.types import Reference, StateEstimate


class PositionOutput(NamedTuple):
    """Attitude and thrust references for the inner loop.

    ``thrust_n``: collective thrust magnitude along -z_body [N]. ``ude_*_m_s2``: the channels'
    lumped-uncertainty estimates ``D_hat`` in their acceleration units (m/s^2, NED, as the
    channel model with the parameter set's b sees it; NaN on the PID law). ``saturated``: tilt
    or thrust limit active.
    """

    roll_ref_rad: float
    pitch_ref_rad: float
    yaw_ref_rad: float
    thrust_n: float
    ude_x_m_s2: float
    ude_y_m_s2: float
    ude_z_m_s2: float
    saturated: bool
    #: reference angle rates [rad/s] from the jerk feed-forward (``feedforward: full``; else 0)
    roll_rate_ref_rad_s: float = 0.0
    pitch_rate_ref_rad_s: float = 0.0
    yaw_rate_ref_rad_s: float = 0.0


# Largest reference jerk per axis the ``full`` feed-forward passes on [m/s^3]: a smooth
# trajectory of the shipped missions stays below about 5; a waypoint corner's acceleration step
# would otherwise become a 1-tick rate spike of tens of rad/s.
JERK_ABS_MAX_M_S3 = 20.0

_REF_FIELDS = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2", "yaw_rad")
_EST_FIELDS = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad")


class PositionController:
    """x, y, z channels (UDE or PID per ``params.position_law``) at period ``dt_s``.

    Parameters
    ----------
    params : ControlParams
        Gains, law, feed-forward mode, tilt and thrust limits.
    vehicle : NominalVehicle
        Nominal mass and g for ``m g`` and ``m g / F``.
    dt_s : float
        Position-loop period [s] the channels are discretised for.
    """

    __slots__ = (
        "params",
        "vehicle",
        "dt_s",
        "_cx",
        "_cy",
        "_cz",
        "_mg",
        "_m",
        "_g",
        "_inv_g",
        "_physical",
        "_full",
        "_a_prev",
        "_fmin",
        "_fmax",
        "_tmax",
        "_tmax2",
        "_cmin",
        "_pending",
    )

    def __init__(self, params: ControlParams, vehicle: NominalVehicle, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"must be a finite number > 0, got {dt_s!r}", where="position dt_s")
        self.params = params
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        law = params.position_law
        self._cx = make_channel(params.x, law, dt_s)
        self._cy = make_channel(params.y, law, dt_s)
        self._cz = make_channel(params.z, law, dt_s)
        self._m = vehicle.mass_kg
        self._g = vehicle.g
        self._inv_g = 1.0 / vehicle.g
        self._mg = vehicle.mass_kg * vehicle.g
        self._physical = params.feedforward in ("physical", "full")
        self._full = params.feedforward == "full"
        self._a_prev: tuple[float, float] | None = None
        self._fmin = params.thrust_min_n
        self._fmax = params.thrust_max_n
        self._tmax = params.max_tilt_rad
        self._tmax2 = params.max_tilt_rad**2
        self._cmin = math.cos(params.max_tilt_rad)
        self._pending: tuple[float, float, float] | None = None

    @property
    def hover_thrust_n(self) -> float:
        """Nominal ``m g`` [N]: the thrust feed-forward and a sensible engage value on the ground."""
        return self._mg

    def reset(self) -> None:
        """Zero every channel state (on disarm)."""
        self._cx.reset()
        self._cy.reset()
        self._cz.reset()
        self._pending = None
        self._a_prev = None

    def engage(self, est: StateEstimate, thrust_n: float, roll_rad: float, pitch_rad: float) -> None:
        """Bumpless start: the next ``step`` outputs this thrust [N] and these roll/pitch [rad]
        (within the limits) and continues smoothly from there.

        The reference is only known at that ``step``, so the channels are set there, from its
        errors. ``thrust_n`` below ``thrust_min_n`` (motors idle, on the ground) is not a thrust
        to continue from: the z channel then starts from zero state, i.e. the ``m g``
        feed-forward, instead of cancelling the weight and integrating it back.
        ``est`` is accepted for the caller's convenience and checked; the step's own estimate is
        what the channels are set from.
        """
        for name, v in (("thrust_n", thrust_n), ("roll_rad", roll_rad), ("pitch_rad", pitch_rad)):
            if not math.isfinite(v):
                raise ControlInputError(f"{name} must be finite, got {v!r}")
        self._check(est, _EST_FIELDS, "estimate")
        self._pending = (thrust_n, roll_rad, pitch_rad)
        self._a_prev = None

    def step(self, ref: Reference, est: StateEstimate) -> PositionOutput:
        """One position-loop tick.

        Parameters
        ----------
        ref : Reference
            Position [m], velocity [m/s], acceleration [m/s^2] references, NED, and heading [rad].
        est : StateEstimate
            Position, velocity (NED) and attitude (Euler ZYX) the loop flies on.

        Returns
        -------
        PositionOutput
            Roll/pitch references within ``max_tilt_rad`` (as a disc), yaw reference wrapped to
            [-pi, pi), thrust within the limits.

        Raises
        ------
        ControlInputError
            A used field non-finite (or beyond 1e6); no state changes.
        """
        rx, ry, rz = ref.x_m, ref.y_m, ref.z_m
        rvx, rvy, rvz = ref.vx_m_s, ref.vy_m_s, ref.vz_m_s
        rax, ray, raz = ref.ax_m_s2, ref.ay_m_s2, ref.az_m_s2
        ryaw = ref.yaw_rad
        x, y, z = est.x_m, est.y_m, est.z_m
        vx, vy, vz = est.vx_m_s, est.vy_m_s, est.vz_m_s
        phi, theta, psi = est.roll_rad, est.pitch_rad, est.yaw_rad
        if not (
            abs(rx)
            + abs(ry)
            + abs(rz)
            + abs(rvx)
            + abs(rvy)
            + abs(rvz)
            + abs(rax)
            + abs(ray)
            + abs(raz)
            + abs(ryaw)
            + abs(x)
            + abs(y)
            + abs(z)
            + abs(vx)
            + abs(vy)
            + abs(vz)
            + abs(phi)
            + abs(theta)
            + abs(psi)
            <= INPUT_ABS_MAX
        ):
            self._check(ref, _REF_FIELDS, "reference")
            self._check(est, _EST_FIELDS, "estimate")
        cx, cy, cz = self._cx, self._cy, self._cz
        physical = self._physical

        ex, ey, ez = rx - x, ry - y, rz - z
        edx, edy, edz = rvx - vx, rvy - vy, rvz - vz
        if physical:
            fx, fy = rax * self._inv_g, ray * self._inv_g
            cphi_t = math.cos(phi) * math.cos(theta)
            if cphi_t < self._cmin:
                cphi_t = self._cmin
            f_ff = self._m * (self._g - raz) / cphi_t
            ix = iy = iz = 0.0  # reference accelerations stay out of the braces
        else:
            fx = fy = 0.0
            f_ff = self._mg
            ix, iy, iz = rax, ray, raz

        cpsi, spsi = math.cos(psi), math.sin(psi)
        cphi = math.cos(phi)
        if cphi < self._cmin:
            cphi = self._cmin

        pend = self._pending
        if pend is not None:
            if pend[0] >= self._fmin:
                cz._engage(f_ff - min(pend[0], self._fmax), ez, edz, rvz, iz)
            else:
                cz.reset()

        # --- z first: its thrust sets m g / F for the tilt map
        sat = False
        uz = cz._command(ez, edz, rvz, iz)
        f = f_ff - uz
        if f < self._fmin:
            f, sat = self._fmin, True
        elif f > self._fmax:
            f, sat = self._fmax, True
        cz._commit(f_ff - f if sat else uz)
        k = self._mg / f

        if pend is not None:
            self._pending = None
            # invert the tilt map at this tick's thrust, back into world-frame demands
            wf_t = -pend[2] * cphi / k
            wr_t = pend[1] / k
            cx._engage(cpsi * wf_t - spsi * wr_t - fx, ex, edx, rvx, ix)
            cy._engage(spsi * wf_t + cpsi * wr_t - fy, ey, edy, rvy, iy)

        # --- x, y: world demands -> heading frame -> eq 48
        ux = cx._command(ex, edx, rvx, ix)
        uy = cy._command(ey, edy, rvy, iy)
        wx = ux + fx
        wy = uy + fy
        wf = cpsi * wx + spsi * wy
        wr = -spsi * wx + cpsi * wy
        pitch_r = -k * wf / cphi
        roll_r = k * wr
        n2 = pitch_r * pitch_r + roll_r * roll_r
        if n2 > self._tmax2:
            s = self._tmax / math.sqrt(n2)
            pitch_r *= s
            roll_r *= s
            sat = True
            cx._commit(s * wx - fx)
            cy._commit(s * wy - fy)
        else:
            cx._commit(ux)
            cy._commit(uy)
        yaw_r = wrap_pi(ryaw)
        if not self._full:
            return PositionOutput(
                roll_r, pitch_r, yaw_r, f, cx.lumped_estimate, cy.lumped_estimate, cz.lumped_estimate, sat
            )
        # --- jerk feed-forward: d/dt of the tilt feed-forward a_ref/g through the same map
        prev = self._a_prev
        self._a_prev = (rax, ray)
        p_rate = r_rate = 0.0
        if prev is not None and n2 <= self._tmax2:
            jm, inv_dt = JERK_ABS_MAX_M_S3, 1.0 / self.dt_s
            jx = min(jm, max(-jm, (rax - prev[0]) * inv_dt)) * self._inv_g
            jy = min(jm, max(-jm, (ray - prev[1]) * inv_dt)) * self._inv_g
            p_rate = -k * (cpsi * jx + spsi * jy) / cphi
            r_rate = k * (-spsi * jx + cpsi * jy)
        yaw_rate = ref.yaw_rate_rad_s
        if not math.isfinite(yaw_rate) or abs(yaw_rate) > INPUT_ABS_MAX:
            yaw_rate = 0.0
        return PositionOutput(
            roll_r,
            pitch_r,
            yaw_r,
            f,
            cx.lumped_estimate,
            cy.lumped_estimate,
            cz.lumped_estimate,
            sat,
            r_rate,
            p_rate,
            yaw_rate,
        )

    @property
    def channels(self) -> tuple[object, object, object]:
        """The x, y and z channels (for tests and diagnostics)."""
        return (self._cx, self._cy, self._cz)

    @staticmethod
    def _check(obj: object, fields: tuple[str, ...], what: str) -> None:
        bad = []
        for f in fields:
            v = getattr(obj, f)
            if not (isinstance(v, int | float) and -INPUT_ABS_MAX <= v <= INPUT_ABS_MAX):
                bad.append(f"{f}={v!r}")
        if bad:
            raise ControlInputError(f"position controller {what} not finite or beyond 1e6: " + ", ".join(bad))
