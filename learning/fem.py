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
``sqrt(diag Sigma)``.
"""

from __future__ import annotations

import numpy as np

from learning.base import Strategy, register

__all__ = ["FEM", "rank_utility"]


def rank_utility(r_new: float, window: np.ndarray, m: int) -> float:
    """Utility of a return ranked among ``window`` (which includes it)."""
    rank = 1 + int(np.sum(window > r_new))  # ties share the better rank
    return (m + 1 - rank) / m if rank <= m else 0.0


@register
class FEM(Strategy):
    name = "fem"

    def __init__(
        self,
        mean,
        sigma,
        popsize: int = 20,
        beta: float = 0.05,
        m: int | None = None,
        sigma_floor: float = 1e-10,
        seed=None,
        max_iterations: int | None = None,
        sigma_tol: float | None = None,
    ) -> None:
        if not 0 < beta <= 1:
            raise ValueError(f"beta must lie in (0, 1], got {beta!r}")
        m = popsize // 2 if m is None else int(m)
        if not 1 <= m <= popsize:
            raise ValueError(f"m must lie in [1, popsize], got {m}")
        super().__init__(
            mean, sigma, popsize, seed, max_iterations, beta=float(beta), m=m, sigma_floor=float(sigma_floor), sigma_tol=sigma_tol
        )

    def _init_state(self) -> None:
        self.state["cov"] = np.diag(self.state["sigma"] ** 2)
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
