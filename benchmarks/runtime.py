"""Per-tick cost of the pure-Python phone runtime (:mod:`hw.runtime`) on this machine,
and the timing of the real-time HIL loop.

1. The full four-layer stack balance + approach + forage + mate (sender), fed
   observations recorded from an arena episode (:func:`arena.scenario.run_stack`); the
   time of ``Runtime.step`` with its safety checks. Target: <= 200 us per tick (a slow
   phone then keeps most of its 5 ms).
2. ``hw.hil.run_hil_realtime``: the phone loop at 200 Hz on the wall clock against the
   simulated IOIO board over loopback TCP (board and watchdog in their own threads):
   tick lateness and period percentiles, reported.

Run: ``python benchmarks/runtime.py`` (``--ticks``, ``--hil-seconds``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

from arena.sensors.observer import Observer  # noqa: E402
from arena.scenario import FROZEN_BALANCE, HAND_GENES, run_stack  # noqa: E402
from arena.world import ArenaConfig, World  # noqa: E402
from behaviours.bundle import bundle_dict, stack_from_bundle  # noqa: E402
from hw.hil import run_hil_realtime  # noqa: E402
from hw.runtime import Runtime  # noqa: E402

GENES = list(HAND_GENES)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--hil-seconds", type=float, default=20.0)
    args = ap.parse_args()
    bundle = bundle_dict(
        [
            ("balance", list(FROZEN_BALANCE), {}),
            ("approach", GENES, {"colour": "blue"}),
            ("forage", GENES, {}),
            ("mate", GENES, {}),
        ]
    )
    w = World(ArenaConfig(n_robots=1, n_chargers=1, start="lying", battery_level=0.2), np.random.default_rng(0))
    obs = Observer(w, vision="analytic", read_qr=False)
    stack = stack_from_bundle(bundle)
    stack.reset(1)
    recorded = []
    run_stack(w, obs, stack, 2000, on_step=lambda t, o, cmd, died: recorded.append([float(v) for v in o[0]]))
    rt = Runtime(bundle)
    t0 = time.perf_counter()
    for k in range(args.ticks):
        now = k * 0.005
        rt.step(recorded[k % len(recorded)], now, now)
    per_tick = (time.perf_counter() - t0) / args.ticks
    pct = rt.jitter_percentiles()
    print(
        f"pure-Python runtime, 4 layers: {per_tick * 1e6:.1f} us per tick "
        f"(target <= 200 us, {per_tick / 200e-6:.2f} x the limit)"
    )
    print("tick time percentiles (us): " + ", ".join(f"{k} {v * 1e6:.1f}" for k, v in pct.items()))
    out = run_hil_realtime(bundle_dict([("balance", list(FROZEN_BALANCE), {})]), seconds=args.hil_seconds)
    fmt = lambda d: ", ".join(f"{k} {v:.3f}" for k, v in d.items())  # noqa: E731
    print(f"real-time HIL, {out['ticks']} ticks in {out['seconds']:.1f} s, max tilt {out['max_tilt_deg']:.2f} deg")
    print(f"  tick lateness (ms): {fmt(out['lateness_ms'])}")
    print(f"  tick period (ms, nominal 5): {fmt(out['period_ms'])}")
    print(f"  tick compute (us): {fmt(out['tick_compute_us'])}; watchdog stops {out['watchdog_stops']}")


if __name__ == "__main__":
    main()
