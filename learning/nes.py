r"""NES: Natural Evolution Strategies (Wierstra et al., CEC 2008 / JMLR 15, 2014;
thesis §3.2.2.4, Algorithm 4).

Search distribution ``theta ~ N(eta, diag sigma^2)`` with ``rho = (eta, sigma)``. With
``s_n = d log p(theta_n | rho) / d rho`` (see :mod:`learning.pgpe`):

    grad J = 1/N sum_n s_n (R_n - b)        (b = mean R, a variance-reducing baseline)
    F      = 1/N sum_n s_n s_n'             (empirical Fisher, Algorithm 4 line 8)
    rho   += alpha F^{-1} grad J

With few samples (N = 20) and many parameters F is singular; the natural gradient is
the least-squares solution of ``(F + ridge * mean(diag F) I) x = grad J``
(``ridge`` = 1e-3 by default). Learning rates ``alpha_eta``, ``alpha_sigma``.

The natural gradient is linear in the returns: returns beyond 2**480 in magnitude are
scaled by a power of two and the step scaled back (exact; smaller returns give the
plain result), so ``R - mean R`` never overflows.
"""

from __future__ import annotations

import numpy as np

from learning.base import LIMIT, DegenerateUpdate, Strategy, as_vector, power_of_two_scale, register
from learning.pgpe import ascend, gaussian_scores

__all__ = ["NES"]


@register
class NES(Strategy):
    name = "nes"

    def __init__(
        self,
        mean,
        sigma,
        popsize: int = 20,
        alpha_eta=1e-3,
        alpha_sigma=1e-4,
        ridge: float = 1e-3,
        sigma_floor: float = 1e-10,
        seed=None,
        max_iterations: int | None = None,
        sigma_tol: float | None = None,
    ) -> None:
        d = as_vector("mean", mean).size
        super().__init__(
            mean,
            sigma,
            popsize,
            seed,
            max_iterations,
            alpha_eta=as_vector("alpha_eta", alpha_eta, d).tolist(),
            alpha_sigma=as_vector("alpha_sigma", alpha_sigma, d).tolist(),
            ridge=float(ridge),
            sigma_floor=float(sigma_floor),
            sigma_tol=sigma_tol,
        )

    _hyper_keys = ("alpha_eta", "alpha_sigma", "ridge", "sigma_floor", "sigma_tol")

    @classmethod
    def _check_own_hyper(cls, c, h, d, popsize) -> dict:
        return {
            "alpha_eta": c.vector(h["alpha_eta"], "$.hyper.alpha_eta", d),
            "alpha_sigma": c.vector(h["alpha_sigma"], "$.hyper.alpha_sigma", d),
            "ridge": c.real(h["ridge"], "$.hyper.ridge", 0.0, LIMIT),
        }

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def natural_gradient(self, thetas, returns) -> tuple[np.ndarray, np.ndarray]:
        s = np.hstack(gaussian_scores(thetas, self.state["mean"], self.state["sigma"]))
        g = np.mean(s * (returns - returns.mean())[:, None], axis=0)
        F = s.T @ s / len(s)
        F += self.hyper["ridge"] * np.mean(np.diag(F)) * np.eye(len(F))
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(g))):  # LAPACK would fail on them
            raise DegenerateUpdate("the Fisher matrix or gradient overflowed")
        x, *_ = np.linalg.lstsq(F, g, rcond=None)
        return x[: self.dim], x[self.dim :]

    def _tell(self, thetas, returns) -> dict:
        s = power_of_two_scale(returns)  # 1.0 unless |R| > 2**480
        R = returns * s
        if np.ptp(R) == 0:
            return {"degenerate": "equal returns: distribution kept"}
        x_eta, x_sigma = self.natural_gradient(thetas, R)
        ascend(self, x_eta, x_sigma, s)
        return {}
