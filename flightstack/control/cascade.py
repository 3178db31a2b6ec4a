"""The full cascade of the paper (Fig 2): UDE position loop -> UDE attitude loop -> allocation.

``Cascade`` bundles one ``PositionController``, one ``AttitudeController`` and a ``Mixer`` and
carries the hand-over between them: the *setpoint* (roll, pitch and yaw references, thrust and
reference rates) of the last position step, one immutable tuple replaced atomically, so an
attitude loop on another thread reads a consistent one. The runtime (``flightstack.runtime``)
flies exactly this object; tests and benchmarks use it the same way.

One vehicle state for both loops: ``StateEstimate`` (``vehicle_state`` builds one from Euler
angles or a quaternion). The position step reads its position, velocity and attitude; the
attitude steps read only its attitude and body rates, so any object with those six fields
(``roll_rad``, ``pitch_rad``, ``yaw_rad``, ``rate_x/y/z_rad_s``; e.g. an ``ImuSample``) will do.

Two attitude outputs:

- ``attitude_step``: torques through the '+' mixer to rotor speeds (motor-level backends). The
  mixer's delivered torques go back to the attitude channels' anti-windup
  (``AttitudeController.report_achieved``), so a mixer that gives up yaw does not wind the yaw
  integrator up.
- ``torque_step``: collective thrust and body torques for a vehicle's own allocator
  (torque-level backends, e.g. PX4 over uXRCE-DDS, or another simulator's). What that allocator
  delivered when it saturated comes back through ``report_allocation``, the same anti-windup.

``tick(now_s, ref, state)`` runs both loops at their rates from one caller (the attitude rate
must be an integer multiple of the position rate; the constructor says so otherwise).
``engage`` starts both loops bumplessly from any thrust and attitude (take-off, an operator's
take-back, a resume after a hand-over). ``hold`` sets the setpoint directly (a blind descent or
a touchdown ramp that bypasses the position loop).

Injection points of the paper's disturbance cases are explicit arguments: an angle added to the
roll/pitch reference (Case III(a), Case V: "added to the x and y controllers' outputs") and a
torque added to the attitude controller's output (Case III(b)); the anti-windup is told only
the controller's own share.

Reference rates (``feedforward: full``): the position step's ``roll/pitch/yaw_rate_ref_rad_s``
reach the attitude loop as its reference rates. ``AttitudeController`` forms
``e_dot = r_dot - omega`` with ``r_dot = 0`` when ``attitude_ref_derivative`` is ``"zero"``, so
handing it ``omega - r_dot,ff`` as the measured rate gives exactly ``e_dot = r_dot,ff - omega``
(``attitude_rate_ff_step``). With the ``"filtered"`` reference derivative the filter already
supplies ``r_dot`` and the feed-forward rates are not added twice. With the other feed-forward
modes the reference rates are exact zeros and ``omega - 0.0`` is ``omega`` bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

from flightstack.control.attitude import AttitudeController, AttitudeOutput
from flightstack.control.mixer import Mixer
from flightstack.control.params import ControlParams, NominalVehicle
from flightstack.control.position import PositionController, PositionOutput
from flightstack.core.errors import ConfigError, ControlInputError
from flightstack.core.rotation import quat_to_euler, unit_quat
from flightstack.core.types import Reference, StateEstimate

_ZERO3 = (0.0, 0.0, 0.0)


class AttitudeState(Protocol):
    """What the attitude steps read of a vehicle state: ZYX Euler angles [rad] and FRD body
    rates [rad/s] (``StateEstimate`` and ``ImuSample`` both have them)."""

    @property
    def roll_rad(self) -> float: ...
    @property
    def pitch_rad(self) -> float: ...
    @property
    def yaw_rad(self) -> float: ...
    @property
    def rate_x_rad_s(self) -> float: ...
    @property
    def rate_y_rad_s(self) -> float: ...
    @property
    def rate_z_rad_s(self) -> float: ...


class Setpoint(NamedTuple):
    """What the attitude loop flies on: angle references [rad], thrust [N], reference rates
    [rad/s] (zeros unless ``feedforward: full`` with the ``zero`` reference derivative)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


class CascadeAttitudeOutput(NamedTuple):
    """One mixed attitude tick: the controller's output, the rotor speeds [rad/s] (rotors 1..4),
    whether the mixer saturated, and the thrust [N] and torques [N m] commanded to it (the
    controller's plus any injected torque)."""

    attitude: AttitudeOutput
    rotor_speed_rad_s: tuple[float, float, float, float]
    mixer_saturated: bool
    thrust_n: float = math.nan
    tau_roll_nm: float = math.nan
    tau_pitch_nm: float = math.nan
    tau_yaw_nm: float = math.nan


class CascadeTorqueOutput(NamedTuple):
    """One thrust-and-torques attitude tick for an external allocator: the controller's output and
    the collective thrust [N] and body torques [N m] to send (the controller's plus any injected
    torque)."""

    attitude: AttitudeOutput
    thrust_n: float
    tau_roll_nm: float
    tau_pitch_nm: float
    tau_yaw_nm: float


class CascadeTick(NamedTuple):
    """One ``Cascade.tick``: the position step's output when it ran this tick (else None), the
    attitude step's when it ran (else None), and the command to apply (this tick's attitude
    output or the last one; None before the first)."""

    position: PositionOutput | None
    attitude: CascadeAttitudeOutput | CascadeTorqueOutput | None
    command: CascadeAttitudeOutput | CascadeTorqueOutput | None


def loop_ratio(position_dt_s: float, attitude_dt_s: float) -> int:
    """Attitude ticks per position tick; ``ConfigError`` unless the attitude rate is a whole
    multiple (>= 1) of the position rate (to 1e-9 relative)."""
    for name, v in (("position", position_dt_s), ("attitude", attitude_dt_s)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"{name} period must be a number > 0 s, got {v!r}", where="cascade rates")
    n = round(position_dt_s / attitude_dt_s)
    if n < 1 or abs(n * attitude_dt_s - position_dt_s) > 1e-9 * position_dt_s:
        raise ConfigError(
            f"the attitude rate ({1.0 / attitude_dt_s:g} Hz) must be a whole multiple of the position "
            f"rate ({1.0 / position_dt_s:g} Hz)",
            where="cascade rates",
        )
    return int(n)


def euler_from_quaternion(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of the quaternion ``[w, x, y, z]`` that rotates FRD
    body vectors into NED, normalised first; ``ControlInputError`` when it is zero or not finite."""
    try:
        q = unit_quat(qw, qx, qy, qz)
    except ValueError as exc:
        raise ControlInputError(f"attitude quaternion {(qw, qx, qy, qz)!r}: {exc}") from None
    return quat_to_euler(*q)


def vehicle_state(
    *,
    timestamp_s: float = 0.0,
    position_m: tuple[float, float, float] = _ZERO3,
    velocity_m_s: tuple[float, float, float] = _ZERO3,
    euler_rad: tuple[float, float, float] | None = None,
    quaternion: tuple[float, float, float, float] | None = None,
    rate_frd_rad_s: tuple[float, float, float] = _ZERO3,
) -> StateEstimate:
    """The vehicle state both loops fly on, with the attitude given either as ZYX Euler angles
    ``(roll, pitch, yaw)`` [rad] or as the quaternion ``[w, x, y, z]`` (FRD -> NED); position [m]
    and velocity [m/s] NED, body rates FRD [rad/s]."""
    if (euler_rad is None) == (quaternion is None):
        raise ControlInputError("vehicle_state: give the attitude as exactly one of euler_rad or quaternion")
    roll, pitch, yaw = euler_rad if euler_rad is not None else euler_from_quaternion(*quaternion)  # type: ignore[misc]
    return StateEstimate(timestamp_s, *position_m, *velocity_m_s, roll, pitch, yaw, *rate_frd_rad_s)


class Cascade:
    """Position loop, attitude loop and allocation for one vehicle.

    Parameters
    ----------
    params : ControlParams
        Parameter set (``get_params``).
    vehicle : NominalVehicle
        Nominal vehicle.
    position_dt_s, attitude_dt_s : float
        Loop periods [s] (0.01 and 0.002 in the runtime); the attitude rate must be a whole
        multiple of the position rate (``ConfigError`` otherwise).

    ``Cascade.of(position, attitude, mixer)`` wraps controllers built elsewhere.
    """

    __slots__ = (
        "position",
        "attitude",
        "mixer",
        "position_dt_s",
        "attitude_dt_s",
        "attitude_per_position",
        "_sp",
        "_use_rate_ff",
        "_injected",
        "_t0_s",
        "_pos_k",
        "_att_k",
        "_last",
    )

    def __init__(
        self, params: ControlParams, vehicle: NominalVehicle, position_dt_s: float, attitude_dt_s: float
    ) -> None:
        loop_ratio(position_dt_s, attitude_dt_s)
        self._wire(
            PositionController(params, vehicle, position_dt_s),
            AttitudeController(params, vehicle, attitude_dt_s),
            Mixer(vehicle),
        )

    @classmethod
    def of(cls, position: PositionController, attitude: AttitudeController, mixer: Mixer) -> Cascade:
        """A cascade over existing controllers (the runtime's components build them)."""
        c = cls.__new__(cls)
        c._wire(position, attitude, mixer)
        return c

    def _wire(self, position: PositionController, attitude: AttitudeController, mixer: Mixer) -> None:
        self.attitude_per_position = loop_ratio(position.dt_s, attitude.dt_s)
        self.position = position
        self.attitude = attitude
        self.mixer = mixer
        self.position_dt_s = position.dt_s
        self.attitude_dt_s = attitude.dt_s
        self._use_rate_ff = (
            position.params.feedforward == "full" and attitude.params.attitude_ref_derivative == "zero"
        )
        self._sp: Setpoint | None = None
        self._injected = _ZERO3
        self._last: CascadeAttitudeOutput | CascadeTorqueOutput | None = None
        self._t0_s = math.nan
        self._pos_k = self._att_k = 0

    # ------------------------------------------------------------------ state
    @property
    def setpoint(self) -> Setpoint | None:
        """The attitude loop's setpoint; None until the first ``position_step`` or ``hold``."""
        return self._sp

    @property
    def references(self) -> tuple[float, float, float, float]:
        """``(roll_ref_rad, pitch_ref_rad, yaw_ref_rad, thrust_n)`` the attitude loop flies on
        (level at ``m g`` before the first setpoint)."""
        sp = self._sp or self._level()
        return (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust_n)

    @property
    def rate_feedforward(self) -> tuple[float, float, float]:
        """Reference rates [rad/s] (roll, pitch, yaw) the attitude loop flies on (zeros unless
        ``feedforward: full`` with the ``zero`` reference derivative)."""
        sp = self._sp
        return _ZERO3 if sp is None else (sp.roll_rate_rad_s, sp.pitch_rate_rad_s, sp.yaw_rate_rad_s)

    def _level(self) -> Setpoint:
        return Setpoint(0.0, 0.0, 0.0, self.position.hover_thrust_n)

    def reset(self) -> None:
        """Zero both loops and forget the setpoint (on disarm)."""
        self.position.reset()
        self.attitude.reset()
        self._sp = None
        self._injected = _ZERO3
        self._last = None
        self._t0_s = math.nan
        self._pos_k = self._att_k = 0

    def engage(
        self,
        state: StateEstimate,
        thrust_n: float | None = None,
        roll_rad: float | None = None,
        pitch_rad: float | None = None,
        torques_nm: tuple[float, float, float] = _ZERO3,
    ) -> None:
        """Bumpless start of both loops: the next position step outputs this thrust [N] and
        roll/pitch [rad], the next attitude step these torques [N m], and both continue smoothly.

        ``thrust_n`` None: the thrust that holds the weight at this attitude,
        ``m g / (cos(roll) cos(pitch))`` (the tilt floored at the tilt limit); ``roll_rad`` /
        ``pitch_rad`` None: the state's. A thrust below ``thrust_min_n`` (motors idle on the
        ground) starts the z channel from its ``m g`` feed-forward instead. ``tick`` restarts its
        schedule at its next call.
        """
        roll = state.roll_rad if roll_rad is None else roll_rad
        pitch = state.pitch_rad if pitch_rad is None else pitch_rad
        if thrust_n is None:
            c = max(math.cos(roll) * math.cos(pitch), math.cos(self.position.params.max_tilt_rad))
            thrust_n = self.position.hover_thrust_n / c
        self.position.engage(state, thrust_n, roll, pitch)
        self.attitude.engage(*torques_nm)
        self._t0_s = math.nan

    def hold(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust_n: float) -> None:
        """Set the attitude loop's setpoint directly (no reference rates): a blind descent or a
        touchdown ramp flies the attitude loop without the position loop."""
        self._sp = Setpoint(roll_rad, pitch_rad, yaw_rad, thrust_n)

    # ------------------------------------------------------------------ position loop
    def position_step(
        self,
        ref: Reference,
        state: StateEstimate,
        roll_ref_offset_rad: float = 0.0,
        pitch_ref_offset_rad: float = 0.0,
        thrust_max_n: float = math.inf,
    ) -> PositionOutput:
        """One position tick; sets the attitude loop's setpoint.

        The offsets [rad] are added to its roll/pitch outputs (disturbance injection point of
        Cases III(a) and V) before the attitude loop sees them; the returned output is the
        controller's own. ``thrust_max_n`` caps the thrust (the runtime's "only down from here"
        once the landing reference is on the ground); the returned output carries the capped
        value. A ``ControlInputError`` leaves the setpoint as it was.
        """
        out = self.position.step(ref, state)
        if out.thrust_n > thrust_max_n:
            out = out._replace(thrust_n=thrust_max_n)
        roll = out.roll_ref_rad + roll_ref_offset_rad
        pitch = out.pitch_ref_rad + pitch_ref_offset_rad
        if self._use_rate_ff:
            self._sp = Setpoint(
                roll,
                pitch,
                out.yaw_ref_rad,
                out.thrust_n,
                out.roll_rate_ref_rad_s,
                out.pitch_rate_ref_rad_s,
                out.yaw_rate_ref_rad_s,
            )
        else:
            self._sp = Setpoint(roll, pitch, out.yaw_ref_rad, out.thrust_n)
        return out

    # ------------------------------------------------------------------ attitude loop
    def _control(
        self, sp: Setpoint, state: AttitudeState, tau_offset_nm: tuple[float, float, float] | None
    ) -> tuple[AttitudeOutput, float, float, float]:
        out = self.attitude.step(
            sp[0],
            sp[1],
            sp[2],
            state.roll_rad,
            state.pitch_rad,
            state.yaw_rad,
            state.rate_x_rad_s - sp[4],
            state.rate_y_rad_s - sp[5],
            state.rate_z_rad_s - sp[6],
        )
        tr, tp, ty = out.tau_roll_nm, out.tau_pitch_nm, out.tau_yaw_nm
        if tau_offset_nm is not None:
            tr += tau_offset_nm[0]
            tp += tau_offset_nm[1]
            ty += tau_offset_nm[2]
        return out, tr, tp, ty

    def attitude_step(
        self,
        state: AttitudeState,
        tau_offset_nm: tuple[float, float, float] | None = None,
        setpoint: Setpoint | None = None,
    ) -> CascadeAttitudeOutput:
        """One attitude tick on the setpoint (``setpoint``: a snapshot the caller already read;
        else the current one, level at ``m g`` before the first), then the '+' mixer.

        ``tau_offset_nm`` (roll, pitch, yaw) [N m] is added to the controller's torques before
        the mixer (Case III(b)); a saturated mixer's delivered torques, less that offset, go to
        the anti-windup.
        """
        sp = setpoint or self._sp or self._level()
        out, tr, tp, ty = self._control(sp, state, tau_offset_nm)
        m = self.mixer.mix_full(sp[3], tr, tp, ty)
        if m.saturated:
            self.attitude.report_achieved(
                m.tau_roll_nm - (tr - out.tau_roll_nm),
                m.tau_pitch_nm - (tp - out.tau_pitch_nm),
                m.tau_yaw_nm - (ty - out.tau_yaw_nm),
            )
        return CascadeAttitudeOutput(out, m.rotor_speed_rad_s, m.saturated, sp[3], tr, tp, ty)

    def torque_step(
        self,
        state: AttitudeState,
        tau_offset_nm: tuple[float, float, float] | None = None,
        setpoint: Setpoint | None = None,
    ) -> CascadeTorqueOutput:
        """One attitude tick for an external allocator: collective thrust and body torques.

        As ``attitude_step`` without the mixer; report what the allocator delivered when it
        saturated with ``report_allocation``.
        """
        sp = setpoint or self._sp or self._level()
        out, tr, tp, ty = self._control(sp, state, tau_offset_nm)
        self._injected = (tr - out.tau_roll_nm, tp - out.tau_pitch_nm, ty - out.tau_yaw_nm)
        return CascadeTorqueOutput(out, sp[3], tr, tp, ty)

    def report_allocation(self, tau_roll_nm: float, tau_pitch_nm: float, tau_yaw_nm: float) -> None:
        """An external allocator saturated and delivered these torques [N m] for the last
        ``torque_step``: the anti-windup takes the controller's share (less the injected torque),
        as it does with the '+' mixer."""
        dr, dp, dy = self._injected
        self.attitude.report_achieved(tau_roll_nm - dr, tau_pitch_nm - dp, tau_yaw_nm - dy)

    # ------------------------------------------------------------------ both, from one caller
    def tick(
        self,
        now_s: float,
        ref: Reference,
        state: StateEstimate,
        *,
        mixed: bool = True,
        roll_ref_offset_rad: float = 0.0,
        pitch_ref_offset_rad: float = 0.0,
        tau_offset_nm: tuple[float, float, float] | None = None,
    ) -> CascadeTick:
        """Run whichever loops are due at ``now_s`` [s]: the position loop every
        ``position_dt_s``, the attitude loop every ``attitude_dt_s`` (``mixed``: rotor speeds,
        else thrust and torques), position first, on a grid from the first call (a call up to a quarter
        of an attitude period early counts). Call it at least at the attitude rate; a caller that falls behind
        resumes on the grid without a burst of catch-up steps."""
        if not math.isfinite(now_s):
            raise ControlInputError(f"tick time must be finite, got {now_s!r}")
        if math.isnan(self._t0_s):
            self._t0_s = now_s
            self._pos_k = self._att_k = 0
        rel = now_s - self._t0_s + 0.25 * self.attitude_dt_s
        pos = None
        att: CascadeAttitudeOutput | CascadeTorqueOutput | None = None
        if rel >= self._pos_k * self.position_dt_s:
            pos = self.position_step(ref, state, roll_ref_offset_rad, pitch_ref_offset_rad)
            self._pos_k = int(rel // self.position_dt_s) + 1
        if rel >= self._att_k * self.attitude_dt_s:
            if mixed:
                att = self.attitude_step(state, tau_offset_nm)
            else:
                att = self.torque_step(state, tau_offset_nm)
            self._att_k = int(rel // self.attitude_dt_s) + 1
            self._last = att
        return CascadeTick(pos, att, self._last)


def attitude_rate_ff_step(
    attitude: AttitudeController,
    refs_rad: tuple[float, float, float],
    rate_refs_rad_s: tuple[float, float, float],
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    rate_x_rad_s: float,
    rate_y_rad_s: float,
    rate_z_rad_s: float,
) -> AttitudeOutput:
    """One attitude step with reference rates [rad/s] (roll, pitch, yaw) as feed-forward.

    The controller's error rate is ``r_dot - omega`` with its own ``r_dot`` (zero in the ``zero``
    reference-derivative mode), so passing ``omega - r_dot,ff`` as the measured rate makes it
    ``r_dot,ff - omega``. Small-angle model of the paper: Euler rates = body rates (eqs 3-5).
    Pass zeros to get the plain step. ``Cascade`` does the same inside its attitude steps.
    """
    pr, qr, rr = rate_refs_rad_s
    return attitude.step(
        refs_rad[0],
        refs_rad[1],
        refs_rad[2],
        roll_rad,
        pitch_rad,
        yaw_rad,
        rate_x_rad_s - pr,
        rate_y_rad_s - qr,
        rate_z_rad_s - rr,
    )
