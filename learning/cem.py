r"""CEM: the cross-entropy method (Rubinstein 1999; de Boer et al., Ann. OR 134, 2005),
the thesis's named peer, over a diagonal Gaussian.

The ``k`` best samples (the elite, default N/2) are weighted equally:

    eta'   = (1 - a) eta   + a mean(elite)
    sigma' = (1 - a) sigma + a std(elite) + noise

with smoothing ``a`` (1 = plain CEM) and an optional additive ``noise`` on sigma
(Szita & Lorincz 2006) against premature collapse.
"""

from __future__ import annotations

import numpy as np

from learning.base import Strategy, register

__all__ = ["CEM"]


@register
class CEM(Strategy):
    name = "cem"

    def __init__(self, mean, sigma, popsize: int = 20, k: int | None = None, smoothing: float = 1.0, noise: float = 0.0, sigma_floor: float = 1e-10, seed=None, max_iterations=None, sigma_tol=None) -> None:
        k = popsize // 2 if k is None else int(k)
        if not 1 <= k <= popsize:
            raise ValueError(f"k must lie in [1, popsize], got {k}")
        if not 0 < smoothing <= 1:
            raise ValueError(f"smoothing must lie in (0, 1], got {smoothing!r}")
        super().__init__(mean, sigma, popsize, seed, max_iterations, k=k, smoothing=float(smoothing), noise=float(noise), sigma_floor=float(sigma_floor), sigma_tol=sigma_tol)

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def _tell(self, thetas, returns) -> dict:
        elite = thetas[np.argsort(-returns, kind="stable")[: self.hyper["k"]]]
        a = self.hyper["smoothing"]
        self.state["mean"] = (1 - a) * self.state["mean"] + a * elite.mean(axis=0)
        sd = (1 - a) * self.state["sigma"] + a * elite.std(axis=0) + self.hyper["noise"]
        self.state["sigma"] = np.maximum(sd, self.hyper["sigma_floor"])
        return {"discarded": len(returns) - self.hyper["k"]}
