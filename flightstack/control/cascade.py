"""The full cascade of the paper (Fig 2): UDE position loop -> UDE attitude loop -> mixer.

``Cascade`` bundles one ``PositionController``, one ``AttitudeController`` and a ``Mixer``, and
carries the hand-over between them (angle references and thrust from the last position step).
The position loop runs at ``position_dt_s``, the attitude loop and the mixer at
``attitude_dt_s``; the caller calls each at its own rate. Injection points of the paper's
disturbance cases are explicit arguments: an angle added to the roll/pitch reference (Case
III(a), Case V: "added to the x and y controllers' outputs") and a torque added to the
attitude controller's output (Case III(b)).

Reference rates (``feedforward: full``): the position step's ``roll/pitch/yaw_rate_ref_rad_s``
reach the attitude loop as its reference rates. ``AttitudeController`` forms
``e_dot = r_dot - omega`` with ``r_dot = 0`` when ``attitude_ref_derivative`` is ``"zero"``, so
handing it ``omega - r_dot,ff`` as the measured rate gives exactly ``e_dot = r_dot,ff - omega``
(``attitude_rate_ff_step``, which the runtime can call the same way). With the ``"filtered"``
reference derivative the filter already supplies ``r_dot`` and the feed-forward rates are not
added twice.

The attitude step feeds the mixer's delivered torques back to the attitude channels'
anti-windup (``AttitudeController.report_achieved``), so a mixer that gives up yaw does not wind
the yaw integrator up.
"""

from __future__ import annotations

from typing import NamedTuple

from flightstack.control.attitude import AttitudeController, AttitudeOutput
from flightstack.control.mixer import Mixer
from flightstack.control.params import ControlParams, NominalVehicle
from flightstack.control.position import PositionController, PositionOutput
from flightstack.core.types import Reference, StateEstimate


class CascadeAttitudeOutput(NamedTuple):
    """One attitude tick: the controller's output and the rotor speeds [rad/s] (rotors 1..4)."""

    attitude: AttitudeOutput
    rotor_speed_rad_s: tuple[float, float, float, float]
    mixer_saturated: bool


class Cascade:
    """Position loop, attitude loop and mixer for one vehicle.

    Parameters
    ----------
    params : ControlParams
        Parameter set (``get_params``).
    vehicle : NominalVehicle
        Nominal vehicle.
    position_dt_s, attitude_dt_s : float
        Loop periods [s] (0.01 and 0.002 in the runtime).
    """

    __slots__ = (
        "position",
        "attitude",
        "mixer",
        "_roll_ref",
        "_pitch_ref",
        "_yaw_ref",
        "_thrust",
        "_rate_ff",
        "_use_rate_ff",
    )

    def __init__(
        self, params: ControlParams, vehicle: NominalVehicle, position_dt_s: float, attitude_dt_s: float
    ) -> None:
        self.position = PositionController(params, vehicle, position_dt_s)
        self.attitude = AttitudeController(params, vehicle, attitude_dt_s)
        self.mixer = Mixer(vehicle)
        self._roll_ref = self._pitch_ref = self._yaw_ref = 0.0
        self._thrust = self.position.hover_thrust_n
        self._rate_ff = (0.0, 0.0, 0.0)
        self._use_rate_ff = params.feedforward == "full" and params.attitude_ref_derivative == "zero"

    @property
    def references(self) -> tuple[float, float, float, float]:
        """``(roll_ref_rad, pitch_ref_rad, yaw_ref_rad, thrust_n)`` the attitude loop flies on."""
        return (self._roll_ref, self._pitch_ref, self._yaw_ref, self._thrust)

    def reset(self) -> None:
        """Zero both loops (on disarm)."""
        self.position.reset()
        self.attitude.reset()
        self._roll_ref = self._pitch_ref = self._yaw_ref = 0.0
        self._thrust = self.position.hover_thrust_n
        self._rate_ff = (0.0, 0.0, 0.0)

    def engage(self, est: StateEstimate, thrust_n: float, roll_rad: float, pitch_rad: float) -> None:
        """Bumpless start of both loops from the current thrust [N] and attitude [rad]."""
        self.position.engage(est, thrust_n, roll_rad, pitch_rad)
        self.attitude.engage()

    def position_step(
        self,
        ref: Reference,
        est: StateEstimate,
        roll_ref_offset_rad: float = 0.0,
        pitch_ref_offset_rad: float = 0.0,
    ) -> PositionOutput:
        """One position tick; the offsets [rad] are added to its roll/pitch outputs (disturbance
        injection point of Cases III(a) and V) before the attitude loop sees them."""
        out = self.position.step(ref, est)
        self._roll_ref = out.roll_ref_rad + roll_ref_offset_rad
        self._pitch_ref = out.pitch_ref_rad + pitch_ref_offset_rad
        self._yaw_ref = out.yaw_ref_rad
        self._thrust = out.thrust_n
        if self._use_rate_ff:
            self._rate_ff = (out.roll_rate_ref_rad_s, out.pitch_rate_ref_rad_s, out.yaw_rate_ref_rad_s)
        return out

    @property
    def rate_feedforward(self) -> tuple[float, float, float]:
        """Reference rates [rad/s] (roll, pitch, yaw) the attitude loop flies on (zeros unless
        ``feedforward: full`` with the ``zero`` reference derivative)."""
        return self._rate_ff

    def attitude_step(
        self,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        rate_x_rad_s: float,
        rate_y_rad_s: float,
        rate_z_rad_s: float,
        tau_offset_nm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> CascadeAttitudeOutput:
        """One attitude tick on the last position output, then the mixer.

        ``tau_offset_nm`` (roll, pitch, yaw) [N m] is added to the controller's torques before
        the mixer (Case III(b)); the anti-windup is told only the controller's own share.
        """
        out = attitude_rate_ff_step(
            self.attitude,
            (self._roll_ref, self._pitch_ref, self._yaw_ref),
            self._rate_ff,
            roll_rad,
            pitch_rad,
            yaw_rad,
            rate_x_rad_s,
            rate_y_rad_s,
            rate_z_rad_s,
        )
        dr, dp, dy = tau_offset_nm
        m = self.mixer.mix_full(
            self._thrust, out.tau_roll_nm + dr, out.tau_pitch_nm + dp, out.tau_yaw_nm + dy
        )
        if m.saturated:
            self.attitude.report_achieved(m.tau_roll_nm - dr, m.tau_pitch_nm - dp, m.tau_yaw_nm - dy)
        return CascadeAttitudeOutput(out, m.rotor_speed_rad_s, m.saturated)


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
    Pass zeros to get the plain step.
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
