import functools

import numpy as np
import pytest

from behaviours.layers import LAYERS

from scenarios import ScenarioError, bundled, load_scenario
from scenarios.cli import main

GOOD = """
[scenario]
kind = "ch2"
name = "tiny"

[sweep]
controllers = ["sine-"]
t_max_nm = { start = 0.05, stop = 0.1, step = 0.05 }
k_n_per_m = [1000.0]
f_hz = 5
"""


def _write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_bundled_scenario_validates():
    names = set(bundled())
    assert {"thesis/ch2_lqr_torque", "thesis/ch2_torque_spring", "thesis/ch2_frequency_spring", "thesis/ch2_example"} <= names
    for path in bundled().values():
        load_scenario(path)


def test_grid_expansion_and_defaults(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.sweep.t_max_nm == (0.05, 0.1)
    assert sc.sweep.f_hz == (5.0,)
    assert sc.protocol.dt_s == 0.01 and sc.protocol.substeps == 100 and sc.protocol.fail_deg == 80.0


@pytest.mark.parametrize(
    "edit, key, words",
    [
        (('controllers = ["sine-"]', 'controllers = ["cosine"]'), "sweep.controllers.0", "'lqr', 'energy_pumping'"),
        (("[sweep]", "[sweep]\ncolour = 3"), "sweep.colour", "unknown key"),
        (("f_hz = 5", "f_hz = -5"), "sweep.f_hz", "values must lie in [0, 50], got -5"),
        (("k_n_per_m = [1000.0]", "k_n_per_m = [-1.0]"), "sweep.k_n_per_m", "values must lie in [0, 1e+06], got -1"),
        (("step = 0.05", "step = 0"), "sweep.t_max_nm", "step > 0"),
        (("step = 0.05 }", "stride = 0.05 }"), "sweep.t_max_nm", "unknown: stride"),
        (('kind = "ch2"', 'kind = "ch9"'), "scenario.kind", "allowed: ch2"),
        (("[sweep]", "[robot]\nbody_mass_kg = -1.0\n[sweep]"), "robot", "body_mass_kg must be > 0"),
        (("[sweep]", "[robot]\nmass = 1.0\n[sweep]"), "robot", "allowed: body_mass_kg"),
        (("[sweep]", "[protocol]\ninner_deg = 50.0\n[sweep]"), "protocol", "must not exceed outer_deg"),
        (("[sweep]", "[protocol]\ndt_s = 'fast'\n[sweep]"), "protocol.dt_s", "valid number"),
    ],
)
def test_malformed_files_name_file_key_and_allowed_values(tmp_path, edit, key, words):
    path = _write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    text = str(err.value)
    assert text.startswith(str(path))
    assert f": {key}" in text
    assert words in text


def test_toml_syntax_error(tmp_path):
    path = _write(tmp_path, GOOD + "\nthis is not toml\n")
    with pytest.raises(ScenarioError, match="TOML syntax error"):
        load_scenario(path)


def test_cli_prints_one_message_and_no_traceback(tmp_path, capsys):
    path = _write(tmp_path, GOOD.replace('controllers = ["sine-"]', 'controllers = ["cosine"]'))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith("phonebots: error: ") and "sweep.controllers.0" in err and "'sine+'" in err
    assert main(["run", "no_such_scenario"]) == 2
    err = capsys.readouterr().err
    assert "bundled: " in err and "thesis/ch2_example" in err and "standup" in err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_list_names_the_bundled_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("ch2_lqr_torque", "ch2_torque_spring", "ch2_frequency_spring", "ch2_example"):
        assert f"thesis/{name}" in out


def test_task_options_are_checked_against_the_task(tmp_path):
    from scenarios import ScenarioError, load_scenario

    f = tmp_path / "bad.toml"
    f.write_text(
        '[scenario]\nkind = "ch3"\nname = "x"\n[experiment]\ntask = "standup"\ntask_options = { speed = 3 }\n'
        '[[method]]\nlabel = "a"\nstrategy = "ephe"\n'
    )
    with pytest.raises(ScenarioError, match="speed not accepted by task 'standup' \\(allowed: horizon\\)"):
        load_scenario(f)


def test_quick_and_seed_override_a_learning_scenario(tmp_path):
    import json

    out = tmp_path / "q"
    assert main(["run", "standup", "--quick", "--seed", "3", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    sc = json.loads((out / "scenario.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    # what ran: the stand-up task's smoke horizon, 10 s to stand up and the 10 s success window
    assert sc["experiment"]["seed"] == 3 and sc["experiment"]["task_options"]["horizon"] == 4000
    assert summary["runs"] == 2 and summary["iterations"] == 3
    from behaviours.bundle import read_bundle, stack_from_bundle

    bundle = read_bundle(out / "bundle.json")  # the best run's learned stack
    assert bundle["layers"][0]["type"] == "balance" and len(stack_from_bundle(bundle).layers) == 1
    # every run's final mean as its own bundle, the best run's equal to bundle.json's
    runs = sorted(p.name for p in (out / "bundles").iterdir())
    assert runs == [f"{m}-run{k}.json" for m in range(2) for k in range(2)]
    best = summary["bundle"]
    own = read_bundle(out / "bundles" / f"{[m['label'] for m in sc['method']].index(best['method'])}-run{best['run']}.json")
    assert own["layers"] == bundle["layers"]
    assert (out / "best_episode.gif").stat().st_size > 1000  # the best run's episode, from above
    # a smoke run still makes a working artefact: the bundle stands up from lying in the HIL
    assert main(["hil", str(out / "bundle.json"), "--seconds", "10", "--seed", "5"]) == 0
    assert main(["run", "thesis/ch2_example", "--quick", "--quiet", "--out", str(tmp_path / "c")]) == 2


# -- choice lists and strategy options come from the registries -------------------------
CH3 = """
[scenario]
kind = "ch3"
name = "probe"

[experiment]
task = "{task}"
runs = 1
iterations = 3
popsize = 8

[[method]]
label = "m"
strategy = "{strategy}"
{options}
"""


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def _ch3(tmp_path, strategy="ephe", task="cartpole", file="probe.toml", **options):
    lines = "\n".join(f"{k} = {_toml(v)}" for k, v in options.items())
    path = tmp_path / file
    path.write_text(CH3.format(task=task, strategy=strategy, options=lines))
    return path


def test_choice_lists_are_exactly_the_registries(tmp_path):
    from typing import get_args

    from arena import TASKS
    from learning import STRATEGIES, WEIGHTINGS
    from scenarios.controllers import CONTROLLERS
    from scenarios.schema import Ch2Sweep, WeightsSpec, one_of

    assert get_args(get_args(Ch2Sweep.model_fields["controllers"].annotation)[0]) == tuple(CONTROLLERS)
    assert get_args(get_args(WeightsSpec.model_fields["weightings"].annotation)[0]) == tuple(WEIGHTINGS)
    # what a file may name: every registry name loads, anything else is refused with the names listed
    for name in CONTROLLERS:
        load_scenario(_write(tmp_path, GOOD.replace('"sine-"', f'"{name}"')))
    for name in WEIGHTINGS:
        load_scenario(_write(tmp_path, f'[scenario]\nkind = "weights"\nname = "w"\n[weights]\nweightings = ["{name}"]\n'))
    for name in TASKS:
        load_scenario(_ch3(tmp_path, task=name))
    for name in STRATEGIES:
        load_scenario(_ch3(tmp_path, strategy=name))
    for path, key, names in (
        (_write(tmp_path, GOOD.replace('"sine-"', '"cosine"'), "c.toml"), "sweep.controllers.0", CONTROLLERS),
        (_write(tmp_path, '[scenario]\nkind = "weights"\nname = "w"\n[weights]\nweightings = ["best"]\n', "w.toml"), "weights.weightings.0", WEIGHTINGS),
        (_ch3(tmp_path, task="juggling", file="t.toml"), "experiment.task", TASKS),
        (_ch3(tmp_path, strategy="simplex", file="m.toml"), "method.0.strategy", STRATEGIES),
    ):
        with pytest.raises(ScenarioError) as err:
            load_scenario(path)
        assert str(err.value).startswith(f"{path}: {key}: must be one of: {one_of(names)}"), str(err.value)


def _non_default(name: str, field, dim: int):
    """A value of the option other than its default, within its bounds (the scenario's
    popsize is 8 and its task has ``dim`` parameters)."""
    from typing import Annotated, Literal, get_args, get_origin

    from learning.options import PerCoordinate

    if any(isinstance(getattr(m, "func", None), PerCoordinate) for m in field.metadata):
        return [0.25 * (i + 1) for i in range(dim)]  # one per coordinate
    ann = field.annotation
    kinds = [a for a in (get_args(ann) if get_origin(ann) not in (None, Literal) else (ann,)) if a is not type(None)]
    kind = kinds[0]
    while get_origin(kind) is Annotated:
        kind = get_args(kind)[0]
    if get_origin(kind) is Literal:
        return next(c for c in get_args(kind) if c != field.default)
    kind = get_origin(kind) or kind
    if kind is bool:
        return not field.default
    if kind is int:
        return 3 if field.default is None else field.default + 1
    if kind is float:
        return 1e-3 if field.default is None else (field.default / 2 if field.default else 0.25)
    raise AssertionError(f"no non-default value for {name} ({ann})")


def test_every_option_of_every_strategy_is_set_from_a_scenario_file(tmp_path):
    """For each strategy of the registry, a method table that sets every option (and
    the spread) to a value other than its default; the strategy the run builds holds
    them all. popsize and max_iterations are the experiment's popsize and iterations."""
    from arena import TASKS
    from learning import STRATEGIES
    from scenarios.ch3 import _factory

    task = TASKS["cartpole"]()
    for name, cls in STRATEGIES.items():
        fields = cls.Options.model_fields
        given = {k: _non_default(k, f, task.dim) for k, f in fields.items() if k not in ("popsize", "max_iterations")}
        spread = "sigma0" if cls.spread == "sigma" else cls.spread
        given[spread] = [0.5 + 0.1 * i for i in range(task.dim)]
        sc = load_scenario(_ch3(tmp_path, strategy=name, **given))
        ex, m = sc.experiment, sc.method[0]
        es = _factory(m, task, ex.popsize, ex.iterations, ex.init)(0, np.random.default_rng(0), np.random.default_rng(1))
        assert type(es) is cls
        expect = {**given, "popsize": 8, "max_iterations": 3}
        assert set(expect) - {"sigma0"} == set(es.hyper), name  # every hyperparameter was set
        for key, value in expect.items():
            if key == "sigma0":
                assert np.array_equal(es.sigma, value), name
            else:
                assert es.hyper[key] == value and es.hyper[key] != (fields[key].default if fields[key].default is not None else None), (name, key)


def test_unknown_and_out_of_bounds_options_name_the_field(tmp_path):
    from learning import STRATEGIES
    from scenarios.schema import METHODS

    for name, cls in STRATEGIES.items():
        path = _ch3(tmp_path, strategy=name, colour=3)
        with pytest.raises(ScenarioError) as err:
            load_scenario(path)
        allowed = ", ".join(METHODS[name].model_fields)
        assert str(err.value) == f"{path}: method.0.colour: not an option of {name} (allowed: {allowed})"
        for key, field in cls.Options.model_fields.items():
            low = [getattr(m, a) for m in field.metadata for a in ("ge", "gt") if getattr(m, a, None) is not None]
            if key in ("popsize", "max_iterations") or not low:
                continue
            bad = low[0] - 1 if isinstance(low[0], int) else -1.0
            path = _ch3(tmp_path, strategy=name, **{key: bad})
            with pytest.raises(ScenarioError) as err:
                load_scenario(path)
            assert str(err.value).startswith(f"{path}: method.0.{key}: Input should be greater than"), str(err.value)


def test_options_that_depend_on_the_experiment_are_checked_against_it(tmp_path):
    for strategy, options, words in (
        ("ephe", {"k": 9}, "method.0.k: must lie in [1, popsize = 8], got 9"),
        ("cem", {"k": 9}, "method.0.k: must lie in [1, popsize = 8], got 9"),
        ("fem", {"m": 9}, "method.0.m: must lie in [1, popsize = 8], got 9"),
        ("fd", {"alpha": [0.1, 0.2]}, "method.0.alpha: has 2 values; the task 'cartpole' has 4 parameters"),
        ("nes", {"sigma0": [1.0, -1.0, 1.0, 1.0]}, "method.0.sigma0[1]: must be > 0, got -1.0"),
    ):
        path = _ch3(tmp_path, strategy=strategy, **options)
        with pytest.raises(ScenarioError) as err:
            load_scenario(path)
        assert str(err.value).startswith(f"{path}: {words}"), str(err.value)
    path = _ch3(tmp_path, strategy="pgpe", symmetric=True)
    load_scenario(path)  # popsize 8 is even
    path.write_text(path.read_text().replace("popsize = 8", "popsize = 7"))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: experiment.popsize: must be even for symmetric sampling, got 7 (for method.0, pgpe)"
    assert load_scenario(_ch3(tmp_path, strategy="power", k=50)).method[0].k == 50  # PoWER's memory may exceed N


def test_no_import_cycles_in_scenarios():
    """Every import between scenarios' modules, at the top or inside a function."""
    import ast
    from pathlib import Path

    import scenarios

    root = Path(scenarios.__file__).parent
    modules = {p.stem: p for p in root.glob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "scenarios":
                parts = node.module.split(".")
                if len(parts) > 1:
                    deps.add(parts[1])
                else:  # from scenarios import plots (a module) or run (the package)
                    deps.update(a.name if a.name in modules else "__init__" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name.split(".")[1] for a in node.names if a.name.startswith("scenarios."))
        graph[name] = deps - {name}
    assert graph["schema"] >= {"errors", "controllers"} and "ch3" not in graph["schema"]

    def visit(name, path):
        assert name not in path, f"import cycle: {' -> '.join(path + [name])}"
        for dep in graph[name]:
            visit(dep, path + [name])

    for name in graph:
        visit(name, [])


# -- the [stack] of layer tasks and populations ------------------------------------------
STACKED = """
[scenario]
kind = "ch3"
name = "stacked"

[experiment]
task = "forage"
runs = 1
iterations = 1
popsize = 4

[stack]
learned = "forage"
layers = [
  { name = "balance", params = "hand" },
  {layer},
]

[[method]]
label = "m"
strategy = "ephe"
"""


def _stacked(tmp_path, layer='{ name = "forage" }', **edits):
    text = STACKED.replace("{layer}", layer)
    for old, new in edits.values():
        text = text.replace(old, new)
    return _write(tmp_path, text, "stacked.toml")


def test_the_bundled_files_write_out_the_stacks_the_tasks_build_by_default():
    from arena import TASKS
    from arena.scenario import StackSpec
    from scenarios.population import Population

    for name, path in bundled().items():
        sc = load_scenario(path)
        if name == "population_avoid":  # the default stack with the avoid layer on top
            default = StackSpec.from_table(Population.default_stack)
            assert sc.stack.spec.layers[:-1] == default.layers and sc.stack.spec.names[-1] == "avoid", name
        elif sc.scenario.kind == "population":
            assert sc.stack.spec == StackSpec.from_table(Population.default_stack), name
        elif sc.scenario.kind == "ch3" and sc.stack is not None:
            default = StackSpec.from_table(TASKS[sc.experiment.task].default_stack)
            if name in ("standup_deg", "standup_thesis"):  # the thesis's initialization (per degree)
                assert sc.stack.spec.layers[0].named == "eta0" and sc.stack.spec.layers[0].params == (0.0,) * 5
                assert sc.stack.spec.layers[0].options == {"angle_unit": "deg" if name == "standup_deg" else "rad"}
            elif name == "approach_thesis_mapped":  # its numbers: test_the_stand_up_files_numbers_follow...
                assert [u.name for u in sc.stack.spec.layers] == [u.name for u in default.layers], name
            elif name.endswith("_thesis"):  # the default stack with the thesis's eta0 in the learned layer
                learned = sc.stack.spec.learned_use
                assert learned.named == "eta0" and learned.params == tuple(float(v) for v in LAYERS[learned.name].eta0)
                assert [u.name for u in sc.stack.spec.layers] == [u.name for u in default.layers], name
            else:
                assert sc.stack.spec == default, name


def test_a_file_without_a_stack_gets_the_tasks_and_the_resolved_scenario_shows_it(tmp_path):
    from arena.layer_tasks import Forage

    sc = load_scenario(_ch3(tmp_path, task="forage"))
    assert sc.model_dump(mode="json")["stack"] == Forage.default_stack
    assert sc.make_task().stack_spec == Forage().stack_spec
    assert load_scenario(_ch3(tmp_path, task="cartpole")).stack is None  # a classic task runs no stack


@pytest.mark.parametrize(
    "layer, key, words",
    [
        ('{ name = "fly" }', "stack.layers.1.name", "'fly' is not a layer (layers: balance, approach, mate, forage, avoid)"),
        ('{ name = "forage", params = [1.0, 2.0] }', "stack.layers.1.params",
         "has 2 values; the forage layer takes 14 (k_th_L, k_thd_L, "),
        ('{ name = "forage", params = "best" }', "stack.layers.1.params", "'best' is not a parameter set (sets: eta0, robot, hand)"),
        ('{ name = "forage", options = { low_leds = 7 } }', "stack.layers.1.options.low_leds", "must lie in [0, 4], got 7"),
        ('{ name = "approach" }', "stack.learned", "'forage' is not a layer of the stack (its layers: balance, approach)"),
        ('{ name = "forage", bundle = "missing.json" }', "stack.layers.1.bundle", "missing.json: cannot read"),
    ],
)
def test_a_bad_stack_names_its_field(tmp_path, layer, key, words):
    path = _stacked(tmp_path, layer)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and words in str(err.value), str(err.value)


def test_a_stack_is_checked_against_the_task_that_runs_it(tmp_path):
    path = _stacked(tmp_path, edit=('task = "forage"', 'task = "mate"'))
    with pytest.raises(ScenarioError, match=r"stacked.toml: stack.layers: the mate scenario needs a mate layer"):
        load_scenario(path)
    path = _stacked(tmp_path, edit=('task = "forage"', 'task = "pendulum"'))
    with pytest.raises(ScenarioError, match=r"stacked.toml: stack: the task 'pendulum' runs no behaviour stack"):
        load_scenario(path)
    path = _stacked(tmp_path, edit=('learned = "forage"\n', ""))
    with pytest.raises(ScenarioError, match=r"stacked.toml: stack.learned: missing: the forage task learns one layer"):
        load_scenario(path)


def test_a_bundle_in_the_stack_is_read_beside_the_scenario_file(tmp_path, monkeypatch):
    from arena.scenario import FROZEN_BALANCE, HAND_GENES
    from behaviours.bundle import bundle_dict, write_bundle

    learned = [v + 1.0 for v in HAND_GENES]
    (tmp_path / "runs").mkdir()
    write_bundle(tmp_path / "runs" / "b.json", bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("forage", learned, {})]))
    path = _stacked(tmp_path, '{ name = "forage", bundle = "runs/b.json" }')
    monkeypatch.chdir(tmp_path / "runs")  # not where the file is
    task = load_scenario(path).make_task()
    assert task.initial_mean.tolist() == learned and task.stack_spec.layers[1].params == tuple(learned)


def test_a_populations_stack_carries_its_genome_in_the_mate_layer(tmp_path):
    text = '[scenario]\nkind = "population"\nname = "p"\n[stack]\nlearned = "{learned}"\nlayers = [{layers}]\n'
    ok = '{ name = "balance", params = "hand" }, { name = "mate", params = "hand" }'
    sc = load_scenario(_write(tmp_path, text.replace("{learned}", "mate").replace("{layers}", ok)))
    assert sc.stack.spec.names == ("balance", "mate")
    path = _write(tmp_path, text.replace("{learned}", "balance").replace("{layers}", ok))
    with pytest.raises(ScenarioError, match=r"stack.learned: must be 'mate', got 'balance': a population's genome"):
        load_scenario(path)
    path = _write(tmp_path, '[scenario]\nkind = "population"\nname = "p"\n[world]\nhungry_leds = 2\n')
    with pytest.raises(ScenarioError, match=r"world.hungry_leds: unknown key"):  # the forage layer's low_leds now
        load_scenario(path)


def test_the_stand_up_files_numbers_follow_their_written_rules():
    """standup.toml's PGPE rates and standup_thesis.toml's mapped sigma0 are numbers
    computed by rules stated in the files' comments; they must still be what the rules
    give for the arena robot (to the 5 significant digits printed), so a change of the
    robot's scales cannot leave them stale."""
    from arena.scenario import PARAMETER_SPREADS
    from behaviours.scales import PGPE_RATES, gradient_rate, scales

    sigma0 = np.asarray(PARAMETER_SPREADS["robot"]["balance"])
    pgpe = next(m for m in load_scenario(bundled()["standup"]).method if m.label == "PGPE")
    np.testing.assert_allclose(pgpe.alpha_eta, gradient_rate(PGPE_RATES[0], sigma0, 12_000), rtol=1e-4)
    np.testing.assert_allclose(pgpe.alpha_sigma, gradient_rate(PGPE_RATES[1], sigma0, 12_000), rtol=1e-4)
    np.testing.assert_allclose(gradient_rate(PGPE_RATES[1], sigma0, 12_000), 0.1 * sigma0**2 / 12_000)
    thesis_learned = np.array([248.66, 1007.23, -8.51, -5.85, 17.15])
    mapped = np.array([100.0, 200.0, 20.0, 20.0, 20.0]) * np.asarray(scales().scale["balance"]) / np.abs(thesis_learned)
    method = next(m for m in load_scenario(bundled()["standup_thesis"]).method if "mapped" in m.label)
    np.testing.assert_allclose(method.sigma0, mapped, rtol=5e-4)
    approach_learned = np.array([290, 955, 4, 226, 1096, 9, 204, 189, 1092, 48, -2230, -33, -11, 25.0])
    factors = np.asarray(scales().scale["approach"]) / np.abs(approach_learned)
    mapped = load_scenario(bundled()["approach_thesis_mapped"])
    np.testing.assert_allclose(mapped.stack.spec.learned_use.params, np.asarray(LAYERS["approach"].eta0) * factors, rtol=5e-4, atol=1e-9)
    np.testing.assert_allclose(mapped.method[0].sigma0, np.asarray(LAYERS["approach"].sigma0) * factors, rtol=5e-4)
    degrees = next(m for m in load_scenario(bundled()["standup_thesis"]).method if "theta in deg" in m.label)
    np.testing.assert_allclose(degrees.sigma0, [100.0 * 180.0 / np.pi, 200.0, 20.0, 20.0, 20.0], rtol=1e-6)


def test_the_chapter_3_balancer_files_rates_follow_the_robots_scales():
    """The ch3_balancer files start from the task's robot initialization (no sigma0 of
    their own) and give PGPE and FD the rates behaviours.scales.gradient_rate makes of
    the task's sigma0 and return scale (to the 5 significant digits printed): PGPE at
    PGPE_RATES, FD at FD_RATE, the rate sweep at the dimensionless 10 ... 0.01; NES keeps
    the thesis's rates. Their _thesis twins keep the earlier box and the thesis's rates."""
    from behaviours.scales import FD_RATE, PGPE_RATES, gradient_rate

    names = ("ephe_pgpe_fd", "ephe_pgpe_fd_mean", "comparison", "rates", "k_sensitivity", "baselines", "return_distribution")
    for name in names:
        sc = load_scenario(bundled()[f"thesis/ch3_balancer_{name}"])
        task = sc.make_task()
        assert task.initial_mean[6] == 0.0  # the robot's initialization: beta 0
        rate = functools.partial(gradient_rate, sigma0=task.initial_sigma, return_scale=task.return_scale)
        assert task.return_scale == 1000.0
        for m in sc.method:
            assert getattr(m, m.spread_key) is None, (name, m.label)  # the task's sigma0
            if m.strategy == "pgpe":
                dimensionless = {"PGPE": PGPE_RATES}.get(m.label) or (float(m.label.split()[1]),) * 2
                np.testing.assert_allclose(m.alpha_eta, rate(dimensionless[0]), rtol=1e-4)
                np.testing.assert_allclose(m.alpha_sigma, rate(dimensionless[1]), rtol=1e-4)
            elif m.strategy == "fd":
                np.testing.assert_allclose(m.alpha, rate(FD_RATE), rtol=1e-4)
            elif m.strategy == "nes":
                assert m.alpha_eta == m.alpha_sigma and m.alpha_eta in (1e-2, 1e-3, 1e-4, 1e-5)
        if name not in ("return_distribution", "ephe_pgpe_fd_mean"):
            old = load_scenario(bundled()[f"thesis/ch3_balancer_{name}_thesis"])
            assert old.experiment.task_options == {"initialization": "box"}
            assert old.make_task().initial_mean[6] == 10.0
    fd = next(m for m in load_scenario(bundled()["thesis/ch3_balancer_ephe_pgpe_fd_thesis"]).method if m.strategy == "fd")
    assert fd.alpha == (1e-4, 1e-4, 1e-4, 1e-4, 1e-5, 1e-2, 1e-2)
