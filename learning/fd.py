r"""Finite differences (thesis §3.2.2.1, Algorithm 1; Peters & Schaal 2008).

A single parameter vector ``theta`` is perturbed with ``delta theta ~ U(-s, s)`` per
coordinate. ``ask`` returns ``theta`` itself (row 0) followed by the N perturbed vectors;
with ``dR_n = R(theta + delta theta_n) - R(theta)`` the least-squares gradient is

    grad = (dTheta' dTheta)^{-1} dTheta' dR,        theta <- theta + alpha grad

(``alpha`` per coordinate, as the thesis's per-parameter rates for the balancer).
``mean`` is ``theta``; ``sigma`` reports the perturbation's standard deviation s/sqrt(3).

``tell`` needs the ``N + 1`` rows ``ask`` gave (the centre first). The gradient is
linear in the returns, so returns beyond 2**480 in magnitude are scaled by a power of
two for the least-squares fit and the gradient scaled back (exact; smaller returns give
the plain result).
"""

from __future__ import annotations

import math

import numpy as np

from learning.base import DegenerateUpdate, Strategy, as_vector, power_of_two_scale, register
from learning.options import Options, PerCoordinatePositive, PerCoordinateReal

__all__ = ["FiniteDifference", "FDOptions"]


class FDOptions(Options):
    """Finite differences' hyperparameters (thesis §3.2.2.1, Algorithm 1)."""

    perturbation: PerCoordinatePositive
    """s, the half-width of the uniform perturbations delta theta ~ U(-s, s), per coordinate (thesis: 3.46 on the pendulum, 3.9 on the cart-pole); the constructor's second argument."""
    alpha: PerCoordinateReal = 0.1
    """alpha, the step along the least-squares gradient, per coordinate (thesis: 0.1 on the pendulum, 0.01 on the cart-pole)."""


@register
class FiniteDifference(Strategy):
    """Arguments: ``mean`` (theta_0), ``perturbation`` (s, a scalar or per coordinate),
    ``seed``, and the other options of :class:`FDOptions` as keywords."""

    name = "fd"
    Options = FDOptions
    spread = "perturbation"

    def __init__(self, mean, perturbation, *, seed=None, **options) -> None:
        s = as_vector("perturbation", perturbation, as_vector("mean", mean).size, positive=True)
        super().__init__(mean, s / np.sqrt(3.0), seed=seed, perturbation=s.tolist(), **options)

    @classmethod
    def spread_of_std(cls, sigma):
        return math.sqrt(3.0) * sigma  # U(-s, s) has standard deviation s / sqrt(3)

    @classmethod
    def _check_own_state(cls, c, s, h, d, out) -> dict:
        if not np.array_equal(out["sigma"], np.asarray(h["perturbation"]) / np.sqrt(3.0)):
            c.fail("$.state.sigma", "must be hyper.perturbation / sqrt(3)")
        return {}

    def _ask(self) -> np.ndarray:
        s = np.asarray(self.hyper["perturbation"])
        delta = self.rng.uniform(-s, s, size=(self.popsize, self.dim))
        return np.vstack([self.state["mean"], self.state["mean"] + delta])

    def _check_rows(self, thetas) -> None:
        if len(thetas) != self.popsize + 1:
            raise ValueError(f"thetas must be the {self.popsize + 1} rows ask() returned (the centre first), got {len(thetas)}")

    def gradient(self, thetas, returns) -> np.ndarray:
        dtheta = thetas[1:] - thetas[0]
        dR = returns[1:] - returns[0]
        if not (np.all(np.isfinite(dtheta)) and np.all(np.isfinite(dR))):  # LAPACK would fail on them
            raise DegenerateUpdate("the perturbations or return differences overflowed")
        g, *_ = np.linalg.lstsq(dtheta, dR, rcond=None)
        return g

    def _tell(self, thetas, returns) -> dict:
        s = power_of_two_scale(returns)  # 1.0 unless |R| > 2**480
        self.state["mean"] = self.state["mean"] + np.asarray(self.hyper["alpha"]) * self.gradient(thetas, returns * s) / s
        return {}
