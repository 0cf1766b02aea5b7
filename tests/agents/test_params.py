import math

import pytest

from agents import PARAM_NAMES, BalancerParams


def test_table3_defaults_and_derived_inertias():
    p = BalancerParams()
    assert (p.body_mass_kg, p.wheel_mass_kg, p.com_length_m, p.wheel_radius_m, p.bumper_height_m) == (
        0.354,
        0.024,
        0.06,
        0.03,
        0.096,
    )
    assert p.I_w == pytest.approx(0.5 * 0.024 * 0.03**2)
    assert p.I_p == pytest.approx(4 / 3 * 0.354 * 0.06**2)
    assert p.gravity_m_s2 == 9.8 and p.axle_friction_nms == 1e-4 and p.damper_ns_per_rad == 0.05
    assert math.degrees(p.bumper_angle_rad) == pytest.approx(60.0)
    vec = p.vector()
    assert len(vec) == len(PARAM_NAMES)
    assert vec[PARAM_NAMES.index("wheel_inertia_kgm2")] == pytest.approx(p.I_w)


def test_explicit_inertia_overrides_the_derived_one():
    assert BalancerParams(body_inertia_kgm2=0.002).I_p == 0.002


def test_frozen():
    with pytest.raises(AttributeError):
        BalancerParams().body_mass_kg = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("body_mass_kg", 0.0, "body_mass_kg must be > 0"),
        ("wheel_mass_kg", -1.0, "wheel_mass_kg must be > 0"),
        ("com_length_m", float("nan"), "com_length_m must be finite"),
        ("spring_n_per_m", -5.0, "spring_n_per_m must be >= 0"),
        ("bumper_angle_rad", math.radians(90.0), "bumper_angle_rad must lie in (0, 90)"),
        ("bumper_angle_rad", 0.0, "bumper_angle_rad must lie in (0, 90)"),
        ("gravity_m_s2", float("inf"), "gravity_m_s2 must be finite"),
        ("wheel_radius_m", "3cm", "wheel_radius_m must be a number"),
    ],
)
def test_bad_values_name_the_field(field, value, words):
    with pytest.raises(ValueError) as err:
        BalancerParams(**{field: value})
    assert words in str(err.value)
