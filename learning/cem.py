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

from typing import ClassVar

from pydantic import Field, model_validator

from learning.base import Strategy, power_of_two_scale, register
from learning.options import LIMIT, GaussianOptions, Int, Real

__all__ = ["CEM", "CEMOptions"]


class CEMOptions(GaussianOptions):
    """CEM's hyperparameters (de Boer et al. 2005; Szita & Lorincz 2006)."""

    half_popsize: ClassVar[tuple[str, ...]] = ("k",)

    k: Int | None = Field(None, ge=1)
    """the elite, in samples, at most N (None: N/2)."""
    smoothing: Real = Field(1.0, gt=0.0, le=1.0)
    """a, the step from the old distribution to the elite's (1: plain CEM)."""
    noise: Real = Field(0.0, ge=0.0, le=LIMIT)
    """added to sigma at every update, in the parameters' units, against premature collapse (Szita & Lorincz 2006)."""

    @model_validator(mode="after")
    def _elite(self):
        self._at_most_popsize("k")
        return self


@register
class CEM(Strategy):
    name = "cem"
    Options = CEMOptions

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
