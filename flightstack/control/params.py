"""Controller parameters, as frozen validated data (SI, units in names), and their re-expression
for a vehicle model (``params_for_vehicle``; the model itself is ``flightstack.vehicle``).

Parameter sets (``PARAM_SETS``, ``get_params``):

``paper``
    Table 2 of the paper converted to SI, as docs/paper.md explains.

    - roll, pitch: lambda 1 1/s, k 10 1/s, T 0.016 s, b 0.0067 N m per rad/s^2 (``b = c I``; the
      Hummingbird's I_xx = I_yy ~ 0.007 kg m^2, so the table is already in N m and rad).
    - yaw: lambda 1, k 10, T 0.020 s, b 0.020 N m per rad/s^2.
    - x, y: lambda 1, k 1, T 0.013 s, b 0.1 *degree* of tilt per m/s^2 = 1.745e-3 rad/(m/s^2).
      The position loop of the paper outputs its tilt reference in degrees; the physical nominal
      1/g = 0.102 rad/(m/s^2) with the same (lambda, k, T) gives an unstable cascade, the degree
      reading gives the measured Case III(a) peak (about 0.58 m for 8 deg).
    - z: lambda 1, k 1, T 0.045 s (Table 2) with **b_z = 0.1 kg** (our choice). Table 2's
      ``b_z = 0.001`` is in AscTec thrust-command units whose scale the paper does not give. Read
      literally in SI (b_z = m = 0.675 kg) the loop is stiff (PID-equivalent 45/22/24 per kg) and,
      with the PX4FLOW sonar at about 10 Hz and z_dot from its finite difference, it diverges in
      the model check. Read as a fraction of full collective (0.001 x 24 N = 0.024 kg) it is stable
      but barely damped (poles -0.16 +- 1.19j: about 14 s to settle within 1 cm after a 0.2 m
      offset). b_z = 0.1 kg keeps the paper's (lambda, k, T) and places the poles at
      -1.45 +- 1.62j, -0.70 (damping 0.67): in the model check (10 Hz sonar, finite-difference
      z_dot, 5 mm noise) 1 cm settling in about 5 s and a true z RMSE of about 3 mm. Larger b_z
      runs into the sonar's delay: with the ``paper`` estimator's filtered z_dot on the simulator,
      0.135 kg settles slowly and 0.2 kg diverges, while 0.1 kg also lifts a 10 % heavy, 10 %
      under-powered vehicle off within the 2.3 s take-off (0.0675 kg: late, with a 3 cm
      overshoot). Like x and y, it sits far below the physical nominal (m = 0.675 kg): the paper
      scales its high-gain UDE terms down the same way.
      ``tests/unit/control/test_control_cases.py`` checks it against the two literal readings.
    - limits: tilt 30 deg; thrust 1..20 N (full collective about 24 N: the rest is headroom for
      roll/pitch differential); torque roll/pitch 0.5625 N m (the paper: 0.225 N m is 40 % of the
      maximum), yaw 0.10 N m (about what the rotors give at hover without changing thrust).
    - the vehicle: every set is designed for the Hummingbird model (``flightstack.vehicle``);
      ``params_for_vehicle`` re-expresses its inertia- and mass-dependent gains and its thrust
      and torque limits for another vehicle model (docs/vehicle.md).
    - PID gains (used when a loop is switched to ``"pid"``): the PID that the first-order UDE is
      (eq 46/47), so switching law does not change the nominal behaviour.

``paper_case5``
    Case V (Sec 5.3.5): x and y UDE with the internal-model filter of eq 49 (k 0.09, lambda 0.7,
    T 0.0118 s, omega 0.2 pi rad/s, Q 1, b as ``paper``); the PID baseline from Table 5 with the
    x, y gains converted from degrees of tilt to radians (kp 6.7213, ki 0.5355, kd 8.5790 deg per
    m, m s, m/s). Table 5's z gains (0.0180, 0.0200, 0.0028) are in the same unscaled AscTec
    command units as Table 2's b_z and give an unstable loop for any scale below about
    270 N per unit, so the z PID is the PID form of the ``paper`` z UDE (the paper flew z with a
    PID in every case, and the first-order UDE is that PID). Everything else as ``paper``.
    Select the baseline with ``get_params("paper_case5", {"position_law": "pid"})``.

``tuned_hummingbird``
    Chosen by ``flightstack tune`` (flightstack/tune/) by flying: the values, the command, seed
    and cost that produced them live in ``flightstack/control/tuned_sets.py``, which the tuner
    writes. Feed-forward ``full`` (reference acceleration through the thrust-vector inverse, jerk
    into the attitude loop's reference rates), x/y ``b = 1/g`` and attitude ``b = I`` (the
    physical input gains, so lambda, k and T carry the loop shape) and a z ``b`` of its own. Its
    PID entries are the tracking PID: the PID equivalent of the tuned UDE channel
    (``pid_equivalent``) with the reference velocity weighted in (``ref_rate_weight`` 1); with
    ``position_law: pid`` and the ``full`` feed-forward it is what a user would pick instead of
    the UDE (docs/control.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from flightstack.core.errors import ConfigError
from flightstack.vehicle.model import G_STANDARD_M_S2 as G_STANDARD_M_S2  # re-exported
from flightstack.vehicle.model import HUMMINGBIRD, VehicleModel

UDE_FILTERS = ("first_order", "internal_model")
LAWS = ("ude", "pid")
FEEDFORWARDS = ("paper", "physical", "full")
REF_DERIVATIVES = ("zero", "filtered")
AXES = ("roll", "pitch", "yaw", "x", "y", "z")


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ConfigError(f"must be a finite number > 0, got {value!r}", where=name)


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"must be a finite number >= 0, got {value!r}", where=name)


def _one_of(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"must be one of {', '.join(allowed)}, got {value!r}", where=name)


# ----------------------------------------------------------------------------- vehicle

#: the nominal vehicle the controllers and the mixer are told about is the one vehicle model
#: (flightstack/vehicle/model.py); these names stay for the code and tests that import them here
NominalVehicle = VehicleModel
#: the Hummingbird the parameter sets were designed for (``flightstack.vehicle.HUMMINGBIRD``)
NOMINAL_HUMMINGBIRD = HUMMINGBIRD


# ----------------------------------------------------------------------------- per-axis laws


@dataclass(frozen=True, slots=True, kw_only=True)
class UdeAxisParams:
    """One UDE channel (eqs 12, 14, 20; Table 2).

    ``b`` is the input gain ``c/B`` of the channel, in output units per (channel acceleration):
    N m per rad/s^2 (roll, pitch, yaw), rad of tilt per m/s^2 (x, y), N per m/s^2 = kg (z).
    ``filter``: ``"first_order"`` (eq 45, G = 1/(T s + 1)) or ``"internal_model"`` (eq 49, with
    ``omega_rad_s`` the disturbance frequency and ``Q`` the notch quality; T as in eq 49).
    """

    lambda_per_s: float
    k_per_s: float
    T_s: float
    b: float
    filter: str = "first_order"
    omega_rad_s: float = 0.0
    Q: float = 1.0

    def __post_init__(self) -> None:
        _positive("lambda_per_s", self.lambda_per_s)
        _positive("k_per_s", self.k_per_s)
        _positive("T_s", self.T_s)
        _positive("b", self.b)
        _one_of("filter", self.filter, UDE_FILTERS)
        if self.filter == "internal_model":
            _positive("omega_rad_s", self.omega_rad_s)
            _positive("Q", self.Q)
        else:
            _non_negative("omega_rad_s", self.omega_rad_s)
            _positive("Q", self.Q)

    def pid_equivalent(self) -> tuple[float, float, float]:
        """(kp, ki, kd) of eq 46/47 times b: the PID this channel is with the first-order filter.

        Units: output units per (error unit, error unit x s, error unit / s).
        """
        lam, k, t = self.lambda_per_s, self.k_per_s, self.T_s
        return (
            self.b * (lam * k + (lam + k) / t),
            self.b * lam * k / t,
            self.b * (lam + k + 1.0 / t),
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class PidAxisParams:
    """PID channel ``u = kp e + ki int(e) + kd (w r_dot - y_dot)`` (Case V, Table 5).

    Gains in output units (N m, rad of tilt, N) per error unit (rad or m), per error x s, per
    error / s. ``ref_rate_weight`` 0 is derivative on measurement (the paper's ``-k_D xi_dot``);
    1 uses the reference rate too. ``tracking_time_s``: anti-windup back-calculation time
    constant; ``None`` picks ``sqrt(kd/ki)`` (``kp/(2 ki)`` without kd).
    """

    kp: float
    ki: float
    kd: float
    ref_rate_weight: float = 0.0
    tracking_time_s: float | None = None

    def __post_init__(self) -> None:
        _non_negative("kp", self.kp)
        _non_negative("ki", self.ki)
        _non_negative("kd", self.kd)
        if not (isinstance(self.ref_rate_weight, int | float) and 0.0 <= self.ref_rate_weight <= 1.0):
            raise ConfigError(f"must be in [0, 1], got {self.ref_rate_weight!r}", where="ref_rate_weight")
        if self.tracking_time_s is not None:
            _positive("tracking_time_s", self.tracking_time_s)


@dataclass(frozen=True, slots=True, kw_only=True)
class AxisParams:
    """Both laws' parameters for one axis; ``ControlParams`` says which law flies."""

    ude: UdeAxisParams
    pid: PidAxisParams

    def __post_init__(self) -> None:
        if not isinstance(self.ude, UdeAxisParams):
            raise ConfigError("must be a UdeAxisParams", where="ude")
        if not isinstance(self.pid, PidAxisParams):
            raise ConfigError("must be a PidAxisParams", where="pid")


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlParams:
    """Everything the cascade needs besides the vehicle and the loop rates.

    ``position_law`` / ``attitude_law``: ``"ude"`` or ``"pid"`` for x, y, z / roll, pitch, yaw.
    ``feedforward``: ``"paper"`` puts the reference acceleration inside the UDE braces (scaled by
    b, as eq 47 prints); ``"physical"`` adds the tilt ``a_ref / g`` (and thrust ``m (g - a_z,ref)``
    with tilt compensation) outside the loop instead.
    ``attitude_ref_derivative``: ``"zero"`` (the position loop gives no analytic derivative of
    its angle references) or ``"filtered"``, a critically damped second-order state-variable
    filter of bandwidth ``attitude_ref_filter_rad_s``.
    """

    roll: AxisParams
    pitch: AxisParams
    yaw: AxisParams
    x: AxisParams
    y: AxisParams
    z: AxisParams
    position_law: str = "ude"
    attitude_law: str = "ude"
    feedforward: str = "paper"
    attitude_ref_derivative: str = "zero"
    attitude_ref_filter_rad_s: float = 20.0
    max_tilt_rad: float = math.radians(30.0)
    thrust_min_n: float = 1.0
    thrust_max_n: float = 20.0
    tau_roll_max_nm: float = 0.5625
    tau_pitch_max_nm: float = 0.5625
    tau_yaw_max_nm: float = 0.10

    def __post_init__(self) -> None:
        for a in AXES:
            if not isinstance(getattr(self, a), AxisParams):
                raise ConfigError("must be an AxisParams", where=a)
        _one_of("position_law", self.position_law, LAWS)
        _one_of("attitude_law", self.attitude_law, LAWS)
        _one_of("feedforward", self.feedforward, FEEDFORWARDS)
        _one_of("attitude_ref_derivative", self.attitude_ref_derivative, REF_DERIVATIVES)
        _positive("attitude_ref_filter_rad_s", self.attitude_ref_filter_rad_s)
        _positive("max_tilt_rad", self.max_tilt_rad)
        if not self.max_tilt_rad < math.radians(80.0):
            raise ConfigError("must be below 80 deg (1.396 rad)", where="max_tilt_rad")
        _positive("thrust_min_n", self.thrust_min_n)
        _positive("thrust_max_n", self.thrust_max_n)
        if not self.thrust_min_n < self.thrust_max_n:
            raise ConfigError("must be below thrust_max_n", where="thrust_min_n")
        _positive("tau_roll_max_nm", self.tau_roll_max_nm)
        _positive("tau_pitch_max_nm", self.tau_pitch_max_nm)
        _positive("tau_yaw_max_nm", self.tau_yaw_max_nm)

    def axis(self, name: str) -> AxisParams:
        """The parameters of one axis by name (``roll`` ... ``z``)."""
        if name not in AXES:
            raise ConfigError(f"unknown axis {name!r}; one of {', '.join(AXES)}")
        ax: AxisParams = getattr(self, name)
        return ax


# ----------------------------------------------------------------------------- shipped sets

DEG_TO_RAD = math.pi / 180.0


def _axis(ude: UdeAxisParams, pid: PidAxisParams | None = None) -> AxisParams:
    if pid is None:
        kp, ki, kd = ude.pid_equivalent()
        pid = PidAxisParams(kp=kp, ki=ki, kd=kd)
    return AxisParams(ude=ude, pid=pid)


# Table 2, converted (see the module docstring).
_PAPER_ROLL = UdeAxisParams(lambda_per_s=1.0, k_per_s=10.0, T_s=0.016, b=0.0067)
_PAPER_YAW = UdeAxisParams(lambda_per_s=1.0, k_per_s=10.0, T_s=0.020, b=0.020)
_PAPER_XY = UdeAxisParams(lambda_per_s=1.0, k_per_s=1.0, T_s=0.013, b=0.1 * DEG_TO_RAD)
# Our altitude choice: b_z = 0.1 kg (module docstring, tests/unit/control/test_control_cases.py).
_PAPER_Z = UdeAxisParams(lambda_per_s=1.0, k_per_s=1.0, T_s=0.045, b=0.1)

_PAPER = ControlParams(
    roll=_axis(_PAPER_ROLL),
    pitch=_axis(_PAPER_ROLL),
    yaw=_axis(_PAPER_YAW),
    x=_axis(_PAPER_XY),
    y=_axis(_PAPER_XY),
    z=_axis(_PAPER_Z),
)

# Case V (Sec 5.3.5, eq 49, Table 5).
_CASE5_XY_UDE = UdeAxisParams(
    lambda_per_s=0.7,
    k_per_s=0.09,
    T_s=0.0118,
    b=0.1 * DEG_TO_RAD,
    filter="internal_model",
    omega_rad_s=0.2 * math.pi,
    Q=1.0,
)
_CASE5_XY_PID = PidAxisParams(kp=6.7213 * DEG_TO_RAD, ki=0.5355 * DEG_TO_RAD, kd=8.5790 * DEG_TO_RAD)
_PAPER_CASE5 = dataclasses.replace(
    _PAPER,
    x=AxisParams(ude=_CASE5_XY_UDE, pid=_CASE5_XY_PID),
    y=AxisParams(ude=_CASE5_XY_UDE, pid=_CASE5_XY_PID),
)

PARAM_SETS: dict[str, ControlParams] = {"paper": _PAPER, "paper_case5": _PAPER_CASE5}


def tracking_pid(ude: UdeAxisParams) -> PidAxisParams:
    """The tracking PID of a UDE channel: its PID equivalent (eq 46/47) with the reference rate
    weighted in, so it differs from the UDE only in having no uncertainty estimate."""
    kp, ki, kd = ude.pid_equivalent()
    return PidAxisParams(kp=kp, ki=ki, kd=kd, ref_rate_weight=1.0)


def params_from_values(values: dict[str, Any], base: ControlParams | None = None) -> ControlParams:
    """A set from ``{"<axis>.<field>": value, "<top-level field>": value}`` over ``base``
    (``paper`` by default), each axis's PID made the tracking PID of its UDE channel."""
    params = base if base is not None else _PAPER
    for key, value in values.items():
        params = _replace(params, key, key.split("."), value)
    axes: dict[str, Any] = {
        a: AxisParams(ude=params.axis(a).ude, pid=tracking_pid(params.axis(a).ude)) for a in AXES
    }
    return dataclasses.replace(params, **axes)


def _register_tuned() -> None:
    try:
        from flightstack.control.tuned_sets import TUNED_SETS
    except ImportError:  # the tuner has not written one yet
        return
    for name, entry in TUNED_SETS.items():
        PARAM_SETS[name] = params_from_values(dict(entry["values"]))


def _coerce(key: str, old: Any, value: Any) -> Any:
    if isinstance(old, str):
        if not isinstance(value, str):
            raise ConfigError(f"expects a string, got {value!r}", where=key)
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"expects a number, got {value!r}", where=key)
    return float(value)


def _replace(obj: Any, key: str, path: list[str], value: Any) -> Any:
    """``dataclasses.replace`` along ``path``; axis shortcuts ``x.lambda_per_s`` -> ``x.ude...``."""
    name = path[0]
    if isinstance(obj, AxisParams) and name not in ("ude", "pid"):
        owners = [c for c in ("ude", "pid") if name in {f.name for f in dataclasses.fields(getattr(obj, c))}]
        if not owners:
            raise ConfigError("unknown parameter", where=key)
        path = [owners[0], *path]
        name = owners[0]
    names = {f.name for f in dataclasses.fields(obj)}
    if name not in names:
        raise ConfigError("unknown parameter", where=key)
    old = getattr(obj, name)
    if len(path) == 1:
        if dataclasses.is_dataclass(old):
            raise ConfigError("names a parameter group, not a value", where=key)
        new = _coerce(key, old, value) if old is not None else _coerce(key, 0.0, value)
    else:
        if not dataclasses.is_dataclass(old):
            raise ConfigError("unknown parameter", where=key)
        new = _replace(old, key, path[1:], value)
    try:
        return dataclasses.replace(obj, **{name: new})
    except ConfigError as exc:
        raise ConfigError(str(exc), where=key) from None


def get_params(name: str, overrides: dict[str, Any] | None = None) -> ControlParams:
    """A shipped parameter set, optionally with some values replaced.

    Parameters
    ----------
    name : str
        ``"paper"``, ``"paper_case5"`` or ``"tuned_hummingbird"``.
    overrides : dict, optional
        Keys ``"<axis>.<field>"`` (``"x.lambda_per_s"``, ``"z.kp"``; the law is found from the
        field name, or say it: ``"x.ude.b"``) or top-level fields (``"max_tilt_rad"``,
        ``"position_law"``). Values in the field's SI unit; strings for the string fields.

    Raises
    ------
    ConfigError
        Unknown set name, unknown key, wrong value type or a value the field rejects.
    """
    if name not in PARAM_SETS:
        raise ConfigError(f"unknown parameter set {name!r}; one of {', '.join(PARAM_SETS)}")
    params = PARAM_SETS[name]
    for key, value in (overrides or {}).items():
        if not isinstance(key, str) or not key:
            raise ConfigError(f"parameter keys must be non-empty strings, got {key!r}")
        params = _replace(params, key, key.split("."), value)
    return params


def params_for_vehicle(
    params: ControlParams, vehicle: VehicleModel, designed_for: VehicleModel = HUMMINGBIRD
) -> ControlParams:
    """``params`` (designed for ``designed_for``, the Hummingbird for every shipped set) re-expressed
    for ``vehicle`` so that each loop commands the same accelerations: its shape (lambda, k, T
    and the ratio of ``b`` to the plant's own input gain, eq 42) stays the one designed.

    - roll, pitch, yaw: ``b`` (N m per rad/s^2, an inertia), the PID gains and the torque limit
      scale with the axis's inertia ratio (the same angular accelerations);
    - z: ``b`` (kg), the PID gains and both thrust limits with the mass ratio (the same vertical
      accelerations);
    - x, y (rad of tilt per m/s^2) and the tilt limit: unchanged;
    - each limit is kept within what the rotors give in the same proportion as on
      ``designed_for``: thrust by full collective ``4 k_f w_max^2``, roll and pitch torque by
      ``l k_f w_max^2``, yaw torque by ``k_M w_max^2``.

    On ``designed_for`` itself every ratio is exactly 1 and ``params`` is returned unchanged.
    """

    def ratio(f: Any) -> float:
        return float(f(vehicle) / f(designed_for))

    r_ixx = ratio(lambda v: v.inertia_xx_kg_m2)
    r_iyy = ratio(lambda v: v.inertia_yy_kg_m2)
    r_izz = ratio(lambda v: v.inertia_zz_kg_m2)
    r_mass = ratio(lambda v: v.mass_kg)
    # what the rotors can give, relative to the design vehicle
    c_thrust = ratio(lambda v: v.max_thrust_n)
    c_tau_rp = ratio(lambda v: v.arm_length_m * v.thrust_coeff_n_s2 * v.rotor_speed_max_rad_s**2)
    c_tau_yaw = ratio(lambda v: v.moment_coeff_nm_s2 * v.rotor_speed_max_rad_s**2)
    if all(r == 1.0 for r in (r_ixx, r_iyy, r_izz, r_mass, c_thrust, c_tau_rp, c_tau_yaw)):
        return params

    def scaled(ax: AxisParams, f: float) -> AxisParams:
        pid = ax.pid
        return AxisParams(
            ude=dataclasses.replace(ax.ude, b=ax.ude.b * f),
            pid=dataclasses.replace(pid, kp=pid.kp * f, ki=pid.ki * f, kd=pid.kd * f),
        )

    thrust_max = params.thrust_max_n * min(r_mass, c_thrust)
    return dataclasses.replace(
        params,
        roll=scaled(params.roll, r_ixx),
        pitch=scaled(params.pitch, r_iyy),
        yaw=scaled(params.yaw, r_izz),
        z=scaled(params.z, r_mass),
        thrust_min_n=min(params.thrust_min_n * r_mass, 0.5 * thrust_max),
        thrust_max_n=thrust_max,
        tau_roll_max_nm=params.tau_roll_max_nm * min(r_ixx, c_tau_rp),
        tau_pitch_max_nm=params.tau_pitch_max_nm * min(r_iyy, c_tau_rp),
        tau_yaw_max_nm=params.tau_yaw_max_nm * min(r_izz, c_tau_yaw),
    )


_register_tuned()
