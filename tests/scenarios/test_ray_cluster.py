"""Runs on a simulated Ray cluster give the bytes a local run gives.

The cluster is ``ray.cluster_utils.Cluster`` on this machine: a head node with no CPU
(the driver's; no task runs there) and two worker nodes of one CPU each, every node its
own raylet and object store, all on the loopback address. On it: a learning scenario, a
ch. 2 sweep and a short population run, each compared file by file with a local run
(``summary.json`` without its ``versions``, the only field that may differ by machine);
and a sweep during which a worker node is killed: Ray runs its lost task again on the
other node and the outputs are still the same.

CI installs the ray extra (``.ci/run``), and there these tests cannot skip: without Ray
they fail. Elsewhere they skip when Ray is not installed.
"""

import os
import sys
import threading
import time
import uuid

import numpy as np
import pytest

# Ray's nodes and drivers take the loopback address (read when Ray is imported): the
# test cluster's traffic stays on 127.0.0.1
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"

if os.environ.get("CI"):
    import ray  # CI installs phonebots[ray]: a missing Ray fails here
else:
    ray = pytest.importorskip("ray", reason="Ray is the optional extra phonebots[ray] (CI installs it)")

from ray.cluster_utils import Cluster  # noqa: E402

from learning.executors import InProcess, RayExecutor, evaluate_batch  # noqa: E402
from scenarios import run  # noqa: E402
from scenarios.runner import partial_folder  # noqa: E402

# this module's functions go to Ray's workers by value (they cannot import it)
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

WORKER_NODES = 2


def test_a_ray_instance_of_its_own_gives_the_same_batch(monkeypatch):
    """Without an address the executor starts Ray on this machine (``workers`` CPUs) and
    stops it on close, whatever ``RAY_ADDRESS`` or a Ray started earlier on the machine
    say (CI once failed here: "When connecting to an existing cluster, num_cpus ... must
    not be provided")."""
    from arena.classic import CartPole  # importable by Ray's workers, unlike this module

    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")  # nothing listens there

    thetas = np.random.default_rng(4).normal(size=(10, 4)) * 10
    a = evaluate_batch(InProcess(), CartPole(), thetas, np.random.default_rng(3).spawn(10))
    with RayExecutor(workers=2) as ex:
        assert ray.cluster_resources()["CPU"] == 2 and ex.workers == 2
        b = evaluate_batch(ex, CartPole(), thetas, np.random.default_rng(3).spawn(10))
    assert not ray.is_initialized()
    assert np.array_equal(a, b)


def _start_cluster(worker_nodes: int = WORKER_NODES) -> Cluster:
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
    for _ in range(worker_nodes):
        cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    return cluster


@pytest.fixture(scope="module")
def cluster():
    c = _start_cluster()
    yield c
    if ray.is_initialized():
        ray.shutdown()
    c.shutdown()


class _Where:
    """A problem whose episodes say where they ran (the node's id), after a pause that
    keeps both nodes busy."""

    name = "where"

    def episodes(self, thetas, rngs):
        time.sleep(0.3)
        return [ray.get_runtime_context().get_node_id()] * len(thetas)


def test_a_batch_on_the_cluster_is_the_in_process_batch_and_uses_every_worker_node(cluster):
    from arena.classic import CartPole  # importable by Ray's workers, unlike this module

    thetas = np.random.default_rng(4).normal(size=(10, 4)) * 10
    a = evaluate_batch(InProcess(), CartPole(), thetas, np.random.default_rng(3).spawn(10))
    with RayExecutor(address=cluster.address) as ex:
        assert ex.workers == WORKER_NODES  # the cluster's CPUs: the head has none
        b = evaluate_batch(ex, CartPole(), thetas, np.random.default_rng(3).spawn(10))
        nodes = {n for part in ex.map(_episodes_where, [(np.zeros(2), None)] * 6) for n in part}
    assert not ray.is_initialized()  # the executor started its Ray connection, and closed it
    assert np.array_equal(a, b)
    workers = {node.node_id for node in cluster.worker_nodes}
    assert nodes == workers  # every task ran on a worker node, and both took some


def _episodes_where(thetas, rngs):
    return _Where().episodes(thetas, rngs)


class _Copies:
    """A problem whose episodes say which process ran them and which copy of the
    problem: every unpickling makes a new copy (its own ``copy`` id)."""

    name = "copies"

    def __init__(self) -> None:
        self.copy = "the driver's"

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.copy = uuid.uuid4().hex

    def episodes(self, thetas, rngs):
        return [(os.getpid(), self.copy)] * len(thetas)


def test_a_shared_problem_is_unpickled_once_per_worker_not_once_per_task(cluster):
    """The problem that every item of a batch carries is unpickled once per worker
    process, and again only when it changes: the tasks of a worker share that copy (Ray
    itself unpickles an argument for every task, which cost the balancer task the
    rebuild of its closed loop)."""
    from learning.executors import _episodes

    problem = _Copies()

    def copies(out) -> dict[int, set]:
        seen: dict[int, set] = {}
        for [(pid, copy)] in out:
            seen.setdefault(pid, set()).add(copy)
        return seen

    with RayExecutor(address=cluster.address) as ex:
        first = copies(ex.map(_episodes, [(problem, np.zeros(1), None)] * 12))
        again = copies(ex.map(_episodes, [(problem, np.zeros(1), None)] * 12))
        problem.horizon = 7  # another problem now: unpickled anew
        changed = copies(ex.map(_episodes, [(problem, np.zeros(1), None)] * 12))
    assert len(first) == WORKER_NODES  # both workers took tasks ...
    assert all(len(c) == 1 for c in first.values())  # ... each with one copy, unpickled there
    assert all(again[pid] == first[pid] for pid in again)  # the next batch: the same copies
    assert all(len(c) == 1 for c in changed.values())
    assert set.union(*changed.values()).isdisjoint(set.union(*first.values()))


def _backend_requested():
    from agents import backend

    return backend.requested()


def test_the_workers_compute_with_the_backend_this_process_chose(cluster):
    """``auto`` goes to the workers as what it means here: ``compiled`` (the test session
    has every kernel, tests/conftest.py), so a worker without them would fail loudly."""
    from agents import backend
    from scenarios.runner import _executor

    for choice, theirs in (("numpy", "numpy"), ("compiled", "compiled"), ("auto", "compiled")):
        with backend.use(choice), _executor("ray", None, cluster.address) as ex:
            assert ex.map(_backend_requested, [()] * 4) == [theirs] * 4


def test_an_address_where_no_cluster_answers_is_one_line(tmp_path, capsys):
    from scenarios.cli import main

    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    started = time.monotonic()
    argv = ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--executor", "ray", "--address", "127.0.0.1:9"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--address 127.0.0.1:9: no Ray cluster there" in err and "Traceback" not in err
    assert time.monotonic() - started < 10  # not Ray's minutes of connection retries
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--address", "auto"]) == 2
    assert "--address names a Ray cluster: it needs --executor ray" in capsys.readouterr().err


LEARNING = """
[scenario]
kind = "ch3"
name = "learning"

[experiment]
task = "pendulum"
runs = 2
iterations = 3
popsize = 8
seed = 3
record_returns = true

[[method]]
label = "EPHE-AB-mean"
strategy = "ephe"
weighting = "ab-mean"

[[method]]
label = "PGPE"
strategy = "pgpe"
"""

SWEEP = """
[scenario]
kind = "ch2"
name = "sweep"

[sweep]
controllers = ["energy_pumping", "sine-", "square-"]
t_max_nm = {start = 0.03, stop = 0.18, step = 0.03}
k_n_per_m = [500.0, 1000.0, 2000.0, 4000.0]
f_hz = 7.0
"""

POPULATION = """
[scenario]
kind = "population"
name = "pop"

[world]
n_robots = 4
n_chargers = 2
size_m = [3.0, 3.0]
minutes = 0.5
battery_wh = 0.05
battery_level = 0.6
seed = 1

[genome]
cooldown_s = 5.0
"""


@pytest.mark.parametrize("text", [LEARNING, SWEEP, POPULATION], ids=["learning", "sweep", "population"])
def test_a_run_on_the_cluster_gives_the_local_runs_bytes(cluster, tmp_path, text, output_files):
    path = tmp_path / "s.toml"
    path.write_text(text)
    local = tmp_path / "local"
    run(str(path), local, workers=1)
    remote = tmp_path / "remote"
    summary = run(str(path), remote, executor="ray", address=cluster.address)
    assert summary["complete"] is True
    assert not ray.is_initialized()
    assert output_files(remote) == output_files(local)
    assert len(output_files(local)) >= 4  # scenario.json, summary.json, records and figures


def test_a_sweep_survives_a_killed_worker_node_with_the_same_bytes(tmp_path, output_files):
    """A worker node (its raylet, object store and workers) killed while the sweep runs:
    its task is lost and Ray runs it again on the other node (the head has no CPU)."""
    from scenarios.ch2 import CHECKPOINT

    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    local = tmp_path / "local"
    run(str(path), local, workers=1)
    c = _start_cluster()
    try:
        remote = tmp_path / "remote"
        done = {}
        thread = threading.Thread(
            target=lambda: done.update(summary=run(str(path), remote, executor="ray", address=c.address))
        )
        thread.start()
        log = partial_folder(remote) / CHECKPOINT
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and thread.is_alive():
            if log.exists() and log.read_bytes().count(b"\n") >= 2:  # the header and one chunk of 9
                break
            time.sleep(0.02)
        assert thread.is_alive(), "the sweep ended before a node could be killed"
        victim = sorted(c.worker_nodes, key=lambda n: n.node_id)[0]
        c.remove_node(victim, allow_graceful=False)  # SIGKILL of the node's processes
        chunks_at_kill = log.read_bytes().count(b"\n") - 1
        thread.join(timeout=240)
        assert not thread.is_alive() and done["summary"]["complete"] is True
    finally:
        if ray.is_initialized():
            ray.shutdown()
        c.shutdown()
    assert 1 <= chunks_at_kill < 9  # killed mid-run: chunks were left for the lost node
    assert output_files(remote) == output_files(local)
