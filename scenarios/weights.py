"""Fig. 26 of the thesis: how each EPHE weighting weighs one sorted batch of returns.

Draws ``n`` returns from ``N(return_mean, return_std^2)`` (seeded), sorts them best
first, and applies each weighting of :mod:`learning.weightings` (``k`` for the elite
variants). Writes ``weights.csv`` (``rank, return`` and one column of normalized weights
``w / sum w`` per weighting), ``weights.png`` (grouped bars by rank) and ``summary.json``
(for each weighting: samples kept, and the largest weight's share).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from learning.weightings import weights as weigh


def run(sc, out: Path) -> dict:
    spec = sc.weights
    rng = np.random.default_rng(spec.seed)
    R = np.sort(rng.normal(spec.return_mean, spec.return_std, size=spec.n))[::-1]
    table = {}
    for name in spec.weightings:
        w = weigh(name, R, k=spec.k, baseline=float(np.median(R)), m=1.0)
        table[name] = w / w.sum() if w.sum() > 0 else w
    out.mkdir(parents=True, exist_ok=True)
    with (out / "weights.csv").open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["rank", "return", *spec.weightings])
        for i in range(spec.n):
            wr.writerow([i + 1, f"{R[i]:.10g}", *(f"{table[name][i]:.10g}" for name in spec.weightings)])
    summary = {
        "scenario": sc.scenario.name,
        "returns": R.tolist(),
        "weightings": {
            name: {"kept": int(np.sum(w > 0)), "top_share": float(w.max())} for name, w in table.items()
        },
    }
    if sc.thesis:
        summary["thesis"] = dict(sc.thesis)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    from scenarios import plots

    plots.weights_figure(out, R, table)
    return summary
