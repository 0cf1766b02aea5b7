r"""Chapter-3 learning experiments (thesis §3.3-3.4): methods x independent runs on a task.

A ``ch3`` scenario names a task (:data:`arena.TASKS`), the number of independent runs,
iterations and the population size N, and a list of ``[[method]]`` tables, each a
strategy from :mod:`learning` with its options. Every method runs ``runs`` independent
searches in lockstep (:func:`learning.runs.independent_runs`) on an executor
(:mod:`learning.executors`: a process pool by default, or Ray).

Initialization: ``init = "mean"`` starts every run at the task's ``initial_mean``;
``"uniform"`` draws each run's start from ``U(initial_low, initial_high)`` (the thesis's
balancer protocol). ``sigma0`` defaults to the task's ``initial_sigma``; FD's
``perturbation`` (half-width of its uniform steps) defaults to ``sqrt(3)`` times it.
A method table's other keys are its strategy's options (:mod:`learning.options`; the
schema's method tables are made from them); ``popsize`` and ``max_iterations`` are the
experiment's ``popsize`` and ``iterations``, the same for every method.

Outputs: ``curves.csv`` (``task, method, run, iteration, episodes, return_mean,
return_std, eval_return, success, discarded``; iteration 0 is the initial
distribution, with no batch), ``bundle.json`` (the best run's learned stack) and
``bundles/M-runK.json`` (every run's: M the method's number in the file, K the run),
``summary.json`` (per method: success rate over runs at
the last iteration and the first iteration by which a given fraction succeeded, mean
returns at iterations 5, 10 and the last, mean discarded samples), PNG learning curves
(mean +- standard error over runs of ``return_mean``) and, when any method discards
samples, the discarded counts per iteration. With ``record_returns = true`` also
``returns.csv`` (every episode's return) and, per method, the return distribution of
run 0 across iterations (``returns_<method>.png``, the thesis's Fig. 41).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from learning.runs import independent_runs
from scenarios.checkpoints import read_checkpoint, write_checkpoint
from scenarios.errors import ScenarioError

__all__ = ["run", "by_eval_return", "CSV_COLUMNS"]

CSV_COLUMNS = ("task", "method", "run", "iteration", "episodes", "return_mean", "return_std", "eval_return", "success", "discarded")


def _factory(method, task, popsize: int, iterations: int, init: str):
    """Run ``run``'s strategy: the method table's options, the experiment's popsize
    and iterations (``max_iterations``), the spread from the table or the task."""
    cls = method.strategy_class
    spread = method.spread(task)
    options = {**method.options(), "popsize": popsize, "max_iterations": iterations}

    def make(run: int, init_rng: np.random.Generator, rng: np.random.Generator):
        if init == "uniform":
            mean0 = init_rng.uniform(task.initial_low, task.initial_high)
        else:
            mean0 = task.initial_mean.copy()
        return cls(mean0, spread, seed=rng, **options)

    return make


def _summary(sc, rows: list[dict]) -> dict:
    ex = sc.experiment
    out = {"scenario": sc.scenario.name, "task": ex.task, "runs": ex.runs, "iterations": ex.iterations, "methods": {}}
    for m in sc.method:
        mine = [r for r in rows if r["method"] == m.label]
        by_it = {}
        for r in mine:
            by_it.setdefault(r["iteration"], []).append(r)
        last = by_it[ex.iterations]
        rate_by_it = {it: float(np.mean([r["success"] for r in rs])) for it, rs in by_it.items()}

        def mean_return(it):
            rs = by_it.get(it)
            if not rs or rs[0]["return_mean"] is None:
                return None
            vals = np.array([r["return_mean"] for r in rs])
            return {"mean": float(vals.mean()), "se": float(vals.std(ddof=1) / math.sqrt(len(vals))) if len(vals) > 1 else 0.0}

        out["methods"][m.label] = {
            "strategy": m.strategy,
            "success_rate": rate_by_it[ex.iterations],
            "success_rate_by_iteration": {str(k): v for k, v in sorted(rate_by_it.items())},
            "first_iteration_90pct": next((it for it, v in sorted(rate_by_it.items()) if v >= 0.9), None),
            "return_at_5": mean_return(5),
            "return_at_10": mean_return(10),
            "final_return": mean_return(ex.iterations),
            "final_eval_return": float(np.mean([r["eval_return"] for r in last])),
            "mean_discarded": float(np.mean([r["discarded"] for r in mine if r["iteration"] > 0])),
        }
    if sc.thesis:
        out["thesis"] = dict(sc.thesis)
    return out


CHECKPOINT = "checkpoint.json"


def _read_learning_checkpoint(out: Path) -> dict | None:
    state = read_checkpoint(out / CHECKPOINT)
    if state is None:
        return None
    method = state.get("method") if isinstance(state, dict) else None
    if not isinstance(state, dict) or not isinstance(state.get("rows"), list) or not isinstance(state.get("runs"), dict):
        raise ScenarioError(f"--resume: {out / CHECKPOINT}: not a learning checkpoint")
    if isinstance(method, bool) or not isinstance(method, int) or method < 0:
        raise ScenarioError(f"--resume: {out / CHECKPOINT}: method must be a non-negative integer")
    done = state["runs"].get("next_iteration")
    if isinstance(done, bool) or not isinstance(done, int) or done < 1:
        raise ScenarioError(f"--resume: {out / CHECKPOINT}: runs.next_iteration must be a positive integer")
    return state


def by_eval_return(row: dict):
    """A run's rank for the bundle: its final mean's evaluation return."""
    return row["eval_return"]


def run(sc, out: Path, executor=None, progress=None, rank=by_eval_return, accept=None) -> dict:
    """Run the scenario into ``out``; returns its summary. A layer task's bundle holds
    the final mean of the run that ``rank`` (a final record -> a sort key) puts first
    (default :func:`by_eval_return`; the first such run on a tie). With ``accept`` (a
    bundle dict -> a dict with a bool ``"passed"``, e.g. a HIL check), the runs are tried
    in ``rank``'s order and the first whose bundle it accepts is taken, else the first;
    each check is recorded in the summary's ``bundle.checked``."""
    ex = sc.experiment
    try:
        task = sc.make_task()
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{sc.scenario.name}: experiment.task_options: {exc}") from None
    rows: list[dict] = []
    out.mkdir(parents=True, exist_ok=True)
    saved = _read_learning_checkpoint(out)
    if saved is not None:
        rows = saved["rows"]
        if progress:  # the iterations already done
            progress(saved["method"] * ex.iterations + saved["runs"]["next_iteration"])
    for i, m in enumerate(sc.method):
        if saved is not None and i < saved["method"]:
            continue
        records = independent_runs(
            _factory(m, task, ex.popsize, ex.iterations, ex.init),
            task,
            ex.runs,
            ex.iterations,
            seed=ex.seed,
            executor=executor,
            n_starts=ex.n_starts,
            progress=progress,
            keep_returns=ex.record_returns,
            checkpoint=lambda state, i=i: write_checkpoint(out / CHECKPOINT, {"method": i, "rows": rows, "runs": state}),
            resume=saved["runs"] if saved is not None and i == saved["method"] else None,
        )
        rows += [{"task": ex.task, "method": m.label, **r} for r in records]
    with (out / "curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow(
                [
                    r["task"],
                    r["method"],
                    r["run"],
                    r["iteration"],
                    r["episodes"],
                    "" if r["return_mean"] is None else f"{r['return_mean']:.10g}",
                    "" if r["return_std"] is None else f"{r['return_std']:.10g}",
                    f"{r['eval_return']:.10g}",
                    int(r["success"]),
                    r["discarded"],
                ]
            )
    if ex.record_returns:
        with (out / "returns.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("task", "method", "run", "iteration", "episode", "return"))
            for r in rows:
                for j, value in enumerate(r.get("returns", [])):
                    w.writerow([r["task"], r["method"], r["run"], r["iteration"], j, f"{value:.10g}"])
    summary = _summary(sc, rows)
    if hasattr(task, "bundle_layers"):
        # the learned stack of the best run (by ``rank`` over methods and runs)
        from behaviours.bundle import bundle_dict, write_bundle

        final = [r for r in rows if r["iteration"] == ex.iterations]
        ranked = sorted(final, key=rank, reverse=True)  # stable: the first run of a tie first
        best, checked = ranked[0], []
        if accept is not None:
            for r in ranked:
                verdict = accept(bundle_dict(task.bundle_layers(r["mean"]), {}))
                checked.append({"method": r["method"], "run": r["run"], **verdict})
                if verdict["passed"]:
                    best = r
                    break
        source = {
            "scenario": sc.scenario.name,
            "method": best["method"],
            "run": best["run"],
            "eval_return": best["eval_return"],
            "success": best["success"],
        }
        write_bundle(out / "bundle.json", bundle_dict(task.bundle_layers(best["mean"]), source))
        summary["bundle"] = source if accept is None else {**source, "checked": checked}
        # every run's final mean as its own bundle: bundles/<method number>-run<k>.json
        (out / "bundles").mkdir(exist_ok=True)  # a resumed run may have made it
        labels = [m.label for m in sc.method]
        for r in final:
            own = {"scenario": sc.scenario.name, "method": r["method"], "run": r["run"],
                   "eval_return": r["eval_return"], "success": r["success"]}  # fmt: skip
            name = f"{labels.index(r['method'])}-run{r['run']}.json"
            write_bundle(out / "bundles" / name, bundle_dict(task.bundle_layers(r["mean"]), own))
        task.record(best["mean"], out / "best_episode.gif", seed=ex.seed)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    from scenarios import plots

    plots.ch3_figures(out, sc, rows)
    (out / CHECKPOINT).unlink(missing_ok=True)
    return summary
