r"""Closed-loop batch rollouts and the thesis's trial metrics.

:func:`rollout` runs ``n`` robots at once: at each control period ``dt_s`` the controller
sees the states (optionally with observation noise) and returns commands; the model
integrates them held constant over ``substeps`` RK4 steps. A robot whose tilt leaves
``theta_bounds_rad`` has failed: its state is frozen from then on (the trial "ends before
the control period terminates", thesis §2.3.3.1) and ``failed_at`` records the step. A
robot whose integration diverges (non-finite state, e.g. a step far too long for a stiff
bumper) is flagged the same way and keeps its last finite state: no NaN is passed on.

:func:`settling_time` implements the thesis's settling time (§2.3.3): the first time
after which ``|theta|`` stays inside the error band for ``hold_s`` seconds; a trial that
fails or never settles early enough counts the full duration. The thesis says the band
is "2 % of LQR control domain"; the LQR-only experiment defines that domain as
``theta in [-60 deg, 60 deg]``, so the band is ``|theta| <= 0.02 * 60 deg = 1.2 deg``
(:data:`SETTLING_BAND_RAD`). Only ``theta`` is banded: with ``Q = 0.01 I`` the LQR
barely regulates the wheel angle, which drifts for seconds after the body is upright.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Rollout", "rollout", "settling_time", "SETTLING_BAND_RAD", "SETTLING_HOLD_S"]

SETTLING_BAND_RAD = 0.02 * math.radians(60.0)
SETTLING_HOLD_S = 3.0


@dataclass(frozen=True)
class Rollout:
    """Result of :func:`rollout`: ``t_s`` (T+1,), ``x`` (n, T+1, nx), ``u`` (n, T, nu or -),
    ``failed_at`` (n,) step index of failure or -1."""

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    failed_at: np.ndarray

    @property
    def failed(self) -> np.ndarray:
        return self.failed_at >= 0


def rollout(
    model,
    controller,
    x0,
    dt_s: float,
    n_steps: int,
    substeps: int = 1,
    p=None,
    theta_bounds_rad: float = math.inf,
    obs_noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
    record: bool = True,
) -> Rollout:
    """Simulate ``controller`` on ``model`` from ``x0`` (shape ``(n, nx)``) for ``n_steps``.

    ``controller(t_s, x_obs) -> u`` must accept a batch. ``obs_noise_std`` adds Gaussian
    noise (from ``rng``, required then) to what the controller sees, not to the state.
    With ``record=False`` only the final state is kept (``x`` has shape (n, 1, nx)).
    """
    x = np.array(x0, dtype=float, ndmin=2)
    n = len(x)
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer, got {n_steps!r}")
    if obs_noise_std > 0 and rng is None:
        raise ValueError("obs_noise_std > 0 needs an explicit numpy Generator rng")
    if hasattr(controller, "reset"):
        controller.reset(n)
    failed_at = np.full(n, -1, dtype=np.int64)
    xs = [x.copy()] if record else []
    us = []
    t = 0.0
    for k in range(int(n_steps)):
        t = k * dt_s
        obs = x + rng.normal(0.0, obs_noise_std, size=x.shape) if obs_noise_std > 0 else x
        u = np.asarray(controller(t, obs), dtype=float)
        with np.errstate(all="ignore"):  # a blow-up is flagged below, not raised
            x_next = model.step(x, u, dt_s, substeps, p)
        alive = failed_at < 0
        finite = np.all(np.isfinite(x_next), axis=1)
        x = np.where((alive & finite)[:, None], x_next, x)  # a diverged robot keeps its last finite state
        bad = alive & (~finite | (np.abs(x[:, 2]) > theta_bounds_rad))
        failed_at[bad] = k + 1
        if record:
            xs.append(x.copy())
            us.append(np.where(alive[:, None] if u.ndim == 2 else alive, u, 0.0))
    t_s = np.arange(int(n_steps) + 1) * dt_s
    if record:
        X = np.stack(xs, axis=1)
        U = np.stack(us, axis=1) if us else np.zeros((n, 0))
    else:
        X, U = x[:, None, :], np.zeros((n, 0))
    return Rollout(t_s=t_s, x=X, u=U, failed_at=failed_at)


def settling_time(
    t_s: np.ndarray,
    theta: np.ndarray,
    failed_at: np.ndarray | None = None,
    band_rad: float = SETTLING_BAND_RAD,
    hold_s: float = SETTLING_HOLD_S,
) -> tuple[np.ndarray, np.ndarray]:
    """Settling times (s) and success flags for tilt trajectories ``theta`` (n, T+1).

    The settling time is the earliest sample time ``t_k`` such that every sample in
    ``[t_k, t_k + hold_s]`` lies inside ``|theta| <= band_rad``; it needs
    ``t_k + hold_s <= t_end``. Failed or unsettled trials get ``t_end`` and ``False``.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n, T1 = theta.shape
    dt = float(t_s[1] - t_s[0])
    hold = int(round(hold_s / dt))
    inside = np.abs(theta) <= band_rad
    # run[:, k] = number of consecutive inside samples starting at k.
    run = np.zeros((n, T1 + 1), dtype=np.int64)
    for k in range(T1 - 1, -1, -1):
        run[:, k] = np.where(inside[:, k], run[:, k + 1] + 1, 0)
    ok = run[:, :T1] >= hold + 1
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
    success = first >= 0
    if failed_at is not None:
        success &= np.asarray(failed_at) < 0
    t_end = float(t_s[-1])
    ts = np.where(success, t_s[np.maximum(first, 0)], t_end)
    return ts, success
