r"""CMA-ES (Hansen & Ostermeier, ECJ 9(2), 2001) through pycma, behind the same API.

pycma is an optional dependency (``pip install cma``); constructing :class:`CMAES`
without it raises ``ImportError`` with the install command. pycma minimizes, so the
returns are negated on the way in. ``sigma`` (a vector) becomes pycma's ``sigma0 =
max(sigma)`` with ``CMA_stds = sigma / sigma0``.

Saving: pycma's state is an object graph that only pickle can write, and phonebots
writes no pickles, so :meth:`CMAES.save` raises ``NotImplementedError``; restart a
CMA-ES run from its mean and sigma instead.

``tell`` needs ``popsize`` rows. Each update is a transaction over pycma's object too:
when pycma fails on a batch (its own assertions, e.g. on thetas of 1e300) or leaves a
non-finite mean, step size or covariance, the pycma object from before the batch is
put back and the batch is degenerate (:mod:`learning.base`).
"""

from __future__ import annotations

import copy

import numpy as np

from learning.base import DegenerateUpdate, Strategy, register
from learning.options import SigmaTolOptions

__all__ = ["CMAES"]


@register
class CMAES(Strategy):
    name = "cmaes"
    #: popsize, max_iterations and sigma_tol; pycma's own options keep pycma's defaults
    Options = SigmaTolOptions

    def __init__(self, mean, sigma, *, seed=None, **options) -> None:
        try:
            import cma
        except ImportError:
            raise ImportError("CMAES needs pycma: pip install cma") from None
        super().__init__(mean, sigma, seed=seed, **options)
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

    savable = False

    def _ask(self) -> np.ndarray:
        return np.array(self._es.ask())

    def _check_rows(self, thetas) -> None:
        if len(thetas) != self.popsize:
            raise ValueError(f"thetas must be the {self.popsize} rows ask() returned, got {len(thetas)}")

    def _tell(self, thetas, returns) -> dict:
        try:
            self._es.tell(list(thetas), (-returns).tolist())
        except (AssertionError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            raise DegenerateUpdate(f"pycma failed on the batch ({type(exc).__name__}: {exc})") from None
        es = self._es
        internal = [np.asarray(es.mean, dtype=float), np.asarray(es.sigma, dtype=float), np.asarray(es.sm.variances, dtype=float)]
        if getattr(es.sm, "C", None) is not None:
            internal.append(np.asarray(es.sm.C, dtype=float))
        if not all(np.all(np.isfinite(a)) for a in internal) or not es.sigma > 0:
            raise DegenerateUpdate("pycma's mean, step size or covariance is not finite")
        self.state["mean"] = np.array(es.mean, dtype=float)
        self.state["sigma"] = es.sigma * np.sqrt(np.array(es.sm.variances, dtype=float))
        return {}

    def _snapshot(self):
        return super()._snapshot(), copy.deepcopy(self._es)

    def _rollback(self, saved) -> None:
        state, self._es = saved
        super()._rollback(state)

    def save(self, path) -> None:
        raise NotImplementedError("CMAES state lives in pycma objects that only pickle can save; restart from mean and sigma")

    def to_dict(self) -> dict:
        raise NotImplementedError("CMAES state lives in pycma objects that only pickle can save; restart from mean and sigma")
