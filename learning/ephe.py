r"""EM-based Policy Hyperparameter Exploration (EPHE), thesis §3.3-3.4.

The search distribution is a product of independent Gaussians ``theta_i ~ N(eta_i,
sigma_i^2)``. Each iteration samples N parameter vectors, evaluates them, turns the
returns into non-negative weights ``w`` (:mod:`learning.weightings`, one function per
variant) and sets the distribution to the weighted maximum-likelihood Gaussian:

    eta'   = sum_n w_n theta_n / sum_n w_n                          (Algorithm 8-9, line 8)
    sigma' = sqrt( sum_n w_n (theta_n - eta')^2 / sum_n w_n )      (line 9)

``sigma'`` is floored at ``sigma_floor`` (default 1e-10 in each coordinate).

Degenerate batches keep ``eta`` and ``sigma`` and say so in the ``tell`` info
(``degenerate``): a non-finite return in the batch, or weights that are all zero
(e.g. all returns equal under a baseline), or a non-positive total weight.

**Sample reuse** (``reuse=L``, the thesis's future work §3.4.4): the last L batches are
kept with the distribution they were drawn from; at each update their returns join the
current ones in the weighting, and each old sample's weight is multiplied by the
importance ratio ``p(theta | rho_now) / p(theta | rho_then)`` (current samples: 1).
This combines with every weighting.

Example::

    es = EPHE(mean0, sigma0, weighting="ab-mean", popsize=20, seed=0)
    for _ in range(10):
        thetas = es.ask()
        es.tell(thetas, evaluate(thetas))
"""

from __future__ import annotations

import numpy as np

from learning.base import Strategy, register
from learning.weightings import WEIGHTINGS, weights

__all__ = ["EPHE", "weighted_gaussian", "log_density", "importance_ratio"]


def weighted_gaussian(thetas: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted maximum-likelihood diagonal Gaussian (mean, std) of the rows of ``thetas``."""
    total = w.sum()
    eta = (w[:, None] * thetas).sum(axis=0) / total
    var = (w[:, None] * (thetas - eta) ** 2).sum(axis=0) / total
    return eta, np.sqrt(var)


def log_density(thetas: np.ndarray, mean: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """log N(theta | mean, diag sigma^2) for each row."""
    z = (thetas - mean) / sigma
    return -0.5 * np.sum(z * z, axis=1) - np.sum(np.log(sigma)) - 0.5 * thetas.shape[1] * np.log(2 * np.pi)


def importance_ratio(thetas, mean_now, sigma_now, mean_then, sigma_then) -> np.ndarray:
    """p(theta | rho_now) / p(theta | rho_then) for each row."""
    return np.exp(log_density(thetas, mean_now, sigma_now) - log_density(thetas, mean_then, sigma_then))


@register
class EPHE(Strategy):
    """EPHE over a diagonal Gaussian with a choice of weighting.

    Arguments: ``mean`` (eta_0), ``sigma`` (sigma_0, scalar or per coordinate),
    ``weighting`` (``none``, ``k-elite``, ``ab-mean``, ``ab-std``, ``fixed``,
    ``cmaes-rank``, ``reps``), ``popsize`` N, ``k`` (elite count for k-elite,
    cmaes-rank and reps; default N/2), ``m`` (for ab-std), ``epsilon`` (for reps, 0.1),
    ``reuse`` L (batches of past samples to reuse, 0 = off), ``sigma_floor``,
    ``seed``, ``max_iterations``, ``sigma_tol``.
    """

    name = "ephe"

    def __init__(
        self,
        mean,
        sigma,
        weighting: str = "ab-mean",
        popsize: int = 20,
        k: int | None = None,
        m: float = 1.0,
        epsilon: float = 0.1,
        reuse: int = 0,
        sigma_floor: float = 1e-10,
        seed=None,
        max_iterations: int | None = None,
        sigma_tol: float | None = None,
    ) -> None:
        if weighting not in WEIGHTINGS:
            raise ValueError(f"unknown weighting {weighting!r} (allowed: {', '.join(WEIGHTINGS)})")
        k = popsize // 2 if k is None else int(k)
        if not 1 <= k <= popsize:
            raise ValueError(f"k must lie in [1, popsize={popsize}], got {k}")
        if int(reuse) != reuse or reuse < 0:
            raise ValueError(f"reuse must be a non-negative integer, got {reuse!r}")
        if not epsilon > 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon!r}")
        super().__init__(
            mean,
            sigma,
            popsize,
            seed,
            max_iterations,
            weighting=weighting,
            k=k,
            m=float(m),
            epsilon=float(epsilon),
            reuse=int(reuse),
            sigma_floor=float(sigma_floor),
            sigma_tol=sigma_tol,
        )

    def _init_state(self) -> None:
        self.state["fixed_baseline"] = None
        self.state["memory"] = []  # [{thetas, returns, mean, sigma}] of the last L batches

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def _weights(self, returns: np.ndarray) -> np.ndarray:
        h = self.hyper
        name = h["weighting"]
        if name == "fixed":
            if self.state["fixed_baseline"] is None:
                self.state["fixed_baseline"] = float(np.median(returns))
            return weights(name, returns, baseline=self.state["fixed_baseline"])
        k = h["k"] if len(returns) == self.popsize else max(1, round(h["k"] * len(returns) / self.popsize))
        return weights(name, returns, k=k, m=h["m"], epsilon=h["epsilon"])

    def _tell(self, thetas: np.ndarray, returns: np.ndarray) -> dict:
        mean, sigma = self.state["mean"], self.state["sigma"]
        pool_t, pool_r, ratio = [thetas], [returns], [np.ones(len(returns))]
        for old in self.state["memory"]:
            pool_t.append(old["thetas"])
            pool_r.append(old["returns"])
            ratio.append(importance_ratio(old["thetas"], mean, sigma, old["mean"], old["sigma"]))
        T, R, rho = np.vstack(pool_t), np.concatenate(pool_r), np.concatenate(ratio)
        w = self._weights(R) * rho
        discarded = int(np.sum(w[: len(returns)] <= 0))
        if self.hyper["reuse"]:
            self.state["memory"] = [
                {"thetas": thetas.copy(), "returns": returns.copy(), "mean": mean.copy(), "sigma": sigma.copy()}
            ] + self.state["memory"][: self.hyper["reuse"] - 1]
        total = w.sum()
        if not np.isfinite(total) or total <= 0:
            return {"degenerate": "all weights zero: distribution kept", "discarded": discarded}
        eta, sd = weighted_gaussian(T, w)
        self.state["mean"] = eta
        self.state["sigma"] = np.maximum(sd, self.hyper["sigma_floor"])
        return {"discarded": discarded, "weight_sum": float(total)}
