"""The parameter sets read the vehicle model: unchanged on the Hummingbird they were designed
for, re-expressed (inertia, mass, thrust and torque) for another airframe."""

from __future__ import annotations

import dataclasses

import pytest

from flightstack.control.mixer import Mixer
from flightstack.control.params import PARAM_SETS, get_params, params_for_vehicle
from flightstack.core.errors import ConfigError
from flightstack.vehicle.model import HUMMINGBIRD, MODELS, VehicleModel


@pytest.mark.parametrize("name", sorted(PARAM_SETS))
def test_every_set_is_unchanged_on_the_hummingbird(name: str) -> None:
    p = get_params(name)
    assert params_for_vehicle(p, HUMMINGBIRD) is p
    # an equal model built anew (a vehicle file with the same numbers) too
    same = VehicleModel(**{**HUMMINGBIRD.values(), "name": "copy"})  # type: ignore[arg-type]
    assert params_for_vehicle(p, same) is p


def test_inertia_mass_and_rotor_changes_scale_what_depends_on_them() -> None:
    p = get_params("paper")
    v = dataclasses.replace(
        HUMMINGBIRD,
        name="big",
        inertia_xx_kg_m2=0.014,  # x2
        inertia_zz_kg_m2=0.018,  # x1.5
        mass_kg=1.35,  # x2
        thrust_coeff_n_s2=2.0 * HUMMINGBIRD.thrust_coeff_n_s2,  # full thrust x2
        arm_length_m=0.255,  # x1.5: roll/pitch torque the rotors give x3
    )
    q = params_for_vehicle(p, v)
    # the same accelerations: gains and limits with inertia (per axis) and mass
    assert q.roll.ude.b == pytest.approx(2.0 * p.roll.ude.b)
    assert q.roll.pid.kp == pytest.approx(2.0 * p.roll.pid.kp)
    assert q.tau_roll_max_nm == pytest.approx(2.0 * p.tau_roll_max_nm)
    assert (q.pitch, q.tau_pitch_max_nm) == (p.pitch, p.tau_pitch_max_nm)  # I_yy unchanged
    assert q.yaw.ude.b == pytest.approx(1.5 * p.yaw.ude.b)
    assert q.z.ude.b == pytest.approx(2.0 * p.z.ude.b) and q.z.pid.ki == pytest.approx(2.0 * p.z.pid.ki)
    assert (q.thrust_min_n, q.thrust_max_n) == pytest.approx((2.0 * p.thrust_min_n, 2.0 * p.thrust_max_n))
    assert (q.x, q.y, q.max_tilt_rad) == (p.x, p.y, p.max_tilt_rad)  # rad of tilt per m/s^2
    # but no limit beyond what the rotors give: k_M and w_max unchanged, so yaw torque stays
    assert q.tau_yaw_max_nm == p.tau_yaw_max_nm
    weak = dataclasses.replace(v, thrust_coeff_n_s2=1.5 * HUMMINGBIRD.thrust_coeff_n_s2)  # x1.5 < x2
    assert params_for_vehicle(p, weak).thrust_max_n == pytest.approx(1.5 * p.thrust_max_n)


def test_the_limits_stay_inside_what_every_named_model_can_give() -> None:
    p = get_params("tuned_hummingbird") if "tuned_hummingbird" in PARAM_SETS else get_params("paper")
    for v in MODELS.values():
        q = params_for_vehicle(p, v)
        assert v.hover_thrust_n < q.thrust_max_n < v.max_thrust_n, v.name
        f_max = v.thrust_coeff_n_s2 * v.rotor_speed_max_rad_s**2
        assert q.tau_roll_max_nm < 2.0 * v.arm_length_m * f_max, v.name


def test_the_mixer_reads_the_model_and_refuses_a_layout_it_cannot_allocate() -> None:
    m = Mixer(HUMMINGBIRD)
    w = m.mix(HUMMINGBIRD.hover_thrust_n, 0.0, 0.0, 0.0)
    assert w == pytest.approx((HUMMINGBIRD.hover_rotor_speed_rad_s(),) * 4)
    object.__setattr__(odd := dataclasses.replace(HUMMINGBIRD), "layout", "x")  # past validation
    with pytest.raises(ConfigError, match="'\\+' layout"):
        Mixer(odd)


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("mass_kg", 0.0, "mass_kg"),
        ("motor_tau_up_s", float("nan"), "motor_tau_up_s"),
        ("rotor_speed_min_rad_s", -1.0, "rotor_speed_min_rad_s"),
        ("inertia_zz_kg_m2", 0.02, "triangle"),
        ("layout", "x", "layout"),
        ("name", " ", "name"),
    ],
)
def test_the_model_validates_itself(field: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        dataclasses.replace(HUMMINGBIRD, **{field: value})
