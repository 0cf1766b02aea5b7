r"""Log, identify, re-tune: the thesis's hardware loop (§2.4.1.1) on telemetry logs.

State and input of the identified model (the thesis's 4-state model, per wheel)::

    x_t = [theta, theta_dot, phi_dot_L, phi_dot_R]     (rad, rad/s; encoder speeds)
    u_t = [u_L, u_R]                                   (motor commands, ±1000)
    x_{t+1} = A x_t + B u_t

:func:`identify_log` fits ``(A, B)`` by eq. (2.3) (:func:`agents.control.identify`) on
the transitions of a telemetry log (:mod:`hw.telemetry`) whose both ticks ran the
motors and lie one control period apart (within 50 %). Balancing alone moves both
wheels together, so ``u_L`` and ``u_R`` are collinear and eq. (2.3) is singular; log
with an excitation (``phonebots hil --excite 300``, or the same random steps added on
the robot) so that every direction is seen.

:func:`retune` computes discrete LQR gains (:func:`agents.control.dlqr`) for the
common-mode input (both wheels the same command, ``B_c = B[:, 0] + B[:, 1]``), with
``Q`` on ``x`` and ``R`` on the command, and writes them into a copy of the bundle's
balance layer: ``u = -K x`` is the command ``k_th theta + k_thd theta_dot + k_phid
phi_dot`` with ``k_th = -K_0``, ``k_thd = -K_1``, ``k_phid = -(K_2 + K_3)`` (the layer
uses the mean wheel speed).

:func:`model_ab` is the simulated robot's own ``(A, B)``: the yaw model linearized
upright with the motor's back-EMF (:class:`agents.motor.DCMotor` below its torque
limit), in these coordinates, discretized with a zero-order hold over ``dt_s``. It is
what an identification of the HIL robot should recover.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.optimize

from agents.control import dlqr, identify
from agents.motor import MAX_COMMAND, MotorParams
from agents.params import ARENA_ROBOT, BalancerParams
from behaviours.bundle import bundle_dict
from behaviours.bundle_format import check_bundle

__all__ = ["identify_log", "model_ab", "retune", "relative_error", "sampled_maps", "DEFAULT_Q", "DEFAULT_R"]

#: dlqr weights on [theta, theta_dot, phi_dot_L, phi_dot_R] and on the command: the
#: arena robot's hand-tuned LQR weights (docs/behaviours.md) carried to this state
DEFAULT_Q = (1.0, 0.1, 0.05, 0.05)
DEFAULT_R = 1e-5


def _arrays(records: list[dict]):
    X = np.array([[r["theta"], r["theta_dot"], r["phi_dot_L"], r["phi_dot_R"]] for r in records], dtype=float)
    U = np.array([[r["u_L"], r["u_R"]] for r in records], dtype=float)
    t = np.array([r["t"] for r in records], dtype=float)
    running = np.array([not r.get("stopped") for r in records], dtype=bool)
    return X, U, t, running


def sampled_maps(F: np.ndarray, G: np.ndarray, dt_s: float):
    """``(A, B, Phi, Gamma, Lambda)`` of the continuous model ``x' = F x + G u`` sampled
    every ``dt_s`` with the input held, when the last two states (the wheel speeds) are
    measured as their averages over the period ending at the sample (what encoder counts
    give):  ``y_{t+1} = Phi y_t + Gamma u_t + Lambda u_{t-1}`` exactly."""
    n = F.shape[0]
    M = np.zeros((3 * n, 3 * n))
    M[:n, :n], M[:n, n : 2 * n], M[n : 2 * n, 2 * n :] = F, np.eye(n), np.eye(n)
    E = scipy.linalg.expm(M * dt_s)
    A, I1, I2 = E[:n, :n], E[:n, n : 2 * n], E[:n, 2 * n :]  # e^{F dt}, its integral, its double integral
    B = I1 @ G
    # the average of x over the next period: (I1 x_t + I2 G u_t) / dt; y_t holds the
    # previous period's: y_t = Ny x_t + Nu u_{t-1}
    Ainv = np.linalg.inv(A)
    Ny = np.vstack([np.eye(n)[:2], (I1 @ Ainv / dt_s)[2:]])
    Nu = np.vstack([np.zeros((2, G.shape[1])), ((I2 @ G - I1 @ Ainv @ B) / dt_s)[2:]])
    Phi = Ny @ A @ np.linalg.inv(Ny)
    return A, B, Phi, Ny @ B + Nu, -Phi @ Nu


def _structured(p: np.ndarray):
    """The robot's continuous model from 15 numbers: theta' = theta_dot; the pitch
    acceleration and each wheel's speed depend on theta, the wheel speeds and the
    commands, not on theta_dot (friction and back-EMF act on the relative speeds)."""
    a1, a2l, a2r, a3l, a3r, a4l, a4r, a5l, a5r, g1l, g1r, g2l, g2r, g3l, g3r = p
    F = np.array([[0, 1, 0, 0], [a1, 0, a2l, a2r], [a3l, 0, a4l, a5l], [a3r, 0, a5r, a4r]], dtype=float)
    G = np.array([[0, 0], [g1l, g1r], [g2l, g3l], [g3r, g2r]], dtype=float) * 1e-3
    return F, G


def identify_log(records: list[dict], dt_s: float | None = None, method: str = "sampled") -> dict:
    """``{"A", "B", "dt_s", "transitions", "method"}`` from telemetry records.

    ``method="eq2.3"`` is the thesis's least squares on ``[theta, theta_dot, phi_dot_L,
    phi_dot_R]`` as logged. It is biased on a robot whose wheel speed settles within
    one period (ours: about 6 ms against 5 ms), because an encoder gives the period's
    average speed, not the speed at the tick, and the quantized counts make the
    regressors noisy.

    ``method="sampled"`` (default) fits the same ``(A, B)`` through the sampled model
    of :func:`sampled_maps`, in two stages: (1) the exact input-output relation
    ``y_{t+1} = Phi y_t + Gamma u_t + Lambda u_{t-1} + c`` by instrumental variables
    (instruments ``y_{t-2}, y_{t-3}, u_{t-2}, u_{t-3}, 1``: the count quantization
    and IMU noise in ``y_t`` do not reach them, so the estimate is not biased toward
    zero as least squares is; ``c`` absorbs the IMU bias); (2) the 15 physical numbers
    of :func:`_structured` whose sampled maps best reproduce stage 1's predictions,
    then ``(A, B)`` of that continuous model sampled with a zero-order hold.
    """
    if method not in ("sampled", "eq2.3"):
        raise ValueError(f"method must be 'sampled' or 'eq2.3', got {method!r}")
    if len(records) < 50:
        raise ValueError(f"a log of {len(records)} records is too short to identify a model")
    X, U, t, running = _arrays(records)
    gaps = np.diff(t)
    dt = float(np.median(gaps)) if dt_s is None else float(dt_s)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"the control period must be positive, got {dt!r}")
    ok = running[:-1] & running[1:] & (np.abs(gaps - dt) <= 0.5 * dt)  # transition t -> t+1
    if method == "eq2.3":
        A, B = identify(X, U, valid=ok)
        return {"A": A, "B": B, "dt_s": dt, "transitions": int(ok.sum()), "method": method}
    # rows t = 3 .. T-2 need transitions t-3 .. t+1 all valid
    T = len(X)
    idx = np.arange(3, T - 1)
    good = ok[idx] & ok[idx - 1] & ok[idx - 2] & ok[idx - 3]
    idx = idx[good]
    if len(idx) < 200:
        raise ValueError(f"only {len(idx)} usable stretches of 5 running ticks in the log (need 200)")
    one = np.ones((len(idx), 1))
    Z = np.hstack([X[idx], U[idx], U[idx - 1], one])
    inst = np.hstack([X[idx - 2], X[idx - 3], U[idx - 2], U[idx - 3], one])
    Y = X[idx + 1]
    if np.linalg.matrix_rank(inst) < inst.shape[1] or np.linalg.matrix_rank(Z) < Z.shape[1]:
        raise ValueError("the log does not excite every direction of [x, u] (log with an excitation)")
    Zhat = inst @ np.linalg.lstsq(inst, Z, rcond=None)[0]
    theta_hat = np.linalg.lstsq(Zhat, Y, rcond=None)[0].T  # (4, 9)
    target = Z @ theta_hat.T
    scale = np.maximum(Y.std(axis=0), 1e-9)
    c_hat = theta_hat[:, -1]

    def residual(p):
        F, G = _structured(p)
        _, _, Phi, Gam, Lam = sampled_maps(F, G, dt)
        pred = Z[:, :8] @ np.hstack([Phi, Gam, Lam]).T + c_hat
        return ((pred - target) / scale).ravel()

    # start: a pendulum falling at ~10 rad/s, wheels settling at ~100 /s, unit gains
    p0 = np.array([100, 10, 10, -100, -100, -100, -100, 10, 10, -1, -1, 10, 10, -1, -1], dtype=float)
    sol = scipy.optimize.least_squares(residual, p0, x_scale="jac", max_nfev=5000)
    F, G = _structured(sol.x)
    A, B, *_ = sampled_maps(F, G, dt)
    return {"A": A, "B": B, "F": F, "G": G, "dt_s": dt, "transitions": len(idx), "method": method}


def model_ab(params: BalancerParams = ARENA_ROBOT, motor: MotorParams | None = None, dt_s: float = 0.005):
    """The robot's discrete ``(A, B)`` in the identification coordinates."""
    from agents import derive_balancer

    motor = motor or MotorParams()
    m = derive_balancer(params, yaw=True)
    Ac, Bc = m.linearize()
    h = params.wheel_separation_m / (2 * params.wheel_radius_m)
    # relative wheel rates w_L,R = phi_dot -+ h psi_dot - theta_dot from the full state
    W = np.zeros((2, 8))
    W[:, 1], W[:, 3], W[0, 5], W[1, 5] = 1.0, -1.0, -h, h
    tau_per_cmd = motor.stall_torque_nm / MAX_COMMAND
    tau_per_rate = motor.stall_torque_nm / motor.no_load_speed_rad_s
    F = Ac - Bc @ (tau_per_rate * W)
    G = Bc * tau_per_cmd
    # y = T s over the states the dynamics depend on, s = P y on those states
    T = np.vstack([np.eye(8)[2], np.eye(8)[3], W])  # [theta, theta_dot, w_L, w_R]
    keep = [1, 2, 3, 5]  # phi_dot, theta, theta_dot, psi_dot
    P = np.zeros((8, 4))
    P[keep] = np.linalg.inv(T[:, keep])
    Fr, Gr = T @ F @ P, T @ G
    n, mm = Fr.shape[0], Gr.shape[1]
    M = np.zeros((n + mm, n + mm))
    M[:n, :n], M[:n, n:] = Fr * dt_s, Gr * dt_s
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def relative_error(est: np.ndarray, true: np.ndarray) -> float:
    """Frobenius-norm error relative to the true matrix."""
    return float(np.linalg.norm(est - true) / np.linalg.norm(true))


def retune(bundle: dict, A, B, Q=DEFAULT_Q, R=DEFAULT_R, source: dict | None = None) -> tuple[dict, np.ndarray]:
    """A new bundle whose balance layer has the dlqr gains of ``(A, B)``; and ``K``."""
    check_bundle(bundle)
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Bc = B.sum(axis=1, keepdims=True) if B.ndim == 2 and B.shape[1] == 2 else B.reshape(-1, 1)
    K, _, E = dlqr(A, Bc, np.diag(np.asarray(Q, dtype=float)), np.array([[float(R)]]))
    if not np.all(np.abs(E) < 1.0):
        raise ValueError(f"the re-tuned loop is not stable (closed-loop eigenvalue moduli {np.abs(E).round(4)})")
    k = K[0]
    gains = [-k[0], -k[1], -(k[2] + k[3])]
    layers, done = [], False
    for layer in bundle["layers"]:
        params = list(layer["params"])
        if layer["type"] == "balance" and not done:
            deg = layer.get("options", {}).get("angle_unit", "rad") == "deg"
            params[:3] = [g * math.pi / 180.0 for g in gains] if deg else gains
            done = True
        layers.append((layer["type"], params, layer.get("options", {})))
    if not done:
        raise ValueError("the bundle has no balance layer to re-tune")
    src = dict(bundle.get("source", {}))
    src.update(source or {})
    return bundle_dict(layers, src, bundle.get("calibration")), K
