"""Parameter sets: Table 2 / Table 5 conversions, validation, overrides."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightstack.control.params import (
    AXES,
    NOMINAL_HUMMINGBIRD,
    PARAM_SETS,
    ControlParams,
    NominalVehicle,
    PidAxisParams,
    UdeAxisParams,
    get_params,
)
from flightstack.core.errors import ConfigError

DEG = math.pi / 180.0


def test_paper_set_is_table2_in_si() -> None:
    p = get_params("paper")
    # attitude: b = c I, already N m per rad/s^2
    for ax, t_s, b in (("roll", 0.016, 0.0067), ("pitch", 0.016, 0.0067), ("yaw", 0.020, 0.020)):
        u = p.axis(ax).ude
        assert (u.lambda_per_s, u.k_per_s, u.T_s, u.b, u.filter) == (1.0, 10.0, t_s, b, "first_order")
    # x, y: 0.1 degree of tilt per m/s^2
    for ax in ("x", "y"):
        u = p.axis(ax).ude
        assert (u.lambda_per_s, u.k_per_s, u.T_s) == (1.0, 1.0, 0.013)
        assert u.b == pytest.approx(1.745e-3, rel=1e-3)
    # z: Table 2's (lambda, k, T) with the documented b_z = 0.1 kg
    z = p.z.ude
    assert (z.lambda_per_s, z.k_per_s, z.T_s, z.b) == (1.0, 1.0, 0.045, 0.1)
    assert (p.position_law, p.attitude_law, p.feedforward, p.attitude_ref_derivative) == (
        "ude",
        "ude",
        "paper",
        "zero",
    )


def test_paper_pid_gains_are_the_ude_it_replaces() -> None:
    p = get_params("paper")
    for ax in AXES:
        a = p.axis(ax)
        assert (a.pid.kp, a.pid.ki, a.pid.kd) == pytest.approx(a.ude.pid_equivalent())


def test_case5_set_has_eq49_filter_and_table5_pid() -> None:
    p = get_params("paper_case5")
    for ax in ("x", "y"):
        u = p.axis(ax).ude
        assert (u.k_per_s, u.lambda_per_s, u.T_s, u.filter, u.Q) == (0.09, 0.7, 0.0118, "internal_model", 1.0)
        assert u.omega_rad_s == pytest.approx(0.2 * math.pi)
        pid = p.axis(ax).pid
        assert (pid.kp / DEG, pid.ki / DEG, pid.kd / DEG) == pytest.approx((6.7213, 0.5355, 8.5790))
        assert pid.ref_rate_weight == 0.0  # derivative on measurement, as the paper
        # the paper chose the UDE gains to match the PID: b (Kp, Ki, Kd) within 0.4 %
        assert u.pid_equivalent() == pytest.approx((pid.kp, pid.ki, pid.kd), rel=4e-3)
    assert p.roll == PARAM_SETS["paper"].roll and p.z == PARAM_SETS["paper"].z


def test_nominal_hummingbird_cites_paper_mass_and_rotors() -> None:
    v = NOMINAL_HUMMINGBIRD
    assert v.mass_kg == 0.675
    assert (v.inertia_xx_kg_m2, v.inertia_yy_kg_m2, v.inertia_zz_kg_m2) == (0.007, 0.007, 0.012)
    assert v.arm_length_m == 0.17
    assert v.moment_coeff_nm_s2 == pytest.approx(0.016 * 8.54858e-06)
    assert v.max_thrust_n == pytest.approx(24.01, abs=0.01)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"lambda_per_s": 0.0}, "lambda_per_s"),
        ({"k_per_s": -1.0}, "k_per_s"),
        ({"T_s": math.nan}, "T_s"),
        ({"b": math.inf}, "b"),
        ({"filter": "second_order"}, "filter"),
        ({"filter": "internal_model"}, "omega_rad_s"),
        ({"filter": "internal_model", "omega_rad_s": 1.0, "Q": 0.0}, "Q"),
    ],
)
def test_ude_params_validation_names_the_field(kwargs: dict, field: str) -> None:
    base = {"lambda_per_s": 1.0, "k_per_s": 1.0, "T_s": 0.01, "b": 1.0}
    with pytest.raises(ConfigError, match=field):
        UdeAxisParams(**(base | kwargs))


def test_other_params_validate() -> None:
    with pytest.raises(ConfigError, match="kd"):
        PidAxisParams(kp=1.0, ki=0.0, kd=-1.0)
    with pytest.raises(ConfigError, match="ref_rate_weight"):
        PidAxisParams(kp=1.0, ki=0.0, kd=0.0, ref_rate_weight=2.0)
    with pytest.raises(ConfigError, match="rotor_speed_min_rad_s"):
        dataclasses.replace(NOMINAL_HUMMINGBIRD, rotor_speed_min_rad_s=900.0)
    with pytest.raises(ConfigError, match="thrust_min_n"):
        dataclasses.replace(PARAM_SETS["paper"], thrust_min_n=30.0)
    with pytest.raises(ConfigError, match="position_law"):
        dataclasses.replace(PARAM_SETS["paper"], position_law="lqr")
    with pytest.raises(ConfigError, match="max_tilt_rad"):
        dataclasses.replace(PARAM_SETS["paper"], max_tilt_rad=1.5)


def test_params_are_frozen() -> None:
    p = get_params("paper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.max_tilt_rad = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.x.ude.b = 1.0  # type: ignore[misc]
    assert isinstance(NOMINAL_HUMMINGBIRD, NominalVehicle) and isinstance(p, ControlParams)


def test_overrides_by_field_name_resolve_the_law() -> None:
    p = get_params(
        "paper",
        {
            "x.lambda_per_s": 2.0,
            "y.ude.b": 0.002,
            "z.kp": 3.0,
            "position_law": "pid",
            "max_tilt_rad": 0.3,
            "roll.pid.tracking_time_s": 0.5,
        },
    )
    assert p.x.ude.lambda_per_s == 2.0 and p.y.ude.b == 0.002 and p.z.pid.kp == 3.0
    assert p.position_law == "pid" and p.max_tilt_rad == 0.3 and p.roll.pid.tracking_time_s == 0.5
    assert PARAM_SETS["paper"].x.ude.lambda_per_s == 1.0  # the shipped set is untouched


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"x.gamma": 1.0}, "x.gamma: unknown parameter"),
        ({"w.lambda_per_s": 1.0}, "unknown parameter"),
        ({"x": 1.0}, "group"),
        ({"x.lambda_per_s": "fast"}, "expects a number"),
        ({"position_law": 1.0}, "expects a string"),
        ({"x.lambda_per_s": -1.0}, "x.lambda_per_s"),
        ({"thrust_max_n": 0.5}, "thrust_max_n"),
    ],
)
def test_bad_overrides_raise_config_error_naming_the_key(overrides: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        get_params("paper", overrides)


def test_unknown_set_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="paper, paper_case5"):
        get_params("case6")
