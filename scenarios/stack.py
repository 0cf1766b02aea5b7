r"""A behaviour stack learned in stages, bottom up (issue 14, item 5; the thesis learns
its layers one at a time, each above the ones learned before, §3.4.3 and §4).

A ``stack`` scenario lists ``[[stage]]`` tables, run in order. Each stage is a ``ch3``
learning scenario of a layer task (:mod:`arena.layer_tasks`): its settings (runs,
iterations, N, horizon, methods, stack) are those of its base scenario (by default the
bundled scenario named as the task: ``standup.toml``, ``forage.toml``, ...), and the
stage's own keys replace them (:class:`scenarios.schema.StackStage`). Before a stage
runs, every layer of its stack that an earlier stage learned is replaced by that
stage's best layer, frozen: its parameters and the options it was learned with (the
balance layer of ``forage.toml``'s stack is then stage 1's learned balance, not the
hand-tuned genes). A layer is learned by one stage only.

The best layer of a stage is the final mean of the run (over its methods and runs)
that ranks first by :func:`rank` (the task's success criterion on that mean,
``success``, then its evaluation return, ``eval_return``; the first such run on a tie)
among those whose stage bundle (the stage's stack with that run's layer) passes the HIL
from lying on every seed of ``[hil]``, as ``stack.json`` must: the runs are checked in
rank order until one passes, and if none does the first by rank is taken. The checks
are the stage summary's ``bundle.checked`` and the stage's ``hil_checked``. It is the
stage's ``bundle.json``. (Why: a layer can meet its task's criterion from the task's
starts and still fall in the HIL, which sees only an unseen target; the mate layers
learned on seed 0 and 1 pass it in 31 of 50 run-seed pairs, docs/behaviours.md.)

Outputs, in the results folder:

* per stage a subfolder (the stage's ``name``, default its task) with the usual ``ch3``
  outputs (``scenario.json``: the stage's resolved scenario with the frozen layers'
  numbers, ``curves.csv``, ``summary.json``, ``bundle.json``, the figures);
* ``stack.json``: one bundle of the whole stack, the layers of ``[bundle]`` (default the
  population's order, balance < mate < forage), each the stage's best layer;
* ``summary.json``: per stage its task, layer, settings, success rate per method at the
  last iteration, the run taken (method, run, success, eval_return) and its parameters,
  the layers frozen in it (and which stage learned them); and the HIL verdict of
  ``stack.json`` (:func:`hw.hil.run_hil` from lying, the seeds of ``[hil]``: what
  ``phonebots hil stack.json --seed S`` prints), with the command that checks it.

Resume: a stage whose subfolder holds its ``summary.json`` and no checkpoint is done
and is read back; the stage that was running continues from its checkpoint
(:func:`scenarios.ch3.run`), so a resumed run's outputs are those of an uninterrupted
one.
"""

from __future__ import annotations

import json
from pathlib import Path

from behaviours.bundle import bundle_dict, read_bundle, write_bundle
from scenarios import ch3

__all__ = ["BUNDLE", "rank", "run"]

#: the bundle of the whole stack, in the results folder
BUNDLE = "stack.json"


def rank(row: dict) -> tuple:
    """A run's rank for the stage's best layer: success of its final mean, then its
    evaluation return."""
    return (bool(row["success"]), row["eval_return"])


def _stage_done(folder: Path) -> bool:
    return (folder / "summary.json").is_file() and (folder / "bundle.json").is_file() and not (folder / ch3.CHECKPOINT).exists()


def run(sc, out: Path, executor=None, progress=None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    learned: dict = {}  # layer name -> (params, options, stage index)
    stages = []
    for i, st in enumerate(sc.stage):
        stage_sc = sc.stage_scenario(i, learned)
        ex = stage_sc.experiment
        folder = out / st.folder_name
        resolved = json.dumps(stage_sc.model_dump(mode="json"), indent=2, ensure_ascii=False) + "\n"
        if _stage_done(folder) and (folder / "scenario.json").read_text(encoding="utf-8") == resolved:
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
            if progress:
                progress(ex.iterations * len(stage_sc.method))
        else:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "scenario.json").write_text(resolved, encoding="utf-8")
            accept = (lambda b: _passes_hil(b, sc.hil)) if sc.hil.seeds else None
            summary = ch3.run(stage_sc, folder, executor, progress, rank=rank, accept=accept)
        use = stage_sc.stack.spec.learned_use
        layer = next(la for la in read_bundle(folder / "bundle.json")["layers"] if la["type"] == use.name)
        frozen = {u.name: learned[u.name][2] for u in stage_sc.stack.spec.layers if u.name in learned and u.name != use.name}
        learned[use.name] = (list(layer["params"]), dict(layer["options"]), i)
        task = stage_sc.make_task()
        stages.append(
            {
                "name": st.folder_name,
                "task": ex.task,
                "layer": use.name,
                "base": sc.base_path(i),
                "runs": ex.runs,
                "iterations": ex.iterations,
                "popsize": ex.popsize,
                "horizon": task.horizon,
                "seed": ex.seed,
                "success_rate": {label: m["success_rate"] for label, m in summary["methods"].items()},
                "taken": {k: summary["bundle"][k] for k in ("method", "run", "success", "eval_return")},
                "hil_checked": [
                    {k: c[k] for k in ("method", "run", "passed", "seeds_passed")} for c in summary["bundle"].get("checked", [])
                ],
                "params": list(layer["params"]),
                "frozen": {name: sc.stage[j].folder_name for name, j in frozen.items()},
            }
        )
    source = {
        "scenario": sc.scenario.name,
        "stages": [{k: s[k] for k in ("name", "task", "layer")} | s["taken"] for s in stages],
    }
    layers = [(name, learned[name][0], learned[name][1]) for name in sc.bundle.layers]
    bundle = bundle_dict(layers, source)
    write_bundle(out / BUNDLE, bundle)
    result = {
        "scenario": sc.scenario.name,
        "stages": stages,
        "bundle": {"file": BUNDLE, "layers": list(sc.bundle.layers)},
        "hil": _hil(bundle, sc.hil),
    }
    if sc.thesis:
        result["thesis"] = dict(sc.thesis)
    (out / "summary.json").write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    return result


def _passes_hil(bundle: dict, table) -> dict:
    """Whether ``bundle`` passes the HIL from lying on every seed of ``table``: a stage
    run's check (``passed``), with the seeds it passed."""
    n = _hil(bundle, table)["passed"]
    return {"passed": n == table.seeds, "seeds_passed": n}


def _hil(bundle: dict, table) -> dict:
    """The HIL verdict of the whole stack from lying, per seed (what ``phonebots hil``
    prints for it), and the command."""
    out = {
        "command": f"phonebots hil RESULTS/{BUNDLE} --seconds {table.seconds:g} --seed S",
        "seconds": table.seconds,
        "seeds": table.seeds,
    }
    if not table.seeds:
        return out
    from hw.hil import run_hil

    per_seed = []
    for seed in range(table.seeds):
        r = run_hil(bundle, seconds=table.seconds, seed=seed, start="lying")
        per_seed.append(
            {
                "seed": seed,
                "success": r.success,
                "stood_up_at_s": r.stood_up_at_s,
                "max_tilt_after_stand_deg": r.max_tilt_after_stand_deg,
                "last10_within_5deg": r.last10_within_5deg,
            }
        )
    return {**out, "passed": sum(p["success"] for p in per_seed), "per_seed": per_seed}
