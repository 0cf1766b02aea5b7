"""The stack scenario (scenarios/stack.py): a stack learned in stages, bottom up, and
a population that starts from its bundle (genome.bundle)."""

import csv
import json

import pytest

from arena.scenario import PARAMETER_SETS
from behaviours.bundle import bundle_dict, read_bundle, write_bundle
from scenarios.cli import main
from scenarios.errors import ScenarioError
from scenarios.runner import _override
from scenarios.schema import load_scenario

TINY = """
[scenario]
kind = "stack"
name = "tiny_stack"

[[stage]]
task = "standup"
runs = 2
iterations = 1
popsize = 4
horizon = 1600
method = [{ label = "EPHE-AB-mean", strategy = "ephe", weighting = "ab-mean" }]

[[stage]]
task = "forage"
runs = 2
iterations = 1
popsize = 4
horizon = 300

[[stage]]
task = "mate"
runs = 2
iterations = 1
popsize = 4
horizon = 300

[bundle]
layers = ["balance", "mate", "forage"]

[hil]
seeds = 1
seconds = 1.0
"""


def _write(tmp_path, text, name="s.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _final_rows(folder, iterations):
    rows = [r for r in csv.DictReader((folder / "curves.csv").open()) if int(r["iteration"]) == iterations]
    return [(r["method"], int(r["run"]), bool(int(r["success"])), float(r["eval_return"])) for r in rows]


def test_a_tiny_stack_freezes_each_stages_best_layer_into_the_next_and_bundles_the_whole_stack(tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert main(["run", str(_write(tmp_path, TINY)), "--out", str(out), "--quiet", "--workers", "1"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert [st["name"] for st in s["stages"]] == ["standup", "forage", "mate"]
    assert [st["layer"] for st in s["stages"]] == ["balance", "forage", "mate"]
    for st in s["stages"]:
        folder = out / st["name"]
        for f in ("scenario.json", "curves.csv", "summary.json", "bundle.json"):
            assert (folder / f).is_file(), (st["name"], f)
        # the runs are checked in HIL in rank order (success, then eval return, over methods
        # and runs) until one passes; the run taken is that one, or else the first by rank
        final = _final_rows(folder, 1)
        ranked = sorted(final, key=lambda r: (r[2], r[3]), reverse=True)
        checked = st["hil_checked"]
        assert [(c["method"], c["run"]) for c in checked] == [r[:2] for r in ranked[: len(checked)]]
        assert all(not c["passed"] for c in checked[:-1]) and (checked[-1]["passed"] or len(checked) == len(ranked))
        assert all(c["passed"] == (c["seeds_passed"] == 1) for c in checked)
        best = ranked[len(checked) - 1] if checked[-1]["passed"] else ranked[0]
        assert (st["taken"]["method"], st["taken"]["run"], st["taken"]["success"]) == best[:3]
        assert st["taken"]["eval_return"] == pytest.approx(best[3], rel=1e-9)
        assert st["runs"] == 2 and st["iterations"] == 1 and st["popsize"] == 4
        assert set(st["success_rate"]) == {m for m, *_ in final}
    assert [st["horizon"] for st in s["stages"]] == [1600, 300, 300]
    balance = read_bundle(out / "standup" / "bundle.json")["layers"][0]
    assert balance["type"] == "balance" and balance["params"] == s["stages"][0]["params"]
    # one update moved the mean off the robot's initialization
    assert balance["params"] != list(PARAMETER_SETS["robot"]["balance"])
    # the frozen layer of the next stages IS stage 1's best balance: its numbers and options
    for name in ("forage", "mate"):
        ran = json.loads((out / name / "scenario.json").read_text())
        layers = ran["stack"]["layers"]
        assert layers[0] == {"name": "balance", "params": balance["params"], "options": balance["options"]}
        assert read_bundle(out / name / "bundle.json")["layers"][0]["params"] == balance["params"]
    assert s["stages"][1]["frozen"] == {"balance": "standup"} == s["stages"][2]["frozen"]
    # stack.json: balance < mate < forage, each the best layer of the stage that learned it
    stack = read_bundle(out / "stack.json")
    assert [la["type"] for la in stack["layers"]] == ["balance", "mate", "forage"]
    by_layer = {st["layer"]: st["params"] for st in s["stages"]}
    for la in stack["layers"]:
        assert la["params"] == by_layer[la["type"]]
    assert stack["layers"][1]["params"] == read_bundle(out / "mate" / "bundle.json")["layers"][1]["params"]
    assert [st["name"] for st in stack["source"]["stages"]] == ["standup", "forage", "mate"]
    # the HIL verdict is what `phonebots hil stack.json` says (exit 0: it stood and balanced)
    hil = s["hil"]
    assert hil["seeds"] == 1 and len(hil["per_seed"]) == 1
    verdict = hil["per_seed"][0]["success"]
    assert main(["hil", str(out / "stack.json"), "--seconds", "1", "--seed", "0"]) == (0 if verdict else 1)
    assert hil["passed"] == int(verdict)

    # killed during stage 3: --resume reads stages 1 and 2 back, runs stage 3, writes the same bytes
    import shutil

    from scenarios import ch3
    from scenarios.runner import partial_folder

    partial = partial_folder(out)
    shutil.copytree(out, partial)
    for f in ("summary.json", "stack.json", "mate/summary.json", "mate/bundle.json"):
        (partial / f).unlink()
    ran, real = [], ch3.run
    monkeypatch.setattr(ch3, "run", lambda sc, *a, **k: ran.append(sc.scenario.name) or real(sc, *a, **k))
    before = {f: (out / f).read_bytes() for f in ("stack.json", "mate/curves.csv", "mate/bundle.json", "forage/curves.csv")}
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet", "--workers", "1", "--resume"]) == 0
    assert ran == ["mate"]
    assert {f: (out / f).read_bytes() for f in before} == before
    again = json.loads((out / "summary.json").read_text())
    assert {k: v for k, v in again.items() if k != "versions"} == {k: v for k, v in s.items() if k != "versions"}


def test_the_bundled_stack_resolves_each_stage_from_its_tasks_scenario():
    sc = load_scenario("scenarios/stack.toml")
    standup, forage, approach, mate = sc.stages
    # the settings of the tasks' bundled scenarios
    assert (standup.experiment.runs, standup.experiment.iterations, standup.experiment.popsize) == (5, 10, 10)
    assert [m.label for m in standup.method] == ["EPHE-AB-mean"]  # the file's override (standup.toml has PGPE too)
    for st in (forage, approach, mate):
        assert (st.experiment.runs, st.experiment.iterations, st.experiment.popsize) == (5, 10, 20)
    assert approach.stack.spec.layers[1].options["colour"] == "blue"  # approach.toml's stack
    # the balance below the upper layers is the learned one (at load: stage 1's initial mean), not the hand genes
    for st in (forage, approach, mate):
        below = st.stack.spec.layers[0]
        assert below.name == "balance" and below.params == standup.stack.spec.learned_use.params
        assert below.options == {"angle_unit": "rad"}
    assert sc.bundle.layers == ("balance", "mate", "forage")
    quick = _override(sc, "stack.toml", 3, True).stages
    assert [(q.experiment.runs, q.experiment.iterations, q.experiment.seed) for q in quick] == [(2, 3, 3)] * 4
    assert [q.experiment.task_options["horizon"] for q in quick] == [4000, 2000, 2000, 2000]


@pytest.mark.parametrize(
    "stages, bundle, message",
    [
        ('[[stage]]\ntask = "cartpole"\n', "", "stage.0.task: must be one of: 'standup'"),
        ('[[stage]]\ntask = "standup"\n[[stage]]\ntask = "standup"\n', "", "stage.1.name: 'standup' is the results folder of stage 0"),
        ('[[stage]]\ntask = "standup"\nname = "stack.json"\n', "", "stage.0.name: 'stack.json' is a file of the stack's results folder"),
        ('[[stage]]\ntask = "standup"\n[[stage]]\ntask = "standup"\nname = "again"\n', "", "stage.1.task: learns the balance layer, which stage 0 learns"),
        ('[[stage]]\ntask = "standup"\n', "", "bundle.layers.1: 'mate' is not learned by a stage (the stages learn: balance)"),
        ('[[stage]]\ntask = "standup"\n', 'layers = ["balance", "balance"]', "bundle.layers.1: 'balance' is layer 0 already"),
        ('[[stage]]\ntask = "standup"\nruns = 0\n', 'layers = ["balance"]', "stage.0.runs: Input should be greater than or equal to 1"),
        ('[[stage]]\ntask = "standup"\nrun = 2\n', 'layers = ["balance"]', "stage.0.run: unknown key"),
        ('[[stage]]\ntask = "standup"\nscenario = "forage"\n', 'layers = ["balance"]', "stage.0.scenario: "),
        ('[[stage]]\ntask = "standup"\nscenario = "nope"\n', 'layers = ["balance"]', "stage.0.scenario: 'nope' is not a bundled scenario"),
        ('[[stage]]\ntask = "standup"\nscenario = "missing.toml"\n', 'layers = ["balance"]', "stage.0.scenario: "),
        ('[[stage]]\ntask = "standup"\nmethod = [{ label = "x", strategy = "ephe", k = 99 }]\n', 'layers = ["balance"]',
         "stage.0: method.0.k"),
    ],
)
def test_bad_stack_files_name_the_field(tmp_path, stages, bundle, message):
    text = '[scenario]\nkind = "stack"\nname = "bad"\n' + stages + (f"[bundle]\n{bundle}\n" if bundle else "")
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, text))
    assert message in str(err.value)
    assert str(err.value).startswith(str(tmp_path / "s.toml"))


def test_a_stage_whose_base_is_another_tasks_scenario_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match=r"stage.0.scenario: .*forage.toml is a ch3 scenario of the task 'forage', not a ch3 scenario of the task 'standup'"):
        load_scenario(_write(tmp_path, '[scenario]\nkind = "stack"\nname = "b"\n[[stage]]\ntask = "standup"\nscenario = "forage"\n[bundle]\nlayers = ["balance"]\n'))


# -- a population that starts from a bundle ---------------------------------------------

POP = (
    '[scenario]\nkind = "population"\nname = "pop"\n'
    "[world]\nn_robots = 4\nn_chargers = 2\nsize_m = [3.0, 3.0]\nminutes = 0.05\nbattery_wh = 0.2\nbattery_level = 0.45\nseed = 1\n"
)

BALANCE = [7000.0, 900.0, 200.0, 25.0, 9000.0]
MATE = [7600.0, 920.0, 205.0, 7600.0, 920.0, 205.0, -350.0, -350.0, 650.0, 0.0, -650.0, 0.0, 27.0, 10000.0]


def _bundle(folder, layers, name="b.json"):
    folder.mkdir(parents=True, exist_ok=True)
    return write_bundle(folder / name, bundle_dict(layers, {"scenario": "test"}))


def test_a_population_starts_from_a_bundles_layers(tmp_path):
    from scenarios import population
    from scenarios.population import Population

    _bundle(tmp_path / "b", [("balance", BALANCE, {}), ("mate", MATE, {}), ("approach", MATE, {})])
    sc = load_scenario(_write(tmp_path, POP + '[genome]\nspread = 0.1\nbundle = "b/b.json"\n'))
    pop = Population(sc)
    layers = {u.name: u for u in pop.stack_spec.layers}
    assert layers["balance"].params == tuple(BALANCE) and layers["mate"].params == tuple(MATE)
    assert layers["forage"].params == tuple(PARAMETER_SETS["hand"]["forage"])  # not in the bundle: the table's
    assert layers["forage"].options == {"low_leds": 2}  # the table's options stay
    # every robot's genes: the bundle's mate genes perturbed by genome.spread, the CPG's kept
    seen = {}
    real = Population.stack

    def spy(self, n, params=None):
        seen["genes"] = params
        return real(self, n, params)

    try:
        Population.stack = spy
        s = population.run(sc, tmp_path / "out")
    finally:
        Population.stack = real
    import numpy as np

    genes = seen["genes"]
    assert genes.shape == (4, 14) and np.all(genes[:, 12:] == MATE[12:])
    finite = np.array(MATE[:12]) != 0.0
    rel = genes[:, :12][:, finite] / np.array(MATE[:12])[finite] - 1.0
    assert 0.0 < np.abs(rel).max() < 0.5 and np.all(genes[:, :12][:, ~finite] == 0.0)
    assert s["genome_bundle"] == {"file": "b/b.json", "layers": ["balance", "mate"]}
    # without the key, the stack and the summary are as before
    plain = load_scenario(_write(tmp_path, POP, "plain.toml"))
    assert Population(plain).stack_spec is plain.stack.spec
    assert "bundle" not in plain.model_dump()["genome"] or plain.genome.bundle is None


def test_a_population_bundle_from_the_stack_scenario_is_read(tmp_path):
    """stack.json's shape: balance < mate < forage, every layer taken."""
    from scenarios.population import Population

    forage = list(PARAMETER_SETS["hand"]["forage"])
    forage[8] = 1500.0
    _bundle(tmp_path, [("balance", BALANCE, {"angle_unit": "rad"}), ("mate", MATE, {"angle_unit": "rad"}), ("forage", forage, {"angle_unit": "rad"})], "stack.json")
    sc = load_scenario(_write(tmp_path, POP + '[genome]\nbundle = "stack.json"\n'))
    assert [u.params for u in Population(sc).stack_spec.layers] == [tuple(BALANCE), tuple(MATE), tuple(forage)]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: None, "b.json: cannot read: No such file or directory"),
        (lambda d: _bundle(d, [("balance", BALANCE, {})]), "genome.bundle: b.json has no mate layer, the population's genome (its layers: balance)"),
        (lambda d: (d / "b.json").write_text("{not json"), "genome.bundle: "),
        (lambda d: (d / "b.json").write_text(json.dumps({**bundle_dict([("mate", MATE, {})]), "hash": "0" * 64})), "genome.bundle: "),
        (lambda d: (d / "b.json").write_text(json.dumps({**bundle_dict([("mate", MATE, {})]), "layers": [{"type": "mate", "params": [1.0]}]})), "genome.bundle: "),
    ],
    ids=["missing", "no-mate-layer", "not-json", "bad-hash", "wrong-param-count"],
)
def test_a_bad_population_bundle_is_a_scenario_error_naming_the_field(tmp_path, make, message):
    make(tmp_path)
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, POP + '[genome]\nbundle = "b.json"\n'))
    text = str(err.value)
    assert text.startswith(f"{tmp_path / 's.toml'}: genome.bundle: ") and message in text, text


def test_a_stage_takes_the_first_run_by_rank_that_its_check_accepts(tmp_path):
    """ch3.run's ``accept`` (the stack's HIL check): the runs are tried in rank order and the
    first accepted is taken; when none is accepted, the first by rank, every check recorded."""
    from scenarios import ch3
    from scenarios.stack import rank

    stage = load_scenario(_write(tmp_path, TINY)).stage_scenario(0, {})
    tried = []

    def only_run(k):
        def accept(bundle):
            tried.append(bundle["layers"][0]["params"])
            return {"passed": len(tried) == k}

        return accept

    a = ch3.run(stage, tmp_path / "a", rank=rank, accept=only_run(2))
    ranked = sorted(_final_rows(tmp_path / "a", 1), key=lambda r: (r[2], r[3]), reverse=True)
    assert [c["run"] for c in a["bundle"]["checked"]] == [r[1] for r in ranked]
    assert [c["passed"] for c in a["bundle"]["checked"]] == [False, True]
    assert a["bundle"]["run"] == ranked[1][1]
    assert read_bundle(tmp_path / "a" / "bundle.json")["layers"][0]["params"] == tried[1]
    tried.clear()
    b = ch3.run(stage, tmp_path / "b", rank=rank, accept=only_run(99))
    assert [c["passed"] for c in b["bundle"]["checked"]] == [False, False] and b["bundle"]["run"] == ranked[0][1]
