r"""Finite differences (thesis §3.2.2.1, Algorithm 1; Peters & Schaal 2008).

A single parameter vector ``theta`` is perturbed with ``delta theta ~ U(-s, s)`` per
coordinate. ``ask`` returns ``theta`` itself (row 0) followed by the N perturbed vectors;
with ``dR_n = R(theta + delta theta_n) - R(theta)`` the least-squares gradient is

    grad = (dTheta' dTheta)^{-1} dTheta' dR,        theta <- theta + alpha grad

(``alpha`` per coordinate, as the thesis's per-parameter rates for the balancer).
``mean`` is ``theta``; ``sigma`` reports the perturbation's standard deviation s/sqrt(3).
"""

from __future__ import annotations

import numpy as np

from learning.base import Strategy, as_vector, register

__all__ = ["FiniteDifference"]


@register
class FiniteDifference(Strategy):
    name = "fd"

    def __init__(
        self,
        mean,
        perturbation,
        popsize: int = 20,
        alpha=0.1,
        seed=None,
        max_iterations: int | None = None,
    ) -> None:
        d = as_vector("mean", mean).size
        s = as_vector("perturbation", perturbation, d, positive=True)
        super().__init__(
            mean, s / np.sqrt(3.0), popsize, seed, max_iterations, perturbation=s.tolist(), alpha=as_vector("alpha", alpha, d).tolist()
        )

    def _ask(self) -> np.ndarray:
        s = np.asarray(self.hyper["perturbation"])
        delta = self.rng.uniform(-s, s, size=(self.popsize, self.dim))
        return np.vstack([self.state["mean"], self.state["mean"] + delta])

    def gradient(self, thetas, returns) -> np.ndarray:
        dtheta = thetas[1:] - thetas[0]
        dR = returns[1:] - returns[0]
        g, *_ = np.linalg.lstsq(dtheta, dR, rcond=None)
        return g

    def _tell(self, thetas, returns) -> dict:
        if len(thetas) != self.popsize + 1:
            raise ValueError(f"FiniteDifference.tell needs the {self.popsize + 1} rows ask() returned")
        self.state["mean"] = self.state["mean"] + np.asarray(self.hyper["alpha"]) * self.gradient(thetas, returns)
        return {}
