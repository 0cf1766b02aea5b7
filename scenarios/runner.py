"""Find, validate and run scenarios; one results folder per run.

Every run writes into ``out``: ``scenario.json`` (the resolved, validated scenario with
all defaults filled in), the kind's records and figures (for ``ch2``: ``sweep.csv``,
``summary.json``, PNGs) -- see :mod:`scenarios.ch2`.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

from scenarios.schema import ScenarioError, load_scenario

__all__ = ["DEFAULT_SCENARIO", "bundled", "resolve", "run"]

#: What ``phonebots run`` runs without a scenario argument.
DEFAULT_SCENARIO = "forage_demo"


def bundled() -> dict[str, Path]:
    """Bundled scenario names -> files (``thesis/ch2_example`` is also ``ch2_example``)."""
    root = resources.files("scenarios")
    found: dict[str, Path] = {}
    for sub in ("", "thesis"):
        folder = root / sub if sub else root
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir(), key=lambda e: e.name):
            if entry.name.endswith(".toml"):
                name = f"{sub}/{entry.name[:-5]}" if sub else entry.name[:-5]
                found[name] = Path(str(entry))
    return found


def _override(sc, path, seed, quick):
    if seed is None and not quick:
        return sc
    if sc.scenario.kind != "ch3":
        raise ScenarioError(f"{path}: --seed and --quick apply to learning (ch3) scenarios, not {sc.scenario.kind!r}")
    ex = sc.experiment
    update = {}
    if seed is not None:
        if seed < 0:
            raise ScenarioError(f"--seed must be >= 0, got {seed}")
        update["seed"] = int(seed)
    if quick:
        import inspect

        from arena.tasks import TASKS

        update["runs"] = min(ex.runs, 2)
        update["iterations"] = min(ex.iterations, 3)
        if "horizon" in inspect.signature(TASKS[ex.task].__init__).parameters:
            horizon = min(int(ex.task_options.get("horizon", TASKS[ex.task].horizon)), 2000)
            update["task_options"] = {**ex.task_options, "horizon": horizon}
    return sc.model_copy(update={"experiment": ex.model_copy(update=update)})


def resolve(name_or_path: str) -> Path:
    """A scenario file path from a bundled name or a path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise ScenarioError(f"{path}: no such file")
        return path
    table = bundled()
    for key in (name_or_path, f"thesis/{name_or_path}"):
        if key in table:
            return table[key]
    raise ScenarioError(f"{name_or_path}: neither a file nor a bundled scenario (bundled: {', '.join(sorted(table))})")


def run(
    name_or_path: str,
    out: str | Path | None = None,
    workers: int | None = None,
    progress=None,
    seed: int | None = None,
    quick: bool = False,
    executor: str = "local",
) -> dict:
    """Validate and run a scenario; returns its summary (also written to ``out``).

    ``seed`` replaces a learning scenario's ``experiment.seed``; ``quick`` shrinks it to
    a smoke run (at most 2 runs of 3 iterations, episodes of at most 2000 periods where
    the task takes a ``horizon``); ``executor`` is "local" (processes on this machine) or
    "ray" (the optional extra)."""
    path = resolve(name_or_path)
    sc = _override(load_scenario(path), path, seed, quick)
    if executor not in ("local", "ray"):
        raise ScenarioError(f"--executor must be local or ray, got {executor!r}")
    out = Path(out) if out is not None else Path("results") / sc.scenario.name
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.json").write_text(
        json.dumps(sc.model_dump(mode="json"), indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    kind = sc.scenario.kind
    if kind == "ch2":
        from scenarios import ch2

        return ch2.run(sc, out, workers, progress)
    if kind == "ch3":
        from scenarios import ch3

        return ch3.run(sc, out, workers, progress, executor)
    if kind == "weights":
        from scenarios import weights

        return weights.run(sc, out)
    if kind == "population":
        from scenarios import population

        return population.run(sc, out, progress)
    raise ScenarioError(f"{path}: scenario.kind: no runner for {kind!r}")  # pragma: no cover - schema guards
