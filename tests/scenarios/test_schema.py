import pytest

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
    from scenarios.schema import ScenarioError, load_scenario

    f = tmp_path / "bad.toml"
    f.write_text(
        '[scenario]\nkind = "ch3"\nname = "x"\n[experiment]\ntask = "standup"\ntask_options = { speed = 3 }\n'
        '[[method]]\nlabel = "a"\nstrategy = "ephe"\n'
    )
    with pytest.raises(ScenarioError, match="speed not accepted by task 'standup' \\(allowed: horizon, angle_unit\\)"):
        load_scenario(f)


def test_quick_and_seed_override_a_learning_scenario(tmp_path):
    import json

    out = tmp_path / "q"
    assert main(["run", "standup", "--quick", "--seed", "3", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    sc = json.loads((out / "scenario.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert sc["experiment"]["seed"] == 3 and sc["experiment"]["task_options"]["horizon"] == 2000  # what ran
    assert summary["runs"] == 2 and summary["iterations"] == 3
    from behaviours.bundle import read_bundle, stack_from_bundle

    bundle = read_bundle(out / "bundle.json")  # the best run's learned stack
    assert bundle["layers"][0]["type"] == "balance" and len(stack_from_bundle(bundle).layers) == 1
    assert (out / "best_episode.gif").stat().st_size > 1000  # the best run's episode, from above
    assert main(["run", "thesis/ch2_example", "--quick", "--quiet", "--out", str(tmp_path / "c")]) == 2
