r"""Control design: LQR, discrete LQR, controllability, least-squares system identification.

Names follow python-control, with explicit signatures.

* :func:`lqr` solves the continuous algebraic Riccati equation
  ``A'S + SA - SBR^{-1}B'S + Q = 0`` and returns ``K = R^{-1}B'S`` (thesis §2.3.2.1;
  defaults ``Q = 0.01 I_4``, ``R = 500``), with ``E`` the eigenvalues of ``A - BK``.
* :func:`dlqr` solves the discrete Riccati equation
  ``S = A'SA - A'SB (R + B'SB)^{-1} B'SA + Q`` and returns
  ``K = (R + B'SB)^{-1} B'SA`` (thesis §2.4.1, MATLAB's ``dlqr``).
* :func:`ctrb` and :func:`is_controllable`: the controllability matrix
  ``[B, AB, ..., A^{n-1}B]`` and its rank.
* :func:`identify` implements eq. (2.3): with ``X_T = [x_2 ... x_T]`` and
  ``Z_{T-1} = [x_1 ... x_{T-1}; u_1 ... u_{T-1}]``,
  ``C = [A B] = X_T Z_{T-1}' (Z_{T-1} Z_{T-1}')^{-1}``, solved as a least-squares
  problem (same minimizer, better conditioned than forming the inverse).

Every function checks its arguments (shapes, finiteness, symmetry and definiteness of
``Q`` and ``R``, stabilizability) and raises ``ValueError`` with the reason.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["lqr", "dlqr", "ctrb", "is_controllable", "identify"]


def _as_matrix(name: str, M, shape: tuple[int, int] | None = None) -> np.ndarray:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.ndim != 2:
        raise ValueError(f"{name} must be a matrix, got an array of shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} contains non-finite values")
    if shape is not None and M.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {M.shape}")
    return M


def _weights(A: np.ndarray, B: np.ndarray, Q, R) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    Q = 0.01 * np.eye(n) if Q is None else _as_matrix("Q", Q, (n, n))
    R = 500.0 * np.eye(m) if R is None else _as_matrix("R", np.asarray(R, dtype=float).reshape(m, m), (m, m))
    for name, M, strict in (("Q", Q, False), ("R", R, True)):
        if not np.allclose(M, M.T, rtol=1e-12, atol=0):
            raise ValueError(f"{name} must be symmetric")
        low = np.linalg.eigvalsh(M).min()
        if (strict and low <= 0) or (not strict and low < -1e-12 * max(1.0, abs(M).max())):
            raise ValueError(f"{name} must be positive {'definite' if strict else 'semidefinite'}")
    return Q, R


def _system(A, B) -> tuple[np.ndarray, np.ndarray]:
    A = _as_matrix("A", A)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got {A.shape}")
    B = np.asarray(B, dtype=float)
    B = B.reshape(n, -1) if B.ndim == 1 else B
    B = _as_matrix("B", B)
    if B.shape[0] != n:
        raise ValueError(f"B must have {n} rows, got {B.shape}")
    return A, B


def ctrb(A, B) -> np.ndarray:
    """Controllability matrix ``[B, AB, A^2 B, ..., A^{n-1} B]``."""
    A, B = _system(A, B)
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def is_controllable(A, B, tol: float | None = None) -> bool:
    """True when ``ctrb(A, B)`` has full row rank (numerical rank with ``tol``).

    The columns are scaled to unit norm first: the balancer's columns span many orders
    of magnitude and an unscaled SVD would call it uncontrollable.
    """
    C = ctrb(A, B)
    norms = np.linalg.norm(C, axis=0)
    C = C / np.where(norms > 0, norms, 1.0)
    return int(np.linalg.matrix_rank(C, tol=tol)) == C.shape[0]


def lqr(A, B, Q=None, R=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time LQR: ``(K, S, E)`` for ``u = -K x`` minimizing ``int x'Qx + u'Ru``."""
    A, B = _system(A, B)
    Q, R = _weights(A, B, Q, R)
    try:
        S = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no stabilizing Riccati solution (is (A, B) stabilizable?): {exc}") from None
    K = np.linalg.solve(R, B.T @ S)
    E = np.linalg.eigvals(A - B @ K)
    return K, S, E


def dlqr(A, B, Q=None, R=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete-time LQR for ``x_{t+1} = A x_t + B u_t``: ``(K, S, E)``, ``u_t = -K x_t``."""
    A, B = _system(A, B)
    Q, R = _weights(A, B, Q, R)
    try:
        S = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no stabilizing discrete Riccati solution: {exc}") from None
    K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
    E = np.linalg.eigvals(A - B @ K)
    return K, S, E


def identify(X, U, valid=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``(A, B)`` of ``x_{t+1} = A x_t + B u_t`` from a log (eq. 2.3).

    ``X``: states, shape ``(T, n)``, one row per time step; ``U``: inputs, shape ``(T,)``
    or ``(T, m)`` (the last input is unused: nothing follows it). ``valid`` (optional,
    ``T - 1`` booleans) keeps only the transitions ``t -> t + 1`` it marks (a log with
    gaps: the motors were stopped, a tick was missed). The log must excite every
    direction: ``Z Z'`` of full rank, else ``ValueError``.
    """
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must have shape (T, n), got {X.shape}")
    U = U.reshape(-1, 1) if U.ndim == 1 else U
    if U.ndim != 2 or U.shape[0] != X.shape[0]:
        raise ValueError(f"U must have shape ({X.shape[0]},) or ({X.shape[0]}, m), got {U.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
        raise ValueError("X and U must be finite")
    n, m = X.shape[1], U.shape[1]
    Z = np.hstack([X[:-1], U[:-1]])  # rows are z_t' = [x_t', u_t']
    X_next = X[1:]
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != (X.shape[0] - 1,):
            raise ValueError(f"valid must hold {X.shape[0] - 1} booleans, got shape {valid.shape}")
        Z, X_next = Z[valid], X_next[valid]
    if Z.shape[0] < n + m or np.linalg.matrix_rank(Z) < n + m:
        raise ValueError(
            f"the log does not excite all {n + m} directions of [x, u] "
            f"({Z.shape[0]} samples, rank {np.linalg.matrix_rank(Z)})"
        )
    # X_T' = Z' C'  ->  C' = lstsq(Z', X_T'), the minimizer of eq. (2.3).
    Ct, *_ = np.linalg.lstsq(Z, X_next, rcond=None)
    C = Ct.T
    return C[:, :n], C[:, n:]
