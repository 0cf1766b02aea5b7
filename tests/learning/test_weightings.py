import math

import numpy as np
import pytest

from learning.weightings import kl_from_uniform, reps_temperature, weights

R = np.array([3.0, 9.0, 1.0, 7.0, 5.0])  # mean 5, population std sqrt(8)


def test_none_and_k_elite():
    assert np.array_equal(weights("none", R), R)
    assert np.array_equal(weights("k-elite", R, k=2), [0.0, 9.0, 0.0, 7.0, 0.0])
    assert np.array_equal(weights("k-elite", R, k=5), R)


def test_adaptive_baselines():
    assert np.array_equal(weights("ab-mean", R), [0.0, 4.0, 0.0, 2.0, 0.0])  # eq. (3.15)
    b1 = 5.0 + math.sqrt(8.0)
    assert np.allclose(weights("ab-std", R, m=1.0), [0.0, 9.0 - b1, 0.0, 0.0, 0.0])
    assert np.array_equal(weights("ab-std", R, m=2.0), np.zeros(5))  # 5 + 2 sqrt 8 > 9
    assert np.array_equal(weights("fixed", R, baseline=4.0), [0.0, 5.0, 0.0, 3.0, 1.0])


def test_cmaes_rank_weights():
    w = weights("cmaes-rank", R, k=3)
    ln = math.log
    # N = 5: ln(3) - ln(rank) for ranks 1..3 -> samples 1 (9), 3 (7), 4 (5)
    assert np.allclose(w, [0.0, ln(3) - ln(1), 0.0, ln(3) - ln(2), ln(3) - ln(3)])
    w20 = weights("cmaes-rank", np.arange(20.0), k=10)  # the thesis's N = 20, K = 10
    assert np.all(w20[10:] > 0) and np.all(w20[:10] == 0)
    assert w20[19] == pytest.approx(math.log(10.5))


def test_reps_temperature_meets_the_kl_bound():
    rng = np.random.default_rng(2)
    for eps in (0.1, 0.5):
        r = rng.normal(100.0, 15.0, size=20)
        eta = reps_temperature(r, eps)
        w = weights("reps", r, epsilon=eps)
        assert kl_from_uniform(w) == pytest.approx(eps, abs=1e-6)
        assert np.allclose(w / w.sum(), np.exp(r / eta) / np.exp(r / eta).sum())
        # eta minimizes the dual: nearby temperatures give a larger g
        g = lambda e: e * eps + e * math.log(np.mean(np.exp((r - r.max()) / e))) + r.max()
        assert g(eta) <= min(g(eta * 1.01), g(eta * 0.99))
    assert math.isinf(reps_temperature(np.ones(5)))  # equal returns: uniform weights
    assert np.array_equal(weights("reps", np.ones(5)), np.ones(5))


def test_reps_over_the_k_best_only():
    w = weights("reps", R, k=3)
    assert np.all(w[[0, 2]] == 0) and np.all(w[[1, 3, 4]] > 0)


def test_unknown_weighting():
    with pytest.raises(ValueError, match="allowed: none, k-elite, ab-mean"):
        weights("softmax", R)
