"""The avoid layer: its spec's rules, its law on hand-made readings, its place in the
stack, the error without the range sensor, its scalar twin on random readings, bundles."""

import math

import numpy as np
import pytest

from agents.observation import CORE_NAMES, INDEX, OBSERVATION_NAMES, RANGE_MIN_M
from behaviours.layers import LAYERS, spec
from behaviours.stack import LAYER_CLASSES, Command, Stack

Avoid, Balance, Forage = (LAYER_CLASSES[n] for n in ("avoid", "balance", "forage"))


def _obs(n=1, left=0.8, front=0.8, right=0.8, **kw):
    o = np.zeros((n, len(OBSERVATION_NAMES)))
    o[:, INDEX["range_left_m"]], o[:, INDEX["range_front_m"]], o[:, INDEX["range_right_m"]] = left, front, right
    for k, v in kw.items():
        o[:, INDEX[k]] = v
    return o


def test_the_spec_follows_its_written_rules():
    from arena.scenario import FROZEN_BALANCE, HAND_GENES

    s = spec("avoid")
    p = dict(zip(s.names, s.eta0))
    assert (p["k_th"], p["k_thd"], p["k_phid"]) == FROZEN_BALANCE[:3]  # the frozen balance layer's gains
    assert p["ref"] == HAND_GENES[6] == HAND_GENES[7]  # the goal layers' forward offset
    d_act = s.defaults["d_act_m"]
    assert p["k_brake"] * (d_act - RANGE_MIN_M) == pytest.approx(-p["ref"])  # brakes to a stop at r_min
    # the turn: pi/2 while covering d_act at |ref| / k_phid * r_wheel, +-30 cmd at a 0.15 m difference
    v = -p["ref"] / p["k_phid"] * 0.03
    dphi = (math.pi / 2) / (d_act / v) * 0.1 / 0.03
    assert p["k_turn"] == p["k_spin"] == pytest.approx(0.5 * dphi * 1000 / 12.6 / (d_act / 2), rel=0.01)
    # d_act below what a sender's ray reads at the mating distance (D = 3 dm: ~0.33 m)
    assert RANGE_MIN_M < d_act < 0.33 and d_act <= spec("mate").defaults["d_target"] / 10
    assert s.sigma0[:3] == tuple(round(0.1 * g, 1) for g in FROZEN_BALANCE[:3])
    assert not s.survival and s.sensors == ("range",) and s.fields == ("range_left_m", "range_front_m", "range_right_m")
    assert list(LAYERS).index("avoid") > max(list(LAYERS).index(n) for n in ("approach", "mate", "forage"))


def test_the_law_on_hand_made_readings():
    layer = Avoid()
    layer.reset(4)
    below = Command.idle(4)
    o = _obs(4)
    o[0, INDEX["range_left_m"]] = 0.2  # something on the left: turn right, keep going
    o[1, INDEX["range_front_m"]] = 0.1  # a wall ahead at r_min: stopped and turning right
    o[2, INDEX["theta"]] = 0.01  # nothing near: inactive
    o[3, INDEX["range_right_m"]] = 0.25
    out = layer.act(o, below)
    assert out.active.tolist() == [True, True, False, True]
    # motors = ref + k_brake (d_act - f)+ +- s: row 0 s = 200 * (0.8 - 0.2) = 120
    assert out.motors[0] == pytest.approx([-300 + 120, -300 - 120])
    # row 1: the brake cancels ref; s = k_spin (0.3 - 0.1) = 40 to the right
    assert out.motors[1] == pytest.approx([40.0, -40.0])
    assert out.motors[2] == pytest.approx([7694 * 0.01 - 300] * 2)
    assert out.motors[3] == pytest.approx([-300 - 110, -300 + 110])  # turns left, away from the right
    assert out.motors[0, 0] > out.motors[0, 1]  # the left wheel forward of the right: a right turn


def test_it_suppresses_forage_only_while_something_is_near():
    from arena.scenario import FROZEN_BALANCE, HAND_FORAGE

    stack = Stack([Balance(FROZEN_BALANCE), Forage(HAND_FORAGE), Avoid()])
    stack.reset(3)
    o = _obs(3, battery_leds=0.25)
    o[1, INDEX["range_front_m"]] = 0.29
    o[2, INDEX["range_front_m"]] = 0.29
    o[2, INDEX["theta"]] = math.radians(25)  # fallen: only the survival layer drives it
    stack.act(o)
    assert stack.driver.tolist() == [1, 2, 0]


def test_a_stack_with_it_refuses_an_observation_without_the_range_sensor():
    stack = Stack([Balance(), Avoid()])
    stack.reset(2)
    message = r"the avoid layer reads the range sensor's fields \(range_left_m, range_front_m, range_right_m\)"
    with pytest.raises(ValueError, match=message):
        stack.check(CORE_NAMES)
    with pytest.raises(ValueError, match=message):
        stack.act(np.zeros((2, len(CORE_NAMES))))
    stack.check(OBSERVATION_NAMES)
    Stack([Balance(), Forage()]).check(CORE_NAMES)  # the others need no sensor


def test_the_twin_commands_what_the_layer_commands_on_random_readings():
    """The registry's equivalence test feeds range fields of 0; here they span the
    sensor's range, on both sides of d_act, with the random balance state."""
    from hw.runtime import TWINS

    s = spec("avoid")
    rng = np.random.default_rng(4)
    compared = active = 0
    for episode in range(30):
        params = list(np.asarray(s.eta0) + np.asarray(s.scales) * rng.normal(size=s.dim))
        options = {"angle_unit": str(rng.choice(["rad", "deg"])), "d_act_m": float(rng.uniform(0.1, 0.8))}
        layer, twin = Avoid(params, **options), TWINS["avoid"](params, options, 0.005)
        layer.reset(1)
        for _ in range(100):
            o = _obs(1, *rng.uniform(0.1, 0.8, 3))[0]
            o[INDEX["theta"]], o[INDEX["theta_dot"]] = rng.uniform(-0.3, 0.3), rng.normal(0, 2)
            o[INDEX["phi_dot_L"]], o[INDEX["phi_dot_R"]] = rng.normal(0, 5, 2)
            below = ((0.0, 0.0), int(rng.integers(4)), None)
            out = layer.act(o[None], Command(np.zeros((1, 2)), np.array([below[1]]), np.zeros(1, bool), np.full(1, None)))
            motors, screen, on, payload = twin.act(o.tolist(), below, None)
            assert on == bool(out.active[0]) and screen == below[1] and payload is None
            assert motors == pytest.approx(tuple(out.motors[0]), rel=0, abs=1e-9)
            compared += 1
            active += on
    assert compared == 3000 and 600 < active < 2900


def test_a_bundle_with_the_avoid_layer_runs_on_the_phone_runtime():
    from behaviours.bundle import bundle_dict, stack_from_bundle
    from behaviours.bundle_format import BundleError, check_bundle
    from hw.runtime import Runtime

    layers = [("balance", [7694.0, 924.0, 208.0, 27.0, 10000.0], {}), ("avoid", list(spec("avoid").eta0), {"d_act_m": 0.4})]
    data = bundle_dict(layers, source={"test": "avoid"})
    check_bundle(data)
    stack = stack_from_bundle(data)
    assert type(stack.layers[1]) is Avoid and stack.layers[1].d_act_m == 0.4
    rt = Runtime(data)
    o = _obs(1, front=0.35)[0].tolist()
    # 0.35 < 0.4: avoid drives: ref + k_brake 0.05 +- k_spin 0.05
    assert rt.command(o)[0] == pytest.approx((-300.0 + 75.0 + 10.0, -300.0 + 75.0 - 10.0))
    with pytest.raises(BundleError, match=r"layers\[0\].options.d_act_m: must be a number in \[0.1, 0.8\], got 2.0"):
        bundle_dict([("avoid", list(spec("avoid").eta0), {"d_act_m": 2.0})], source={})


def test_near_moving_leaves_a_robot_its_goal_holds_still_standing():
    """activation = "near_moving" (the population's): active only while something is near
    AND the robot drives forward at half the goal layers' approach speed or more
    (300 / 208 / 2 = 0.72 rad/s of mean wheel speed); "near" (the default) whenever
    something is near."""
    o = _obs(3)
    o[:, INDEX["range_front_m"]] = 0.2  # something ahead of every robot
    o[1, INDEX["phi_dot_L"]] = o[1, INDEX["phi_dot_R"]] = 1.0  # driving forward
    o[2, INDEX["phi_dot_L"]] = o[2, INDEX["phi_dot_R"]] = 0.5  # creeping, below 0.72
    for activation, expected in (("near", [True, True, True]), ("near_moving", [False, True, False])):
        layer = Avoid(activation=activation)
        layer.reset(3)
        assert layer.act(o, Command.idle(3)).active.tolist() == expected, activation
    assert Avoid().phid_moving == pytest.approx(300 / 208 / 2)
    with pytest.raises(TypeError, match="no option 'moving'"):
        Avoid(moving=True)
