import math

import numpy as np
import pytest

from agents import ctrb, derive_balancer, dlqr, identify, is_controllable, lqr


def test_lqr_double_integrator_analytic():
    # x'' = u, Q = I, R = 1: K = [1, sqrt(3)] (python-control's test case).
    K, S, E = lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), [[1.0]])
    assert np.allclose(K, [[1.0, math.sqrt(3.0)]], rtol=1e-12)
    assert np.allclose(S, [[math.sqrt(3.0), 1.0], [1.0, math.sqrt(3.0)]], rtol=1e-12)
    assert np.all(E.real < 0)


def test_lqr_on_the_balancer_satisfies_riccati_and_is_hurwitz():
    A, B = derive_balancer().linearize()
    K, S, E = lqr(A, B)  # thesis defaults Q = 0.01 I, R = 500
    Q, R = 0.01 * np.eye(4), np.array([[500.0]])
    residual = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T @ S) + Q
    scale = max(np.abs(A.T @ S).max(), np.abs(Q).max())
    assert np.abs(residual).max() / scale < 1e-8
    assert np.allclose(K, np.linalg.solve(R, B.T @ S))
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    assert np.allclose(np.sort_complex(E), np.sort_complex(np.linalg.eigvals(A - B @ K)))
    # the gain leans the wheels under a forward tilt: u falls with theta (ours: u>0 drives forward)
    assert K[0, 2] < 0


def test_dlqr_scalar_analytic_and_discrete_riccati():
    # x+ = x + u, q = r = 1: S = (1 + sqrt 5)/2, K = S/(1 + S).
    K, S, E = dlqr([[1.0]], [[1.0]], [[1.0]], [[1.0]])
    s = (1 + math.sqrt(5)) / 2
    assert S[0, 0] == pytest.approx(s, rel=1e-12)
    assert K[0, 0] == pytest.approx(s / (1 + s), rel=1e-12)
    A, B = derive_balancer().linearize()
    Ad = np.eye(4) + 0.005 * A  # any discrete system will do
    Bd = 0.005 * B
    K, S, E = dlqr(Ad, Bd, np.eye(4), [[1.0]])
    R = np.array([[1.0]])
    rhs = Ad.T @ S @ Ad - Ad.T @ S @ Bd @ np.linalg.solve(R + Bd.T @ S @ Bd, Bd.T @ S @ Ad) + np.eye(4)
    assert np.abs(S - rhs).max() / np.abs(S).max() < 1e-9
    assert np.all(np.abs(np.linalg.eigvals(Ad - Bd @ K)) < 1)


def test_controllability():
    A, B = derive_balancer().linearize()
    assert is_controllable(A, B)
    assert ctrb(A, B).shape == (4, 4)
    assert not is_controllable(np.diag([1.0, 2.0]), [[1.0], [0.0]])


def test_identify_recovers_a_known_system_with_measurement_noise():
    rng = np.random.default_rng(7)
    A = np.array([[0.95, 0.1, 0.0], [-0.05, 0.9, 0.02], [0.0, 0.03, 0.97]])
    B = np.array([[0.0, 0.5], [1.0, 0.0], [0.2, 0.3]])
    T = 20000
    X = np.zeros((T, 3))
    U = rng.normal(size=(T, 2))
    for t in range(T - 1):
        X[t + 1] = A @ X[t] + B @ U[t]
    noisy = X + rng.normal(scale=1e-3 * X.std(axis=0), size=X.shape)
    A_hat, B_hat = identify(noisy, U)
    assert np.linalg.norm(A_hat - A) / np.linalg.norm(A) < 0.01
    assert np.linalg.norm(B_hat - B) / np.linalg.norm(B) < 0.01


def test_bad_arguments_give_clear_errors():
    with pytest.raises(ValueError, match="A must be square"):
        lqr(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="R must be positive definite"):
        lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), [[0.0]])
    with pytest.raises(ValueError, match="Q must be symmetric"):
        lqr([[0, 1], [0, 0]], [[0], [1]], [[1, 1], [0, 1]], [[1.0]])
    with pytest.raises(ValueError, match="non-finite"):
        dlqr([[np.nan]], [[1.0]])
    with pytest.raises(ValueError, match="does not excite"):
        identify(np.ones((10, 2)), np.zeros(10))
    with pytest.raises(ValueError, match="U must have shape"):
        identify(np.ones((10, 2)), np.zeros(9))
