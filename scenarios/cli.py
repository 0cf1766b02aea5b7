"""The ``phonebots`` command line.

::

    phonebots list                         # bundled scenarios with their descriptions
    phonebots run [NAME|FILE] [--out DIR] [--seed N] [--workers N] [--executor local|ray] [--address ADDRESS|auto]
                  [--quick] [--quiet] [--force] [--resume]
    phonebots hil BUNDLE | identify LOG --bundle B | deploy BUNDLE --to HOST | phone --hil   (hw.cli)

``run`` without a scenario runs the default (:data:`scenarios.runner.DEFAULT_SCENARIO`).
Errors in scenario files or parameters print one message (file, key, allowed values)
and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from hw import cli as hw_cli
from scenarios.runner import DEFAULT_SCENARIO, _override, resolve, run
from scenarios.errors import ScenarioError
from scenarios.schema import bundled, load_scenario


def _list() -> int:
    for name, path in bundled().items():
        try:
            sc = load_scenario(path)
            desc = sc.scenario.description.strip().splitlines()[0] if sc.scenario.description.strip() else ""
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        print(f"{name:32s} {desc}")
    return 0


def _run(args) -> int:
    from tqdm import tqdm

    path = resolve(args.scenario)
    sc = _override(load_scenario(path), path, args.seed, args.quick)
    if sc.scenario.kind == "ch2":
        total, unit = sc.sweep.n_trials, "trial"
    elif sc.scenario.kind == "ch3":
        total, unit = sc.experiment.iterations * len(sc.method), "iteration"
    elif sc.scenario.kind == "stack":
        total, unit = sum(st.experiment.iterations * len(st.method) for st in sc.stages), "iteration"
    elif sc.scenario.kind == "population":
        total, unit = int(round(sc.world.minutes * 60)), "sim-s"
    else:
        total, unit = None, "step"
    bar = tqdm(total=total, unit=unit, desc=sc.scenario.name, disable=args.quiet, file=sys.stderr)

    def progress(n=1, info=None):
        bar.update(n)
        if info:
            bar.set_postfix({k: (f"{v:.1f}" if isinstance(v, float) else v) for k, v in info.items()}, refresh=False)

    try:
        summary = run(
            str(path),
            args.out,
            args.workers,
            progress=progress,
            seed=args.seed,
            quick=args.quick,
            executor=args.executor,
            force=args.force,
            resume=args.resume,
            address=args.address,
        )
    finally:
        bar.close()
    out = args.out or f"results/{sc.scenario.name}"
    if not args.quiet:
        print(json.dumps(summary, indent=2, ensure_ascii=False))
        for line in verdict(summary, out):
            print(line, file=sys.stderr)
        print(f"outputs in {out}", file=sys.stderr)
    return 0


def verdict(summary: dict, out: str) -> list[str]:
    """A learning run's result in words (README: "Reading a run"): per method, the runs
    whose final policy meets the task's success criterion, and where the best policy is."""
    lines = []
    for label, m in summary.get("methods", {}).items():
        runs = summary.get("runs", 0)
        done = round(m["success_rate"] * runs)
        first = m.get("first_iteration_90pct")
        when = f", 90 % of runs by update {first}" if first is not None else ""
        lines.append(f"{label}: {done} of {runs} runs learned the {summary.get('task', '')} task (success_rate {m['success_rate']:g}{when})")
    if "bundle" in summary:
        b = summary["bundle"]
        ok = "meets" if b["success"] else "does not meet"
        lines.append(f"best policy: {out}/bundle.json ({b['method']}, run {b['run']}; it {ok} the success criterion); try it: phonebots hil {out}/bundle.json")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="phonebots", description="Smartphone balancer robots: run scenarios, check and deploy bundles."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="name the bundled scenarios")
    p_run = sub.add_parser("run", help="run a scenario file or a bundled scenario")
    p_run.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"NAME or FILE (default {DEFAULT_SCENARIO})"
    )
    p_run.add_argument("--out", default=None, help="results folder (default results/NAME)")
    p_run.add_argument(
        "--workers", type=int, default=None, help="processes (default: all cores; with ray: the cluster's CPUs)"
    )
    p_run.add_argument("--seed", type=int, default=None, help="replace the learning scenario's seed")
    p_run.add_argument(
        "--executor", default="local", choices=("local", "ray"), help="where episodes run (ray: the optional extra)"
    )
    p_run.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the cluster's address (HOST:PORT, ray://HOST:10001, or auto: the one started "
        "here with 'ray start'); default: a Ray instance of this machine's own",
    )
    p_run.add_argument(
        "--quick", action="store_true", help="a smoke run: at most 2 runs of 3 iterations, episodes of at most the task's quick_horizon"
    )
    p_run.add_argument("--quiet", action="store_true", help="no progress bar, no summary on stdout")
    p_run.add_argument("--force", action="store_true", help="replace a non-empty results folder")
    p_run.add_argument(
        "--resume", action="store_true", help="continue a killed learning run into the same results folder"
    )
    hw_cli.add_parsers(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            return _list()
        if args.command in hw_cli.COMMANDS:
            return hw_cli.run(args)
        return _run(args)
    except ScenarioError as exc:
        print(f"phonebots: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # bad parameters from validated objects, e.g. BalancerParams
        print(f"phonebots: error: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as exc:  # a refused push, a lost link, an unreadable file
        print(f"phonebots: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
