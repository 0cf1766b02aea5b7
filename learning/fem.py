r"""FEM: Fitness Expectation Maximization (Wierstra, Schaul, Peters, Schmidhuber,
PPSN 2008; thesis §3.2.3.3, Algorithm 7).

Online: samples are processed one at a time (in the order ``ask`` returned them). Each
new sample's return is ranked among the last ``window`` (= N) returns seen, itself
included; the rank-based utility is ``u = (m + 1 - r) / m`` for rank ``r = 1..m``
(best = 1, m-th best = 1/m) and 0 for the ``N - m`` worst (``m`` default N/2 -- the
paper leaves it open). With forgetting factor ``beta`` and ``eps = theta - eta``:

    eta   <- (1 - beta u) eta   + beta u theta        (Algorithm 7, line 8)
    Sigma <- (1 - beta u) Sigma + beta u eps eps'     (line 9)

``Sigma`` is a full covariance; ``ask`` samples from ``N(eta, Sigma)`` through its
Cholesky factor (with ``sigma_floor^2`` on the diagonal for safety); ``sigma`` reports
``sqrt(diag Sigma)`` (so it may be 0 where ``Sigma`` has a zero diagonal entry).

An update whose ``Sigma`` is not symmetric, has an entry beyond 1e300, or has no
finite Cholesky factor with that floor (e.g. ``beta = 1`` with ``m = 1``: the best
sample alone makes ``Sigma`` rank one) is not kept: the batch is degenerate
(:mod:`learning.base`). Ranking makes the update independent of the returns' scale.
"""

from __future__ import annotations

import numpy as np

from typing import ClassVar

from pydantic import Field, model_validator

from learning.base import Strategy, register
from learning.options import LIMIT, GaussianOptions, Int, Real

__all__ = ["FEM", "FEMOptions", "rank_utility"]


def rank_utility(r_new: float, window: np.ndarray, m: int) -> float:
    """Utility of a return ranked among ``window`` (which includes it)."""
    rank = 1 + int(np.sum(window > r_new))  # ties share the better rank
    return (m + 1 - rank) / m if rank <= m else 0.0


class FEMOptions(GaussianOptions):
    """FEM's hyperparameters (thesis §3.2.3.3, Algorithm 7)."""

    half_popsize: ClassVar[tuple[str, ...]] = ("m",)

    beta: Real = Field(0.05, gt=0.0, le=1.0)
    """beta, the forgetting factor of the online update (Algorithm 7, lines 8-9)."""
    m: Int | None = Field(None, ge=1)
    """m, the samples of positive utility among the last N, at most N (None: N/2; the paper leaves it open)."""

    @model_validator(mode="after")
    def _ranked(self):
        self._at_most_popsize("m")
        return self


@register
class FEM(Strategy):
    name = "fem"
    Options = FEMOptions

    _state_keys = ("cov", "window")
    _sigma_positive = False

    @classmethod
    def _check_own_state(cls, c, s, h, d, out) -> dict:
        cov = c.array(s["cov"], "$.state.cov", (d, d), bound=LIMIT)
        if not np.array_equal(cov, cov.T):
            c.fail("$.state.cov", "must be symmetric")
        if np.any(np.diag(cov) < 0):
            c.fail("$.state.cov", "must have a non-negative diagonal")
        try:
            L = np.linalg.cholesky(cov + h["sigma_floor"] ** 2 * np.eye(d))
        except np.linalg.LinAlgError:
            L = None
        if L is None or not np.all(np.isfinite(L)):
            c.fail("$.state.cov", "must be positive definite (with sigma_floor^2 added to its diagonal)")
        if not np.array_equal(out["sigma"], np.sqrt(np.diag(cov))):
            c.fail("$.state.sigma", "must be sqrt(diag(cov))")
        window = c.array(s["window"], "$.state.window", (None,))
        if len(window) > h["popsize"]:
            c.fail("$.state.window", f"holds {len(window)} returns, more than popsize = {h['popsize']}")
        return {"cov": cov, "window": window}

    def _init_state(self) -> None:
        with np.errstate(over="ignore"):  # sigma > 1e154: refused by the state check
            self.state["cov"] = np.diag(self.state["sigma"] ** 2)
        self.state["sigma"] = np.sqrt(np.diag(self.state["cov"]))  # the same numbers (sqrt(x*x) == x), or 0 on underflow
        self.state["window"] = np.zeros(0)

    def _ask(self) -> np.ndarray:
        cov = self.state["cov"] + self.hyper["sigma_floor"] ** 2 * np.eye(self.dim)
        L = np.linalg.cholesky(cov)
        return self.state["mean"] + self.rng.standard_normal((self.popsize, self.dim)) @ L.T

    def _tell(self, thetas, returns) -> dict:
        beta, m, n = self.hyper["beta"], self.hyper["m"], self.popsize
        eta, cov, window = self.state["mean"].copy(), self.state["cov"].copy(), self.state["window"]
        discarded = 0
        for theta, r in zip(thetas, returns):
            window = np.append(window, r)[-n:]
            u = rank_utility(r, window, m)
            if u == 0:
                discarded += 1
                continue
            eps = theta - eta
            eta = (1 - beta * u) * eta + beta * u * theta
            cov = (1 - beta * u) * cov + beta * u * np.outer(eps, eps)
        self.state.update(mean=eta, cov=cov, window=window, sigma=np.sqrt(np.diag(cov)))
        return {"discarded": discarded}
