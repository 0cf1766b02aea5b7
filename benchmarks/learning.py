"""Learning-library performance, side by side in one process.

1. One EPHE iteration on the balancer task (N = 20, T = 1000): ask + 20 episodes + tell.
   Target: <= 20 ms.
2. ask + tell overhead of phonebots' EPHE against pycma's CMA-ES at d = 7 and d = 256
   (returns from a trivial function, so only the strategy's own cost is timed).
3. Episodes to success of EPHE-AB-mean against pycma CMA-ES at equal budgets (N = 20 per
   iteration, up to ``--budget-iterations``) on the three tasks, over ``--runs`` runs.
4. The whole Table-5 experiment (``ch3_balancer_ephe_pgpe_fd``: 3 methods x 20 runs)
   on 2 worker processes. Target: <= 60 s.

Run: ``python benchmarks/learning.py`` (``--skip-table5`` and ``--runs`` to shorten).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

# This file is named like the package it measures; run as a script, its own folder
# would shadow the package, so drop that folder from the import path.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

from arena import TASKS  # noqa: E402
from learning import CMAES, EPHE  # noqa: E402


def time_iteration(task, repeat: int = 10) -> tuple[float, float]:
    """(best, median) wall time of one ask + evaluate + tell over ``repeat`` iterations."""
    es = EPHE(task.initial_mean, task.initial_sigma, weighting="ab-mean", popsize=20, seed=0)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        thetas = es.ask()
        es.tell(thetas, task.evaluate(thetas, es.rng))
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times))


def ask_tell_overhead(d: int, iterations: int = 200) -> tuple[float, float]:
    f = lambda T: -np.sum(T * T, axis=1)  # noqa: E731
    out = []
    for make in (lambda: EPHE(np.ones(d), 1.0, popsize=20, seed=0), lambda: CMAES(np.ones(d), 1.0, popsize=20, seed=0)):
        es = make()
        t = time.perf_counter()
        for _ in range(iterations):
            T = es.ask()
            es.tell(T, f(T))
        out.append((time.perf_counter() - t) / iterations)
    return out[0], out[1]


def episodes_to_success(task, make, runs: int, max_iterations: int) -> list[float]:
    found = []
    for r in range(runs):
        es = make(task, r)
        episodes = 0
        hit = float("nan")
        for _ in range(max_iterations):
            T = es.ask()
            es.tell(T, task.evaluate(T, es.rng))
            episodes += len(T)
            if task.success(es.mean):
                hit = episodes
                break
        found.append(hit)
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--budget-iterations", type=int, default=30)
    ap.add_argument("--skip-table5", action="store_true")
    args = ap.parse_args()

    bal = TASKS["balancer"]()
    t_best, t_med = time_iteration(bal)
    print(
        f"1. one EPHE iteration, balancer N=20 T=1000, {bal.substeps} RK4 substeps: best {t_best * 1e3:.1f} ms, "
        f"median {t_med * 1e3:.1f} ms of 10 (target <= 20 ms; best/limit {t_best / 0.020:.2f}, median/limit {t_med / 0.020:.2f})"
    )

    for d in (7, 256):
        ours, cma = ask_tell_overhead(d)
        print(f"2. ask+tell overhead d={d:3d}: EPHE {ours * 1e6:8.1f} us, pycma {cma * 1e6:8.1f} us, ours/pycma = {ours / cma:.3f}")

    makers = {
        "EPHE-AB-mean": lambda task, r: EPHE(task.initial_mean, task.initial_sigma, weighting="ab-mean", popsize=20, seed=r),
        "CMA-ES (pycma)": lambda task, r: CMAES(task.initial_mean, task.initial_sigma, popsize=20, seed=r + 1),
    }
    for name in ("cartpole", "balancer", "pendulum"):
        task = TASKS[name]()
        for label, make in makers.items():
            hits = np.array(episodes_to_success(task, make, args.runs, args.budget_iterations))
            ok = np.isfinite(hits)
            med = f"{np.median(hits[ok]):.0f}" if ok.any() else "-"
            print(f"3. {name:9s} {label:15s} solved {ok.sum()}/{len(hits)} within {args.budget_iterations * 20} episodes; median episodes to success {med}")

    if not args.skip_table5:
        from scenarios import run

        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            run("ch3_balancer_ephe_pgpe_fd", out, workers=2)
            wall = time.perf_counter() - t
        print(f"4. Table-5 experiment (3 methods x 20 runs x 20 iterations) on 2 workers: {wall:.1f} s (target <= 60 s, ratio {wall / 60:.2f})")


if __name__ == "__main__":
    main()
