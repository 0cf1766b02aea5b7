"""Arena throughput, side by side in one process: agent-steps per second.

* ours: ``arena.parallel_env`` at 1, 10, 50 and 200 robots, ``vision="analytic"`` and
  ``vision="camera"`` (rendered 160 x 120 frames every 30 ms, read by OpenCV), random
  actions (motors and screens, drawn beforehand and cycled so that sampling is not
  timed), the floor grown with the population (1 robot per m^2, at least 3 x 3 m, one
  charger per 10 robots);
* peer: the ``mpe2`` package's ``simple_spread_v3`` parallel env at N = 10 (continuous
  actions), the same way.

Targets: >= 30 x MPE2's agent-steps/s at N = 10 with analytic vision, >= 5 x with
rendered cameras, and cost per agent-step growing <= 1.5 x from 10 to 200 robots. The
ratios to MPE2 are judged on paired windows (``--rounds``): MPE2 and our two modes
alternate in 1.5 s windows, each of ours divided by the mean of the MPE2 windows around
it, and the median is the verdict (this machine's speed drifts by up to 1.5 x within a
minute, which single windows minutes apart cannot separate from our own speed).

Run: ``python benchmarks/arena.py`` (``--seconds`` per measurement, ``--sizes``);
MPE2 comes with ``pip install -e '.[bench]'``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

import arena  # noqa: E402


#: at least this many env steps per measurement (50 camera frames at 30 ms): with fewer,
#: the few 8 ms QR decodes a run happens to meet decide the rate (200 robots with cameras
#: step about 14 times a second, so 3 s alone measured 1.26-1.97 x for the same code)
MIN_STEPS = 300


class _Runner:
    """An environment with its pool of random actions, stepped in measuring windows."""

    def __init__(self, env, make_actions) -> None:
        self.env = env
        env.reset(seed=0)
        self.pool = [make_actions(env, k) for k in range(50)]
        self.steps = 0

    def rate(self, seconds: float) -> float:
        """Agent-steps per second over a window of at least ``seconds`` and MIN_STEPS."""
        env, pool = self.env, self.pool
        steps = agent_steps = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds or steps < MIN_STEPS:
            if not env.agents:
                env.reset(seed=self.steps)
            acts = pool[self.steps % len(pool)]
            acts = {a: acts[a] for a in env.agents}
            env.step(acts)
            agent_steps += len(acts)
            steps += 1
            self.steps += 1
        return agent_steps / (time.perf_counter() - t0)


def our_runner(n: int, vision: str) -> _Runner:
    side = max(3.0, math.sqrt(n))
    env = arena.parallel_env(
        n_robots=n, n_chargers=max(1, n // 10), vision=vision, size_m=(side, side), max_cycles=10**9
    )
    rng = np.random.default_rng(0)

    def make(env, k):
        return {
            a: {"motors": rng.uniform(-1000, 1000, 2).astype(np.float32), "screen": int(rng.integers(4))}
            for a in env.possible_agents
        }

    return _Runner(env, make)


def mpe2_runner(n: int) -> _Runner:
    try:
        from mpe2 import simple_spread_v3
    except ImportError as exc:  # a missing peer is a failure, never a skipped line
        raise SystemExit(f"benchmarks/arena.py: the peer mpe2.simple_spread_v3 is missing ({exc}); "
                         "pip install -e '.[bench]' (mpe2==1.1.1)") from None
    env = simple_spread_v3.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    return _Runner(env, lambda env, k: {a: env.action_space(a).sample() for a in env.possible_agents})


def ours(n: int, vision: str, seconds: float) -> float:
    return our_runner(n, vision).rate(seconds)


def mpe2_spread(n: int, seconds: float) -> float:
    return mpe2_runner(n).rate(seconds)


def paired(rounds: int, seconds: float) -> dict[str, list[float]]:
    """Ratios to MPE2 at N = 10, measured in alternating windows: MPE2, analytic, MPE2,
    cameras, MPE2, ... Each of our windows is divided by the mean of the MPE2 windows
    just before and after it, so a drift of the machine's speed over the run cancels."""
    peer = mpe2_runner(10)
    mine = {v: our_runner(10, v) for v in ("analytic", "camera")}
    out: dict[str, list[float]] = {v: [] for v in mine}
    before = peer.rate(seconds)
    for _ in range(rounds):
        for vision, runner in mine.items():
            rate = runner.rate(seconds)
            after = peer.rate(seconds)
            out[vision].append(rate / ((before + after) / 2))
            before = after
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 50, 200])
    ap.add_argument("--rounds", type=int, default=5, help="paired windows against MPE2 at N = 10 (0: none)")
    ap.add_argument("--pair-seconds", type=float, default=1.5)
    args = ap.parse_args()
    # the peer is measured before, between and after our runs, and our N = 10 rates are
    # compared with the mean: a shared machine's speed drifts over a minute's run
    peers = [mpe2_spread(10, args.seconds)]
    print(f"MPE2 simple_spread N=10: {peers[0]:,.0f} agent-steps/s")
    results = {}
    for vision in ("analytic", "camera"):
        for n in args.sizes:
            rate = ours(n, vision, args.seconds)
            results[(vision, n)] = rate
            print(f"phonebots {vision:8s} N={n:4d}: {rate:,.0f} agent-steps/s ({1e6 / rate:.1f} us per agent-step)")
        if 10 in args.sizes and 200 in args.sizes:
            growth = results[(vision, 10)] / results[(vision, 200)]
            print(f"  {vision}: cost per agent-step at 200 robots / at 10 robots = {growth:.2f} (target <= 1.5)")
        peers.append(mpe2_spread(10, args.seconds))
        print(f"MPE2 simple_spread N=10: {peers[-1]:,.0f} agent-steps/s")
    if ("analytic", 10) in results:
        peer = sum(peers) / len(peers)
        print(
            f"one window each (MPE2 mean {peer:,.0f}, range {min(peers):,.0f}-{max(peers):,.0f}): "
            f"analytic {results[('analytic', 10)] / peer:.1f} x, camera {results[('camera', 10)] / peer:.1f} x"
        )
    if args.rounds:
        ratios = paired(args.rounds, args.pair_seconds)
        for vision, target in (("analytic", 30), ("camera", 5)):
            r = sorted(ratios[vision])
            print(
                f"target {vision} >= {target} x MPE2 at N = 10, {len(r)} paired windows: median {statistics.median(r):.1f} x "
                f"(range {r[0]:.1f}-{r[-1]:.1f}: " + ", ".join(f"{v:.1f}" for v in ratios[vision]) + ")"
            )


if __name__ == "__main__":
    main()
