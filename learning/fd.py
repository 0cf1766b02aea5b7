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

import numpy as np

from learning.base import DegenerateUpdate, Strategy, as_vector, power_of_two_scale, register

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

    _hyper_keys = ("perturbation", "alpha")

    @classmethod
    def _check_own_hyper(cls, c, h, d, popsize) -> dict:
        return {
            "perturbation": c.vector(h["perturbation"], "$.hyper.perturbation", d, above=0.0),
            "alpha": c.vector(h["alpha"], "$.hyper.alpha", d),
        }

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
