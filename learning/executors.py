"""Executors: where the episodes of a batch (or independent runs) are evaluated.

* :class:`InProcess` -- in this process, one call;
* :class:`ProcessPool` -- a local process pool (the default for scenario runs);
* :class:`RayExecutor` -- Ray (``pip install phonebots[ray]``), for more machines.

``executor.map(fn, items)`` applies a picklable top-level function to each item and
returns the results in order. :func:`evaluate_batch` splits a batch of episodes into
contiguous chunks, one per worker, and each episode carries its own random generator,
so every executor returns bit-identical returns for the same seed.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

__all__ = ["InProcess", "ProcessPool", "RayExecutor", "make_executor", "evaluate_batch"]


class InProcess:
    workers = 1

    def map(self, fn, items):
        return [fn(*item) for item in items]

    def close(self) -> None:
        return None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ProcessPool(InProcess):
    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._pool = ProcessPoolExecutor(max_workers=self.workers)

    def map(self, fn, items):
        futures = [self._pool.submit(fn, *item) for item in items]
        return [f.result() for f in futures]

    def close(self) -> None:
        self._pool.shutdown()


class RayExecutor(InProcess):
    def __init__(self, workers: int | None = None, **init_kwargs) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError("RayExecutor needs Ray: pip install 'phonebots[ray]'") from None
        self._ray = ray
        if not ray.is_initialized():
            ray.init(num_cpus=workers, include_dashboard=False, **init_kwargs)
        self.workers = workers or int(ray.available_resources().get("CPU", 1))

    def map(self, fn, items):
        remote = self._ray.remote(fn)
        return self._ray.get([remote.remote(*item) for item in items])


def make_executor(name: str = "process", workers: int | None = None):
    if name == "inprocess":
        return InProcess()
    if name == "process":
        return ProcessPool(workers) if (workers or os.cpu_count() or 1) > 1 else InProcess()
    if name == "ray":
        return RayExecutor(workers)
    raise ValueError(f"unknown executor {name!r} (allowed: inprocess, process, ray)")


def _episodes(problem, thetas, rngs):
    return problem.episodes(thetas, rngs)


def evaluate_batch(executor, problem, thetas: np.ndarray, rngs: list) -> np.ndarray:
    """Returns of one episode per row, split over the executor's workers.

    ``problem`` is any picklable object with ``episodes(thetas, rngs) -> returns`` that
    draws each episode's randomness from its own generator in ``rngs``.
    """
    fn = _episodes
    n = len(thetas)
    parts = max(1, min(executor.workers, n))
    bounds = np.linspace(0, n, parts + 1).astype(int)
    items = [(problem, thetas[a:b], rngs[a:b]) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    return np.concatenate(executor.map(fn, items))
