"""The episodic-problem interface every task shares: policy parameter vectors in, episode
returns out, all episodes of a batch stepped as arrays.

* ``evaluate(thetas, rng, n_starts=1) -> returns`` (shape ``(N,)``): every row of
  ``thetas`` is run from ``n_starts`` start conditions and its returns averaged
  (multi-start evaluation, §3.4.4). Randomness: ``rng`` spawns one child generator per
  episode, and an episode draws its start and its whole noise sequence from its own
  child, so results do not depend on how a batch is split across workers
  (``episodes(thetas, rngs)`` is what an executor runs on a chunk).
* ``initial_mean``, ``initial_sigma``: the thesis's initialization for EM methods;
  ``initial_low``, ``initial_high``: the box a per-run uniform initialization draws
  from (a point for the tasks the thesis starts at 0).
* ``success(theta) -> bool``: the task's success criterion for one parameter vector;
* ``quick_horizon``: a smoke run's longest episode (steps), within which success is possible.

The chapter-3 benchmarks (:mod:`arena.classic`) and the layer-learning tasks in the
arena (:mod:`arena.layer_tasks`) implement it; ``arena.TASKS`` names them all.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Task"]


class Task:
    """Base class: subclasses define ``dim``, ``initial_mean``, ``initial_sigma``, ``run``."""

    name = "task"
    dt_s = 0.02
    #: the longest episode of a smoke run (``phonebots run --quick``), in steps: short, and
    #: long enough that the success criterion can be met
    quick_horizon = 2000
    horizon = 1000

    def evaluate(self, thetas, rng: np.random.Generator, n_starts: int = 1) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        if thetas.shape[1] != self.dim:
            raise ValueError(f"{self.name}: thetas must have {self.dim} columns, got {thetas.shape}")
        if int(n_starts) != n_starts or n_starts < 1:
            raise ValueError(f"n_starts must be a positive integer, got {n_starts!r}")
        rep = np.repeat(thetas, n_starts, axis=0)
        returns = self.episodes(rep, rng.spawn(len(rep)))
        return returns.reshape(len(thetas), n_starts).mean(axis=1)

    def episodes(self, thetas, rngs: list[np.random.Generator]) -> np.ndarray:
        """Returns of one episode per row of ``thetas``, each with its own generator."""
        return self.run(np.asarray(thetas, dtype=float), rngs)["returns"]

    def run(self, thetas: np.ndarray, rngs) -> dict:
        raise NotImplementedError

    def successes(self, thetas) -> np.ndarray:
        """The success criterion for each row (deterministic: fixed seeds)."""
        raise NotImplementedError

    def success(self, theta) -> bool:
        return bool(self.successes(np.atleast_2d(theta))[0])
