r"""Log, identify, re-tune: the thesis's hardware loop (§2.4.1.1) on telemetry logs.

State and input of the identified model (the thesis's 4-state model, per wheel)::

    x_t = [theta, theta_dot, phi_dot_L, phi_dot_R]     (rad, rad/s; encoder speeds)
    u_t = [u_L, u_R]                                   (motor commands, ±1000)
    x_{t+1} = A x_t + B u_t

:func:`identify_log` fits ``(A, B)`` from a telemetry log (:mod:`hw.telemetry`): by
default with the log's exact timing (``method="sampled"``: IMU sample ages, encoder
interval averages, every tick interval, instrumental variables), or by the thesis's
eq. (2.3) on the log as written (``method="eq2.3"``, :func:`agents.control.identify`),
which is biased on this robot (docs/deploy.md). Balancing alone moves both wheels
together, so ``u_L`` and ``u_R`` are collinear and the fit is singular; log with an
excitation (``phonebots hil --excite 600``, or the same random steps added on the robot)
so that every direction is seen.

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
from behaviours.layers import spec

__all__ = ["identify_log", "model_ab", "retune", "relative_error", "zoh", "DEFAULT_Q", "DEFAULT_R"]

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


def zoh(F: np.ndarray, G: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``x' = F x + G u`` sampled every ``dt_s`` with the input held."""
    n, m = F.shape[0], G.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = F * dt_s, G * dt_s
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def _structured(p: np.ndarray):
    """The robot's continuous model from 15 numbers: theta' = theta_dot; the pitch
    acceleration and each wheel's speed depend on theta, the wheel speeds and the
    commands, not on theta_dot (friction and back-EMF act on the relative speeds)."""
    a1, a2l, a2r, a3l, a3r, a4l, a4r, a5l, a5r, g1l, g1r, g2l, g2r, g3l, g3r = p[:15]
    F = np.array([[0, 1, 0, 0], [a1, 0, a2l, a2r], [a3l, 0, a4l, a5l], [a3r, 0, a5r, a4r]], dtype=float)
    G = np.array([[0, 0], [g1l, g1r], [g2l, g3l], [g3r, g2r]], dtype=float) * 1e-3
    return F, G


def _flows(F: np.ndarray, tau: np.ndarray, kinds: tuple) -> list[np.ndarray]:
    """Per time ``tau`` (array): ``E = e^{F tau}``, ``I1 = int_0^tau e^{F s} ds`` and
    ``I2 = int_0^tau int_0^s e^{F r} dr ds``, by the eigenvectors of F."""
    lam, V = np.linalg.eig(F.astype(complex))
    Vi = np.linalg.inv(V)
    z = lam[None, :] * tau[:, None]
    small = np.abs(z) < 1e-6
    zs = np.where(small, 1.0, z)
    e = np.exp(z)
    out = []
    for kind in kinds:
        if kind == "E":
            d = e
        elif kind == "I1":
            d = np.where(small, 1 + z / 2 + z * z / 6, (e - 1) / zs) * tau[:, None]
        else:
            d = np.where(small, 0.5 + z / 6 + z * z / 24, (e - 1 - z) / zs**2) * (tau**2)[:, None]
        out.append(np.real((V[None] * d[:, None, :]) @ Vi))
    return out


def _measurement(F, G, age, d_prev):
    """How tick k's logged ``y_k`` relates to the state ``x_k`` at the tick:
    ``y_k = N_k x_k + M1_k u_{k-1} + M2_k u_{k-2} + bias``. The tilt and rate are the IMU
    sample taken ``age`` before the tick (under ``u_{k-1}``, and ``u_{k-2}`` before the
    previous tick when the sample is older than ``d_prev``, the last tick interval); the
    wheel speeds are the encoders' averages over that interval."""
    e, r = np.minimum(age, d_prev), np.maximum(age - d_prev, 0.0)
    (E_a,) = _flows(F, -age, ("E",))
    (I1_e,) = _flows(F, e, ("I1",))
    (E_r,) = _flows(F, -r, ("E",))
    (I1_r,) = _flows(F, r, ("I1",))
    (E_d,) = _flows(F, -d_prev, ("E",))
    I1_d, I2_d = _flows(F, d_prev, ("I1", "I2"))
    n = len(age)
    N, M1, M2 = np.empty((n, 4, 4)), np.empty((n, 4, 2)), np.zeros((n, 4, 2))
    N[:, :2] = E_a[:, :2]
    M1[:, :2] = -(E_a @ (I1_e @ G))[:, :2]
    M2[:, :2] = -(E_r @ (I1_r @ G))[:, :2]
    inv_d = 1.0 / d_prev[:, None, None]
    W = I1_d @ E_d * inv_d  # the interval's mean state from the state at its end
    N[:, 2:] = W[:, 2:]
    M1[:, 2:] = ((I2_d @ G) * inv_d - W @ (I1_d @ G))[:, 2:]
    return N, M1, M2, I1_d, E_d


#: instrument lags of the ``sampled`` method: ticks k-2 .. k-8 (the noise at k-1, k, k+1
#: cannot reach them: one IMU sample spans at most two ticks, a count error two periods)
_LAGS = range(2, 9)


def identify_log(records: list[dict], dt_s: float | None = None, method: str = "sampled") -> dict:
    """``{"A", "B", "dt_s", "transitions", "method", ...}`` from telemetry records.

    ``method="eq2.3"`` is the thesis's least squares on ``[theta, theta_dot, phi_dot_L,
    phi_dot_R]`` as logged. It is badly biased on this robot (docs/deploy.md):

    * the wheel speed settles within about one period (time constant about 6 ms against
      the 5 ms tick), and an encoder gives the period's *average* speed, not the speed at
      the tick;
    * the IMU sample is 0-6 ms old at the tick (its own 5-6 ms clock);
    * the quantized counts and the IMU noise make the regressors noisy, which biases
      least squares toward zero.

    ``method="sampled"`` (default) fits the continuous model of :func:`_structured` (15
    numbers, plus the IMU's tilt and rate biases) so that it predicts each logged
    ``y_{k+1}`` from ``y_k`` and the commands with the log's own timing: every tick
    interval as it was, each IMU sample at its timestamp, the wheel speeds as interval
    averages (:func:`_measurement`). The noise in ``y_k`` is handled by instrumental
    variables: the fit makes the prediction errors uncorrelated with the log ``2 .. 8``
    ticks earlier (a generalized method of moments with identity weights). ``(A, B)``
    are then the fitted model sampled with a zero-order hold over ``dt_s`` (default: the
    log's median tick interval), the same coordinates as eq. 2.3.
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
    if method == "eq2.3":
        ok = running[:-1] & running[1:] & (np.abs(gaps - dt) <= 0.5 * dt)
        A, B = identify(X, U, valid=ok)
        return {"A": A, "B": B, "dt_s": dt, "transitions": int(ok.sum()), "method": method}
    stamp = np.array([np.nan if r.get("stamp") is None else r["stamp"] for r in records], dtype=float)
    age = t - stamp
    lag = max(_LAGS)
    k = np.arange(lag, len(X) - 1)
    ok = np.ones(len(k), dtype=bool)
    for j in range(0, lag + 1):
        ok &= running[k - j]
    ok &= running[k + 1] & np.isfinite(age[k]) & np.isfinite(age[k + 1])
    ok &= (gaps[k - 1] > 0.5 * dt) & (gaps[k] > 0.5 * dt) & (age[k] >= 0) & (age[k + 1] >= 0)
    ok &= (age[k] <= gaps[k - 1] + gaps[k - 2]) & (age[k + 1] <= gaps[k] + gaps[k - 1])
    k = k[ok]
    if len(k) < 500:
        raise ValueError(f"only {len(k)} usable ticks in the log (need 500 running ticks with IMU stamps)")
    inst = np.hstack([X[k - j] for j in _LAGS] + [U[k - j] for j in _LAGS] + [np.ones((len(k), 1))])
    if np.linalg.matrix_rank(inst) < inst.shape[1]:
        raise ValueError("the log does not excite every direction of [x, u] (log with an excitation)")
    inst_scale = inst.std(axis=0)
    inst_scale[-1] = 1.0
    inst = inst / inst_scale
    Y = X[k + 1]
    y_scale = np.maximum(Y.std(axis=0), 1e-9)
    need = np.unique(np.concatenate([k, k + 1]))
    at = np.searchsorted(need, k)
    at1 = np.searchsorted(need, k + 1)
    age_n, dprev_n = age[need], gaps[need - 1]

    def predict(p):
        F, G = _structured(p)
        bias = np.array([p[15] * 1e-3, p[16] * 1e-3, 0.0, 0.0])
        N, M1, M2, I1_d, E_back = _measurement(F, G, age_n, dprev_n)
        rhs = X[k] - bias - np.einsum("nij,nj->ni", M1[at], U[k - 1]) - np.einsum("nij,nj->ni", M2[at], U[k - 2])
        x_k = np.linalg.solve(N[at], rhs[..., None])[..., 0]
        # across interval k: x_{k+1} = e^{F d_k} x_k + I1(d_k) G u_k (tick k+1's flows)
        x_next = np.linalg.solve(E_back[at1], x_k[..., None])[..., 0] + np.einsum("nij,nj->ni", I1_d[at1] @ G, U[k])
        return (
            np.einsum("nij,nj->ni", N[at1], x_next)
            + np.einsum("nij,nj->ni", M1[at1], U[k])
            + np.einsum("nij,nj->ni", M2[at1], U[k - 1])
            + bias
        )

    def moments(p):
        return (inst.T @ ((Y - predict(p)) / y_scale) / len(k)).ravel()

    # start: a pendulum falling at ~10 rad/s, wheels settling at ~100 /s, unit gains
    p0 = np.array([100, 10, 10, -100, -100, -100, -100, 10, 10, -1, -1, 10, 10, -1, -1, 0, 0], dtype=float)
    sol = scipy.optimize.least_squares(moments, p0, x_scale="jac", max_nfev=2000)
    F, G = _structured(sol.x)
    A, B = zoh(F, G, dt)
    return {
        "A": A,
        "B": B,
        "F": F,
        "G": G,
        "imu_bias": (sol.x[15] * 1e-3, sol.x[16] * 1e-3),
        "dt_s": dt,
        "transitions": len(k),
        "method": method,
        "converged": bool(sol.success),
    }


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
    return zoh(T @ F @ P, T @ G, dt_s)


def relative_error(est: np.ndarray, true: np.ndarray) -> float:
    """Frobenius-norm error relative to the true matrix."""
    return float(np.linalg.norm(est - true) / np.linalg.norm(true))


def retune(bundle: dict, A, B, Q=DEFAULT_Q, R=DEFAULT_R, source: dict | None = None) -> tuple[dict, np.ndarray]:
    """A new bundle whose balance layer has the dlqr gains of ``(A, B)``; and ``K``."""
    check_bundle(bundle)
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    shapes = A.shape == (4, 4) and B.shape in ((4, 2), (4, 1), (4,))
    if not (shapes and np.isfinite(A).all() and np.isfinite(B).all()):
        raise ValueError(f"A must be a finite 4x4 and B a finite 4x2 matrix, got shapes {A.shape} and {B.shape}")
    try:
        q, r = np.asarray(Q, dtype=float), float(R)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"Q must be 4 weights and R one, got Q = {Q!r:.80} and R = {R!r:.40}") from None
    if q.shape != (4,) or not np.all(np.isfinite(q) & (q >= 0)):
        raise ValueError(f"Q must be 4 finite weights >= 0, got {Q!r:.80}")
    if isinstance(R, bool) or not (math.isfinite(r) and r > 0):
        raise ValueError(f"R must be a finite weight > 0, got {R!r:.40}")
    Bc = B.sum(axis=1, keepdims=True) if B.ndim == 2 and B.shape[1] == 2 else B.reshape(-1, 1)
    K, _, E = dlqr(A, Bc, np.diag(q), np.array([[r]]))
    if not np.all(np.abs(E) < 1.0):
        raise ValueError(f"the re-tuned loop is not stable (closed-loop eigenvalue moduli {np.abs(E).round(4)})")
    k = K[0]
    gains = {"k_th": -k[0], "k_thd": -k[1], "k_phid": -(k[2] + k[3])}
    names = spec("balance").names
    layers, done = [], False
    for layer in bundle["layers"]:
        params = list(layer["params"])
        if layer["type"] == "balance" and not done:
            deg = layer.get("options", {}).get("angle_unit", "rad") == "deg"
            for name, g in gains.items():  # by the spec's names, not by position
                params[names.index(name)] = g * math.pi / 180.0 if deg else g
            done = True
        layers.append((layer["type"], params, layer.get("options", {})))
    if not done:
        raise ValueError("the bundle has no balance layer to re-tune")
    src = dict(bundle.get("source", {}))
    src.update(source or {})
    return bundle_dict(layers, src, bundle.get("calibration")), K
