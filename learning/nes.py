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

from pydantic import Field

from learning.base import DegenerateUpdate, Strategy, power_of_two_scale, register
from learning.options import LIMIT, GaussianOptions, PerCoordinateReal, Real
from learning.pgpe import ascend, gaussian_scores

__all__ = ["NES", "NESOptions"]


class NESOptions(GaussianOptions):
    """NES's hyperparameters (thesis §3.2.2.4, Algorithm 4)."""

    alpha_eta: PerCoordinateReal = 1e-3
    """alpha_eta, the learning rate of the mean along the natural gradient, per coordinate."""
    alpha_sigma: PerCoordinateReal = 1e-4
    """alpha_sigma, the learning rate of sigma along the natural gradient, per coordinate."""
    ridge: Real = Field(1e-3, ge=0.0, le=LIMIT)
    """the ridge added to the empirical Fisher matrix, as a fraction of mean(diag F) (ours: F is singular for N < 2d)."""


@register
class NES(Strategy):
    name = "nes"
    Options = NESOptions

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
