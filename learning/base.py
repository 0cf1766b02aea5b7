"""The ask/tell contract every strategy follows, and exact save/restore.

A strategy searches a distribution over parameter vectors ``theta`` (shape ``(d,)``)
to **maximize** the expected return:

* ``ask() -> thetas`` of shape ``(popsize, d)``;
* ``tell(thetas, returns) -> info`` updates the state from the evaluated batch and
  returns a dict describing the update (always ``iteration`` and ``discarded``, plus
  ``degenerate`` with a reason when the batch could not move the distribution; a batch
  with a non-finite return never reaches the update rule);
* ``stop() -> list[str]``: the reasons to stop (empty while the search should go on);
* ``mean`` and ``sigma``: the current search distribution's centre and spread.

Hyperparameters (``self.hyper``, a plain dict of numbers and strings fixed at
construction) are kept apart from the state (``self.state``, a dict of numpy arrays and
numbers that ``tell`` changes). ``save(path)`` writes both, the random generator's
state included, as JSON; ``Strategy.load(path)`` rebuilds the strategy so that it
continues exactly as the uninterrupted one would (floats round-trip exactly through
JSON's shortest repr). No pickle anywhere: a saved file is data.

Randomness comes only from ``self.rng`` (a ``numpy.random.Generator``), made from
``seed`` (an int, or a Generator to share).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Strategy", "as_vector", "make_rng", "STRATEGIES"]

#: name -> class, filled by each strategy module (for loading and for scenario files).
STRATEGIES: dict[str, type["Strategy"]] = {}


def make_rng(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return np.random.Generator(np.random.PCG64(seed))
    raise ValueError(f"seed must be an int, None or a numpy Generator, got {seed!r}")


def as_vector(name: str, value, d: int | None = None, positive: bool = False) -> np.ndarray:
    v = np.array(value, dtype=float, ndmin=1)
    if v.ndim != 1:
        raise ValueError(f"{name} must be a vector, got shape {v.shape}")
    if d is not None:
        if v.size == 1:
            v = np.full(d, v[0])
        elif v.size != d:
            raise ValueError(f"{name} must have {d} entries, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    if positive and np.any(v <= 0):
        raise ValueError(f"{name} must be > 0")
    return v


def _encode(value: Any):
    if isinstance(value, np.ndarray):
        return {"__array__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, dict):
        return {k: _encode(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode(v) for v in value]
    return value


def _decode(value: Any):
    if isinstance(value, dict):
        if "__array__" in value:
            return np.array(value["__array__"], dtype=value["dtype"])
        return {k: _decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v) for v in value]
    return value


class Strategy:
    """Base class: subclasses implement ``_ask`` and ``_tell`` and set ``name``."""

    name = "strategy"

    def __init__(self, mean, sigma, popsize: int, seed=None, max_iterations: int | None = None, **hyper) -> None:
        mean = as_vector("mean", mean)
        sigma = as_vector("sigma", sigma, mean.size, positive=True)
        if int(popsize) != popsize or popsize < 2:
            raise ValueError(f"popsize must be an integer >= 2, got {popsize!r}")
        self.rng = make_rng(seed)
        self.hyper: dict[str, Any] = {"popsize": int(popsize), "max_iterations": max_iterations, **hyper}
        self.state: dict[str, Any] = {"mean": mean.copy(), "sigma": sigma.copy(), "iteration": 0, "best_return": -math.inf}
        self.history: list[dict] = []
        self._init_state()

    # -- to override -------------------------------------------------------------
    def _init_state(self) -> None:
        return None

    def _ask(self) -> np.ndarray:
        raise NotImplementedError

    def _gaussian_batch(self) -> np.ndarray:
        """``popsize`` draws from N(mean, diag sigma^2)."""
        return self.state["mean"] + self.state["sigma"] * self.rng.standard_normal((self.popsize, self.dim))

    def _tell(self, thetas: np.ndarray, returns: np.ndarray) -> dict:
        raise NotImplementedError

    # -- the contract ------------------------------------------------------------
    @property
    def dim(self) -> int:
        return int(self.state["mean"].size)

    @property
    def popsize(self) -> int:
        return int(self.hyper["popsize"])

    @property
    def mean(self) -> np.ndarray:
        return self.state["mean"].copy()

    @property
    def sigma(self) -> np.ndarray:
        return self.state["sigma"].copy()

    def ask(self) -> np.ndarray:
        return self._ask()

    def tell(self, thetas, returns) -> dict:
        thetas = np.array(thetas, dtype=float, ndmin=2)
        returns = np.array(returns, dtype=float, ndmin=1)
        if thetas.shape[1] != self.dim:
            raise ValueError(f"thetas must have {self.dim} columns, got shape {thetas.shape}")
        if returns.shape != (len(thetas),):
            raise ValueError(f"returns must have shape ({len(thetas)},), got {returns.shape}")
        finite = np.isfinite(returns)
        if finite.any():
            self.state["best_return"] = max(self.state["best_return"], float(returns[finite].max()))
        if finite.all():
            info = self._tell(thetas, returns)
        else:  # one NaN would poison every update rule: keep the distribution, say so
            info = {"degenerate": "non-finite returns: distribution kept", "discarded": len(returns)}
        self.state["iteration"] += 1
        info = {"iteration": self.state["iteration"], "discarded": 0, **info}
        self.history.append(info)
        return info

    def stop(self) -> list[str]:
        reasons = []
        max_it = self.hyper.get("max_iterations")
        if max_it is not None and self.state["iteration"] >= max_it:
            reasons.append(f"max_iterations: {self.state['iteration']} >= {max_it}")
        if not np.all(np.isfinite(self.state["mean"])) or not np.all(np.isfinite(self.state["sigma"])):
            reasons.append("non-finite distribution")
        tol = self.hyper.get("sigma_tol")
        if tol is not None and np.all(self.state["sigma"] <= tol):
            reasons.append(f"sigma_tol: every sigma <= {tol}")
        return reasons

    # -- persistence -------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "strategy": self.name,
            "hyper": _encode(self.hyper),
            "state": _encode(self.state),
            "rng": _encode(self.rng.bit_generator.state),
            "history": _encode(self.history),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def from_dict(cls, data: dict) -> "Strategy":
        name = data.get("strategy")
        klass = STRATEGIES.get(name)
        if klass is None:
            raise ValueError(f"unknown strategy {name!r} (known: {', '.join(sorted(STRATEGIES))})")
        if cls is not Strategy and klass is not cls:
            raise ValueError(f"saved strategy is {name!r}, not {cls.name!r}")
        obj = klass.__new__(klass)
        try:
            obj.hyper = _decode(data["hyper"])
            obj.state = _decode(data["state"])
            obj.history = _decode(data.get("history", []))
            rng_state = _decode(data["rng"])
            if rng_state.get("bit_generator") not in ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937"):
                raise ValueError(f"unknown bit generator {rng_state.get('bit_generator')!r}")
            bitgen = getattr(np.random, rng_state["bit_generator"])()
            bitgen.state = rng_state
            mean = as_vector("state.mean", obj.state["mean"])
            as_vector("state.sigma", obj.state["sigma"], mean.size, positive=True)
            if int(obj.hyper["popsize"]) < 2:
                raise ValueError("hyper.popsize must be >= 2")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"not a valid saved {name} strategy: {exc}") from None
        obj.rng = np.random.Generator(bitgen)
        obj._restore()
        return obj

    def _restore(self) -> None:
        return None

    @classmethod
    def load(cls, path: str | Path) -> "Strategy":
        return cls.from_dict(json.loads(Path(path).read_text()))


def register(cls):
    STRATEGIES[cls.name] = cls
    return cls
