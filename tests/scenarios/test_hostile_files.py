"""Every case the hardening probe found in scenario files and the CLI: one line naming
the file and the field, and what is allowed; never a traceback, never a silent run."""

import sys

import pytest

from scenarios import ScenarioError, load_scenario, run
from scenarios.cli import main

CH3 = """
[scenario]
kind = "ch3"
name = "probe"

[experiment]
task = "cartpole"
runs = 2
iterations = 2
popsize = 6

[[method]]
label = "EPHE"
strategy = "ephe"
weighting = "k-elite"
"""

CH2 = """
[scenario]
kind = "ch2"
name = "probe"

[protocol]
lqr_q = 0.01

[sweep]
controllers = ["sine-"]
t_max_nm = 0.1
"""

WEIGHTS = """
[scenario]
kind = "weights"
name = "probe"

[weights]
return_mean = 10.0
"""

CASES = [
    (CH3, ('kind = "ch3"', 'kind = ["ch3"]'), "scenario.kind", "unknown kind ['ch3'] (allowed: ch2, ch3, weights, population, stack)"),
    (CH2, ("t_max_nm = 0.1", "t_max_nm = {start = 0.0, stop = 1.0, step = 1e-300}"), "sweep.t_max_nm", "has more than 100000 values"),
    (CH3, ("popsize = 6", "popsize = 6\ntask_options = {}\n"), None, None),
    (CH3.replace('task = "cartpole"', 'task = "standup"'), ("popsize = 6", "popsize = 6\ntask_options = { horizon = 1e12 }"),
     "experiment.task_options", "horizon must be an integer in [1, 1000000], got 1000000000000.0"),
    (CH3.replace('task = "cartpole"', 'task = "standup"'), ("popsize = 6", "popsize = 6\ntask_options = { horizon = true }"),
     "experiment.task_options", "horizon must be an integer in [1, 1000000], got True"),
    (CH3, ("runs = 2", "runs = true"), "experiment.runs", "Input should be a valid integer"),
    (CH3, ("runs = 2", "runs = 2.0"), "experiment.runs", "Input should be a valid integer"),
    (CH2, ("t_max_nm = 0.1", "t_max_nm = 1e308"), "sweep.t_max_nm", "values must lie in [0, 10], got 1e+308"),
    (CH2, ("t_max_nm = 0.1", "t_max_nm = true"), "sweep.t_max_nm", "must be a number, a list of numbers or {start, stop, step}"),
    (CH2, ("lqr_q = 0.01", "lqr_q = inf"), "protocol.lqr_q", "non-finite number inf"),
    (CH2, ("lqr_q = 0.01", "lqr_q = nan"), "protocol.lqr_q", "non-finite number nan"),
    (WEIGHTS, ("return_mean = 10.0", "return_mean = 1e300"), "weights.return_mean", "less than or equal to 1000000000000"),
    (CH3, ('name = "probe"', 'name = "../../x"'), "scenario.name", "should match pattern"),
    (CH3, ('name = "probe"', 'name = "/tmp/x"'), "scenario.name", "should match pattern"),
    (CH3, ('weighting = "k-elite"', 'weighting = "k-elite"\nsigma0 = [1.0, 2.0, 3.0]'), "method.0.sigma0",
     "has 3 values; the task 'cartpole' has 4 parameters"),
    (CH3, ('weighting = "k-elite"', 'weighting = "k-elite"\nk = 7'), "method.0.k", "must lie in [1, popsize = 6], got 7"),
    (CH3, ('weighting = "k-elite"', 'weighting = "k-elite"\nsigma0 = [1.0, true, 3.0, 4.0]'), "method.0.sigma0",
     "must be a number or a non-empty list of numbers"),
    (CH3, ('strategy = "ephe"\nweighting = "k-elite"', 'strategy = "pgpe"\nsymmetric = 1'), "method.0.symmetric", "valid boolean"),
    (CH3, ("runs = 2", "runs = 99999999999999999"), "experiment.runs", "less than or equal to 1000"),
]


@pytest.mark.parametrize("base, edit, key, words", CASES)
def test_hostile_values_get_one_line_naming_file_and_field(tmp_path, base, edit, key, words):
    path = tmp_path / "s.toml"
    path.write_text(base.replace(*edit))
    if key is None:
        load_scenario(path)
        return
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    text = str(err.value)
    assert "\n" not in text, f"more than one line (a knock-on error?):\n{text}"
    assert text.startswith(f"{path}: {key}: ") and words in text, text


def test_a_bad_method_table_gives_no_knock_on_lines(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(CH3.replace('strategy = "ephe"\nweighting = "k-elite"', 'strategy = "fd"\nalpha = "fast"'))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert "\n" not in str(err.value) and "Tuple should have at least 1 item" not in str(err.value)
    assert str(err.value).startswith(f"{path}: method.0.alpha: must be a number")


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--workers", "100000"], "--workers must be an integer in [1, "),
        (["--workers", "0"], "--workers must be an integer in [1, "),
        (["--executor", "ray"], "--executor ray needs Ray, which is not installed: pip install 'phonebots[ray]'"),
    ],
)
def test_cli_resource_options_are_bounded_and_missing_ray_is_one_line(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed: import ray fails
    path = tmp_path / "s.toml"
    path.write_text(CH3)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err


def test_a_failed_run_leaves_no_folder_that_looks_complete(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(CH3)
    out = tmp_path / "o"
    run(str(path), out, workers=1)
    assert (out / "summary.json").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(CH3.replace("[[method]]", '[experiment.task_options]\nangle_unit = "rad"\n[[method]]'))
    with pytest.raises(ScenarioError):
        run(str(bad), out, workers=1, force=True)
    assert (out / "summary.json").exists()  # the earlier, complete run is untouched
