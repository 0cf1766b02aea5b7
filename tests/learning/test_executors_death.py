import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from learning.executors import ProcessPool, WorkerDied, evaluate_batch


class _Suicide:
    """A problem whose episodes kill their own worker (as a crash in pymunk would)."""

    name = "suicide"

    def episodes(self, thetas, rngs):
        os.kill(os.getpid(), signal.SIGKILL)


def test_a_dead_worker_is_reported_with_its_signal_task_and_seeds():
    rngs = np.random.default_rng(12345).spawn(4)
    with ProcessPool(2) as pool:
        with pytest.raises(WorkerDied) as err:
            evaluate_batch(pool, _Suicide(), np.zeros((4, 2)), rngs)
    text = str(err.value)
    assert "signal 9 (SIGKILL)" in text and "task 'suicide', 2 episodes" in text
    assert "entropy 12345, spawn key (0,)" in text and "--resume" in text


_PARENT = r"""
import sys, time
import numpy as np
from learning.executors import ProcessPool, evaluate_batch

class Slow:
    def episodes(self, thetas, rngs):
        time.sleep(60)

pool = ProcessPool(2)
pool._pool.submit(time.sleep, 0)  # start the workers
time.sleep(1.0)
print(" ".join(str(p) for p in pool._pool._processes), flush=True)
evaluate_batch(pool, Slow(), np.zeros((2, 1)), np.random.default_rng(0).spawn(2))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pool_workers_die_with_a_killed_parent():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2
    parent.kill()  # SIGKILL: no cleanup runs in the parent
    parent.wait()
    deadline = time.monotonic() + 10
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if _exists(p)]
        time.sleep(0.1)
    assert not alive, f"orphaned workers {alive}"


def _exists(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pools_fork_so_that_their_workers_parent_is_the_run():
    """With a fork server (Python 3.14's default start method) a worker's parent would be
    the server, and die_with_parent would end every worker at once."""
    from learning.executors import pool_options

    assert pool_options()["mp_context"].get_start_method() == "fork"
    with ProcessPool(2) as pool:
        assert pool.map(_ppid, [(), ()]) == [os.getpid(), os.getpid()]


def _ppid():
    return os.getppid()
