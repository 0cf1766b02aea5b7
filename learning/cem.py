r"""CEM: the cross-entropy method (Rubinstein 1999; de Boer et al., Ann. OR 134, 2005),
the thesis's named peer, over a diagonal Gaussian.

The ``k`` best samples (the elite, default N/2) are weighted equally:

    eta'   = (1 - a) eta   + a mean(elite)
    sigma' = (1 - a) sigma + a std(elite) + noise

with smoothing ``a`` (1 = plain CEM) and an optional additive ``noise`` on sigma
(Szita & Lorincz 2006) against premature collapse.

The elite's mean and std are computed on the elite scaled by a power of two when its
entries exceed 2**480 (:func:`learning.base.power_of_two_scale`; exact, so smaller thetas
give the plain result), which keeps the std of huge thetas from overflowing.
"""

from __future__ import annotations

import numpy as np

from learning.base import LIMIT, Strategy, power_of_two_scale, register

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

    _hyper_keys = ("k", "smoothing", "noise", "sigma_floor", "sigma_tol")

    @classmethod
    def _check_own_hyper(cls, c, h, d, popsize) -> dict:
        return {
            "k": c.integer(h["k"], "$.hyper.k", 1, popsize),
            "smoothing": c.real(h["smoothing"], "$.hyper.smoothing", hi=1.0, above=0.0),
            "noise": c.real(h["noise"], "$.hyper.noise", 0.0, LIMIT),
        }

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def _tell(self, thetas, returns) -> dict:
        elite = thetas[np.argsort(-returns, kind="stable")[: self.hyper["k"]]]
        a = self.hyper["smoothing"]
        s = power_of_two_scale(elite)  # 1.0 unless |theta| > 2**480
        self.state["mean"] = (1 - a) * self.state["mean"] + a * ((elite * s).mean(axis=0) / s)
        sd = (1 - a) * self.state["sigma"] + a * ((elite * s).std(axis=0) / s) + self.hyper["noise"]
        self.state["sigma"] = np.maximum(sd, self.hyper["sigma_floor"])
        return {"discarded": len(returns) - len(elite)}
