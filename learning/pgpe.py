r"""PGPE: Policy Gradients with Parameter-based Exploration (Sehnke et al., Neural
Networks 23(4), 2010; thesis §3.2.2.3, Algorithm 3).

Search distribution ``theta ~ N(eta, diag sigma^2)``; per sample the log-likelihood
gradients are

    d log p / d eta   = (theta - eta) / sigma^2
    d log p / d sigma = ((theta - eta)^2 - sigma^2) / sigma^3

and the gradient estimate with the optimal baseline (per coordinate) is

    grad_rho J = 1/N sum_n  d log p(theta_n | rho) (R_n - b),
    b = sum_n (d log p)^2 R_n / sum_n (d log p)^2.

The update uses separate learning rates: ``eta += alpha_eta grad_eta``,
``sigma += alpha_sigma grad_sigma`` (sigma floored at ``sigma_floor``).

``symmetric=True`` draws pairs ``eta +- eps`` (Sehnke 2010, §3.4): with ``r+-`` the pair's
returns and ``b`` the batch mean,
``grad_eta = mean eps (r+ - r-) / (2 sigma^2)`` and
``grad_sigma = mean ((eps^2 - sigma^2)/sigma^3) ((r+ + r-)/2 - b)``; ``tell`` then needs
the mirrored pairs ``ask`` gave (row ``i + n/2`` = 2 eta - row ``i``).

The gradient is linear in the returns: returns beyond 2**480 in magnitude are scaled by
a power of two and the gradient scaled back (exact; smaller returns give the plain
result), so the baselines never overflow.
"""

from __future__ import annotations

import numpy as np

from pydantic import model_validator

from learning.base import Strategy, power_of_two_scale, register
from learning.options import Flag, GaussianOptions, OptionError, PerCoordinateReal

__all__ = ["PGPE", "PGPEOptions", "gaussian_scores", "ascend"]


def gaussian_scores(thetas: np.ndarray, mean: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample d log N(theta | mean, diag sigma^2) / d mean and / d sigma, each (n, d)."""
    return (thetas - mean) / sigma**2, ((thetas - mean) ** 2 - sigma**2) / sigma**3


def ascend(strategy: Strategy, step_eta: np.ndarray, step_sigma: np.ndarray, scale: float = 1.0) -> None:
    """``eta += alpha_eta step_eta / scale``, ``sigma += alpha_sigma step_sigma / scale``
    (floored); ``scale`` is the power of two the returns were multiplied by."""
    h, st = strategy.hyper, strategy.state
    st["mean"] = st["mean"] + np.asarray(h["alpha_eta"]) * step_eta / scale
    st["sigma"] = np.maximum(st["sigma"] + np.asarray(h["alpha_sigma"]) * step_sigma / scale, h["sigma_floor"])


class PGPEOptions(GaussianOptions):
    """PGPE's hyperparameters (thesis §3.2.2.3, Algorithm 3)."""

    alpha_eta: PerCoordinateReal = 1e-3
    """alpha_eta, the learning rate of the mean, per coordinate (thesis: 1e-3 on the pendulum and cart-pole)."""
    alpha_sigma: PerCoordinateReal = 1e-4
    """alpha_sigma, the learning rate of sigma, per coordinate (thesis: 1e-4; 1e-5 on the cart-pole in §3.4)."""
    symmetric: Flag = False
    """draw mirrored pairs eta +- eps (Sehnke 2010, §3.4; needs an even popsize)."""

    @model_validator(mode="after")
    def _pairs(self):
        if self.symmetric and self.popsize % 2:
            raise OptionError("popsize", f"must be even for symmetric sampling, got {self.popsize}")
        return self


@register
class PGPE(Strategy):
    name = "pgpe"
    Options = PGPEOptions

    def _check_rows(self, thetas) -> None:
        if not self.hyper["symmetric"]:
            return
        n, mean = len(thetas), self.state["mean"]
        if n % 2:
            raise ValueError(f"thetas must be the mirrored pairs ask() gave (symmetric PGPE), got an odd {n} rows")
        plus, minus = thetas[: n // 2] - mean, mean - thetas[n // 2 :]
        if not np.all(np.abs(plus - minus) <= 1e-9 * (np.abs(mean) + np.abs(plus))):
            raise ValueError("thetas must be the mirrored pairs ask() gave (symmetric PGPE): row i + n/2 = 2 mean - row i")

    def _ask(self) -> np.ndarray:
        mean, sigma = self.state["mean"], self.state["sigma"]
        if self.hyper["symmetric"]:
            eps = sigma * self.rng.standard_normal((self.popsize // 2, self.dim))
            return np.vstack([mean + eps, mean - eps])
        return self._gaussian_batch()

    def gradient(self, thetas: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (eta, sigma) gradient estimate for a batch drawn from the current state."""
        mean, sigma = self.state["mean"], self.state["sigma"]
        if self.hyper["symmetric"]:
            half = len(thetas) // 2
            eps = thetas[:half] - mean
            r_plus, r_minus = returns[:half], returns[half:]
            b = returns.mean()
            g_eta = np.mean(eps * ((r_plus - r_minus) / 2)[:, None], axis=0) / sigma**2
            g_sig = np.mean(gaussian_scores(thetas[:half], mean, sigma)[1] * ((r_plus + r_minus) / 2 - b)[:, None], axis=0)
            return g_eta, g_sig
        d_eta, d_sig = gaussian_scores(thetas, mean, sigma)
        out = []
        for d in (d_eta, d_sig):
            sq = d**2
            b = (sq * returns[:, None]).sum(axis=0) / np.where(sq.sum(axis=0) > 0, sq.sum(axis=0), 1.0)
            out.append(np.mean(d * (returns[:, None] - b), axis=0))
        return out[0], out[1]

    def _tell(self, thetas, returns) -> dict:
        s = power_of_two_scale(returns)  # 1.0 unless |R| > 2**480
        g_eta, g_sig = self.gradient(thetas, returns * s)
        ascend(self, g_eta, g_sig, s)
        return {"grad_norm": float(np.linalg.norm(np.concatenate([g_eta, g_sig]))) / s}
