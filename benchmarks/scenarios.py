"""Wall time of a thesis-length forage learning run: EPHE-AB-mean, 10 updates of 20
episodes of 12 000 periods (200 episodes, 2.4 M robot-steps; the real robot took 200
minutes), on 2 worker processes, with analytic vision and with rendered cameras.
Target (analytic): <= 120 s.

Run: ``python benchmarks/scenarios.py`` (``--vision analytic camera``, ``--workers``,
``--updates`` to shorten: the time is then also scaled to 10 updates and printed).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

from arena.layer_tasks import Forage  # noqa: E402
from learning import EPHE  # noqa: E402
from learning.executors import evaluate_batch, make_executor  # noqa: E402


class _Forage(Forage):
    def __init__(self, vision: str) -> None:
        super().__init__()
        self.vision = vision


def forage_run(vision: str, workers: int, updates: int) -> tuple[float, float]:
    """(seconds, best mean return) of one learning run of ``updates`` updates."""
    task = _Forage(vision)
    es = EPHE(task.initial_mean, task.initial_sigma, weighting="ab-mean", popsize=20, seed=0)
    t0 = time.perf_counter()
    best = -np.inf
    with make_executor("process" if workers > 1 else "inprocess", workers) as ex:
        for _ in range(updates):
            thetas = es.ask()
            returns = evaluate_batch(ex, task, thetas, es.rng.spawn(len(thetas)))
            es.tell(thetas, returns)
            best = max(best, float(np.mean(returns)))
    return time.perf_counter() - t0, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vision", nargs="+", default=["analytic", "camera"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--updates", type=int, default=10)
    args = ap.parse_args()
    for vision in args.vision:
        seconds, best = forage_run(vision, args.workers, args.updates)
        full = seconds * 10 / args.updates
        target = f" (target <= 120 s: {full / 120:.2f} x the limit)" if vision == "analytic" else ""
        print(
            f"forage learning, {vision:8s}: {args.updates} updates x 20 episodes x 12000 periods in {seconds:.1f} s"
            f" on {args.workers} workers; 10 updates: {full:.1f} s{target}; best mean return {best:.0f}"
        )


if __name__ == "__main__":
    main()
