"""The scenario class, the stack description and the one loop (arena.scenario)."""

import math

import numpy as np
import pytest

from arena.layer_tasks import Forage, Mate, StandUp
from arena.sensors.observer import Observer
from arena.scenario import FROZEN_BALANCE, HAND_GENES, PARAMETER_SETS, StackError, StackSpec, run_stack
from arena.world import ArenaConfig, World
from behaviours.bundle import bundle_dict, write_bundle
from behaviours.layers import LAYERS
from behaviours.genome import Genome, decode, encode
from behaviours.stack import LAYER_CLASSES, Stack

Balance, ForageLayer, MateLayer = (LAYER_CLASSES[n] for n in ("balance", "forage", "mate"))


def _pair():
    """A receiver (0) and a sender (1) 1.4 m apart, facing each other."""
    w = World(ArenaConfig(n_robots=2, n_chargers=0, size_m=(3.0, 3.0), start="upright"), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[0, 6:8], w.x[0, 4] = (1.0, 1.5), 0.0
    w.x[1, 6:8], w.x[1, 4] = (2.4, 1.6), math.pi
    w.sync()
    return w


def _mating_stack(genome):
    mate = MateLayer(HAND_GENES, roles=[MateLayer.RECEIVER, MateLayer.SENDER], payload=[None, encode(genome)])
    stack = Stack([Balance(FROZEN_BALANCE), mate])
    stack.reset(2)
    return stack, mate


# -- run_stack ---------------------------------------------------------------------------
def test_run_stack_shows_the_senders_payload_passes_the_read_text_and_stops_on_request():
    genome = Genome("robot_1", "mate", HAND_GENES)
    w = _pair()
    before = list(w.payloads)
    observer = Observer(w, vision="analytic", read_qr="geometry")
    stack, mate = _mating_stack(genome)
    shown = []

    def on_step(t, obs, cmd, died):
        if cmd.payloads[1] is not None:
            shown.append(list(w.payloads))

    end = run_stack(w, observer, stack, 6000, on_step=on_step, on_observe=lambda t, obs: bool(mate.completed.all()))
    assert mate.completed.all() and end < 6000  # the handshake took about 9 s
    assert mate.received[0] == genome and mate.rejected[0] == 0
    # the sender's screen carried its genome from the first period it showed the code;
    # the receiver's payload was never touched
    assert shown and all(p == [before[0], encode(genome)] for p in shown)
    assert decode(w.payloads[1]) == genome


def test_run_stack_started_at_a_checkpoint_continues_bit_for_bit():
    def setup():
        w = World(ArenaConfig(n_robots=3, n_chargers=1, battery_level=0.2), np.random.default_rng(5))
        obs = Observer(w, vision="analytic", read_qr=True)
        stack = Stack([Balance(FROZEN_BALANCE), ForageLayer(HAND_GENES)])
        stack.reset(3)
        return w, obs, stack

    saved = {}

    def checkpoint(parts, keep):
        w, obs, stack = parts

        def on_step(t, o, cmd, died):
            if t + 1 == 400:  # as the population does: a fresh space, then the state is kept
                w.sync()
                if keep:
                    saved.update(world=w.snapshot(), observer=obs.snapshot(), stack=stack.snapshot())

        return on_step

    reference = setup()
    assert run_stack(*reference, 900, on_step=checkpoint(reference, False)) == 900
    killed = setup()
    run_stack(*killed, 400, on_step=checkpoint(killed, True))
    resumed = setup()
    for part, key in zip(resumed, ("world", "observer", "stack")):
        part.restore(saved[key])
    assert run_stack(*resumed, 900, first=400) == 900
    assert np.array_equal(resumed[0].x, reference[0].x) and resumed[0].time_s == reference[0].time_s
    assert np.array_equal(resumed[0].batteries.energy_j, reference[0].batteries.energy_j)
    assert not np.array_equal(reference[0].x, setup()[0].x)  # the robots did move


def test_set_payloads_changes_only_the_selected_robots():
    w = World(ArenaConfig(n_robots=4, n_chargers=0), np.random.default_rng(0))
    before = list(w.payloads)
    w.set_payloads(np.array([False, True, False, True]), np.array(["b", "d"], dtype=object))
    assert w.payloads == [before[0], "b", before[2], "d"]


# -- the stack description ---------------------------------------------------------------
def _table(*layers, learned=None):
    return {"layers": list(layers), **({"learned": learned} if learned else {})}


def test_named_sets_and_lists_give_the_parameters():
    spec = StackSpec.from_table(
        _table({"name": "balance", "params": "hand"}, {"name": "forage"}, {"name": "approach", "params": list(range(14))},
               learned="forage")  # fmt: skip
    )
    assert spec.names == ("balance", "forage", "approach") and spec.learned == "forage"
    assert spec.layers[0].params == FROZEN_BALANCE and spec.layers[1].params == LAYERS["forage"].eta0  # eta0: the default
    assert spec.layers[2].params == tuple(float(v) for v in range(14))
    assert spec.bundle_layers([1.0] * 14)[1] == ("forage", [1.0] * 14, {})
    assert set(PARAMETER_SETS) == {"eta0", "robot", "hand"}
    # a named set brings its spread: the thesis's sigma0 with eta0, the robot's with robot
    assert spec.layers[1].named == "eta0" and spec.layers[1].sigma0 == LAYERS["forage"].sigma0
    assert spec.layers[0].named == "hand" and spec.layers[0].sigma0 == LAYERS["balance"].sigma0  # none of its own
    assert spec.layers[2].named is None


def test_the_robot_set_is_the_robots_initialization():
    """params = "robot": the mean and spread behaviours.scales.initialization gives the
    arena robot: the LQR's balance gains, omega at the bounce frequency with the growing
    sign, beta 0 (the mean lies still); the spreads a quarter scale (one for beta)."""
    from behaviours.scales import scales

    use = StackSpec.from_table(_table({"name": "balance", "params": "robot"}, learned="balance")).layers[0]
    s = scales()
    assert use.params == pytest.approx(s.signed("balance")[:4] + (0.0,), rel=1e-12)
    assert use.params[:3] == pytest.approx((7694.3, 924.4, 208.1), abs=0.1) and use.params[3] < 0
    assert use.sigma0 == pytest.approx(tuple(f * v for f, v in zip((0.25,) * 4 + (1.0,), s.scale["balance"])), rel=1e-12)
    forage = StackSpec.from_table(_table({"name": "forage", "params": "robot"}, learned="forage")).layers[0]
    spec = LAYERS["forage"]
    p = dict(zip(spec.names, forage.params))
    assert p["k_c_L"] == p["k_c_R"] == 0.0  # the task's geometry sets the steering's signs
    assert p["ref_L"] == p["ref_R"] == 0.0  # the law's rest point is its target distance
    k_d = -s.scale["forage"][spec.names.index("k_d_L")]  # a far target drives forward
    assert p["k_d_L"] == p["k_d_R"] == pytest.approx(k_d, rel=1e-12) and k_d == pytest.approx(-26.2, abs=0.1)


@pytest.mark.parametrize(
    "table, field, words",
    [
        (_table({"name": "fly"}), "layers.0.name", "'fly' is not a layer (layers: balance, approach, mate, forage, avoid)"),
        (_table({"params": "hand"}), "layers.0.name", "missing (layers: balance, approach, mate, forage, avoid)"),
        (_table({"name": "balance", "params": [1.0, 2.0]}), "layers.0.params",
         "has 2 values; the balance layer takes 5 (k_th, k_thd, k_phid, omega, beta)"),
        (_table({"name": "balance", "params": [1.0, 2.0, True, 4.0, 5.0]}), "layers.0.params.2", "must be a finite number"),
        (_table({"name": "balance", "params": "best"}), "layers.0.params", "'best' is not a parameter set (sets: eta0, robot, hand)"),
        (_table({"name": "balance"}, learned="forage"), "learned", "'forage' is not a layer of the stack (its layers: balance)"),
        (_table({"name": "balance"}, {"name": "balance"}, learned="balance"), "learned", "'balance' is 2 layers of the stack"),
        (_table({"name": "forage", "options": {"low_leds": 9}}), "layers.0.options.low_leds", "must lie in [0, 4], got 9"),
        (_table({"name": "mate", "options": {"colour": "blue"}}), "layers.0.options.colour",
         "not an option of the mate layer a stack sets (options: angle_unit, wheel_speed, d_thre, qr_timeout_s, retries)"),
        (_table({"name": "balance", "params": "hand", "bundle": "b.json"}), "layers.0", "give params or bundle, not both"),
        (_table({"name": "balance", "speed": 1}), "layers.0.speed", "unknown key (allowed: name, params, bundle, options)"),
        ({"layers": []}, "layers", "must be a list of 1 to 16 layers"),
    ],
)
def test_a_bad_stack_names_the_field(table, field, words):
    with pytest.raises(StackError) as err:
        StackSpec.from_table(table)
    assert err.value.field == field and words in err.value.reason


def test_a_bundle_gives_its_layers_parameters_and_options(tmp_path):
    learned = [float(v) + 0.5 for v in HAND_GENES]
    write_bundle(tmp_path / "b.json", bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("forage", learned, {"low_leds": 2})]))
    spec = StackSpec.from_table(
        _table({"name": "balance", "bundle": "b.json"}, {"name": "forage", "bundle": "b.json", "options": {"angle_unit": "rad"}},
               learned="forage"),  # fmt: skip
        folder=tmp_path,
    )
    assert spec.layers[0].params == FROZEN_BALANCE
    assert spec.layers[1].params == tuple(learned) and spec.layers[1].options == {"low_leds": 2, "angle_unit": "rad"}
    task = Forage(stack=spec)
    assert task.initial_mean.tolist() == learned  # the learned layer's search starts at its parameters
    with pytest.raises(StackError, match="b.json has no mate layer .its layers: balance, forage."):
        StackSpec.from_table(_table({"name": "mate", "bundle": "b.json"}), folder=tmp_path)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(StackError) as err:
        StackSpec.from_table(_table({"name": "mate", "bundle": "bad.json"}), folder=tmp_path)
    assert err.value.field == "layers.0.bundle" and "bad.json" in err.value.reason


# -- tasks are scenarios ----------------------------------------------------------------
def test_a_task_runs_the_stack_it_is_given():
    default = StandUp(horizon=300)
    same = StandUp(horizon=300, stack=StandUp.default_stack)
    thetas = np.array([FROZEN_BALANCE, np.zeros(5)])
    a = default.run(thetas, [np.random.default_rng(1), np.random.default_rng(2)])
    b = same.run(thetas, [np.random.default_rng(1), np.random.default_rng(2)])
    assert np.array_equal(a["theta"], b["theta"])
    deg = StandUp(horizon=300, stack=_table({"name": "balance", "options": {"angle_unit": "deg"}}, learned="balance"))
    c = deg.run(thetas, [np.random.default_rng(1), np.random.default_rng(2)])
    assert not np.array_equal(a["theta"][:, 0], c["theta"][:, 0])  # the gains now multiply degrees
    assert deg.bundle_layers([1.0] * 5) == [("balance", [1.0] * 5, {"angle_unit": "deg"})]


def test_a_task_refuses_a_stack_it_cannot_run():
    with pytest.raises(StackError, match="learned: missing: the forage task learns one layer"):
        Forage(stack=_table({"name": "balance"}, {"name": "forage"}))
    with pytest.raises(StackError, match="layers: the mate scenario needs a mate layer .the stack has: balance, forage."):
        Mate(stack=_table({"name": "balance"}, {"name": "forage"}, learned="forage"))
