"""Per-tick cost of the pure-Python phone runtime (:mod:`hw.runtime`) on this machine.

The stack balance + approach + forage (the mate layer does not run on the phone yet),
fed observations recorded from an arena episode; the time of ``Runtime.step`` with its
safety checks. Target: <= 200 us per tick (a slow phone then keeps most of its 5 ms).

Run: ``python benchmarks/runtime.py`` (``--ticks``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

from arena.observer import Observer  # noqa: E402
from arena.tasks import FROZEN_BALANCE, HAND_GENES  # noqa: E402
from arena.world import ArenaConfig, World  # noqa: E402
from behaviours.bundle import bundle_dict, stack_from_bundle  # noqa: E402
from hw.runtime import Runtime  # noqa: E402

GENES = list(HAND_GENES)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    bundle = bundle_dict(
        [("balance", list(FROZEN_BALANCE), {}), ("approach", GENES, {"colour": "blue"}), ("forage", GENES, {})]
    )
    w = World(ArenaConfig(n_robots=1, n_chargers=1, start="lying", battery_level=0.2), np.random.default_rng(0))
    obs = Observer(w, vision="analytic", read_qr=False)
    stack = stack_from_bundle(bundle)
    stack.reset(1)
    recorded = []
    for _ in range(2000):
        o = obs.observe()
        recorded.append([float(v) for v in o[0]])
        w.step(stack.act(o).motors)
        obs.after_step()
    rt = Runtime(bundle)
    t0 = time.perf_counter()
    for k in range(args.ticks):
        now = k * 0.005
        rt.step(recorded[k % len(recorded)], now, now)
    per_tick = (time.perf_counter() - t0) / args.ticks
    pct = rt.jitter_percentiles()
    print(
        f"pure-Python runtime, 3 layers: {per_tick * 1e6:.1f} us per tick (target <= 200 us, {per_tick / 200e-6:.2f} x the limit)"
    )
    print("tick time percentiles (us): " + ", ".join(f"{k} {v * 1e6:.1f}" for k, v in pct.items()))


if __name__ == "__main__":
    main()
