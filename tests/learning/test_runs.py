import numpy as np

from learning import EPHE, FiniteDifference
from learning.executors import InProcess, ProcessPool, evaluate_batch
from learning.runs import independent_runs


class Noisy:
    """A tiny problem with per-episode noise: R = 100 - |theta - 1|^2 + 0.05 noise."""

    def episodes(self, thetas, rngs):
        noise = 0.05 * np.array([g.normal() for g in rngs])
        return 100.0 - np.sum((thetas - 1.0) ** 2, axis=1) + noise

    def successes(self, thetas):
        return np.linalg.norm(thetas - 1.0, axis=1) < 0.3


def make(run, init_rng, rng):
    return EPHE(init_rng.uniform(-2, 2, size=3), 1.0, weighting="ab-mean", popsize=8, seed=rng)


def test_executors_give_bit_identical_batches():
    rngs = lambda: np.random.default_rng(3).spawn(10)  # noqa: E731
    thetas = np.random.default_rng(4).normal(size=(10, 3))
    a = evaluate_batch(InProcess(), Noisy(), thetas, rngs())
    with ProcessPool(2) as pool:
        b = evaluate_batch(pool, Noisy(), thetas, rngs())
    assert np.array_equal(a, b)


def test_a_run_is_the_same_alone_or_in_lockstep():
    four = independent_runs(make, Noisy(), n_runs=4, iterations=10, seed=11)
    one = independent_runs(make, Noisy(), n_runs=1, iterations=10, seed=11)
    assert [r for r in four if r["run"] == 0] == one
    assert len(four) == 4 * 11
    last = [r for r in four if r["iteration"] == 10]
    assert all(r["episodes"] == 80 for r in last)
    first = [r for r in four if r["iteration"] == 0]
    assert all(b["eval_return"] > a["eval_return"] for a, b in zip(first, last))  # every run improved
    assert any(r["success"] for r in last)  # observed: 1 of 4 within 0.3 (EM updates shrink sigma fast)


def test_finite_difference_counts_its_centre_episode():
    rec = independent_runs(lambda r, i, g: FiniteDifference(np.zeros(3), 0.5, popsize=6, alpha=0.1, seed=g), Noisy(), 1, 2, seed=0)
    assert [r["episodes"] for r in rec] == [0, 7, 14]
