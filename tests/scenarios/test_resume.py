"""Resume: a killed learning run continues from its last completed iteration, and its
outputs are byte-identical to an uninterrupted run's."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from learning import STRATEGIES
from learning.runs import independent_runs
from scenarios import ScenarioError, run
from scenarios.runner import partial_folder

SCENARIO = """
[scenario]
kind = "ch3"
name = "resumable"

[experiment]
task = "{task}"
runs = 2
iterations = {iterations}
popsize = 8
seed = 3
record_returns = true

[[method]]
label = "EPHE-AB-mean"
strategy = "ephe"
weighting = "ab-mean"
reuse = 1

[[method]]
label = "PGPE"
strategy = "pgpe"

[[method]]
label = "CEM"
strategy = "cem"
"""


class _Quadratic:
    name = "quadratic"

    def episodes(self, thetas, rngs):
        return np.array([-np.sum((t - 1.0) ** 2) + 0.1 * g.standard_normal() for t, g in zip(thetas, rngs)])


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_independent_runs_resumed_from_any_iteration_give_the_same_records(name):
    def make(run, init_rng, rng):
        return STRATEGIES[name](np.zeros(3), np.full(3, 0.5), popsize=6, seed=rng)

    saved = []
    if name == "cmaes":  # pycma's state cannot be saved without pickle: never checkpointed
        independent_runs(make, _Quadratic(), 2, 2, seed=5, checkpoint=saved.append)
        assert saved == []
        return
    whole = independent_runs(make, _Quadratic(), 2, 6, seed=5, checkpoint=lambda s: saved.append(json.dumps(s)))
    assert len(saved) == 6
    for k in (0, 2, 5):
        again = independent_runs(make, _Quadratic(), 2, 6, seed=5, resume=json.loads(saved[k]))
        assert json.dumps(again) == json.dumps(json.loads(json.dumps(whole))), f"resumed after iteration {k + 1}"


def test_a_run_killed_with_sigkill_resumes_to_byte_identical_outputs(tmp_path, output_files):
    """A real ``kill -9`` of ``phonebots run`` (2 pool workers) mid-run, then ``--resume``."""
    path = tmp_path / "resumable.toml"
    path.write_text(SCENARIO.format(task="pendulum", iterations=6))
    ref = tmp_path / "ref"
    run(str(path), ref, workers=1)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "scenarios", "run", str(path), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = partial_folder(out) / "checkpoint.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if checkpoint.exists() and json.loads(checkpoint.read_text())["method"] >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and checkpoint.exists()  # nothing looks complete
    with pytest.raises(ScenarioError, match="not empty|holds no interrupted run|another scenario"):
        run(str(path), out, workers=2, resume=True, seed=4)
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert not partial_folder(out).exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and set(summary["versions"]) >= {"phonebots", "numpy", "pymunk", "python"}
    assert output_files(out) == output_files(ref)


def test_resume_needs_an_interrupted_run_and_a_non_empty_out_needs_force(tmp_path):
    path = tmp_path / "resumable.toml"
    path.write_text(SCENARIO.format(task="cartpole", iterations=2))
    out = tmp_path / "out"
    with pytest.raises(ScenarioError, match="holds no interrupted run to continue"):
        run(str(path), out, workers=1, resume=True)
    run(str(path), out, workers=1)
    with pytest.raises(ScenarioError, match="not empty; pass --force"):
        run(str(path), out, workers=1)
    first = (out / "curves.csv").read_bytes()
    run(str(path), out, workers=1, force=True, seed=9)
    assert (out / "curves.csv").read_bytes() != first


SWEEP = """
[scenario]
kind = "ch2"
name = "sweep"

[sweep]
controllers = ["energy_pumping", "sine-", "square-"]
t_max_nm = {start = 0.03, stop = 0.18, step = 0.03}
k_n_per_m = [500.0, 1000.0, 2000.0, 4000.0]
f_hz = 7.0
"""


def test_a_killed_sweep_resumes_from_its_completed_chunks_to_byte_identical_outputs(tmp_path, output_files):
    from scenarios.ch2 import CHECKPOINT

    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    ref = tmp_path / "ref"
    run(str(path), ref, workers=2)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "scenarios", "run", str(path), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = partial_folder(out) / CHECKPOINT
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_bytes().count(b"\n") >= 3:  # the header and two chunks
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = log.read_bytes().count(b"\n") - 1
    assert not out.exists() and 2 <= done_before < 8
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert output_files(out) == output_files(ref)


POPULATION = """
[scenario]
kind = "population"
name = "pop"

[world]
n_robots = 4
n_chargers = 2
size_m = [3.0, 3.0]
minutes = 2.2
battery_wh = 0.05
battery_level = 0.6
seed = 1

[genome]
cooldown_s = 5.0
"""


def test_a_killed_population_resumes_from_its_last_minute_to_byte_identical_outputs(tmp_path, output_files):
    from scenarios.population import CHECKPOINT

    path = tmp_path / "pop.toml"
    path.write_text(POPULATION)
    ref = tmp_path / "ref"
    run(str(path), ref)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "scenarios", "run", str(path), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = partial_folder(out) / CHECKPOINT
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not checkpoint.exists():
        time.sleep(0.02)
    time.sleep(0.5)  # into the second minute
    assert proc.poll() is None, "the population ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and json.loads(checkpoint.read_text())["step"] == 12_000
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert output_files(out) == output_files(ref)
    events = (out / "events.csv").read_text().splitlines()
    assert any(",death," in e for e in events) and any(",charge," in e for e in events)


def test_out_may_not_be_the_current_folder_or_a_link(tmp_path, monkeypatch):
    """--out . --force once deleted the working folder (the partial folder sat inside it)."""
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(task="cartpole", iterations=1))
    work = tmp_path / "work"
    work.mkdir()
    (work / "keep.txt").write_text("mine")
    monkeypatch.chdir(work)
    for out in (".", "..", str(tmp_path)):
        with pytest.raises(ScenarioError, match="is the current folder or one above it"):
            run(str(path), out, workers=1, force=True)
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    with pytest.raises(ScenarioError, match="is a symbolic link"):
        run(str(path), tmp_path / "link", workers=1, force=True)
    assert (work / "keep.txt").read_text() == "mine"
    run(str(path), tmp_path / "out", workers=1)
    run(str(path), tmp_path / "out", workers=1, force=True)  # replaced through a rename, nothing left aside
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "out", "s.toml", "target", "work"]


def test_a_sweep_killed_twice_mid_line_still_resumes(tmp_path):
    """A chunk line cut short by a kill is run again, wherever it ends up in the log."""
    from scenarios.ch2 import CHECKPOINT, execute
    from scenarios.schema import load_scenario

    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    sc = load_scenario(path)
    whole = execute(sc)[1]
    folder = tmp_path / "partial"
    folder.mkdir()
    execute(sc, checkpoint=folder)
    log = folder / CHECKPOINT
    lines = log.read_bytes().split(b"\n")
    log.write_bytes(b"\n".join(lines[:3]) + b"\n" + lines[3][:40])  # killed mid-line
    log.write_bytes(log.read_bytes() + b"\n" + lines[4][:25])  # resumed, and killed mid-line again
    assert execute(sc, checkpoint=folder)[1] == whole


def test_a_checkpoint_keeps_non_finite_records(tmp_path):
    """An episode that blew up (a NaN return) is a record like any other: the checkpoint
    carries it and a resume gives it back."""
    from scenarios.checkpoints import read_checkpoint, write_checkpoint

    state = {"records": [{"return_mean": float("nan"), "eval_return": float("-inf")}], "x": [1.5, float("inf")]}
    write_checkpoint(tmp_path / "c.json", state)
    back = read_checkpoint(tmp_path / "c.json")
    assert np.isnan(back["records"][0]["return_mean"]) and back["records"][0]["eval_return"] == -np.inf
    assert back["x"] == [1.5, np.inf]
