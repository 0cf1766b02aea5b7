"""Executors: where the episodes of a batch (or independent runs) are evaluated.

* :class:`InProcess` -- in this process, one call;
* :class:`ProcessPool` -- a local process pool (the default for scenario runs); its
  workers die with their parent (Linux), and a worker that dies anyway raises
  :class:`WorkerDied` naming the signal and the lost items' task, size and seeds;
* :class:`RayExecutor` -- Ray tasks (``pip install 'phonebots[ray]'``), on a cluster of
  machines (``address``) or a Ray instance of its own on this one; a task whose worker
  or node dies is run again elsewhere (Ray's task retries, ``max_retries``).

``executor.map(fn, items)`` applies a picklable top-level function to each item and
returns the results in order; ``executor.imap(fn, items)`` yields them in order as they
come. :func:`evaluate_batch` splits a batch of episodes into contiguous chunks, one per
worker, and each episode carries its own random generator, so every executor returns
bit-identical returns for the same seed. What moves per task and what a cluster's
machines need: ``docs/scale.md``.
"""

from __future__ import annotations

import ctypes
import hashlib
import multiprocessing
import os
import pickle
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

__all__ = [
    "InProcess", "ProcessPool", "RayExecutor", "WorkerDied", "make_executor", "evaluate_batch", "pool_options",
    "INSTALL_RAY",
]  # fmt: skip

#: what to do when Ray is missing (one line)
INSTALL_RAY = "pip install 'phonebots[ray]'"


class InProcess:
    workers = 1

    def imap(self, fn, items):
        for item in items:
            yield fn(*item)

    def map(self, fn, items):
        return list(self.imap(fn, items))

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

    def imap(self, fn, items):
        items = list(items)
        futures = [self._pool.submit(fn, *item) for item in items]
        # the workers, kept here: a broken pool forgets its processes before we can ask them
        self._workers.update(getattr(self._pool, "_processes", None) or {})
        done = 0
        try:
            for f in futures:
                yield f.result()
                done += 1
        except BrokenProcessPool:
            raise WorkerDied(self._death_report(futures, items)) from None
        finally:
            for f in futures[done:]:  # a consumer that stops early (or an error) leaves nothing queued
                f.cancel()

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
    """Tasks on Ray: a cluster's at ``address`` (``"auto"``: the one started on this
    machine with ``ray start``; ``"ray://host:10001"``: Ray Client), else a Ray instance
    of its own on this machine with ``workers`` CPUs. Ray started here is shut down by
    :meth:`close`; a Ray the caller started is left running.

    ``workers`` (default: the cluster's CPUs) is how many parts :func:`evaluate_batch`
    makes of a batch. ``env`` are environment variables every task runs with (the
    runner passes ``PHONEBOTS_BACKEND``, so that the workers compute as this process
    does). A task whose worker process or node dies runs again, up to ``max_retries``
    times, on any node; since every item carries its own seeds, the results are the same.
    An argument shared by several items (the same object, e.g. the problem) is pickled
    once per :meth:`imap`, put into Ray's object store and fetched once per node; each
    worker process unpickles it once, and again only when its pickle changes
    (:func:`_call_shared`), so the tasks of one worker share one copy, as the items of
    :class:`InProcess` share the object. Unpickled for every task (Ray's way with an
    argument), the chapter-3 balancer task rebuilt its model's closed loop each time
    (``docs/scale.md``).
    """

    def __init__(
        self, workers: int | None = None, address: str | None = None, env: dict | None = None, max_retries: int = 3
    ) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(f"the Ray executor needs Ray, which is not installed: {INSTALL_RAY}") from None
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._ray = ray
        self._owner = not ray.is_initialized()
        self._options = {"max_retries": int(max_retries), "retry_exceptions": False}
        if self._owner:
            import logging

            kwargs = {"include_dashboard": False, "logging_level": logging.WARNING}
            if env:
                kwargs["runtime_env"] = {"env_vars": {str(k): str(v) for k, v in env.items()}}
            if address is None:  # "local": a new instance, whatever RAY_ADDRESS or a cluster started here say
                address, kwargs["num_cpus"] = "local", workers
            else:
                _answers(address)
            ray.init(address=address, **kwargs)
        elif env:  # a Ray the caller started: the variables go with each task
            self._options["runtime_env"] = {"env_vars": {str(k): str(v) for k, v in env.items()}}
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(_call_shared)

    def imap(self, fn, items):
        ray = self._ray
        items = [tuple(item) for item in items]
        shared, refs = {}, {}
        for item in items:  # objects that more than one item carries
            for arg in item:
                shared[id(arg)] = shared.get(id(arg), 0) + 1
        for item in items:
            for arg in item:
                if shared[id(arg)] > 1 and id(arg) not in refs and not isinstance(arg, (int, float, str, bool, type(None))):
                    refs[id(arg)] = ray.put(_Shared(arg))
        # the task is named after fn (Ray's listings and errors say ray::fn), not after the wrapper
        remote = self._remote.options(name=getattr(fn, "__qualname__", "task"), **self._options)
        pending = [remote.remote(fn, *(refs.get(id(arg), arg) for arg in item)) for item in items]
        done = 0
        lost = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.ObjectLostError)
        try:
            for ref in pending:
                try:
                    yield ray.get(ref)
                except lost as exc:
                    raise WorkerDied(
                        f"a Ray task was lost {self._options['max_retries'] + 1} times ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else ''}). "
                        "A learning run can be continued from its last completed iteration with --resume."
                    ) from None
                done += 1
        finally:
            for ref in pending[done:]:  # a consumer that stops early (or an error) leaves nothing running
                ray.cancel(ref)

    def close(self) -> None:
        if self._owner and self._ray.is_initialized():
            self._ray.shutdown()


class _Shared:
    """An argument that several tasks of one :meth:`RayExecutor.imap` share, pickled once
    by the driver (``blob``, with its digest ``key``): a task unpickles it only when its
    worker process has not met that digest yet (:func:`_call_shared`)."""

    __slots__ = ("key", "blob")

    def __init__(self, value) -> None:
        from ray import cloudpickle

        self.blob = cloudpickle.dumps(value)
        self.key = hashlib.sha256(self.blob).digest()

    def __reduce__(self):
        return (_shared_from, (self.key, self.blob))


def _shared_from(key: bytes, blob: bytes) -> _Shared:
    shared = _Shared.__new__(_Shared)
    shared.key, shared.blob = key, blob
    return shared


#: a Ray worker process's shared arguments, by the digest of their pickle (most recent
#: last); a few are kept, enough for the imap under way
_SHARED: dict[bytes, object] = {}
_SHARED_KEPT = 4


def _call_shared(fn, *args):
    """A Ray task: ``fn(*args)``, every :class:`_Shared` argument replaced by its value,
    unpickled by the first task of this worker process that meets it and kept in
    :data:`_SHARED` for the next ones."""
    values = []
    for arg in args:
        if isinstance(arg, _Shared):
            if arg.key not in _SHARED:
                while len(_SHARED) >= _SHARED_KEPT:
                    del _SHARED[next(iter(_SHARED))]
                # the bytes this job's driver pickled (_Shared): inside Ray's trust boundary,
                # where every task argument and result is a pickle already; no outside input
                _SHARED[arg.key] = pickle.loads(arg.blob)
            arg = _SHARED[arg.key]
        values.append(arg)
    return fn(*values)


def _answers(address: str, timeout_s: float = 5.0) -> None:
    """ConnectionError unless something accepts a TCP connection at ``HOST:PORT`` (Ray's own
    connect retries for minutes); ``auto`` and ``ray://`` addresses Ray checks itself."""
    import socket

    host, sep, port = address.rpartition(":")
    if address == "auto" or "://" in address or not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConnectionError(f"nothing answers at {address} ({exc.strerror or exc})") from None


def make_executor(name: str = "process", workers: int | None = None, address: str | None = None, env: dict | None = None):
    """``inprocess``; ``process`` (in-process for one worker); ``ray`` (``address``, ``env``:
    :class:`RayExecutor`)."""
    if address is not None and name != "ray":
        raise ValueError(f"an address is for the ray executor, not {name!r}")
    if name == "inprocess":
        return InProcess()
    if name == "process":
        return ProcessPool(workers) if (workers or os.cpu_count() or 1) > 1 else InProcess()
    if name == "ray":
        return RayExecutor(workers, address=address, env=env)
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
