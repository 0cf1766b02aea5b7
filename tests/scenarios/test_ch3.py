import csv
import json

import pytest

from scenarios import ScenarioError, load_scenario, run
from scenarios.ch3 import CSV_COLUMNS

TINY = """
[scenario]
kind = "ch3"
name = "tiny"

[experiment]
task = "cartpole"
runs = 3
iterations = 3
popsize = 10
record_returns = true

[[method]]
label = "EPHE-AB-mean"
strategy = "ephe"
weighting = "ab-mean"

[[method]]
label = "FD"
strategy = "fd"
perturbation = 3.9
alpha = 0.01
"""


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_tiny_learning_scenario_outputs_and_workers(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    s1 = run(str(path), tmp_path / "one", workers=1)
    run(str(path), tmp_path / "two", workers=2)
    assert (tmp_path / "one" / "curves.csv").read_bytes() == (tmp_path / "two" / "curves.csv").read_bytes()
    rows = _rows(tmp_path / "one" / "curves.csv")
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert len(rows) == 2 * 3 * (3 + 1)
    ephe = [r for r in rows if r["method"] == "EPHE-AB-mean" and r["iteration"] == "3"]
    assert {r["episodes"] for r in ephe} == {"30"}
    fd = [r for r in rows if r["method"] == "FD" and r["iteration"] == "3"]
    assert {r["episodes"] for r in fd} == {"33"}  # FD also evaluates its centre
    assert all(int(r["discarded"]) > 0 for r in ephe)  # the mean baseline discards
    assert s1 == json.loads((tmp_path / "one" / "summary.json").read_text())
    m = s1["methods"]["EPHE-AB-mean"]
    assert 0.0 <= m["success_rate"] <= 1.0 and m["return_at_5"] is None and m["final_return"]["mean"] > 0
    assert (tmp_path / "one" / "curves.png").exists() and (tmp_path / "one" / "discarded.png").exists()
    ret = _rows(tmp_path / "one" / "returns.csv")
    assert len(ret) == 3 * 3 * 10 + 3 * 3 * 11  # EPHE: 10 episodes an update, FD: 11
    assert (tmp_path / "one" / "returns_EPHE-AB-mean.png").exists()


def test_options_a_strategy_does_not_take_are_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace('weighting = "ab-mean"', 'weighting = "ab-mean"\nbeta = 0.1'))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    text = str(err.value)
    assert text == (
        f"{path}: method.0.beta: not an option of ephe "
        "(allowed: label, strategy, sigma0, sigma_tol, sigma_floor, weighting, k, m, epsilon, reuse)"
    )
    path.write_text(TINY.replace('alpha = 0.01', 'alpha = 0.01\nsigma0 = 2.0'))
    with pytest.raises(ScenarioError, match="method.1.sigma0: not an option of fd .allowed: label, strategy, perturbation, alpha."):
        load_scenario(path)
    path.write_text(TINY.replace('alpha = 0.01', 'alpha = 0.01\npopsize = 4'))
    with pytest.raises(ScenarioError, match="method.1.popsize: not an option of a method: experiment.popsize sets it for every method"):
        load_scenario(path)
    path.write_text(TINY.replace('strategy = "fd"', 'strategy = "simplex"'))
    with pytest.raises(ScenarioError, match="method.1.strategy"):
        load_scenario(path)
    path.write_text(TINY.replace('label = "FD"', 'label = "EPHE-AB-mean"'))
    with pytest.raises(ScenarioError, match="labels must be unique"):
        load_scenario(path)


def test_weights_scenario_fig26(tmp_path):
    s = run("ch3_weights", tmp_path, workers=1)
    w = s["weightings"]
    assert w["k-elite"]["kept"] == 10 and w["none"]["kept"] == 20
    assert w["ab-mean"]["kept"] < 20
    # AB-mean "enhances the differences": its best sample's share beats K-elite's and none's
    assert w["ab-mean"]["top_share"] > w["k-elite"]["top_share"] > w["none"]["top_share"]
    rows = _rows(tmp_path / "weights.csv")
    assert len(rows) == 20 and abs(sum(float(r["ab-mean"]) for r in rows) - 1.0) < 1e-9
    assert (tmp_path / "weights.png").exists()


def test_a_learning_runs_verdict_says_how_many_runs_learned_and_where_the_best_policy_is():
    from scenarios.cli import verdict

    summary = {
        "task": "forage", "runs": 5,
        "methods": {"EPHE-AB-mean": {"success_rate": 0.8, "first_iteration_90pct": None},
                    "PGPE": {"success_rate": 1.0, "first_iteration_90pct": 3}},
        "bundle": {"method": "PGPE", "run": 2, "success": True},
    }  # fmt: skip
    assert verdict(summary, "results/x") == [
        "EPHE-AB-mean: 4 of 5 runs learned the forage task (success_rate 0.8)",
        "PGPE: 5 of 5 runs learned the forage task (success_rate 1, 90 % of runs by update 3)",
        "best policy: results/x/bundle.json (PGPE, run 2; it meets the success criterion); "
        "try it: phonebots hil results/x/bundle.json",
    ]
    summary["bundle"]["success"] = False
    assert "it does not meet the success criterion" in verdict(summary, "r")[-1]
    assert verdict({"charges": 3}, "r") == []  # a population's summary has no learning verdict
