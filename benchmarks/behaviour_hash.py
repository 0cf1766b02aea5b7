"""The behaviour fingerprint: one SHA-256 over what the simulator computes, to show that a
refactoring changed no number.

It hashes, as raw float64 bytes:

1. 600 steps of ``arena.parallel_env(n_robots=10)`` with seeded random actions: every
   observation, reward, termination and truncation;
2. 400 control periods of each arena layer-learning task (standup, forage, approach,
   mate) at its initial mean plus seeded noise, 3 episodes each: returns, tilt traces,
   done flags and final fractions;
3. the canonical JSON of a bundle made of every layer at its initial mean.

Run it on both backends and compare with the values written in docs/architecture.md::

    python benchmarks/behaviour_hash.py
    PHONEBOTS_BACKEND=numpy python benchmarks/behaviour_hash.py

The compiled and numpy hashes differ from each other (the model kernel's arithmetic
order differs); each must stay the same across a change that means to keep behaviour.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np

import arena
from agents.command import MAX_COMMAND
from arena import TASKS
from behaviours.bundle import bundle_dict
from behaviours.layers import spec

LAYER_TASKS = ("standup", "forage", "approach", "mate")
#: the layers of part 3's bundle, in the order the fingerprint was first taken in (the
#: registry's order is by priority; a layer added to it does not change the fingerprint)
BUNDLE_LAYERS = ("balance", "approach", "forage", "mate")


def _feed(h, value) -> None:
    h.update(np.ascontiguousarray(np.asarray(value, dtype=float)).tobytes())


def env_part(h) -> None:
    env = arena.parallel_env(n_robots=10)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(7)
    for _ in range(600):
        actions = {a: {"motors": rng.uniform(-MAX_COMMAND, MAX_COMMAND, 2), "screen": int(rng.integers(4))}
                   for a in env.agents}
        obs, rew, term, trunc, _ = env.step(actions)
        for a in sorted(obs):
            _feed(h, obs[a])
            _feed(h, [rew[a], term[a], trunc[a]])
        if not env.agents:
            break
    env.close()


def task_part(h) -> None:
    for name in LAYER_TASKS:
        task = TASKS[name](horizon=400)
        rng = np.random.default_rng(11)
        thetas = task.initial_mean + rng.normal(size=(3, task.dim)) * task.initial_sigma
        out = task.run(thetas, [np.random.default_rng(s) for s in (1, 2, 3)])
        for key in sorted(out):
            _feed(h, out[key])


def bundle_part(h) -> None:
    layers = [(name, list(spec(name).eta0), {}) for name in BUNDLE_LAYERS]
    data = bundle_dict(layers, source={"scenario": "fingerprint"})
    h.update(json.dumps(data, sort_keys=True).encode())


def main() -> None:
    parts = {"env": env_part, "tasks": task_part, "bundle": bundle_part}
    total = hashlib.sha256()
    for name, fn in parts.items():
        h = hashlib.sha256()
        fn(h)
        total.update(h.digest())
        print(f"{name:7s} {h.hexdigest()}")
    print(f"all     {total.hexdigest()}")


if __name__ == "__main__":
    main()
