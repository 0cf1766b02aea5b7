"""Scaling of one fixed sweep on the local process pool and on a simulated Ray cluster.

The sweep: ``--episodes`` (default 8192) stand-up episodes of the chapter-3 balancer task
(:class:`arena.classic.BalancerStandUp`, 1000 periods of 20 ms each), parameter vectors
drawn around the task's initial mean, every episode with its own generator; batched into
tasks of ``--task-size`` episodes (default 256: 32 tasks). It runs at 1, 2, 4 and 8
workers on

* ``pool``: :class:`learning.executors.ProcessPool` of that many processes;
* ``ray``: :class:`learning.executors.RayExecutor` on a ``ray.cluster_utils.Cluster`` of
  this machine: a head node with no CPU (the driver's) and one worker node of one CPU
  per worker, each its own raylet and object store, on the loopback address.

Every worker computes with one BLAS thread (``OPENBLAS_NUM_THREADS=1``, ``OMP_NUM_THREADS=1``
unless set): one worker, one core. Ray sets this for its workers itself; a process pool's
workers otherwise inherit OpenBLAS's thread per core, which on this 2-core machine made
the pool at 2 workers slower than at 1 (``docs/scale.md``).

Each configuration runs in a fresh Python process of its own (a process pool forked
from a process that has had Ray's driver threads in it ran at half speed here), is
warmed up first (worker processes started, phonebots imported: its
time is printed as ``start``, not counted), then timed over the whole sweep. Printed per
configuration: the rate (episodes/s), the efficiency against one worker of the same
executor (``rate_n / (n rate_1)``; on a machine of C cores at most ``min(n, C)/n``),
Ray's rate over the pool's at equal workers, and Ray's overhead per task: the round trip
of an empty task (``--noop`` of them, in a row, one at a time) and the bytes a task moves
(its arguments as Ray pickles them, the problem once per node through the object store,
and its result). The returns of every configuration are checked to be the in-process
ones, bit for bit.

``--task-sizes 16 64 256 1024`` first runs the sweep at 2 workers at each task size on
both executors: the choice of task size (``docs/scale.md``). ``--bytes`` only prints
what a task of the bundled scenarios moves (pickled as Ray pickles them): a learning
task's problem and its arguments per episode, a sweep chunk's arguments and result.

Run: ``python benchmarks/scale.py`` (``--workers 1 2``, ``--executors pool``,
``--episodes``, ``--task-size``, ``--repeat``).
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import subprocess
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]
# a simulated cluster's nodes and driver take the loopback address (read when Ray is imported)
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):  # one worker, one core (read when numpy is imported)
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from arena.classic import BalancerStandUp  # noqa: E402
from learning.executors import InProcess, ProcessPool, RayExecutor  # noqa: E402


def _episodes(problem, thetas, rngs):
    return problem.episodes(thetas, rngs)


def _noop():
    return None


def sweep(episodes: int, task_size: int, seed: int = 0):
    """The problem and its tasks ``(problem, thetas, rngs)`` of ``task_size`` episodes."""
    problem = BalancerStandUp()
    rng = np.random.default_rng(seed)
    thetas = problem.initial_mean + problem.initial_sigma * rng.standard_normal((episodes, problem.initial_mean.size))
    rngs = [np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(seed).spawn(episodes)]
    return problem, [(problem, thetas[a : a + task_size], rngs[a : a + task_size]) for a in range(0, episodes, task_size)]


def _fresh(tasks):
    """The tasks with fresh copies of their generators (a run draws from them)."""
    problem = tasks[0][0]
    return [(problem, thetas, copy.deepcopy(rngs)) for _, thetas, rngs in tasks]


class _Cluster:
    """A head node with no CPU and ``n`` worker nodes of one CPU each, and an executor on it."""

    def __init__(self, n: int) -> None:
        from ray.cluster_utils import Cluster

        self.cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
        for _ in range(n):
            self.cluster.add_node(num_cpus=1)
        self.cluster.wait_for_nodes()
        self.executor = RayExecutor(address=self.cluster.address)

    def close(self) -> None:
        self.executor.close()
        self.cluster.shutdown()


def timed(name: str, n: int, tasks, repeat: int, noop: int) -> dict:
    """Seconds of the sweep (the best of ``repeat``), start time, returns, per-task facts."""
    t0 = time.perf_counter()
    holder = _Cluster(n) if name == "ray" else None
    ex = holder.executor if holder else ProcessPool(n)
    try:
        problem = tasks[0][0]
        warm = [(problem, tasks[0][1][:1], copy.deepcopy(tasks[0][2][:1]))] * (2 * n)
        ex.map(_episodes, warm)
        start_s = time.perf_counter() - t0
        runs = []
        for _ in range(repeat):
            fresh = _fresh(tasks)
            t1 = time.perf_counter()
            out = ex.map(_episodes, fresh)
            runs.append(time.perf_counter() - t1)
        digest = hashlib.sha256(np.ascontiguousarray(np.concatenate(out)).tobytes()).hexdigest()
        facts = {"start_s": start_s, "seconds": min(runs), "runs": runs, "returns": digest}
        if name == "ray" and noop:
            ray = ex._ray
            remote = ray.remote(_noop)
            ray.get(remote.remote())
            t2 = time.perf_counter()
            for _ in range(noop):
                ray.get(remote.remote())
            facts["noop_ms"] = 1e3 * (time.perf_counter() - t2) / noop
            t3 = time.perf_counter()
            ray.get([remote.remote() for _ in range(noop)])
            facts["noop_batched_ms"] = 1e3 * (time.perf_counter() - t3) / noop
        return facts
    finally:
        if holder:
            holder.close()
        else:
            ex.close()


def timed_apart(name: str, n: int, episodes: int, task_size: int, repeat: int, noop: int) -> dict:
    """:func:`timed` in a fresh Python process."""
    argv = [sys.executable, os.path.abspath(__file__), "--one", name, str(n), "--episodes", str(episodes),
            "--task-size", str(task_size), "--repeat", str(repeat), "--noop", str(noop)]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, check=True)
    return json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][-1])


def task_bytes(tasks) -> dict:
    """What one task moves: its arguments without the problem (pickled as Ray does), the
    problem (once per node, through the object store) and its result."""
    from ray import cloudpickle

    problem, thetas, rngs = tasks[0]
    result = _episodes(*_fresh(tasks[:1])[0])
    return {"args": len(cloudpickle.dumps((thetas, rngs))), "problem": len(cloudpickle.dumps(problem)),
            "result": len(cloudpickle.dumps(result))}  # fmt: skip


def scenario_bytes() -> None:
    """What a task of some bundled scenarios moves, in bytes (pickled as Ray does)."""
    from ray import cloudpickle

    from scenarios import ch2
    from scenarios.runner import resolve
    from scenarios.schema import load_scenario

    for name in ("standup", "forage", "thesis/ch3_balancer_comparison"):
        sc = load_scenario(resolve(name))
        task, ex = sc.make_task(), sc.experiment
        n = ex.popsize * ex.runs * ex.n_starts
        thetas = np.tile(task.initial_mean, (n, 1))
        args = len(cloudpickle.dumps((thetas, np.random.default_rng(0).spawn(n))))
        result = len(cloudpickle.dumps(np.zeros(n)))
        print(f"{name}: problem {len(cloudpickle.dumps(task))} B; a batch of {n} episodes: arguments {args} B "
              f"({args / n:.0f} B per episode), returns {result} B")  # fmt: skip
    for name in ("thesis/ch2_torque_spring", "thesis/ch2_torque_frequency"):
        sc = load_scenario(resolve(name))
        trials = ch2.expand(sc)
        chunks = ch2._chunks(trials, 2, int(round(sc.protocol.duration_s / sc.protocol.dt_s)))
        item = (sc.model_dump(mode="json"), ch2.gain(sc).tolist(), [trials[i] for i in chunks[0]], False)
        t0 = time.perf_counter()
        result = ch2.run_trials(*item)
        seconds = time.perf_counter() - t0
        print(f"{name}: {len(trials)} trials in {len(chunks)} chunks (2 workers); a chunk of {len(chunks[0])}: "
              f"arguments {len(cloudpickle.dumps(item))} B, result {len(cloudpickle.dumps(result))} B, "
              f"{seconds:.2f} s on one core")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--executors", nargs="+", default=["pool", "ray"], choices=("pool", "ray"))
    ap.add_argument("--episodes", type=int, default=8192)
    ap.add_argument("--task-size", type=int, default=256)
    ap.add_argument("--task-sizes", type=int, nargs="*", default=[], help="first compare these task sizes at 2 workers")
    ap.add_argument("--repeat", type=int, default=2, help="timed sweeps per configuration (the best counts)")
    ap.add_argument("--noop", type=int, default=200, help="empty tasks timed for Ray's round trip")
    ap.add_argument("--bytes", action="store_true", help="only print what tasks of bundled scenarios move")
    ap.add_argument("--one", nargs=2, metavar=("EXECUTOR", "WORKERS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.bytes:
        return scenario_bytes()
    if args.one:  # one configuration, for timed_apart
        _, tasks = sweep(args.episodes, args.task_size)
        return print(json.dumps(timed(args.one[0], int(args.one[1]), tasks, args.repeat, args.noop)))
    print(
        f"{os.cpu_count()} cores; load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}; "
        f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}"
    )
    problem, tasks = sweep(args.episodes, args.task_size)
    reference = hashlib.sha256(np.concatenate(InProcess().map(_episodes, _fresh(tasks))).tobytes()).hexdigest()

    for size in args.task_sizes:
        line = []
        for name in args.executors:
            f = timed_apart(name, 2, args.episodes, size, args.repeat, 0)
            assert np.array_equal(f["returns"], reference), f"{name}: other returns at task size {size}"
            line.append(f"{name} {args.episodes / f['seconds']:7.0f} ep/s")
        print(f"task size {size:5d} ({-(-args.episodes // size):4d} tasks), 2 workers: {'; '.join(line)}")

    b = task_bytes(tasks)
    print(
        f"sweep: {args.episodes} episodes of {problem.horizon} periods in {len(tasks)} tasks of {args.task_size}; "
        f"per task: arguments {b['args']} B, result {b['result']} B, problem {b['problem']} B (once per node)"
    )
    rates: dict[tuple[str, int], float] = {}
    for n in args.workers:
        for name in args.executors:
            f = timed_apart(name, n, args.episodes, args.task_size, args.repeat, args.noop if name == "ray" else 0)
            assert np.array_equal(f["returns"], reference), f"{name} at {n} workers: other returns"
            rate = args.episodes / f["seconds"]
            rates[name, n] = rate
            text = f"{name:4s} {n} workers: {rate:7.0f} episodes/s ({' '.join(f'{s:.2f}' for s in f['runs'])} s; start {f['start_s']:.1f} s)"
            if (name, 1) in rates:
                text += f", efficiency {rate / (n * rates[name, 1]):5.1%}"
            if name == "ray" and ("pool", n) in rates:
                text += f", {rate / rates['pool', n]:.2f}x the pool"
                per_task = (args.episodes / rate - args.episodes / rates["pool", n]) * n / len(tasks)
                text += f"; overhead per task {1e3 * per_task:+.1f} ms against the pool"
            if "noop_ms" in f:
                text += f"; empty task {f['noop_ms']:.2f} ms one at a time, {f['noop_batched_ms']:.2f} ms in a batch"
            print(text, flush=True)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
