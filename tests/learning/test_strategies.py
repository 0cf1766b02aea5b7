import json

import numpy as np
import pytest
from scipy.stats import norm

from learning import CEM, CMAES, EPHE, FEM, NES, PGPE, FiniteDifference, PoWER, Strategy
from learning.ephe import importance_ratio, weighted_gaussian
from learning.fem import rank_utility
from learning.weightings import weights


def quadratic(center, height=1000.0):
    return lambda T: height - np.sum((T - center) ** 2, axis=1)


def test_ephe_update_is_the_weighted_gaussian_mle():
    rng = np.random.default_rng(0)
    for w_name in ("ab-mean", "k-elite", "cmaes-rank", "reps", "none"):
        es = EPHE(np.zeros(3), 2.0, weighting=w_name, popsize=10, k=4, seed=1)
        T = es.ask()
        R = rng.uniform(1.0, 10.0, size=10)
        es.tell(T, R)
        w = weights(w_name, R, k=4)
        eta = (w[:, None] * T).sum(0) / w.sum()
        sd = np.sqrt((w[:, None] * (T - eta) ** 2).sum(0) / w.sum())
        assert np.allclose(es.mean, eta) and np.allclose(es.sigma, sd)
        # and it is the maximum of the weighted log-likelihood
        def wll(m, s):
            return np.sum(w * norm.logpdf(T, m, s).sum(axis=1))
        best = wll(eta, sd)
        for d in (np.array([0.01, 0, 0]), np.array([0, -0.01, 0])):
            assert wll(eta + d, sd) < best and wll(eta, sd * (1 + d + 0.0)) <= best + 1e-12


def test_ephe_reports_discarded_samples_and_degenerate_batches():
    es = EPHE(np.zeros(2), 1.0, weighting="ab-mean", popsize=6, seed=0)
    T = es.ask()
    info = es.tell(T, np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
    assert info["discarded"] == 3  # mean 3.5: three below
    m, s = es.mean, es.sigma
    info = es.tell(es.ask(), np.full(6, 2.0))  # equal returns: every weight 0
    assert "all weights zero" in info["degenerate"]
    assert np.array_equal(es.mean, m) and np.array_equal(es.sigma, s)
    info = es.tell(es.ask(), np.array([1.0, np.nan, 3.0, 4.0, 5.0, 6.0]))
    assert "non-finite" in info["degenerate"]
    assert np.array_equal(es.mean, m) and es.state["iteration"] == 3 and len(es.history) == 3
    es = EPHE(np.zeros(2), 1.0, weighting="k-elite", k=1, popsize=4, sigma_floor=1e-3, seed=0)
    es.tell(es.ask(), np.array([1.0, 2.0, 3.0, 4.0]))  # one elite: zero spread
    assert np.all(es.sigma == 1e-3)


def test_fixed_baseline_is_set_once():
    es = EPHE(np.zeros(1), 1.0, weighting="fixed", popsize=4, seed=0)
    es.tell(es.ask(), np.array([1.0, 2.0, 3.0, 4.0]))
    assert es.state["fixed_baseline"] == 2.5
    es.tell(es.ask(), np.array([10.0, 20.0, 30.0, 40.0]))
    assert es.state["fixed_baseline"] == 2.5


def test_importance_ratio_is_the_density_ratio():
    rng = np.random.default_rng(3)
    T = rng.normal(size=(5, 3))
    m1, s1, m0, s0 = np.array([0.1, 0, -0.2]), np.array([1.0, 0.5, 2.0]), np.zeros(3), np.ones(3)
    ratio = importance_ratio(T, m1, s1, m0, s0)
    expect = norm.pdf(T, m1, s1).prod(axis=1) / norm.pdf(T, m0, s0).prod(axis=1)
    assert np.allclose(ratio, expect, rtol=1e-12)


def test_reuse_weights_old_samples_by_the_density_ratio():
    es = EPHE(np.zeros(2), 1.0, weighting="none", popsize=4, reuse=1, seed=0)
    T0 = es.ask()
    R0 = np.array([1.0, 2.0, 3.0, 4.0])
    es.tell(T0, R0)
    m1, s1 = es.mean, es.sigma
    T1 = es.ask()
    R1 = np.array([4.0, 3.0, 2.0, 1.0])
    es.tell(T1, R1)
    w = np.concatenate([R1, R0 * importance_ratio(T0, m1, s1, np.zeros(2), np.ones(2))])
    eta, sd = weighted_gaussian(np.vstack([T1, T0]), w)
    assert np.allclose(es.mean, eta) and np.allclose(es.sigma, sd)


def test_pgpe_gradient_matches_the_exact_gradient_of_a_quadratic():
    # R = -sum a (theta - c)^2: dE[R]/deta = -2a(eta - c), dE[R]/dsigma = -2a sigma.
    # Tolerance: 4 Monte-Carlo standard errors, estimated from the per-sample terms.
    a, c = np.array([1.0, 3.0]), np.array([1.0, -2.0])
    eta, sigma = np.array([0.5, 0.0]), np.array([0.7, 0.4])
    n = 200_000
    for symmetric in (False, True):
        es = PGPE(eta, sigma, popsize=n, symmetric=symmetric, seed=4)
        T = es.ask()
        R = -np.sum(a * (T - c) ** 2, axis=1)
        g_eta, g_sig = es.gradient(T, R)
        if symmetric:
            eps, half = T[: n // 2] - eta, n // 2
            t_eta = eps * ((R[:half] - R[half:]) / 2)[:, None] / sigma**2
            t_sig = ((eps**2 - sigma**2) / sigma**3) * ((R[:half] + R[half:]) / 2 - R.mean())[:, None]
        else:
            t_eta = (T - eta) / sigma**2 * (R - R.mean())[:, None]
            t_sig = ((T - eta) ** 2 - sigma**2) / sigma**3 * (R - R.mean())[:, None]
        se_eta = t_eta.std(axis=0) / np.sqrt(len(t_eta))
        se_sig = t_sig.std(axis=0) / np.sqrt(len(t_sig))
        assert np.all(np.abs(g_eta - (-2 * a * (eta - c))) < 4 * se_eta + 1e-12)
        assert np.all(np.abs(g_sig - (-2 * a * sigma)) < 4 * se_sig)
        assert np.all(se_sig < 0.05 * np.abs(2 * a * sigma))  # the check is tight enough to mean something


def test_fem_worked_example():
    es = FEM(np.zeros(2), 1.0, popsize=3, beta=0.5, m=2, seed=0)
    T = np.array([[1.0, 0.0], [0.0, 2.0], [2.0, 2.0]])
    es.tell(T, np.array([1.0, 0.0, 5.0]))
    # sample 1: window [1], rank 1 -> u = 1: eta = (1 - .5) 0 + .5 [1, 0] = [.5, 0]
    #           cov = .5 I + .5 [[1, 0], [0, 0]] = diag(1, .5)
    # sample 2: window [1, 0], rank 2 -> u = 1/2 (m = 2): b = .25, eps = [-.5, 2]
    #           eta = .75 [.5, 0] + .25 [0, 2] = [.375, .5]
    #           cov = .75 diag(1, .5) + .25 [[.25, -1], [-1, 4]]
    # sample 3: window [1, 0, 5], rank 1 -> u = 1: b = .5, eps = [1.625, 1.5]
    eta2 = np.array([0.375, 0.5])
    cov2 = 0.75 * np.diag([1.0, 0.5]) + 0.25 * np.array([[0.25, -1.0], [-1.0, 4.0]])
    eps = np.array([2.0, 2.0]) - eta2
    eta3 = 0.5 * eta2 + 0.5 * np.array([2.0, 2.0])
    cov3 = 0.5 * cov2 + 0.5 * np.outer(eps, eps)
    assert np.allclose(es.mean, eta3) and np.allclose(es.state["cov"], cov3)
    assert rank_utility(0.0, np.array([1.0, 0.0, 5.0]), 2) == 0.0


def test_finite_difference_recovers_a_linear_gradient():
    es = FiniteDifference(np.zeros(3), 0.5, popsize=10, alpha=1.0, seed=0)
    T = es.ask()
    assert np.array_equal(T[0], np.zeros(3)) and np.all(np.abs(T[1:]) <= 0.5)
    g = np.array([1.0, -2.0, 0.5])
    es.tell(T, T @ g + 3.0)
    assert np.allclose(es.mean, g)


@pytest.mark.parametrize(
    "make, reached",
    [
        # 20 seeds, d = 3, start 5.2 from the optimum, sigma0 = 3, N = 20, 40 iterations;
        # "reached" = ||mean - c|| < 0.3. Observed counts (2026-12-12): EPHE ab-mean 16,
        # reps 16, cmaes-rank 14, k-elite 11 (EM updates can collapse sigma early: the
        # known failure mode), PGPE 19, FEM 20, PoWER 20, CMA-ES 20, FD 20, CEM 11.
        (lambda s: EPHE(np.zeros(3), 3.0, weighting="ab-mean", seed=s), 13),
        (lambda s: EPHE(np.zeros(3), 3.0, weighting="reps", seed=s), 13),
        (lambda s: EPHE(np.zeros(3), 3.0, weighting="cmaes-rank", seed=s), 11),
        (lambda s: EPHE(np.zeros(3), 3.0, weighting="k-elite", seed=s), 8),
        (lambda s: PGPE(np.zeros(3), 3.0, alpha_eta=0.1, alpha_sigma=0.02, seed=s), 16),
        (lambda s: FEM(np.zeros(3), 3.0, beta=0.1, seed=s), 18),
        (lambda s: PoWER(np.zeros(3), 3.0, seed=s), 18),
        (lambda s: CEM(np.zeros(3), 3.0, seed=s), 8),
        (lambda s: CMAES(np.zeros(3), 3.0, seed=s), 18),
        (lambda s: FiniteDifference(np.zeros(3), 1.0, alpha=0.1, seed=s), 18),
    ],
)
def test_convergence_on_a_shifted_quadratic(make, reached):
    f = quadratic(3.0)
    count = 0
    for seed in range(20):
        es = make(seed)
        for _ in range(40):
            T = es.ask()
            es.tell(T, f(T))
        count += np.linalg.norm(es.mean - 3.0) < 0.3
    assert count >= reached


def test_nes_natural_gradient_improves_the_mean():
    f = quadratic(3.0)
    es = NES(np.zeros(3), 3.0, alpha_eta=0.005, alpha_sigma=0.001, seed=0)
    d0 = np.linalg.norm(es.mean - 3.0)
    for _ in range(40):
        T = es.ask()
        es.tell(T, f(T))
    assert np.linalg.norm(es.mean - 3.0) < 0.2 * d0


def test_seeded_golden_values():
    es = EPHE(np.zeros(3), 1.0, weighting="ab-mean", popsize=8, seed=42)
    f = quadratic(np.array([1.0, -1.0, 0.5]))
    for _ in range(3):
        T = es.ask()
        es.tell(T, f(T))
    assert np.allclose(es.mean, GOLDEN_MEAN, rtol=0, atol=1e-12)
    assert np.allclose(es.sigma, GOLDEN_SIGMA, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        lambda: EPHE(np.zeros(4), 1.0, weighting="reps", k=6, seed=7),
        lambda: EPHE(np.zeros(4), 1.0, weighting="fixed", seed=7),
        lambda: EPHE(np.zeros(4), 1.0, weighting="ab-mean", reuse=2, seed=7),
        lambda: PGPE(np.zeros(4), 1.0, seed=7, symmetric=True),
        lambda: NES(np.zeros(4), 1.0, seed=7),
        lambda: FEM(np.zeros(4), 1.0, seed=7),
        lambda: FiniteDifference(np.zeros(4), 1.0, seed=7),
        lambda: PoWER(np.zeros(4), 1.0, seed=7),
        lambda: CEM(np.zeros(4), 1.0, seed=7),
    ],
)
def test_save_restore_continue_equals_an_uninterrupted_run(make, tmp_path):
    f = quadratic(np.array([1.0, 2.0, -1.0, 0.5]))
    a, b = make(), make()
    for _ in range(3):
        T = a.ask()
        a.tell(T, f(T) + a.rng.normal(size=len(T)))  # evaluation noise from the strategy's rng
        T = b.ask()
        b.tell(T, f(T) + b.rng.normal(size=len(T)))
    b.save(tmp_path / "s.json")
    json.loads((tmp_path / "s.json").read_text())  # plain JSON
    c = Strategy.load(tmp_path / "s.json")
    assert type(c) is type(a)
    for _ in range(3):
        T = a.ask()
        a.tell(T, f(T) + a.rng.normal(size=len(T)))
        T = c.ask()
        c.tell(T, f(T) + c.rng.normal(size=len(T)))
    assert np.array_equal(a.mean, c.mean) and np.array_equal(a.sigma, c.sigma)
    assert a.history == c.history


def test_cmaes_refuses_to_save(tmp_path):
    with pytest.raises(NotImplementedError, match="pickle"):
        CMAES(np.zeros(2), 1.0, seed=0).save(tmp_path / "c.json")


def test_stop_reasons_and_bad_arguments():
    es = EPHE(np.zeros(2), 1.0, popsize=4, max_iterations=1, sigma_tol=1e-3, seed=0)
    assert es.stop() == []
    es.tell(es.ask(), np.array([1.0, 2.0, 3.0, 4.0]))
    assert any(r.startswith("max_iterations") for r in es.stop())
    with pytest.raises(ValueError, match="sigma must be > 0"):
        EPHE(np.zeros(2), 0.0)
    with pytest.raises(ValueError, match=r"\$\.hyper\.weighting: must be one of 'none', 'k-elite', .* got 'best'"):
        EPHE(np.zeros(2), 1.0, weighting="best")
    with pytest.raises(ValueError, match="returns must have shape"):
        es.tell(es.ask(), np.ones(3))
    with pytest.raises(ValueError, match="unknown strategy"):
        Strategy.from_dict({"strategy": "simulated-annealing"})
    good = EPHE(np.zeros(2), 1.0, seed=0).to_dict()
    for breakage in (
        lambda d: d["state"].pop("mean"),
        lambda d: d["state"]["sigma"].update({"__array__": [1.0, -1.0]}),
        lambda d: d["rng"].update({"bit_generator": "os.system"}),
        lambda d: d["hyper"].update({"popsize": 1}),
    ):
        bad = json.loads(json.dumps(good))
        breakage(bad)
        with pytest.raises(ValueError, match="not a valid saved ephe strategy"):
            Strategy.from_dict(bad)


# EPHE-AB-mean, seed 42, N = 8, three iterations on the quadratic above (numpy PCG64).
GOLDEN_MEAN = [1.0149995636745606, -0.753577826544616, 0.3178368889164363]
GOLDEN_SIGMA = [0.2118990991874812, 0.12830139699843296, 0.12759657587105214]
