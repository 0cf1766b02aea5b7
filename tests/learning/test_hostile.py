"""Hostile input to every strategy: property tests (hypothesis) and plain regressions.

Two properties, one test per strategy each:

* ``tell`` under hostile batches (random shapes, NaN/inf, huge values, empty, 3-D,
  bools, object arrays, strings, wrong return counts): after each call either a
  ValueError was raised and the state is exactly as before, or the state is finite
  (sigma > 0, a positive definite covariance) and ``ask`` gives finite samples;
* ``Strategy.load`` of corrupted save files (a real saved state with keys deleted,
  types changed, NaN, huge ints, deep nesting, truncated or flipped bytes): either a
  ValueError, or a strategy whose state is finite and whose ask/tell work.

The probes return an outcome string per input (``OK`` lists the acceptable ones), so
the same generators also count crashes and wrong acceptances outside pytest.
Budgets: the whole file takes about 10 s of CPU (20 s on a 2-core machine at load 4).
"""

from __future__ import annotations

import copy
import json
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learning import CEM, EPHE, FEM, NES, PGPE, FiniteDifference, PoWER, Strategy

D = 3  # dimension of every probed strategy
N = 6  # population size

# name -> variants (each a maker); one property test per name
VARIANTS = {
    "cem": [lambda: CEM(np.zeros(D), 1.0, popsize=N, seed=1), lambda: CEM(np.zeros(D), 1.0, popsize=N, smoothing=0.5, noise=0.1, seed=1)],
    "ephe": [
        lambda: EPHE(np.zeros(D), 1.0, weighting="ab-mean", popsize=N, reuse=2, seed=1),
        lambda: EPHE(np.zeros(D), 1.0, weighting="fixed", popsize=N, seed=1),
        lambda: EPHE(np.zeros(D), 1.0, weighting="reps", popsize=N, k=4, seed=1),
        lambda: EPHE(np.zeros(D), 1.0, weighting="none", popsize=N, seed=1),
        lambda: EPHE(np.zeros(D), 1.0, weighting="ab-std", popsize=N, reuse=1, seed=1),
        lambda: EPHE(np.zeros(D), 1.0, weighting="cmaes-rank", popsize=N, seed=1),
    ],
    "fd": [lambda: FiniteDifference(np.zeros(D), 0.5, popsize=N, alpha=0.1, seed=1)],
    "fem": [lambda: FEM(np.zeros(D), 1.0, popsize=N, beta=0.2, seed=1), lambda: FEM(np.zeros(D), 1.0, popsize=N, beta=0.5, m=1, seed=1)],
    "nes": [lambda: NES(np.zeros(D), 1.0, popsize=N, alpha_eta=0.01, alpha_sigma=0.001, seed=1)],
    "pgpe": [
        lambda: PGPE(np.zeros(D), 1.0, popsize=N, alpha_eta=0.01, alpha_sigma=0.001, seed=1),
        lambda: PGPE(np.zeros(D), 1.0, popsize=N, alpha_eta=0.01, alpha_sigma=0.001, symmetric=True, seed=1),
    ],
    "power": [lambda: PoWER(np.zeros(D), 1.0, popsize=N, seed=1), lambda: PoWER(np.zeros(D), 1.0, popsize=N, k=3, seed=1)],
}
try:  # pycma is the optional extra phonebots[test]; without it CMAES is not probed
    import cma  # noqa: F401

    from learning import CMAES

    VARIANTS["cmaes"] = [lambda: CMAES(np.zeros(D), 1.0, popsize=N, seed=1)]
except ImportError:  # pragma: no cover
    pass

SAVABLE = [name for name in VARIANTS if name != "cmaes"]  # pycma's state only pickles
_DIR = Path(tempfile.mkdtemp(prefix="phonebots-hostile-"))
OK = {"rejected", "accepted"}
TELL_EXAMPLES = 80
LOAD_EXAMPLES = 250


def objective(T):
    """A quadratic, clipped to finite numbers (a real task's returns are finite)."""
    with np.errstate(all="ignore"):
        R = 100.0 - np.sum((np.asarray(T, dtype=float) - 1.0) ** 2, axis=1)
    return np.clip(np.nan_to_num(R, nan=-1e300), -1e300, 1e300)


# -- what a finite, usable state is ----------------------------------------------------
def _snapshot(es):
    return copy.deepcopy(es.state), len(es.history), copy.deepcopy(es.rng.bit_generator.state)


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _finite_values(value, path="state") -> str | None:
    """The path of the first non-finite number in a state tree, else None."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            return f"{path} has dtype {value.dtype}"
        return None if np.all(np.isfinite(value)) else path
    if isinstance(value, dict):
        for k, v in value.items():
            if path == "state" and k == "best_return":
                continue  # -inf before the first return is the documented start
            bad = _finite_values(v, f"{path}.{k}")
            if bad:
                return bad
        return None
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            bad = _finite_values(v, f"{path}[{i}]")
            if bad:
                return bad
        return None
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return None
    if isinstance(value, (int, np.integer)):
        return None
    if isinstance(value, (float, np.floating)):
        return None if math.isfinite(value) else path
    return f"{path} is a {type(value).__name__}"


def state_problem(es) -> str | None:
    """Why ``es`` is not a finite, usable strategy (None if it is)."""
    try:
        bad = _finite_values(es.state)
        if bad:
            return f"non-finite {bad}"
        sigma, mean = es.state["sigma"], es.state["mean"]
        if not isinstance(mean, np.ndarray) or mean.shape != (es.dim,) or not isinstance(sigma, np.ndarray) or sigma.shape != (es.dim,):
            return "mean or sigma not a vector"
        if not (np.all(sigma > 0) or (es.name == "fem" and np.all(sigma >= 0))):
            return f"bad sigma {sigma!r}"
        if "cov" in es.state:
            cov = es.state["cov"]
            if not isinstance(cov, np.ndarray) or cov.shape != (es.dim, es.dim) or not np.array_equal(cov, cov.T):
                return "covariance not a symmetric matrix"
    except Exception as exc:  # noqa: BLE001 -- a state too malformed to inspect
        return f"malformed state ({type(exc).__name__}: {exc})"
    try:
        T = es.ask()
    except Exception as exc:  # noqa: BLE001 -- any failure of ask is the finding
        return f"ask raised {type(exc).__name__}: {exc}"
    if not isinstance(T, np.ndarray) or T.ndim != 2 or T.shape[1] != es.dim or not np.all(np.isfinite(T)):
        return "ask gave non-finite samples"
    return None


def probe_tell(es, thetas, returns) -> str:
    """One hostile tell: 'rejected' (ValueError, state unchanged), 'accepted' (finite
    state), or what went wrong."""
    before = _snapshot(es)
    try:
        es.tell(thetas, returns)
    except ValueError:
        return "rejected" if _same(before, _snapshot(es)) else "wrong: state changed by a rejected tell"
    except Exception as exc:  # noqa: BLE001
        return f"crash: {type(exc).__name__} in tell: {exc}"
    problem = state_problem(es)
    return "accepted" if problem is None else f"wrong: accepted into {problem}"


# -- hostile batches ------------------------------------------------------------------
EXTREME = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 1e300, -1e300, 1e154, 5e-324, -0.0]
BIG = [1e308, -1e308, 1.7976931348623157e308, -1.7976931348623157e308, 1e300, -1e300, 1e200]


@st.composite
def hostile_thetas(draw, asked: np.ndarray, mean: np.ndarray):
    with np.errstate(all="ignore"), warnings.catch_warnings():  # overflowing on purpose
        warnings.simplefilter("ignore")
        return _hostile_thetas(draw, asked, mean)


def _hostile_thetas(draw, asked: np.ndarray, mean: np.ndarray):
    n, d = asked.shape
    kind = draw(st.sampled_from(["asked", "asked", "scaled", "mirrored", "poke", "shape", "dtype"]))
    if kind == "asked":
        return asked.copy()
    if kind == "scaled":  # the asked batch blown up about the mean (mirrored pairs stay mirrored)
        scale = 10.0 ** draw(st.integers(1, 308))
        return mean + (asked - mean) * scale
    if kind == "mirrored":  # huge mirrored pairs about the mean
        e = np.array(draw(st.lists(st.sampled_from(BIG + [1.0, -2.0]), min_size=(n // 2) * d, max_size=(n // 2) * d))).reshape(n // 2, d)
        return np.vstack([mean + e, mean - e])
    if kind == "poke":
        T = asked.copy()
        for _ in range(draw(st.integers(1, 3))):
            T[draw(st.integers(0, n - 1)), draw(st.integers(0, d - 1))] = draw(st.sampled_from(EXTREME))
        return T
    if kind == "shape":
        shape = draw(st.sampled_from([(0, d), (n, d + 1), (n, d - 1), (n,), (d,), (n, d, 2), (), (1, d), (n + 1, d), (n - 1, d), (2 * n, d), (n, 0), (0,)]))
        return np.ones(shape) * draw(st.sampled_from([0.5, 1e300, -3.0]))
    which = draw(st.sampled_from(["bool", "object-none", "object-str", "complex", "int", "float32", "list", "ragged", "string", "none", "dict"]))
    if which == "bool":
        return asked > 0
    if which == "object-none":
        T = asked.astype(object)
        T[0, 0] = None
        return T
    if which == "object-str":
        T = asked.astype(object)
        T[-1, -1] = "1.0"
        return T
    if which == "complex":
        return asked + 1j
    if which == "int":
        return np.round(asked).astype(int)
    if which == "float32":
        return asked.astype(np.float32)
    if which == "list":
        return asked.tolist()
    if which == "ragged":
        rows = asked.tolist()
        rows[0] = rows[0][:-1]
        return rows
    if which == "string":
        return "thetas"
    if which == "none":
        return None
    return {"thetas": asked.tolist()}


@st.composite
def hostile_returns(draw, thetas):
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _hostile_returns(draw, thetas)


def _hostile_returns(draw, thetas):
    try:
        n = len(thetas)
    except TypeError:
        n = N
    kind = draw(st.sampled_from(["objective", "objective", "huge", "poke", "const", "shape", "dtype"]))
    try:
        good = objective(np.asarray(thetas, dtype=float).reshape(n, -1))
        good = np.where(np.isfinite(good), good, 0.0)
    except Exception:  # noqa: BLE001 -- a malformed batch: any numbers will do
        good = np.linspace(1.0, 2.0, n)
    if kind == "objective":
        return good
    if kind == "huge":
        return np.array(draw(st.lists(st.sampled_from(BIG + [1.0, -1.0, 0.0]), min_size=n, max_size=n)), dtype=float)
    if kind == "poke":
        R = good.copy()
        if n:
            R[draw(st.integers(0, n - 1))] = draw(st.sampled_from(EXTREME))
        return R
    if kind == "const":
        return np.full(n, draw(st.sampled_from([0.0, 1.0, -5.0, 1e308])))
    if kind == "shape":
        shape = draw(st.sampled_from([(n + 1,), (max(n - 1, 0),), (n, 1), (1, n), (), (0,), (n, 2)]))
        return np.ones(shape)
    which = draw(st.sampled_from(["bool", "object", "complex", "int", "list", "string", "none"]))
    if which == "bool":
        return good > 50
    if which == "object":
        R = good.astype(object)
        if n:
            R[0] = None
        return R
    if which == "complex":
        return good + 0j
    if which == "int":
        return np.round(good).astype(int)
    if which == "list":
        return good.tolist()
    if which == "string":
        return "returns"
    return None


def run_tell_sequence(data, name: str) -> list[str]:
    """A fresh strategy of kind ``name`` given 1-4 hostile tells between normal ones;
    the outcome of each hostile tell (stops at the first wrong one)."""
    es = data.draw(st.sampled_from(VARIANTS[name]))()
    outcomes = []
    for _ in range(data.draw(st.integers(1, 4))):
        try:
            if data.draw(st.booleans()):  # a normal iteration first
                T = es.ask()
                es.tell(T, objective(T))
            asked = es.ask()
        except Exception as exc:  # noqa: BLE001
            outcomes.append(f"crash: {type(exc).__name__} in a normal ask/tell: {exc}")
            break
        thetas = data.draw(hostile_thetas(asked, es.mean))
        returns = data.draw(hostile_returns(thetas))
        outcomes.append(probe_tell(es, thetas, returns))
        if outcomes[-1] not in OK:
            return outcomes
    if name in SAVABLE:  # the state tell left is one load accepts, and it continues the same
        outcomes.append(probe_round_trip(es, _DIR / f"round-trip-{name}.json"))
    return outcomes


def probe_round_trip(es, path) -> str:
    try:
        es.save(path)
        again = Strategy.load(path)
    except Exception as exc:  # noqa: BLE001
        return f"crash: {type(exc).__name__} in save/load after hostile tells: {exc}"
    if not (_same(es.state, again.state) and _same(es.hyper, again.hyper) and np.array_equal(es.ask(), again.ask())):
        return "wrong: save/load changed the strategy"
    return "accepted"


@pytest.mark.parametrize("name", sorted(VARIANTS))
@settings(max_examples=TELL_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_hostile_tell_rejects_or_stays_finite(name, data):
    for outcome in run_tell_sequence(data, name):
        assert outcome in OK, outcome


# -- corrupted save files ---------------------------------------------------------------
_SAVED: dict[tuple[str, int], str] = {}


def saved_text(name: str, variant: int, iterations: int = 3) -> str:
    """The JSON text of a real saved strategy after a few noisy iterations (cached)."""
    key = (name, variant)
    if key not in _SAVED:
        es = VARIANTS[name][variant]()
        for _ in range(iterations):
            T = es.ask()
            es.tell(T, objective(T) + es.rng.normal(size=len(T)))
        path = _DIR / f"{name}-{variant}.json"
        es.save(path)
        _SAVED[key] = path.read_text()
    return _SAVED[key]


def _paths(tree, prefix=()):
    yield prefix
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _paths(v, prefix + (i,))


def _deep(levels: int):
    v = 1.0
    for _ in range(levels):
        v = [v]
    return v


HOSTILE_VALUES = [
    None, True, False, "x", "", "float64", "PCG64", 0, -1, 1, 2, 7, 2**31, 2**53, 2**53 + 1, 2**64, 2**128, 2**129, 10**30, -(10**30),
    1e308, -1e308, 1e300, 5e-324, 0.5, -0.0, -1.0, math.nan, math.inf, -math.inf, [], {}, [1.0], [[1.0, 2.0]], {"__array__": [], "dtype": "float64"},
    {"__array__": [1.0, "x"], "dtype": "float64"}, {"__array__": [[1.0]], "dtype": "object"},
]  # fmt: skip


@st.composite
def corrupted(draw, text: str) -> bytes:
    tree = json.loads(text)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["delete", "replace", "replace", "scale", "deep", "grow", "shrink", "retype"]))
        paths = [p for p in _paths(tree) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = tree
        for k in path[:-1]:
            parent = parent[k]
        key, value = path[-1], parent[path[-1]]
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(HOSTILE_VALUES)))
        elif op == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[key] = value * draw(st.sampled_from([-1, 0, 2, 1e300, 1e-300, 2**60, -(2**70)]))
        elif op == "deep":
            parent[key] = _deep(draw(st.integers(30, 200)))
        elif op == "grow" and isinstance(value, list):
            value.append(copy.deepcopy(value[-1]) if value else 1.0)
        elif op == "shrink" and isinstance(value, list) and value:
            value.pop(draw(st.integers(0, len(value) - 1)))
        elif op == "retype":
            parent[key] = str(value) if not isinstance(value, str) else [value]
    data = json.dumps(tree).encode()  # NaN and Infinity appear as their JS literals
    for _ in range(draw(st.integers(0, 2))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "cut"]))
        if not data:
            break
        at = draw(st.integers(0, len(data) - 1))
        if op == "truncate":
            data = data[:at]
        elif op == "flip":
            data = data[:at] + bytes([data[at] ^ draw(st.integers(1, 255))]) + data[at + 1 :]
        elif op == "insert":
            data = data[:at] + draw(st.binary(min_size=1, max_size=8)) + data[at:]
        else:
            data = data[:at] + data[at + draw(st.integers(1, 16)) :]
    return data


def probe_load(path) -> str:
    """Load a (corrupted) file: 'rejected' (ValueError) or 'accepted' (finite state,
    two ask/tell iterations work and stay finite), or what went wrong."""
    try:
        es = Strategy.load(path)
    except ValueError:
        return "rejected"
    except Exception as exc:  # noqa: BLE001
        return f"crash: {type(exc).__name__} in load: {exc}"
    problem = state_problem(es)
    if problem is not None:
        return f"wrong: loaded {problem}"
    for _ in range(2):
        try:
            T = es.ask()
            es.tell(T, objective(T))
        except Exception as exc:  # noqa: BLE001
            return f"crash: {type(exc).__name__} in ask/tell after load: {exc}"
        problem = state_problem(es)
        if problem is not None:
            return f"wrong: tell after load gave {problem}"
    return "accepted"


def run_load_case(data, name: str) -> str:
    variant = data.draw(st.integers(0, len(VARIANTS[name]) - 1))
    blob = data.draw(corrupted(saved_text(name, variant)))
    path = _DIR / f"corrupt-{name}.json"
    path.write_bytes(blob)
    return probe_load(path)


@pytest.mark.parametrize("name", SAVABLE)
@settings(max_examples=LOAD_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_corrupted_save_files_are_refused_or_work(name, data):
    outcome = run_load_case(data, name)
    assert outcome in OK, outcome


# -- regressions: the cases the probe found -------------------------------------------------
def _fresh(name: str, variant: int = 0):
    return VARIANTS[name][variant]()


def _kept_or_finite(es, before, info):
    """A degenerate update keeps the distribution exactly; any other leaves it finite."""
    assert state_problem(es) is None
    if "degenerate" in info:
        assert np.array_equal(es.mean, before.mean) and np.array_equal(es.sigma, before.sigma)


@pytest.mark.parametrize("name", ["fd", "nes", "pgpe", "power"])
def test_returns_of_1e308_leave_a_finite_state(name):
    for variant in range(len(VARIANTS[name])):
        es = _fresh(name, variant)
        T = es.ask()
        for R in (np.resize([1e308, -1e308], len(T)), np.full(len(T), 1e308), np.resize([1.7976931348623157e308, 0.0, -1e308], len(T))):
            before = copy.deepcopy(es)
            info = es.tell(T, R)
            _kept_or_finite(es, before, info)
        T = es.ask()
        es.tell(T, objective(T))  # and it goes on normally
        assert state_problem(es) is None


@pytest.mark.parametrize(
    "make",
    [
        lambda a: FiniteDifference(np.zeros(D), 0.5, popsize=N, alpha=a, seed=3),
        lambda a: NES(np.zeros(D), 1.0, popsize=N, alpha_eta=a, alpha_sigma=a, seed=3),
        lambda a: PGPE(np.zeros(D), 1.0, popsize=N, alpha_eta=a, alpha_sigma=a, seed=3),
        lambda a: PGPE(np.zeros(D), 1.0, popsize=N, alpha_eta=a, alpha_sigma=a, symmetric=True, seed=3),
    ],
    ids=["fd", "nes", "pgpe", "pgpe-symmetric"],
)
def test_gradient_steps_on_returns_near_1e308_are_the_exactly_rescaled_steps(make):
    # The step is linear in the returns: returns R ~ 1e308 with learning rate a give the
    # step of returns R 2^-1000 with rate a 2^1000, bit for bit (the plain formulas
    # overflow on R: mean R and the baselines are sums of 1e308s).
    a = 1e-300
    R = np.random.default_rng(0).uniform(-1.0, 1.0, size=N + 1) * 1e308
    big, small = make(a), make(a * 2.0**1000)
    T = big.ask()
    assert np.array_equal(T, small.ask())
    R = R[: len(T)]
    info = big.tell(T, R)
    small.tell(T, R * 2.0**-1000)
    assert "degenerate" not in info
    assert np.array_equal(big.mean, small.mean) and np.array_equal(big.sigma, small.sigma)
    assert not np.array_equal(big.mean, np.zeros(D)) and state_problem(big) is None


@pytest.mark.parametrize(
    "make",
    [
        lambda: PoWER(np.zeros(D), 1.0, popsize=N, seed=3),
        lambda: EPHE(np.zeros(D), 1.0, weighting="ab-mean", popsize=N, seed=3),
        lambda: EPHE(np.zeros(D), 1.0, weighting="ab-std", popsize=N, seed=3),
        lambda: EPHE(np.zeros(D), 1.0, weighting="reps", popsize=N, seed=3),
        lambda: EPHE(np.zeros(D), 1.0, weighting="fixed", popsize=N, seed=3),
    ],
    ids=["power", "ephe-ab-mean", "ephe-ab-std", "ephe-reps", "ephe-fixed"],
)
def test_weighted_updates_do_not_depend_on_the_returns_scale_up_to_1e308(make):
    R = np.array([1.0, 30.0, 7.0, 80.0, 55.0, 2.0])
    big, small = make(), make()
    T = big.ask()
    small.ask()
    info = big.tell(T, R * 2.0**1017)  # up to 1.4e308: their sum overflows
    small.tell(T, R)
    assert "degenerate" not in info
    assert np.array_equal(big.mean, small.mean) and np.array_equal(big.sigma, small.sigma)


@pytest.mark.parametrize("name", ["cem", "ephe", "fem", "pgpe"])
def test_huge_thetas_leave_a_finite_state(name):
    for variant in range(len(VARIANTS[name])):
        for scale in (1e300, 1e200, 1e154, 1e307):
            es = _fresh(name, variant)
            with np.errstate(over="ignore"):
                T = es.mean + np.clip((es.ask() - es.mean) * scale, -1.7e308, 1.7e308)  # mirrored pairs stay mirrored
                T = np.clip(T, -1.7e308, 1.7e308)
            before = copy.deepcopy(es)
            info = es.tell(T, np.linspace(1.0, 2.0, len(T)))
            _kept_or_finite(es, before, info)
    for name_, variant in (("fem", 0), ("pgpe", 0)):  # Sigma ~ theta^2, scores ~ theta / sigma^2
        es = _fresh(name_, variant)
        info = es.tell(es.ask() * 1e300, np.linspace(1.0, 2.0, N))
        assert "degenerate" in info and np.array_equal(es.mean, np.zeros(D))


def test_cem_and_ephe_estimate_huge_thetas_at_a_smaller_scale():
    R = np.array([1.0, 30.0, 7.0, 80.0, 55.0, 2.0])
    for make, exact in ((lambda: CEM(np.zeros(D), 1.0, popsize=N, seed=2), True), (lambda: EPHE(np.zeros(D), 1.0, popsize=N, seed=2), False)):
        big, small = make(), make()
        T = small.ask()
        small.tell(T, R)
        info = big.tell(T * 2.0**900, R)  # 8e270: squares overflow
        assert "degenerate" not in info
        if exact:  # CEM: the elite's mean and std scale exactly
            assert np.array_equal(big.mean, small.mean * 2.0**900) and np.array_equal(big.sigma, small.sigma * 2.0**900)
        else:  # EPHE: the weights are normalized on that path
            assert np.allclose(big.mean, small.mean * 2.0**900, rtol=1e-13, atol=0)
            assert np.allclose(big.sigma, small.sigma * 2.0**900, rtol=1e-13, atol=0)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_malformed_batches_are_refused_naming_the_argument_and_change_nothing(name):
    for variant in range(len(VARIANTS[name])):
        es = _fresh(name, variant)
        T = es.ask()
        R = objective(T)
        before = _snapshot(es)
        cases = [
            (np.zeros((0, D)), np.zeros(0), "thetas is an empty batch"),
            (np.zeros((len(T), D, 2)), R, r"thetas must have shape \(n, 3\)"),  # 3-D
            (T[:, :2], R, r"thetas must have shape \(n, 3\)"),
            (T[0], R[:1], r"thetas must have shape \(n, 3\)"),
            (T, R[:-1], r"returns must have shape"),
            (T, R[:, None], r"returns must have shape"),
            (T > 0, R, "thetas must hold real numbers.*bool"),
            (T, R > 50, "returns must hold real numbers.*bool"),
            (T.astype(object), R, "thetas must hold real numbers.*object"),
            ([[1.0, 2.0], [3.0]], R, "thetas must be an array of real numbers"),
            (T + 1j, R, "thetas must hold real numbers.*complex"),
            (np.where(np.arange(T.size).reshape(T.shape) == 4, np.inf, T), R, r"thetas must be finite: thetas\[1, 1\] is inf"),
        ]
        for thetas, returns, match in cases:
            with pytest.raises(ValueError, match=match):
                es.tell(thetas, returns)
            assert _same(before, _snapshot(es))


def test_batches_that_are_not_the_asked_kind_are_refused():
    fd = _fresh("fd")
    T = fd.ask()
    with pytest.raises(ValueError, match="7 rows ask"):
        fd.tell(T[1:], objective(T[1:]))
    sym = _fresh("pgpe", 1)
    T = sym.ask()
    with pytest.raises(ValueError, match="mirrored pairs"):
        sym.tell(T[:-1], objective(T[:-1]))
    T[-1, 0] += 0.1
    with pytest.raises(ValueError, match="mirrored pairs"):
        sym.tell(T, objective(T))
    if "cmaes" in VARIANTS:
        cm = _fresh("cmaes")
        T = cm.ask()
        with pytest.raises(ValueError, match="6 rows ask"):
            cm.tell(T[:3], objective(T[:3]))
    for es in (_fresh("cem"), _fresh("ephe"), _fresh("fem"), _fresh("nes"), _fresh("pgpe"), _fresh("power")):
        T = es.ask()[:2]  # a partial batch is fine where the rule allows it
        es.tell(T, objective(T))
        assert state_problem(es) is None


def test_fem_with_a_rank_one_covariance_is_degenerate_not_a_crash_in_ask():
    es = FEM(np.zeros(D), 1.0, popsize=N, beta=1.0, m=1, seed=0)  # the best sample alone: Sigma = eps eps'
    degenerate = 0
    for _ in range(5):
        T = es.ask()
        degenerate += "degenerate" in es.tell(T, objective(T))
        assert state_problem(es) is None
    assert degenerate >= 1


def test_bad_hyperparameters_are_refused_at_construction():
    for make, match in (
        (lambda: CEM(np.zeros(2), 1.0, noise=-1.0), r"\$\.hyper\.noise"),
        (lambda: EPHE(np.zeros(2), 1.0, sigma_floor=0.0), r"\$\.hyper\.sigma_floor: must be > 0"),
        (lambda: PGPE(np.zeros(2), 1.0, alpha_eta=np.inf), r"PGPE arguments: \$\.hyper\.alpha_eta: must be finite, got inf"),
        (lambda: NES(np.zeros(2), 1e301), r"\$\.state\.sigma\[0\]: must lie in"),
        (lambda: FEM(np.zeros(2), 1e200), r"FEM arguments: \$\.state\.sigma\[0\]: must be finite, got inf"),  # sigma^2 overflows
        (lambda: PoWER(np.zeros(2), 1.0, max_iterations=-1), r"\$\.hyper\.max_iterations"),
        (lambda: EPHE(np.zeros(0), 1.0), r"\$\.state\.mean: must have at least one entry"),
    ):
        with pytest.raises(ValueError, match=match):
            make()


# -- regressions: saved files ---------------------------------------------------------------------
@pytest.mark.parametrize("name", SAVABLE)
def test_a_strategy_saved_before_its_first_tell_loads_and_continues_exactly(name, tmp_path):
    for variant in range(len(VARIANTS[name])):
        a, b = _fresh(name, variant), _fresh(name, variant)
        b.save(tmp_path / "s.json")  # best_return is -inf (saved as null), PoWER's memory is (0, d)
        c = Strategy.load(tmp_path / "s.json")
        for _ in range(3):
            for es in (a, c):
                T = es.ask()
                es.tell(T, objective(T))
        assert np.array_equal(a.mean, c.mean) and np.array_equal(a.sigma, c.sigma) and a.history == c.history


@pytest.mark.parametrize("bitgen", ["PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937"])
def test_every_bit_generator_round_trips(bitgen, tmp_path):
    rng = lambda: np.random.Generator(getattr(np.random, bitgen)(5))  # noqa: E731
    a, b = EPHE(np.zeros(D), 1.0, popsize=N, seed=rng()), EPHE(np.zeros(D), 1.0, popsize=N, seed=rng())
    b.rng.standard_normal(3), a.rng.standard_normal(3)
    b.rng.integers(0, 10, size=1), a.rng.integers(0, 10, size=1)  # a buffered 32-bit half
    b.save(tmp_path / "s.json")
    c = Strategy.load(tmp_path / "s.json")
    assert np.array_equal(a.ask(), c.ask()) and type(c.rng.bit_generator).__name__ == bitgen


def _saved(name="ephe", variant=0) -> dict:
    return json.loads(saved_text(name, variant))


@pytest.mark.parametrize(
    "name, breakage, field",
    [
        ("ephe", lambda d: d["state"]["sigma"]["__array__"].__setitem__(1, -1.0), r"\$\.state\.sigma\[1\]: must be > 0"),
        ("ephe", lambda d: d["state"]["mean"]["__array__"].__setitem__(0, True), r"\$\.state\.mean\[0\]: must be a number"),
        ("ephe", lambda d: d["state"]["mean"]["__array__"].pop(), r"\$\.state\.sigma: must have 2 entries"),
        ("ephe", lambda d: d["state"].update(iteration=-3), r"\$\.state\.iteration: must lie in \[0,"),
        ("ephe", lambda d: d["state"].update(extra=1), r"\$\.state: unknown field 'extra'"),
        ("ephe", lambda d: d["state"]["memory"][0]["sigma"]["__array__"].__setitem__(0, 0.0), r"\$\.state\.memory\[0\]\.sigma\[0\]: must be > 0"),
        ("ephe", lambda d: d["hyper"].update(popsize=2**40), r"\$\.hyper\.popsize: must lie in"),
        ("ephe", lambda d: d["hyper"].update(weighting="best"), r"\$\.hyper\.weighting: must be one of"),
        ("ephe", lambda d: d["hyper"].update(reuse=0), r"\$\.state\.memory: holds 2 batches, more than reuse = 0"),
        ("ephe", lambda d: d["rng"]["state"].update(state=-1), r"\$\.rng\.state\.state: must lie in"),
        ("ephe", lambda d: d["rng"].update(has_uint32=2), r"\$\.rng\.has_uint32: must lie in \[0, 1\]"),
        ("ephe", lambda d: d["rng"].update(bit_generator="os.system"), r"\$\.rng\.bit_generator: must be one of"),
        ("ephe", lambda d: d["history"].append({"iteration": 4, "discarded": [1]}), r"\$\.history\[3\]\[\"discarded\"\]"),
        ("fem", lambda d: d["state"]["cov"]["__array__"][0].__setitem__(1, 0.5), r"\$\.state\.cov: must be symmetric"),
        ("fem", lambda d: d["state"]["cov"].update(__array__=[[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), r"\$\.state\.cov: must be positive definite"),
        ("fem", lambda d: d["state"]["sigma"]["__array__"].__setitem__(0, 5.0), r"\$\.state\.sigma: must be sqrt\(diag\(cov\)\)"),
        ("fd", lambda d: d["hyper"]["perturbation"].__setitem__(0, 0.0), r"\$\.hyper\.perturbation\[0\]: must be > 0"),
        ("pgpe", lambda d: d["hyper"].update(symmetric=1), r"\$\.hyper\.symmetric: must be true or false"),
        ("power", lambda d: d["hyper"].update(k=1), r"\$\.state\.memory_thetas: holds 3 rollouts, more than k = 1"),
        ("cem", lambda d: d["hyper"].update(smoothing=0.0), r"\$\.hyper\.smoothing: must be > 0"),
        ("nes", lambda d: d["hyper"].pop("ridge"), r"\$\.hyper: missing ridge"),
    ],
)
def test_corrupted_fields_are_named_with_the_file(name, breakage, field, tmp_path):
    data = _saved(name)
    breakage(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=f"not a valid saved {name} strategy \\({path}\\): {field}"):
        Strategy.load(path)


def test_unreadable_files_are_refused_naming_the_file(tmp_path):
    text = saved_text("ephe", 0)
    path = tmp_path / "bad.json"
    for blob, match in (
        (text[: len(text) // 2].encode(), "not JSON"),
        (text.replace('"iteration": 3', '"iteration": NaN', 1).encode(), r"\$\.state\.iteration: non-finite number NaN"),
        (text.replace('"iteration": 3', '"iteration": 1e999', 1).encode(), "non-finite"),
        (text.replace('"iteration": 3', '"iteration": ' + "[" * 40 + "]" * 40, 1).encode(), "nested 42 deep, more than the limit of 32"),
        (text.replace('"iteration": 3', '"iteration": 123456789012345678901234567890123456789012', 1).encode(), "integer of 42 digits"),
        (b"\xff" + text.encode(), "not UTF-8"),
        (b"[]", r"must be an object, got list"),
        (json.dumps({**json.loads(text), "strategy": "cmaes"}).encode(), "cmaes strategies cannot be saved or loaded"),
        (json.dumps({**json.loads(text), "strategy": ["ephe"]}).encode(), "unknown strategy"),
    ):
        path.write_bytes(blob)
        with pytest.raises(ValueError, match=match) as exc:
            Strategy.load(path)
        assert str(path) in str(exc.value)


def test_from_dict_leaves_extra_top_level_keys_to_the_caller():
    data = {**_saved("cem"), "generator": {"seed_seq": None}}  # a run checkpoint's entry
    es = Strategy.from_dict(data)
    assert isinstance(es, CEM) and state_problem(es) is None


def test_the_reps_temperature_of_returns_near_1e308_is_the_rescaled_one():
    from learning.weightings import reps_temperature

    R = np.array([1e308, -1e308, 0.0, 5e307])
    eta = reps_temperature(R)  # the span, 2e308, overflows: computed at 2^-544 of the scale
    assert math.isfinite(eta) and eta == reps_temperature(R * 2.0**-600) * 2.0**600


@pytest.mark.parametrize("name", sorted(VARIANTS))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_return_flags_the_batch_and_keeps_the_distribution(name, bad):
    """docs/learning.md: an episode that blew up keeps eta and sigma; the batch is flagged
    degenerate (the run goes on), and nothing in the state turns non-finite."""
    es = _fresh(name)
    T = es.ask()
    R = objective(T)
    R[1] = bad
    mean, sigma = es.mean, es.sigma
    info = es.tell(T, R)
    assert info["degenerate"].startswith(f"non-finite return: returns[1] is {bad!r}") and info["discarded"] == len(R)
    assert np.array_equal(es.mean, mean) and np.array_equal(es.sigma, sigma) and es.state["iteration"] == 1
    T = es.ask()  # and the search goes on
    es.tell(T, objective(T))
    assert np.isfinite(es.mean).all() and es.state["iteration"] == 2


@pytest.mark.parametrize("name", sorted(n for n in VARIANTS if n != "cmaes"))
def test_a_loaded_strategy_spawns_the_generators_an_uninterrupted_one_does(name, tmp_path):
    """save/load is exact for rng.spawn() too: the seed sequence is saved beside the state."""
    es = _fresh(name)
    T = es.ask()
    es.tell(T, objective(T))
    es.rng.spawn(3)
    es.save(tmp_path / "s.json")
    back = type(es).load(tmp_path / "s.json")
    a, b = es.rng.spawn(2), back.rng.spawn(2)
    assert [g.random() for g in a] == [g.random() for g in b]
    assert np.array_equal(es.ask(), back.ask())
    data = json.loads((tmp_path / "s.json").read_text())
    data["seed_seq"]["pool_size"] = 10**9
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"\$\.seed_seq: seed_seq\.pool_size must be an integer in \[4, 64\]"):
        type(es).load(tmp_path / "bad.json")
