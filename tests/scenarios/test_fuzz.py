"""Property-based checks: no input crashes the validators with anything but a clear error."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from agents import BalancerParams
from scenarios import ScenarioError, parse_scenario

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)
keys = st.sampled_from(["kind", "name", "controllers", "t_max_nm", "k_n_per_m", "f_hz", "start", "stop", "step", "dt_s", "body_mass_kg", "x"])
tables = st.dictionaries(keys, values, max_size=5)


@settings(max_examples=300, deadline=None)
@given(
    meta=st.dictionaries(st.sampled_from(["kind", "name", "description", "extra"]), st.one_of(st.just("ch2"), scalars), max_size=4),
    robot=tables,
    protocol=tables,
    sweep=tables,
)
def test_scenario_validation_never_crashes(meta, robot, protocol, sweep):
    data = {"scenario": meta, "robot": robot, "protocol": protocol, "sweep": sweep}
    try:
        sc = parse_scenario(data, "fuzz.toml")
    except ScenarioError as err:
        assert str(err).startswith("fuzz.toml: ")
        return
    # anything accepted is fully usable: finite grids, valid parameters
    assert all(math.isfinite(v) for v in sc.sweep.t_max_nm + sc.sweep.k_n_per_m + sc.sweep.f_hz)
    assert isinstance(sc.params(), BalancerParams)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["body_mass_kg", "com_length_m", "spring_n_per_m", "bumper_angle_rad", "damper_ns_per_rad"]), st.floats(allow_nan=True, allow_infinity=True)))
def test_params_are_valid_or_refused_with_the_field_named(changes):
    try:
        p = BalancerParams(**changes)
    except ValueError as err:
        assert any(name in str(err) for name in changes)
        return
    assert all(math.isfinite(v) for v in p.vector())
    assert p.body_mass_kg > 0 and 0 < p.bumper_angle_rad < math.pi / 2
