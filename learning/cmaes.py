r"""CMA-ES (Hansen & Ostermeier, ECJ 9(2), 2001) through pycma, behind the same API.

pycma is an optional dependency (``pip install cma``); constructing :class:`CMAES`
without it raises ``ImportError`` with the install command. pycma minimizes, so the
returns are negated on the way in. ``sigma`` (a vector) becomes pycma's ``sigma0 =
max(sigma)`` with ``CMA_stds = sigma / sigma0``.

Saving: pycma's state is an object graph that only pickle can write, and phonebots
writes no pickles, so :meth:`CMAES.save` raises ``NotImplementedError``; restart a
CMA-ES run from its mean and sigma instead.
"""

from __future__ import annotations

import numpy as np

from learning.base import Strategy, register

__all__ = ["CMAES"]


@register
class CMAES(Strategy):
    name = "cmaes"

    def __init__(self, mean, sigma, popsize: int = 20, seed=None, max_iterations=None, sigma_tol=None) -> None:
        try:
            import cma
        except ImportError:
            raise ImportError("CMAES needs pycma: pip install cma") from None
        super().__init__(mean, sigma, popsize, seed, max_iterations, sigma_tol=sigma_tol)
        s0 = float(self.state["sigma"].max())
        opts = {
            "popsize": self.popsize,
            "seed": int(self.rng.integers(1, 2**31 - 1)),
            "CMA_stds": (self.state["sigma"] / s0).tolist(),
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        }
        self._es = cma.CMAEvolutionStrategy(self.state["mean"].tolist(), s0, opts)

    def _ask(self) -> np.ndarray:
        return np.array(self._es.ask())

    def _tell(self, thetas, returns) -> dict:
        self._es.tell(list(thetas), (-returns).tolist())
        self.state["mean"] = np.array(self._es.mean)
        self.state["sigma"] = self._es.sigma * np.sqrt(np.array(self._es.sm.variances))
        return {}

    def save(self, path) -> None:
        raise NotImplementedError("CMAES state lives in pycma objects that only pickle can save; restart from mean and sigma")

    def to_dict(self) -> dict:
        raise NotImplementedError("CMAES state lives in pycma objects that only pickle can save; restart from mean and sigma")
