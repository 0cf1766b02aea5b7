r"""Episodic PoWER: Policy learning by Weighting Exploration with the Returns (Kober &
Peters, NIPS 2008 / MLJ 84, 2011; thesis §3.2.3.2, Algorithm 6), with exploration in
parameter space (one ``eps ~ N(0, diag sigma^2)`` per episode, so ``W(x)`` is the
identity).

PoWER keeps the best rollouts seen so far ("importance sampling": reweight rollouts,
discard low-importance ones, Algorithm 6 line 7): a memory of the ``k`` best
``(theta, R)`` over all iterations. With ``eps_j = theta_j - eta`` over that memory:

    eta'   = eta + sum_j R_j eps_j / sum_j R_j
    sigma' = sqrt( sum_j R_j eps_j^2 / sum_j R_j )

Returns must be positive (the EM weights); samples with ``R <= 0`` get weight 0. The
update is independent of the returns' scale: returns beyond 2**480 in magnitude are
scaled by a power of two before weighting (exact; smaller returns give the plain
result), so ``sum_j R_j`` never overflows.
"""

from __future__ import annotations

import numpy as np

from typing import ClassVar

from pydantic import Field

from learning.base import Strategy, power_of_two_scale, register
from learning.options import MAX_COUNT, GaussianOptions, Int

__all__ = ["PoWER", "PoWEROptions"]


class PoWEROptions(GaussianOptions):
    """PoWER's hyperparameters (thesis §3.2.3.2, Algorithm 6)."""

    half_popsize: ClassVar[tuple[str, ...]] = ("k",)

    k: Int | None = Field(None, ge=1, le=MAX_COUNT)
    """the best rollouts kept over all iterations, in rollouts (None: N/2; Algorithm 6, line 7)."""


@register
class PoWER(Strategy):
    name = "power"
    Options = PoWEROptions

    _state_keys = ("memory_thetas", "memory_returns")

    @classmethod
    def _check_own_state(cls, c, s, h, d, out) -> dict:
        T = c.array(s["memory_thetas"], "$.state.memory_thetas", (None, d))
        if len(T) > h["k"]:
            c.fail("$.state.memory_thetas", f"holds {len(T)} rollouts, more than k = {h['k']}")
        return {"memory_thetas": T, "memory_returns": c.array(s["memory_returns"], "$.state.memory_returns", (len(T),))}

    def _init_state(self) -> None:
        self.state["memory_thetas"] = np.zeros((0, self.dim))
        self.state["memory_returns"] = np.zeros(0)

    def _ask(self) -> np.ndarray:
        return self._gaussian_batch()

    def _tell(self, thetas, returns) -> dict:
        n_before = len(self.state["memory_returns"])
        T = np.vstack([self.state["memory_thetas"], thetas])
        R = np.concatenate([self.state["memory_returns"], returns])
        keep = np.argsort(-R, kind="stable")[: self.hyper["k"]]
        discarded = len(returns) - int(np.sum(keep >= n_before))  # current samples left out
        T, R = T[keep], R[keep]
        self.state["memory_thetas"], self.state["memory_returns"] = T, R
        w = np.maximum(R * power_of_two_scale(R), 0.0)  # the scale is 1.0 unless |R| > 2**480
        if w.sum() <= 0:
            return {"degenerate": "no positive return in memory: distribution kept", "discarded": len(returns)}
        eps = T - self.state["mean"]
        self.state["mean"] = self.state["mean"] + (w[:, None] * eps).sum(axis=0) / w.sum()
        self.state["sigma"] = np.maximum(np.sqrt((w[:, None] * eps**2).sum(axis=0) / w.sum()), self.hyper["sigma_floor"])
        return {"discarded": discarded}
