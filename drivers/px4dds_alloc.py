"""Newtons and newton-metres to PX4's normalised thrust and torque setpoints (pure).

PX4 v1.15's ``control_allocator`` turns ``vehicle_torque_setpoint`` / ``vehicle_thrust_setpoint``
(normalised, FRD) into rotor commands ``u`` in [0, 1] with the pseudo-inverse of its
effectiveness matrix ``B`` built from the ``CA_ROTOR*`` parameters, column-normalised
(``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` and
``normalizeControlAllocationMatrix``, PX4 v1.15.2, src/modules/control_allocator):

- ``B`` per rotor i: moment ``ct_i (p_i x a_i) - ct_i km_i a_i``, thrust ``ct_i a_i``
  (``ActuatorEffectivenessRotors::computeEffectivenessMatrix``; ``a_i`` the unit rotor axis);
- ``M = pinv(B)``; roll and pitch columns divided by ``max(sqrt(|M_roll|^2 / (n_roll / 2)),
  same for pitch)`` (n = rotors with ``|M| > 1e-3``), yaw by ``max(M_yaw)``, the thrust columns
  by the mean ``|M|`` of the rotors that produce thrust on that axis; entries under 1e-3 zeroed.

What a rotor command ``u`` means in newtons is not in PX4's parameters (``CA_ROTOR*_CT`` only
shapes the matrix; SITL airframes even give unit-less positions). It comes from the vehicle
model: rotor ``i`` pushes ``u_i T_max`` along its axis at its true position, with the yaw moment
``k_yaw`` [m] per newton of thrust, the spin sense taken from ``CA_ROTOR*_KM``'s sign. The true
positions are the ``CA_ROTOR*_P*`` directions at the model's arm length. So the physical wrench of
a normalised setpoint ``c`` is ``W = B_phys(T_max) M_norm c``; :class:`TorqueMap` inverts that
(roll, pitch, yaw torque and z thrust, the four a quadrotor controls) for each command.
``T_max`` is refined in flight from the learned hover thrust (the backend, as the MAVSDK
backend does): ``T_max = m g / (n_rotors h)``.

The map assumes PX4 passes ``u`` linearly to the motors (``THR_MDL_FAC`` 0, as on SIH).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from flightstack.core.errors import ConfigError

G_M_S2 = 9.80665
#: PX4's zeroing threshold for mix entries and its "non-zero" test in the roll/pitch scale
PX4_SMALL = 1e-3
#: PX4's CA_ROTOR*_CT default, used when the vehicle does not report it
PX4_CT_DEFAULT = 6.5


@dataclass(frozen=True, slots=True)
class RotorGeometry:
    """One rotor as PX4's ``CA_ROTOR<i>_*`` parameters describe it (FRD)."""

    px: float
    py: float
    pz: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    az: float = -1.0
    ct: float = PX4_CT_DEFAULT
    km: float = 0.05


def rotors_from_params(params: Mapping[str, float]) -> tuple[RotorGeometry, ...]:
    """``CA_ROTOR_COUNT`` rotors from PX4 parameter values (``CA_ROTOR0_PX`` ...); missing axis
    and pz keep PX4's defaults. ConfigError names the first missing parameter."""
    if "CA_ROTOR_COUNT" not in params:
        raise ConfigError("PX4 did not report CA_ROTOR_COUNT", "px4dds control allocation")
    n = int(params["CA_ROTOR_COUNT"])
    if not 2 <= n <= 12:
        raise ConfigError(f"CA_ROTOR_COUNT {n} is not a multicopter this backend flies", "px4dds")
    out = []
    for i in range(n):
        p = f"CA_ROTOR{i}_"
        for k in ("PX", "PY", "KM"):
            if p + k not in params:
                raise ConfigError(f"PX4 did not report {p + k}", "px4dds control allocation")
        out.append(
            RotorGeometry(
                px=float(params[p + "PX"]),
                py=float(params[p + "PY"]),
                pz=float(params.get(p + "PZ", 0.0)),
                ax=float(params.get(p + "AX", 0.0)),
                ay=float(params.get(p + "AY", 0.0)),
                az=float(params.get(p + "AZ", -1.0)),
                ct=float(params.get(p + "CT", PX4_CT_DEFAULT)),
                km=float(params[p + "KM"]),
            )
        )
    return tuple(out)


def param_names(count: int) -> tuple[str, ...]:
    """The parameters :func:`rotors_from_params` reads for ``count`` rotors."""
    names = ["CA_ROTOR_COUNT"]
    for i in range(count):
        names += [f"CA_ROTOR{i}_{k}" for k in ("PX", "PY", "PZ", "AX", "AY", "AZ", "CT", "KM")]
    return tuple(names)


def _axis(r: RotorGeometry) -> np.ndarray:
    a = np.array([r.ax, r.ay, r.az], dtype=float)
    n = float(np.linalg.norm(a))
    if n <= 1e-9:
        raise ConfigError("a CA_ROTOR axis is zero", "px4dds control allocation")
    return a / n


def effectiveness(rotors: tuple[RotorGeometry, ...]) -> np.ndarray:
    """PX4's 6 x n effectiveness matrix (rows: roll, pitch, yaw moment, thrust x, y, z)."""
    b = np.zeros((6, len(rotors)))
    for i, r in enumerate(rotors):
        a = _axis(r)
        p = np.array([r.px, r.py, r.pz])
        b[:3, i] = r.ct * np.cross(p, a) - r.ct * r.km * a
        b[3:, i] = r.ct * a
    return b


def normalized_mix(rotors: tuple[RotorGeometry, ...]) -> np.ndarray:
    """PX4's normalised n x 6 allocation matrix (``u = M c``)."""
    m = np.linalg.pinv(effectiveness(rotors))
    n = m.shape[0]
    scale = np.ones(6)
    nr = int(np.sum(np.abs(m[:, 0]) > PX4_SMALL))
    npi = int(np.sum(np.abs(m[:, 1]) > PX4_SMALL))
    rs = math.sqrt(float(m[:, 0] @ m[:, 0]) / (nr / 2.0)) if nr else 1.0
    ps = math.sqrt(float(m[:, 1] @ m[:, 1]) / (npi / 2.0)) if npi else 1.0
    scale[0] = scale[1] = max(rs, ps)
    scale[2] = float(np.max(m[:, 2]))
    scale[5] = 1.0
    for axis in (2, 1, 0):
        col = np.abs(m[:, 3 + axis])
        nz = int(np.sum(col > np.finfo(np.float32).eps))
        scale[3 + axis] = float(col.sum()) / nz if nz else scale[5]
    out = m.copy()
    if scale[0] > 1e-7:
        out[:, 0] /= scale[0]
        out[:, 1] /= scale[1]
    if scale[2] > 1e-7:
        out[:, 2] /= scale[2]
    if scale[3] > 1e-7:
        out[:, 3:] /= scale[3:]
    out[np.abs(out) < PX4_SMALL] = 0.0
    assert out.shape == (n, 6)
    return out


@dataclass(frozen=True, slots=True)
class Normalized:
    """One normalised setpoint pair and what the allocator will make of it."""

    thrust_z: float  # vehicle_thrust_setpoint.xyz[2] (negative: up)
    torque: tuple[float, float, float]  # vehicle_torque_setpoint.xyz
    saturated: bool
    # torques [N m] the rotors deliver after clipping u to [0, 1] (= the request when not saturated)
    achieved_nm: tuple[float, float, float]


class TorqueMap:
    """Physical thrust [N] and body torques [N m] <-> PX4 normalised setpoints (see module doc).

    ``arm_length_m``: rotor distance from the centre (the vehicle model); ``yaw_moment_m``: rotor
    drag moment per newton of thrust (moment_coeff / thrust_coeff); ``rotor_thrust_max_n``: one
    rotor's thrust at u = 1 (updated in flight by :meth:`set_rotor_thrust_max`).
    """

    def __init__(
        self,
        rotors: tuple[RotorGeometry, ...],
        *,
        arm_length_m: float,
        yaw_moment_m: float,
        rotor_thrust_max_n: float,
    ) -> None:
        for name, v in (
            ("arm_length_m", arm_length_m),
            ("yaw_moment_m", yaw_moment_m),
            ("rotor_thrust_max_n", rotor_thrust_max_n),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be > 0, got {v!r}", where=f"px4dds {name}")
        self.rotors = rotors
        self.n = len(rotors)
        self.mix = normalized_mix(rotors)
        phys = np.zeros((6, self.n))  # wrench per newton of rotor thrust
        for i, r in enumerate(rotors):
            a = _axis(r)
            p = np.array([r.px, r.py, r.pz])
            norm = float(np.linalg.norm(p))
            p_true = p * (arm_length_m / norm) if norm > 1e-9 else p
            phys[:3, i] = np.cross(p_true, a) - math.copysign(yaw_moment_m, r.km) * a
            phys[3:, i] = a
        self._phys_per_n = phys
        self.rotor_thrust_max_n = rotor_thrust_max_n
        self._idx = [0, 1, 2, 5]
        self._update()

    def set_rotor_thrust_max(self, rotor_thrust_max_n: float) -> None:
        if math.isfinite(rotor_thrust_max_n) and rotor_thrust_max_n > 0:
            self.rotor_thrust_max_n = rotor_thrust_max_n
            self._update()

    def _update(self) -> None:
        self._phys = self._phys_per_n * self.rotor_thrust_max_n
        a = self._phys @ self.mix  # physical wrench per unit of normalised control
        a4 = a[np.ix_(self._idx, self._idx)]
        self.gain = a4  # [roll, pitch, yaw N m; Fz N] per [tau_n x3, thrust_z]
        self._inv = np.linalg.inv(a4)
        self._inv_l = [[float(v) for v in row] for row in self._inv]
        self._mix4_l = [[float(v) for v in row] for row in self.mix[:, self._idx]]

    def hover_norm(self, mass_kg: float) -> float:
        """Normalised collective thrust that carries ``mass_kg`` in level flight."""
        return mass_kg * G_M_S2 / (self.n * self.rotor_thrust_max_n)

    def to_normalized(self, thrust_n: float, tau_nm: tuple[float, float, float]) -> Normalized:
        # plain Python on precomputed lists: numpy's per-call overhead was ~150 us here, this is
        # called at the attitude loop's rate
        w = (tau_nm[0], tau_nm[1], tau_nm[2], -thrust_n)
        c4 = [r[0] * w[0] + r[1] * w[1] + r[2] * w[2] + r[3] * w[3] for r in self._inv_l]
        sat = False
        for r in self._mix4_l:
            u = r[0] * c4[0] + r[1] * c4[1] + r[2] * c4[2] + r[3] * c4[3]
            if u < -1e-9 or u > 1.0 + 1e-9:
                sat = True
                break
        if sat:
            c = np.zeros(6)
            c[self._idx] = c4
            ach = self._phys @ np.clip(self.mix @ c, 0.0, 1.0)
            achieved = (float(ach[0]), float(ach[1]), float(ach[2]))
        else:
            achieved = (float(tau_nm[0]), float(tau_nm[1]), float(tau_nm[2]))

        def clip(v: float, lo: float, hi: float) -> float:
            return lo if v < lo else hi if v > hi else v

        return Normalized(
            thrust_z=clip(c4[3], -1.0, 0.0),
            torque=(clip(c4[0], -1.0, 1.0), clip(c4[1], -1.0, 1.0), clip(c4[2], -1.0, 1.0)),
            saturated=sat,
            achieved_nm=achieved,
        )

    def to_physical(self, thrust_z: float, torque: tuple[float, float, float]) -> tuple[float, ...]:
        """Inverse: (thrust [N], roll, pitch, yaw [N m]) of a normalised setpoint."""
        w = self.gain @ np.array([torque[0], torque[1], torque[2], thrust_z])
        return (float(-w[3]), float(w[0]), float(w[1]), float(w[2]))
