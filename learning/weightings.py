r"""EPHE's sample weightings, one function per variant (thesis §3.3-3.4).

Each function maps the batch's returns ``R`` (shape ``(N,)``, in sample order) to
non-negative weights ``w`` of the same shape; EPHE's M-step is then the weighted
Gaussian maximum-likelihood estimate (:func:`learning.ephe.weighted_gaussian`):

* ``none``        ``w_n = R_n`` (no elitism; the plain EM weights need ``R > 0``);
* ``k-elite``     ``w_n = R_n`` for the K best, 0 otherwise (Algorithm 8);
* ``ab-mean``     ``w_n = max(0, R_n - mean R)`` (eq. 3.15, Algorithm 9);
* ``ab-std``      ``w_n = max(0, R_n - (mean R + m std R))``, m = 1 or 2 (§3.4.1; the
  thesis writes "mean - m std" and defines it as mean + m std);
* ``fixed``       ``w_n = max(0, R_n - b)`` with a baseline ``b`` that does not adapt:
  the median of the first batch's returns (so it keeps half the samples at first),
  held for the rest of the run -- the thesis names the variant but not its value;
* ``cmaes-rank``  ``w = ln((N + 1)/2) - ln k`` for the sample of rank ``k = 1..K``
  (EPHE-CW). The thesis prints ``ln((K+1)/2)``; that is negative from rank 6 on for
  K = 10, so we read it as CMA-ES's own rule with the population size N (= 20), for
  which all K = 10 elite weights are positive; weights that would be negative are 0;
* ``reps``        ``w_k = exp(R_k / eta)`` over the K best (all N when K is None), with
  the temperature ``eta > 0`` minimizing the dual
  ``g(eta) = eta eps + eta log (1/M sum_k exp(R_k / eta))`` (eps = 0.1), solved with
  scipy on ``log eta``; the weights then have KL divergence ``eps`` from uniform
  (EPHE-RW = episodic REPS).

Ties are broken by sample order (a stable sort), so results are deterministic. The
REPS temperature is found on returns scaled by a power of two when they exceed 2**480
(exact; the span of returns near ±1e308 would overflow); EPHE scales the returns it
passes here the same way, so no weighting overflows there.
"""

from __future__ import annotations

import math

import numpy as np

from learning.base import power_of_two_scale

__all__ = ["WEIGHTINGS", "weights", "reps_temperature", "kl_from_uniform"]


def _ranks(R: np.ndarray) -> np.ndarray:
    """Indices of R from best to worst (stable)."""
    return np.argsort(-R, kind="stable")


def w_none(R: np.ndarray, **_) -> np.ndarray:
    return R.copy()


def w_k_elite(R: np.ndarray, k: int, **_) -> np.ndarray:
    w = np.zeros_like(R)
    top = _ranks(R)[: int(k)]
    w[top] = R[top]
    return w


def w_ab_mean(R: np.ndarray, **_) -> np.ndarray:
    return np.maximum(0.0, R - R.mean())  # eq. (3.15)


def w_ab_std(R: np.ndarray, m: float = 1.0, **_) -> np.ndarray:
    return np.maximum(0.0, R - (R.mean() + m * R.std()))


def w_fixed(R: np.ndarray, baseline: float, **_) -> np.ndarray:
    return np.maximum(0.0, R - baseline)


def w_cmaes_rank(R: np.ndarray, k: int, **_) -> np.ndarray:
    n = len(R)
    w = np.zeros_like(R)
    order = _ranks(R)[: int(k)]
    ranks = np.arange(1, len(order) + 1)
    w[order] = np.maximum(0.0, math.log((n + 1) / 2) - np.log(ranks))
    return w


def reps_temperature(R: np.ndarray, epsilon: float = 0.1) -> float:
    """The temperature eta > 0 minimizing g(eta) = eta eps + eta log mean exp(R / eta)."""
    from scipy.optimize import minimize_scalar  # here: scipy.optimize takes 0.3 s to import

    R = np.asarray(R, dtype=float)
    s = power_of_two_scale(R)  # 1.0 unless |R| > 2**480: then the span cannot overflow
    R = R * s
    span = float(R.max() - R.min())
    if span == 0.0:
        return math.inf
    Rs = (R - R.max()) / span  # scale-free: eta is found for R / span, then rescaled

    def g(log_eta: float) -> float:
        eta = math.exp(log_eta)
        return eta * epsilon + eta * (math.log(np.mean(np.exp(Rs / eta))))

    res = minimize_scalar(g, bounds=(-12.0, 12.0), method="bounded", options={"xatol": 1e-12})
    return math.exp(res.x) * span / s


def kl_from_uniform(w: np.ndarray) -> float:
    """KL(q || uniform) of the normalized weights q = w / sum w (nats)."""
    q = np.asarray(w, dtype=float) / np.sum(w)
    nz = q > 0
    return float(np.sum(q[nz] * np.log(q[nz] * len(q))))


def w_reps(R: np.ndarray, epsilon: float = 0.1, k: int | None = None, **_) -> np.ndarray:
    w = np.zeros_like(R)
    idx = _ranks(R)[: int(k)] if k is not None else np.arange(len(R))
    eta = reps_temperature(R[idx], epsilon)
    sel = R[idx]
    w[idx] = np.ones_like(sel) if math.isinf(eta) else np.exp((sel - sel.max()) / eta)
    return w


WEIGHTINGS = {
    "none": w_none,
    "k-elite": w_k_elite,
    "ab-mean": w_ab_mean,
    "ab-std": w_ab_std,
    "fixed": w_fixed,
    "cmaes-rank": w_cmaes_rank,
    "reps": w_reps,
}


def weights(name: str, R, **params) -> np.ndarray:
    """Weights of the variant ``name`` for returns ``R`` (see the module docstring)."""
    if name not in WEIGHTINGS:
        raise ValueError(f"unknown weighting {name!r} (allowed: {', '.join(WEIGHTINGS)})")
    return WEIGHTINGS[name](np.asarray(R, dtype=float), **params)
