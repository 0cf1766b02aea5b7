"""The ask/tell contract every strategy follows, and exact save/restore.

A strategy searches a distribution over parameter vectors ``theta`` (shape ``(d,)``)
to **maximize** the expected return:

* ``ask() -> thetas`` of shape ``(popsize, d)``;
* ``tell(thetas, returns) -> info`` updates the state from the evaluated batch and
  returns a dict describing the update (always ``iteration`` and ``discarded``, plus
  ``degenerate`` with a reason when the batch could not move the distribution);
* ``stop() -> list[str]``: the reasons to stop (empty while the search should go on);
* ``mean`` and ``sigma``: the current search distribution's centre and spread.

What ``tell`` accepts: ``thetas`` a 2-D array of real numbers (ints or floats -- not
bools, complex numbers, strings or objects) with ``d`` columns and at least one row,
``returns`` one real number per row, everything finite, and the rows as the strategy
needs them (FD: the ``popsize + 1`` rows of ``ask``; symmetric PGPE: mirrored pairs;
CMA-ES: ``popsize`` rows). Anything else raises ValueError naming the argument, and the
state is untouched.

A valid batch reaches the update rule as a transaction: when the state the update
gives is not usable -- a non-finite number, sigma <= 0, a covariance that is not
symmetric positive definite, a mean, sigma or covariance entry beyond ``LIMIT`` =
1e300 in magnitude (so that ``ask``'s samples stay finite) -- the previous state is
kept and ``degenerate`` names the field. Where rescaling by a power of two avoids an
overflow it is done first (:func:`power_of_two_scale`: returns, and CEM's and EPHE's
thetas, beyond 2**480 in magnitude); a power of two scales exactly, and inputs below
2**480 are not touched, so their results are bit-identical to the plain formulas.

Hyperparameters are declared once per strategy, as a frozen pydantic model
(``Strategy.Options``, :mod:`learning.options`: types, defaults, bounds and a line of
meaning each); the constructor takes them as keyword options checked against it (an
unknown one is a TypeError listing the options), and keeps them as ``self.hyper``, a
plain dict of numbers and strings fixed at construction (per-coordinate options as
lists of ``d`` numbers, None defaults that stand for N/2 resolved), apart from the state (``self.state``, a dict of numpy arrays and
numbers that ``tell`` changes). ``save(path)`` writes both, the random generator's
state included, as JSON; ``Strategy.load(path)`` rebuilds the strategy so that it
continues exactly as the uninterrupted one would (floats round-trip exactly through
JSON's shortest repr; ``best_return`` before the first return, -inf, is saved as
null). No pickle anywhere: a saved file is data.

A saved file is untrusted input: ``load`` parses it with :func:`untrusted.loads`
(bounded size, depth and integers, finite numbers, no repeated keys) and ``from_dict``
checks every field -- type, shape, finiteness and range of the hyperparameters, the
state (the same checks ``tell`` applies to the state an update gives), the random
generator's state and the history -- raising ValueError that names the file and the
field's JSON path (``$.state.sigma[1]``). A file that loads works in ``ask`` and ``tell``.

Randomness comes only from ``self.rng`` (a ``numpy.random.Generator``), made from
``seed`` (an int, or a Generator to share); ``tell`` draws nothing from it.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pydantic import ValidationError

from learning.generators import generator_from_dict, generator_to_dict
from learning.options import LIMIT, MAX_COUNT, Options, problems
from untrusted import UntrustedError, check_tree, loads

__all__ = ["Strategy", "as_vector", "make_rng", "power_of_two_scale", "DegenerateUpdate", "STRATEGIES", "register"]

#: name -> class, filled by each strategy module's ``@register`` (for loading and for
#: scenario files, whose ``strategy`` names are these keys)
STRATEGIES: dict[str, type["Strategy"]] = {}

#: the largest batch, popsize * d numbers (512 MiB of float64)
MAX_ELEMENTS = 2**26
#: the largest saved file (128 MiB: FEM's covariance for d = 1000 is about 20 MiB)
MAX_FILE_BYTES = 1 << 27
_RNG_INT = 2**128  # PCG64's state and increment are 128-bit integers
_SCALE_ABOVE = 2.0**480  # sums of 2**26 squares of numbers up to 2**481 stay finite


class DegenerateUpdate(Exception):
    """Raised inside ``_tell`` when a valid batch cannot move the distribution: the
    previous state is kept and the message becomes the ``degenerate`` reason."""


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


def power_of_two_scale(*arrays) -> float:
    """A power of two ``s`` with ``max |x| * s <= 2**480`` over the (finite) arrays;
    exactly 1.0 when every entry is within 2**480 already.

    Multiplying by a power of two is exact (short of underflow), so an update computed
    on ``x * s`` and scaled back by ``1 / s`` equals the plain one wherever the plain one
    does not overflow, and stays finite where it would."""
    m = 0.0
    for a in arrays:
        a = np.asarray(a, dtype=float)
        if a.size:
            m = max(m, float(np.max(np.abs(a))))
    if not (m > _SCALE_ABOVE and math.isfinite(m)):
        return 1.0
    return math.ldexp(1.0, 480 - math.frexp(m)[1])


def _real_array(name: str, value) -> np.ndarray:
    """``value`` as a float64 array, or ValueError if it is not an array of real numbers."""
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nesting
        raise ValueError(f"{name} must be an array of real numbers ({exc})") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers (ints or floats), got dtype {a.dtype}")
    return a.astype(float)  # a copy: the caller's array is never kept or changed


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


def _short(v) -> str:
    text = repr(v) if not isinstance(v, (dict, list)) else type(v).__name__
    return text if len(text) <= 60 else text[:57] + "..."


def _kind(v) -> str:
    return "null" if v is None else type(v).__name__


class Check:
    """Checks of one strategy's fields, shared by ``from_dict`` (saved JSON: arrays are
    ``{"__array__": [...], "dtype": "float64"}``) and by ``tell`` and the constructor
    (in memory: numpy arrays). Every failure is an :class:`UntrustedError` naming the
    field's JSON path; the checks return the decoded values."""

    def __init__(self, what: str) -> None:
        self.what = what

    def fail(self, path: str, reason: str):
        raise UntrustedError(self.what, path, reason)

    def keys(self, v, path: str, required, optional=()) -> dict:
        if not isinstance(v, dict):
            self.fail(path, f"must be an object, got {_kind(v)}")
        missing = [k for k in required if k not in v]
        if missing:
            self.fail(path, f"missing {', '.join(missing)}")
        unknown = [k for k in v if k not in required and k not in optional]
        if unknown:
            self.fail(path, f"unknown field {_short(unknown[0])} (allowed: {', '.join(list(required) + list(optional))})")
        return v

    def integer(self, v, path: str, lo: int, hi: int) -> int:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            self.fail(path, f"must be an integer, got {_short(v)}")
        v = int(v)
        if not lo <= v <= hi:
            self.fail(path, f"must lie in [{lo}, {hi}], got {_short(v)}")
        return v

    def real(self, v, path: str, lo: float = -LIMIT, hi: float = LIMIT, above: float | None = None) -> float:
        """A finite number in [lo, hi] (and > ``above`` if given); ints become floats."""
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            self.fail(path, f"must be a number, got {_short(v)}")
        x = float(v)
        if not math.isfinite(x):
            self.fail(path, f"must be finite, got {x!r}")
        if above is not None and not x > above:
            self.fail(path, f"must be > {above:g}, got {x!r}")
        if not lo <= x <= hi:
            self.fail(path, f"must lie in [{lo:g}, {hi:g}], got {x!r}")
        return x

    def choice(self, v, path: str, options) -> str:
        if not isinstance(v, str) or v not in options:
            self.fail(path, f"must be one of {', '.join(options)}, got {_short(v)}")
        return v

    def _row(self, v, path: str, n: int | None) -> None:
        if not isinstance(v, list):
            self.fail(path, f"must be a list of numbers, got {_kind(v)}")
        if n is not None and len(v) != n:
            self.fail(path, f"must have {n} entries, got {len(v)}")
        for i, x in enumerate(v):
            if type(x) is not float and type(x) is not int:
                self.fail(f"{path}[{i}]", f"must be a number, got {_short(x)}")

    def array(self, v, path: str, shape: tuple, *, bound: float = math.inf, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
        """A finite float64 array of ``shape`` (None: any length) with entries within
        ``±bound``, > 0 if ``positive``, >= 0 if ``nonnegative``."""
        if isinstance(v, np.ndarray):
            a = v
            if a.dtype != np.float64:
                self.fail(path, f"must hold float64 numbers, got dtype {a.dtype}")
        else:
            self.keys(v, path, ("__array__", "dtype"))
            if v["dtype"] != "float64":
                self.fail(f"{path}.dtype", f"must be 'float64', got {_short(v['dtype'])}")
            rows = v["__array__"]
            if len(shape) == 1:
                self._row(rows, path, shape[0])
                a = np.array(rows, dtype=float)
            else:
                if not isinstance(rows, list):
                    self.fail(path, f"must be a list of rows, got {_kind(rows)}")
                for i, row in enumerate(rows):
                    self._row(row, f"{path}[{i}]", shape[1])
                a = np.array(rows, dtype=float).reshape(len(rows), shape[1])
        if a.ndim != len(shape) or any(n is not None and m != n for m, n in zip(a.shape, shape)):
            want = "(" + ", ".join("n" if n is None else str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"
            self.fail(path, f"must have shape {want}, got {a.shape}")
        for bad, reason in (
            (~np.isfinite(a), "must be finite"),
            (np.abs(a) > bound, f"must lie in [-{bound:g}, {bound:g}]"),
            (a <= 0 if positive else None, "must be > 0"),
            (a < 0 if nonnegative else None, "must be >= 0"),
        ):
            if bad is not None and bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                self.fail(path + "".join(f"[{i}]" for i in idx), f"{reason}, got {float(a[idx])!r}")
        return a

    def uints(self, v, path: str, n: int, bits: int) -> np.ndarray:
        """``n`` unsigned ``bits``-bit integers saved as ``{"__array__": [...], "dtype": "uint<bits>"}``."""
        self.keys(v, path, ("__array__", "dtype"))
        if v["dtype"] != f"uint{bits}":
            self.fail(f"{path}.dtype", f"must be 'uint{bits}', got {_short(v['dtype'])}")
        vals = v["__array__"]
        if not isinstance(vals, list) or len(vals) != n:
            self.fail(path, f"must be a list of {n} integers")
        for i, x in enumerate(vals):
            self.integer(x, f"{path}[{i}]", 0, 2**bits - 1)
        return np.array(vals, dtype=f"uint{bits}")


# The layout of each bit generator's state: ("int", bits), ("uints", n, bits) or ("in", lo, hi).
_WORD = {"has_uint32": ("int", 1), "uinteger": ("int", 32)}
_BIT_GENERATORS = {
    "PCG64": {"state": {"state": ("int", 128), "inc": ("int", 128)}, **_WORD},
    "PCG64DXSM": {"state": {"state": ("int", 128), "inc": ("int", 128)}, **_WORD},
    "SFC64": {"state": {"state": ("uints", 4, 64)}, **_WORD},
    "Philox": {"state": {"counter": ("uints", 4, 64), "key": ("uints", 2, 64)}, "buffer": ("uints", 4, 64), "buffer_pos": ("in", 0, 4), **_WORD},
    "MT19937": {"state": {"key": ("uints", 624, 32), "pos": ("in", 0, 624)}},
}


def _rng_fields(c: Check, v, path: str, layout: dict) -> dict:
    c.keys(v, path, tuple(layout))
    out = {}
    for key, spec in layout.items():
        p = f"{path}.{key}"
        if isinstance(spec, dict):
            out[key] = _rng_fields(c, v[key], p, spec)
        elif spec[0] == "int":
            out[key] = c.integer(v[key], p, 0, 2 ** spec[1] - 1)
        elif spec[0] == "uints":
            out[key] = c.uints(v[key], p, spec[1], spec[2])
        else:
            out[key] = c.integer(v[key], p, spec[1], spec[2])
    return out


def _check_rng(c: Check, v) -> np.random.Generator:
    """The generator of a saved ``bit_generator.state`` (checked field by field, then
    set and read back unchanged)."""
    if not isinstance(v, dict):
        c.fail("$.rng", f"must be an object, got {_kind(v)}")
    name = c.choice(v.get("bit_generator"), "$.rng.bit_generator", tuple(_BIT_GENERATORS))
    state = {"bit_generator": name, **_rng_fields(c, {k: x for k, x in v.items() if k != "bit_generator"}, "$.rng", _BIT_GENERATORS[name])}
    bitgen = getattr(np.random, name)()
    try:
        bitgen.state = state
    except (ValueError, TypeError, OverflowError) as exc:
        c.fail("$.rng", f"refused by numpy's {name}: {exc}")
    if _encode(bitgen.state) != v:
        c.fail("$.rng", f"numpy's {name} reads this state back differently")
    return np.random.Generator(bitgen)


def _check_history(c: Check, v) -> list[dict]:
    if not isinstance(v, list):
        c.fail("$.history", f"must be a list, got {_kind(v)}")
    out = []
    for i, entry in enumerate(v):
        p = f"$.history[{i}]"
        if not isinstance(entry, dict):
            c.fail(p, f"must be an object, got {_kind(entry)}")
        for key, x in entry.items():
            if not (x is None or isinstance(x, (str, bool, int, float))):
                c.fail(f"{p}[{json.dumps(key)}]", f"must be a number, text, bool or null, got {_kind(x)}")
        c.integer(entry.get("iteration"), f"{p}.iteration", 1, MAX_COUNT)
        c.integer(entry.get("discarded"), f"{p}.discarded", 0, MAX_COUNT)
        out.append(dict(entry))
    return out


class Strategy:
    """Base class: subclasses implement ``_ask`` and ``_tell``, set ``name``, declare
    their hyperparameters as ``Options`` (a subclass of :class:`learning.options.Options`)
    and their state fields (``_state_keys``, checked by ``_check_own_state``)."""

    name = "strategy"
    #: the hyperparameters: the keyword options of the constructor
    Options: type[Options] = Options
    #: the constructor's second argument, the initial spread: ``sigma`` (standard
    #: deviations), or an option of the strategy's own (FD's ``perturbation``)
    spread = "sigma"
    #: the subclass's state fields beyond mean, sigma, iteration and best_return
    _state_keys: tuple[str, ...] = ()
    #: False where sigma only reports the spread (FEM: sqrt(diag Sigma), may reach 0)
    _sigma_positive = True
    #: False where the state cannot be written as JSON (CMA-ES)
    savable = True

    def __init__(self, mean, sigma, *, seed=None, **options) -> None:
        mean = as_vector("mean", mean)
        sigma = as_vector("sigma", sigma, mean.size, positive=True)
        unknown = [k for k in options if k not in self.Options.model_fields]
        if unknown:
            raise TypeError(f"{type(self).__name__} got an unknown option {unknown[0]!r} (options: {', '.join(self.Options.model_fields)})")
        c = Check(f"{type(self).__name__} arguments")
        self.hyper: dict[str, Any] = self._check_hyper(c, options, mean.size, complete=False)
        self.rng = make_rng(seed)
        self.state: dict[str, Any] = {"mean": mean.copy(), "sigma": sigma.copy(), "iteration": 0, "best_return": -math.inf}
        self.history: list[dict] = []
        self._init_state()
        self._check_state(c, self.state, self.hyper, self.dim)

    @classmethod
    def spread_of_std(cls, sigma: np.ndarray) -> np.ndarray:
        """The constructor's second argument that gives a search distribution of
        standard deviations ``sigma`` (for FD: the half-width sqrt(3) sigma)."""
        return sigma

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

    def _check_rows(self, thetas: np.ndarray) -> None:
        """ValueError when the batch is not the kind of batch ``ask`` gives, where the
        update needs that (row count, mirrored pairs)."""
        return None

    @classmethod
    def _check_own_state(cls, c: Check, s: dict, h: dict, d: int, out: dict) -> dict:
        """The subclass's state fields, checked and decoded (``out`` holds the common ones)."""
        return {}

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

    def check_batch(self, thetas, returns) -> tuple[np.ndarray, np.ndarray]:
        """``(thetas, returns)`` as float64 arrays if ``tell`` accepts them, else ValueError
        naming the argument (see the module docstring)."""
        T = _real_array("thetas", thetas)
        if T.ndim != 2 or T.shape[1] != self.dim:
            raise ValueError(f"thetas must have shape (n, {self.dim}), one row per evaluated vector, got shape {T.shape}")
        if len(T) == 0:
            raise ValueError("thetas is an empty batch: tell needs at least one evaluated row")
        R = _real_array("returns", returns)
        if R.shape != (len(T),):
            raise ValueError(f"returns must have shape ({len(T)},), one per row of thetas, got {R.shape}")
        bad = ~np.isfinite(T)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"thetas must be finite: thetas[{', '.join(map(str, idx))}] is {float(T[idx])!r}")
        self._check_rows(T)
        return T, R

    def tell(self, thetas, returns) -> dict:
        thetas, returns = self.check_batch(thetas, returns)
        bad = np.flatnonzero(~np.isfinite(returns))
        if bad.size:  # an episode that blew up: one NaN would poison the update (docs/learning.md)
            return self._kept(f"non-finite return: returns[{int(bad[0])}] is {float(returns[bad[0]])!r}", returns)
        saved = self._snapshot()
        try:
            with np.errstate(all="ignore"):  # overflow is caught below, as a state check
                info = self._tell(thetas, returns)
                problem = self._state_problem()
        except DegenerateUpdate as exc:
            problem = str(exc)
        except np.linalg.LinAlgError as exc:
            problem = f"linear algebra failed ({exc})"
        except BaseException:
            self._rollback(saved)
            raise
        if problem is not None:
            self._rollback(saved)
            return self._kept(problem, returns)
        return self._record(info, returns)

    def _kept(self, problem: str, returns: np.ndarray) -> dict:
        """The iteration of a batch that leaves the distribution as it was."""
        return self._record({"degenerate": f"{problem}: distribution kept", "discarded": len(returns)}, returns)

    def _record(self, info: dict, returns: np.ndarray) -> dict:
        finite = returns[np.isfinite(returns)]
        if finite.size:
            self.state["best_return"] = max(self.state["best_return"], float(finite.max()))
        self.state["iteration"] += 1
        info = {"iteration": self.state["iteration"], "discarded": 0, **info}
        info = {k: v for k, v in info.items() if not (isinstance(v, float) and not math.isfinite(v))}
        self.history.append(info)
        return info

    def _snapshot(self):
        return copy.deepcopy(self.state)

    def _rollback(self, saved) -> None:
        self.state = saved

    def _state_problem(self) -> str | None:
        """What is wrong with the state an update gave (None: it may be kept)."""
        try:
            self._check_state(Check("state"), self.state, self.hyper, self.dim)
        except UntrustedError as exc:
            return f"update rejected, {exc.path.replace('$.', '', 1)} {exc.reason}"
        return None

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

    # -- validation ----------------------------------------------------------------
    @classmethod
    def _check_hyper(cls, c: Check, h, d: int, complete: bool = True) -> dict:
        """The hyperparameters ``h`` checked against ``Options`` (every field when
        ``complete``, as in a saved file; else the defaults fill in), as ``self.hyper``
        keeps them."""
        names = tuple(cls.Options.model_fields)
        c.keys(h, "$.hyper", names if complete else (), names)
        try:
            options = cls.Options.model_validate(h)
        except ValidationError as err:
            path, reason = problems(err)[0]
            c.fail(f"$.hyper.{path}" if path else "$.hyper", reason)
        out = options.resolved()
        rows = max(MAX_ELEMENTS // max(d, 1) - 1, 2)
        if out["popsize"] > rows:
            c.fail("$.hyper.popsize", f"must lie in [2, {rows}] for d = {d}, got {out['popsize']}")
        for name in cls.Options.per_coordinate():
            v = out[name]
            if isinstance(v, tuple) and len(v) != d:
                c.fail(f"$.hyper.{name}", f"must have {d} entries (or be one number), got {len(v)}")
            out[name] = [v] * d if isinstance(v, float) else list(v)
        return out

    @classmethod
    def _check_state(cls, c: Check, s, h: dict, d: int) -> dict:
        c.keys(s, "$.state", ("mean", "sigma", "iteration", "best_return") + cls._state_keys)
        if d < 1:
            c.fail("$.state.mean", "must have at least one entry")
        out = {
            "mean": c.array(s["mean"], "$.state.mean", (d,), bound=LIMIT),
            "sigma": c.array(s["sigma"], "$.state.sigma", (d,), bound=LIMIT, positive=cls._sigma_positive, nonnegative=True),
            "iteration": c.integer(s["iteration"], "$.state.iteration", 0, MAX_COUNT),
        }
        best = s["best_return"]
        if best is None or (isinstance(best, float) and best == -math.inf):  # no return yet
            out["best_return"] = -math.inf
        else:
            out["best_return"] = c.real(best, "$.state.best_return", -math.inf, math.inf)
        own = cls._check_own_state(c, s, h, d, out)
        out.update((k, own[k]) for k in cls._state_keys)
        return out

    # -- persistence -------------------------------------------------------------
    def to_dict(self) -> dict:
        state = _encode(self.state)
        if state["best_return"] == -math.inf:
            state["best_return"] = None  # JSON has no -inf
        return {
            "strategy": self.name,
            "hyper": _encode(self.hyper),
            "state": state,
            "rng": _encode(self.rng.bit_generator.state),
            "seed_seq": generator_to_dict(self.rng)["seed_seq"],  # for rng.spawn() after a load
            "history": _encode(self.history),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), allow_nan=False))

    @classmethod
    def from_dict(cls, data: dict, source: str | None = None) -> "Strategy":
        """The strategy ``to_dict`` gave, every field checked (see the module docstring);
        ValueError names ``source`` (a file) and the bad field. Top-level keys other than
        strategy, hyper, state, rng, seed_seq and history are left to the caller."""
        where = f" ({source})" if source else ""
        if not isinstance(data, dict):
            raise UntrustedError(f"not a saved strategy{where}", "$", f"must be an object, got {_kind(data)}")
        name = data.get("strategy")
        klass = STRATEGIES.get(name) if isinstance(name, str) else None
        if klass is None:
            raise ValueError(f"unknown strategy {_short(name)}{where} (known: {', '.join(sorted(STRATEGIES))})")
        if cls is not Strategy and klass is not cls:
            raise ValueError(f"saved strategy is {name!r}, not {cls.name!r}{where}")
        c = Check(f"not a valid saved {name} strategy{where}")
        if not klass.savable:
            c.fail("$.strategy", f"{name} strategies cannot be saved or loaded")
        for key in ("hyper", "state", "rng"):
            if key not in data:
                c.fail("$", f"missing {key}")
        history = data.get("history", [])
        for key, value in (("hyper", data["hyper"]), ("state", data["state"]), ("rng", data["rng"]), ("history", history)):
            check_tree(value, c.what, max_int=_RNG_INT, path=f"$.{key}")
        state = data["state"]
        if not isinstance(state, dict):
            c.fail("$.state", f"must be an object, got {_kind(state)}")
        if "mean" not in state:
            c.fail("$.state", "missing mean")
        d = len(c.array(state["mean"], "$.state.mean", (None,), bound=LIMIT))
        obj = klass.__new__(klass)
        obj.hyper = klass._check_hyper(c, data["hyper"], d)
        obj.state = klass._check_state(c, state, obj.hyper, d)
        obj.history = _check_history(c, history)
        obj.rng = _check_rng(c, data["rng"])
        if data.get("seed_seq") is not None:  # files from before seed sequences were saved lack it
            try:
                obj.rng = generator_from_dict({"state": obj.rng.bit_generator.state, "seed_seq": data["seed_seq"]})
            except ValueError as exc:
                c.fail("$.seed_seq", str(exc).removeprefix("not a saved generator: "))
        obj._restore()
        return obj

    def _restore(self) -> None:
        return None

    @classmethod
    def load(cls, path: str | Path) -> "Strategy":
        data = loads(Path(path).read_bytes(), f"strategy file {path}", max_bytes=MAX_FILE_BYTES, max_int=_RNG_INT)
        return cls.from_dict(data, source=str(path))


def register(cls):
    STRATEGIES[cls.name] = cls
    return cls
