"""Find, validate and run scenarios; one results folder per run.

Every run writes into ``out``: ``scenario.json`` (the resolved, validated scenario with
all defaults filled in), the kind's records and figures (for ``ch2``: ``sweep.csv``,
``summary.json``, PNGs) -- see :mod:`scenarios.ch2`.

A run cannot be mistaken for another:

* the outputs are written to a sibling folder ``.NAME.partial`` and renamed to ``out``
  only when everything is written, so ``out`` is either a complete run or absent;
* ``summary.json`` carries ``"complete": true`` and ``"versions"`` (phonebots, Python
  and the libraries that compute: numpy, scipy, casadi, pymunk, OpenCV, pydantic);
* a non-empty ``out`` named by the caller (``--out``) is refused unless ``force``
  (``--force``) is given; the default folder ``results/NAME`` is the scenario's own and
  a new run replaces it (only once the new run is complete);
* a scenario's default folder is ``results/NAME`` and NAME is a plain folder name
  (the schema refuses ``../x`` and absolute paths); ``--out`` names any folder;
* pool workers die with their parent (:mod:`learning.executors`).

Where the work runs (``executor``): ``"local"``, this machine (a process pool of
``workers``, or this process for one); ``"ray"``, Ray tasks, on the cluster at
``address`` (``"auto"``: the one ``ray start`` began on this machine) or on a Ray
instance of its own here. Learning runs and sweeps split their batches over the
cluster's CPUs (or ``workers`` parts); a population runs as one task. The workers
compute with this process's ``PHONEBOTS_BACKEND`` choice (:mod:`agents.backend`), and the
outputs are byte-identical to a local run's (``docs/scale.md``).

A learning (``ch3``) run keeps a checkpoint in its partial folder after every
iteration (:func:`learning.runs.independent_runs`), a sweep (``ch2``) after every chunk
of trials (:func:`scenarios.ch2.execute`), a population after every simulated minute
(:mod:`scenarios.population`), a stack (:mod:`scenarios.stack`) its finished stages and
the running stage's checkpoint; ``resume`` (``--resume``) continues a killed
run from it, and its outputs are byte-identical to an uninterrupted run's.

Resource bounds: ``workers`` at most :data:`MAX_WORKERS` (4 per core, at most 256);
the schema bounds the rest (:mod:`scenarios.schema`).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
from importlib import metadata
from pathlib import Path

from learning.executors import INSTALL_RAY, make_executor
from scenarios.errors import ScenarioError
from scenarios.schema import bundled, load_scenario

__all__ = ["DEFAULT_SCENARIO", "MAX_WORKERS", "resolve", "run", "partial_folder", "versions"]

#: What ``phonebots run`` runs without a scenario argument.
DEFAULT_SCENARIO = "forage_demo"

#: the most worker processes a run may ask for
MAX_WORKERS = min(256, 4 * (os.cpu_count() or 1))

_VERSIONED = ("phonebots", "numpy", "scipy", "casadi", "pymunk", "opencv-python-headless", "pydantic")


def versions() -> dict[str, str]:
    """The versions that computed a run (recorded in its summary)."""
    found = {"python": platform.python_version()}
    for dist in _VERSIONED:
        try:
            found[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            found[dist] = "not installed"
    return found


def partial_folder(out: Path) -> Path:
    """Where a run into ``out`` writes until it is complete."""
    return out.parent / f".{out.name}.partial"


def _override(sc, path, seed, quick):
    if seed is None and not quick:
        return sc
    if sc.scenario.kind == "stack":
        return _override_stages(sc, path, seed, quick)
    if sc.scenario.kind != "ch3":
        raise ScenarioError(f"{path}: --seed and --quick apply to learning (ch3, stack) scenarios, not {sc.scenario.kind!r}")
    ex = sc.experiment
    update = {}
    if seed is not None:
        if seed < 0:
            raise ScenarioError(f"--seed must be >= 0, got {seed}")
        update["seed"] = int(seed)
    if quick:
        import inspect

        from arena import TASKS

        update["runs"] = min(ex.runs, 2)
        update["iterations"] = min(ex.iterations, 3)
        if "horizon" in inspect.signature(TASKS[ex.task].__init__).parameters:
            horizon = min(int(ex.task_options.get("horizon", TASKS[ex.task].horizon)), TASKS[ex.task].quick_horizon)
            update["task_options"] = {**ex.task_options, "horizon": horizon}
    return sc.model_copy(update={"experiment": ex.model_copy(update=update)})


def _override_stages(sc, path, seed, quick):
    """A stack scenario with every stage's ``--seed`` and ``--quick`` settings (those of
    its ch3 scenario), written into the stages' tables."""
    from scenarios.schema import StackScenario

    data = sc.model_dump(mode="json")
    for table, stage in zip(data["stage"], sc.stages):
        ex = _override(stage, path, seed, quick).experiment
        table.update(runs=ex.runs, iterations=ex.iterations, seed=ex.seed)
        if "horizon" in ex.task_options:
            table["horizon"] = ex.task_options["horizon"]
    return StackScenario.model_validate(data, context={"folder": sc.folder})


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
    force: bool = False,
    resume: bool = False,
    address: str | None = None,
) -> dict:
    """Validate and run a scenario; returns its summary (also written to ``out``).

    ``seed`` replaces a learning scenario's ``experiment.seed`` (a stack's: every
    stage's); ``quick`` shrinks it (every stage of a stack) to a smoke run (at most 2
    runs of 3 iterations, episodes of at most the task's ``quick_horizon`` periods where
    the task takes a ``horizon``); ``executor`` is "local" (processes on this machine) or
    "ray" (the optional extra; ``address`` names its cluster). ``force`` replaces a
    non-empty ``out``; ``resume`` continues a killed run into the same ``out`` (see the
    module docstring)."""
    path = resolve(name_or_path)
    sc = _override(load_scenario(path), path, seed, quick)
    if executor not in ("local", "ray"):
        raise ScenarioError(f"--executor must be local or ray, got {executor!r}")
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ScenarioError(f"--executor ray needs Ray, which is not installed: {INSTALL_RAY}") from None
    elif address is not None:
        raise ScenarioError("--address names a Ray cluster: it needs --executor ray")
    named = out is not None
    out = Path(out) if named else Path("results") / sc.scenario.name
    _check_out(out)
    if workers is None and executor == "local":
        workers = os.cpu_count() or 1
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS):
        raise ScenarioError(f"--workers must be an integer in [1, {MAX_WORKERS}] (4 per core), got {workers!r}")
    resolved = json.dumps(sc.model_dump(mode="json"), indent=2, ensure_ascii=False) + "\n"
    partial = partial_folder(out)
    kind = sc.scenario.kind
    if resume:
        if kind not in ("ch2", "ch3", "population", "stack"):
            raise ScenarioError(f"--resume continues learning, sweep, population and stack runs, not {kind!r} scenarios")
        if not (partial / "scenario.json").is_file():
            raise ScenarioError(f"--resume: {partial} holds no interrupted run to continue")
        if (partial / "scenario.json").read_text(encoding="utf-8") != resolved:
            raise ScenarioError(f"--resume: the run in {partial} is of another scenario or seed; run it again without --resume")
    else:
        if named and out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
            raise ScenarioError(f"{out}: not empty; pass --force to replace it, or --out another folder")
        if partial.exists():
            shutil.rmtree(partial)
        partial.mkdir(parents=True)
        (partial / "scenario.json").write_text(resolved, encoding="utf-8")
    if kind == "ch2":
        from scenarios import ch2

        with _executor(executor, workers, address) as ex:
            summary = ch2.run(sc, partial, ex, progress)
    elif kind == "ch3":
        from scenarios import ch3

        with _executor(executor, workers, address) as ex:
            summary = ch3.run(sc, partial, ex, progress)
    elif kind == "weights":
        from scenarios import weights

        summary = weights.run(sc, partial)
    elif kind == "population":
        from scenarios import population

        if executor == "ray":
            with _executor(executor, workers, address) as ex:
                summary = population.run_on(ex, sc, partial, progress)
        else:
            summary = population.run(sc, partial, progress)
    elif kind == "stack":
        from scenarios import stack

        with _executor(executor, workers, address) as ex:
            summary = stack.run(sc, partial, ex, progress)
    else:  # pragma: no cover - the schema guards
        raise ScenarioError(f"{path}: scenario.kind: no runner for {kind!r}")
    summary = {**summary, "complete": True, "versions": versions()}
    (partial / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    # the earlier results are set aside, not deleted, until the new ones are in place
    old = out.parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        os.replace(out, old)
    os.replace(partial, out)
    if old.exists():
        shutil.rmtree(old) if old.is_dir() else old.unlink()
    return summary


def workers_backend() -> str:
    """The ``PHONEBOTS_BACKEND`` Ray's workers get, so that they compute as this process
    does: this process's choice, where it is ``auto`` the one it comes to here --
    ``compiled`` when every kernel library loads here (a worker without them then fails
    loudly instead of computing other numbers), ``numpy`` when none does."""
    from agents import _compiled, backend
    from agents.kernels.compiler import KERNEL_FOLDERS

    choice = backend.requested()
    if choice != "auto":
        return choice
    root = Path(_compiled.__file__).resolve().parent.parent
    loaded = [
        not isinstance(_compiled._load(src.parent, src.stem), Exception)
        for folder in KERNEL_FOLDERS
        for src in sorted((root / folder).glob("*.c"))
    ]
    return "compiled" if all(loaded) else "numpy" if not any(loaded) else "auto"


def _executor(executor: str, workers: int | None, address: str | None):
    """The run's executor: a process pool of ``workers`` (this process for one), or Ray
    tasks that compute with this process's backend (:func:`workers_backend`)."""
    if executor == "ray":
        try:
            return make_executor("ray", workers, address=address, env={"PHONEBOTS_BACKEND": workers_backend()})
        except ConnectionError as exc:
            where = f"--address {address}: no Ray cluster there" if address else "--executor ray: Ray did not start"
            raise ScenarioError(f"{where} ({str(exc).splitlines()[0]})") from None
    return make_executor("process", workers)


def _check_out(out: Path) -> None:
    """A results folder the run may replace: not a symbolic link, and not this folder
    or one above it (replacing it would delete where the run stands)."""
    if out.is_symlink():
        raise ScenarioError(f"{out}: is a symbolic link; give the folder it points to as --out")
    here, target = Path.cwd().resolve(), out.resolve()
    if target == here or target in here.parents or target.parent == target:
        raise ScenarioError(f"{out}: is the current folder or one above it; give a folder of its own as --out")
