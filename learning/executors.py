"""Executors: where the episodes of a batch (or independent runs) are evaluated.

* :class:`InProcess` -- in this process, one call;
* :class:`ProcessPool` -- a local process pool (the default for scenario runs); its
  workers die with their parent (Linux), and a worker that dies anyway raises
  :class:`WorkerDied` naming the signal and the lost items' task, size and seeds;
* :class:`RayExecutor` -- Ray (``pip install phonebots[ray]``), for more machines.

``executor.map(fn, items)`` applies a picklable top-level function to each item and
returns the results in order. :func:`evaluate_batch` splits a batch of episodes into
contiguous chunks, one per worker, and each episode carries its own random generator,
so every executor returns bit-identical returns for the same seed.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

__all__ = ["InProcess", "ProcessPool", "RayExecutor", "WorkerDied", "make_executor", "evaluate_batch", "pool_options"]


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


def die_with_parent(parent: int) -> None:
    """Pool worker initializer: on Linux, ask the kernel to kill this process when its
    parent dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``), so that a killed run leaves no
    orphans; elsewhere nothing."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            return
        if os.getppid() != parent:  # the parent died before the request took effect
            os._exit(1)


def pool_options() -> dict:
    """Keyword arguments for a ``ProcessPoolExecutor`` whose workers die with this
    process: on Linux the ``fork`` start method (a worker's parent is then this process,
    not a fork server, as Python 3.14's default would make it) and :func:`die_with_parent`."""
    if not sys.platform.startswith("linux"):
        return {}
    return {"mp_context": multiprocessing.get_context("fork"), "initializer": die_with_parent,
            "initargs": (os.getpid(),)}  # fmt: skip


def describe_item(item) -> str:
    """A work item ``(problem, thetas, rngs)`` as words: the problem's name, the number
    of episodes and the seed sequences of their generators (entropy, spawn key)."""
    problem, thetas, rngs = item
    name = getattr(problem, "name", type(problem).__name__)
    seeds = []
    for g in list(rngs)[:3]:
        ss = getattr(g.bit_generator, "seed_seq", None)
        seeds.append(f"entropy {ss.entropy}, spawn key {ss.spawn_key}" if ss is not None else "unknown seed")
    more = f" and {len(rngs) - 3} more" if len(rngs) > 3 else ""
    return f"task {name!r}, {len(thetas)} episodes, generators [{'; '.join(seeds)}{more}]"


class WorkerDied(RuntimeError):
    """A pool worker died (a signal, or an exit) while evaluating a work item."""


class ProcessPool(InProcess):
    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._pool = ProcessPoolExecutor(max_workers=self.workers, **pool_options())
        self._workers: dict = {}

    def map(self, fn, items):
        futures = [self._pool.submit(fn, *item) for item in items]
        # the workers, kept here: a broken pool forgets its processes before we can ask them
        self._workers.update(getattr(self._pool, "_processes", None) or {})
        try:
            return [f.result() for f in futures]
        except BrokenProcessPool:
            raise WorkerDied(self._death_report(futures, items)) from None

    def _death_report(self, futures, items) -> str:
        for proc in self._workers.values():
            proc.join(timeout=2.0)  # a dead worker's exit code is known once it is reaped
        codes = sorted({p.exitcode for p in self._workers.values() if p.exitcode})
        how = ", ".join(
            f"signal {-c} ({signal.Signals(-c).name})" if c < 0 and -c in signal.valid_signals() else f"exit status {c}"
            for c in codes
        ) or "an unknown cause"
        lost = [describe_item(item) for f, item in zip(futures, items) if f.exception() is not None]
        return (
            f"a worker process died ({how}) while evaluating: {' | '.join(lost)}. "
            "A learning run can be continued from its last completed iteration with --resume."
        )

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
