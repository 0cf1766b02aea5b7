r"""EM-based Policy Hyperparameter Exploration (EPHE), thesis §3.3-3.4.

The search distribution is a product of independent Gaussians ``theta_i ~ N(eta_i,
sigma_i^2)``. Each iteration samples N parameter vectors, evaluates them, turns the
returns into non-negative weights ``w`` (:mod:`learning.weightings`, one function per
variant) and sets the distribution to the weighted maximum-likelihood Gaussian:

    eta'   = sum_n w_n theta_n / sum_n w_n                          (Algorithm 8-9, line 8)
    sigma' = sqrt( sum_n w_n (theta_n - eta')^2 / sum_n w_n )      (line 9)

``sigma'`` is floored at ``sigma_floor`` (default 1e-10 in each coordinate).

Degenerate batches keep ``eta`` and ``sigma`` and say so in the ``tell`` info
(``degenerate``): weights that are all zero (e.g. all returns equal under a baseline),
a non-positive or non-finite total weight, or an update whose result is not a usable
state (e.g. ``weighting="none"`` with negative returns gives a negative variance); a
non-finite return or theta is refused by ``tell`` with ValueError
(:mod:`learning.base`). Returns beyond 2**480 in magnitude (and the fixed baseline with
them) are scaled by a power of two before weighting, and so are thetas beyond 2**480 in
the weighted estimate: every weighting is scale-free up to the normalization by
``sum w``, so the update is the same, without overflow.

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

from typing import ClassVar, Literal

from pydantic import Field, model_validator

from learning.base import Strategy, power_of_two_scale, register
from learning.options import LIMIT, GaussianOptions, Int, Real
from learning.weightings import WEIGHTINGS, weights

__all__ = ["EPHE", "EPHEOptions", "weighted_gaussian", "log_density", "importance_ratio"]


def weighted_gaussian(thetas: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted maximum-likelihood diagonal Gaussian (mean, std) of the rows of ``thetas``.

    Thetas beyond 2**480 in magnitude: the same estimate on ``thetas`` scaled by a power
    of two with the weights normalized to a maximum of 1, scaled back."""
    s = power_of_two_scale(thetas)
    if s != 1.0:
        eta, sd = weighted_gaussian(thetas * s, w / w.max())
        return eta / s, sd / s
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


class EPHEOptions(GaussianOptions):
    """EPHE's hyperparameters (thesis §3.3-3.4, Algorithms 8-9)."""

    half_popsize: ClassVar[tuple[str, ...]] = ("k",)

    weighting: Literal[tuple(WEIGHTINGS)] = "ab-mean"
    """the EM weighting of the returns, one function per variant (learning.weightings; thesis §3.3-3.4)."""
    k: Int | None = Field(None, ge=1)
    """K, the elite of k-elite, cmaes-rank and reps, in samples, at most N (None: N/2; the thesis's K = 10 for N = 20)."""
    m: Real = Field(1.0, ge=0.0, le=LIMIT)
    """m of the ab-std baseline mean R + m std R (thesis §3.4.1: m = 1 or 2)."""
    epsilon: Real = Field(0.1, gt=0.0, le=LIMIT)
    """the KL bound of the reps weighting, in nats (thesis §3.3: epsilon = 0.1)."""
    reuse: Int = Field(0, ge=0, le=100)
    """L, past batches whose samples join the update with importance weights (0: off; the thesis's future work §3.4.4)."""

    @model_validator(mode="after")
    def _elite(self):
        self._at_most_popsize("k")
        return self


@register
class EPHE(Strategy):
    """EPHE over a diagonal Gaussian with a choice of weighting.

    Arguments: ``mean`` (eta_0), ``sigma`` (sigma_0, scalar or per coordinate),
    ``seed``, and the options of :class:`EPHEOptions` as keywords (``weighting``,
    ``popsize`` N, ``k``, ``m``, ``epsilon``, ``reuse``, ``sigma_floor``,
    ``max_iterations``, ``sigma_tol``).
    """

    name = "ephe"
    Options = EPHEOptions

    _state_keys = ("fixed_baseline", "memory")

    @classmethod
    def _check_own_state(cls, c, s, h, d, out) -> dict:
        b = s["fixed_baseline"]
        if b is not None:
            if h["weighting"] != "fixed":
                c.fail("$.state.fixed_baseline", f"must be null for the {h['weighting']} weighting")
            b = c.real(b, "$.state.fixed_baseline", -np.inf, np.inf)
        memory = s["memory"]
        if not isinstance(memory, list):
            c.fail("$.state.memory", f"must be a list, got {type(memory).__name__}")
        if len(memory) > h["reuse"]:
            c.fail("$.state.memory", f"holds {len(memory)} batches, more than reuse = {h['reuse']}")
        batches = []
        for i, old in enumerate(memory):
            p = f"$.state.memory[{i}]"
            c.keys(old, p, ("thetas", "returns", "mean", "sigma"))
            thetas = c.array(old["thetas"], f"{p}.thetas", (None, d))
            if len(thetas) == 0:
                c.fail(f"{p}.thetas", "must hold at least one row")
            batches.append(
                {
                    "thetas": thetas,
                    "returns": c.array(old["returns"], f"{p}.returns", (len(thetas),)),
                    "mean": c.array(old["mean"], f"{p}.mean", (d,), bound=LIMIT),
                    "sigma": c.array(old["sigma"], f"{p}.sigma", (d,), bound=LIMIT, positive=True),
                }
            )
        return {"fixed_baseline": b, "memory": batches}

    def _init_state(self) -> None:
        self.state["fixed_baseline"] = None
        self.state["memory"] = []  # [{thetas, returns, mean, sigma}] of the last L batches

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def _weights(self, returns: np.ndarray) -> tuple[np.ndarray, float]:
        """The weights of ``returns`` scaled by a power of two ``s`` (1.0 unless some
        return or the baseline exceeds 2**480), and ``s``."""
        h = self.hyper
        name = h["weighting"]
        if name == "fixed":
            if self.state["fixed_baseline"] is None:
                s = power_of_two_scale(returns)
                self.state["fixed_baseline"] = float(np.median(returns * s)) / s
            b = self.state["fixed_baseline"]
            s = power_of_two_scale(returns, b)
            return weights(name, returns * s, baseline=b * s), s
        k = h["k"] if len(returns) == self.popsize else max(1, round(h["k"] * len(returns) / self.popsize))
        s = power_of_two_scale(returns)
        return weights(name, returns * s, k=k, m=h["m"], epsilon=h["epsilon"]), s

    def _tell(self, thetas: np.ndarray, returns: np.ndarray) -> dict:
        mean, sigma = self.state["mean"], self.state["sigma"]
        pool_t, pool_r, ratio = [thetas], [returns], [np.ones(len(returns))]
        for old in self.state["memory"]:
            pool_t.append(old["thetas"])
            pool_r.append(old["returns"])
            ratio.append(importance_ratio(old["thetas"], mean, sigma, old["mean"], old["sigma"]))
        T, R, rho = np.vstack(pool_t), np.concatenate(pool_r), np.concatenate(ratio)
        w, scale = self._weights(R)
        w = w * rho
        discarded = int(np.sum(w[: len(returns)] <= 0))
        if self.hyper["reuse"]:
            self.state["memory"] = [
                {"thetas": thetas.copy(), "returns": returns.copy(), "mean": mean.copy(), "sigma": sigma.copy()}
            ] + self.state["memory"][: self.hyper["reuse"] - 1]
        total = w.sum()
        if not np.isfinite(total):
            return {"degenerate": f"total weight {total}: distribution kept", "discarded": discarded}
        if total <= 0:
            return {"degenerate": "all weights zero: distribution kept", "discarded": discarded}
        eta, sd = weighted_gaussian(T, w)
        self.state["mean"] = eta
        self.state["sigma"] = np.maximum(sd, self.hyper["sigma_floor"])
        info = {"discarded": discarded, "weight_sum": float(total)}
        if scale != 1.0:
            info["returns_scaled_by"] = scale
        return info
