r"""The smartphone balancer standing up from its bumper (thesis §3.3.2.3): the batched
task and its gymnasium environment.

The foundation's derived model (:mod:`agents.model`, Table 3, k = 1000 N/m), start at
rest on the bumper from theta = 60 deg. Policy (thesis §3.3.2.3, Fig. 19), in the
thesis's torque convention ``u_th = -u`` (:mod:`behaviours.standup`):
``theta = [k_phi, k_phi_dot, k_th, k_th_dot, th_thre_deg, omega, beta]``;
``u_th = -(k . x)`` if |th| < th_thre else the CPG output (3.14); |u| <= T_max.
Observation noise std 0.01 on every state component; dt 0.02 s (2 RK4 substeps),
T = 1000. Choices the thesis leaves open: T_max = 0.1 Nm (the chapter-2 torque
budget), Q = diag(1e-4, 1e-3, 1, 1e-2) over [phi, phi_dot, th, th_dot] in the reward
(3.13) (lying at 60 deg earns 0.33 a step, upright 1), R = 1; the initialization below.
Success: up and within +-5 deg for the last 5 s (observation noise seeded 0).

The environment (``phonebots/BalancerStandUp-v0``) steps the task's ``step`` and
``reward`` with a batch of one.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents import BalancerParams, derive_balancer, lqr
from arena.task import Task
from behaviours.standup import cpg_switching_sx

__all__ = ["BalancerStandUp", "BalancerStandUpEnv", "SETTINGS"]


class BalancerStandUp(Task):
    name = "balancer"
    dim = 7
    substeps = 2
    t_max_nm = 0.1
    obs_noise = 0.01
    start_deg = 60.0
    Q = np.array([1e-4, 1e-3, 1.0, 1e-2])
    R = 1.0

    def __init__(self, params: BalancerParams | None = None) -> None:
        self.params = params or BalancerParams(spring_n_per_m=1000.0)
        self.model = derive_balancer(self.params)
        A, B = self.model.linearize()
        K = lqr(A, B)[0][0]
        # The thesis draws eta0 uniformly and fixes sigma0 "from prior knowledge"
        # (§3.3.2.3) without the numbers. Our box: each gain in [0, 2|K_LQR|] (the
        # chapter-2 LQR, thesis torque convention), th_thre in [10, 40] deg, omega in
        # [10, 50] rad/s (1.6-8 Hz, chapter 2's working band), beta in [0, 20];
        # initial_mean is the box's centre, sigma0 a quarter of its width.
        low = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 10.0, 0.0])
        high = np.array([*(2 * np.abs(K)), 40.0, 50.0, 20.0])
        self.initial_low, self.initial_high = low, high
        self.initial_mean = (low + high) / 2
        self.initial_sigma = (high - low) / 4

    def reward(self, x, u):
        q = self.Q  # (3.13) with Q = diag(q), R
        return np.exp(
            -(q[0] * x[:, 0] ** 2 + q[1] * x[:, 1] ** 2 + q[2] * x[:, 2] ** 2 + q[3] * x[:, 3] ** 2) - self.R * u**2
        )

    def step(self, x, u):
        """One control period (RK4 substeps); a diverged robot keeps its last finite state."""
        with np.errstate(all="ignore"):
            x_next = self.model.step(x, u, self.dt_s, self.substeps)
        return np.where(np.all(np.isfinite(x_next), axis=1)[:, None], x_next, x)

    def controller(self) -> ca.Function:
        """The policy, observation noise and reward of one control period as a casadi
        function ``(x, noise, c, theta) -> (u, c_next, r)`` for ``model.closed_loop``;
        each row of its ``theta`` is a policy's parameters followed by
        :meth:`settings`. Its C is generated ahead (``agents/kernels/controllers.c``)."""
        return _balancer_controller()

    def settings(self) -> np.ndarray:
        """The controller's numbers that are not learned, in the order of
        :data:`SETTINGS`, as its ``theta`` rows hold them after the policy's parameters."""
        return np.array([self.dt_s, self.t_max_nm, self.obs_noise, *self.Q, self.R], dtype=float)

    def run(self, thetas, rngs) -> dict:
        n = len(thetas)
        noise = np.stack([r.normal(size=(self.horizon, 4)) for r in rngs], axis=0)
        x0 = np.zeros((n, 4))
        x0[:, 2] = math.radians(self.start_deg)
        rows = np.hstack([np.asarray(thetas, dtype=float).reshape(n, self.dim), np.tile(self.settings(), (n, 1))])
        out = self.model.closed_loop(self.controller(), x0, np.zeros((n, 2)), rows, noise, self.dt_s, self.substeps)
        return {"returns": out.returns, "theta": out.states[:, :, 2].T}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        out = self.run(thetas, [np.random.default_rng(0) for _ in thetas])
        last = out["theta"][-int(5.0 / self.dt_s) :]
        return np.all(np.abs(np.degrees(last)) < 5.0, axis=0)


#: the controller's settings (:meth:`BalancerStandUp.settings`), after the policy's 7
#: parameters in each row of its theta: control period (s), torque limit (N m), observation
#: noise std, the reward's Q diagonal over [phi, phi_dot, th, th_dot] and its R
SETTINGS = ("dt_s", "t_max_nm", "obs_noise", "q_phi", "q_phi_dot", "q_th", "q_th_dot", "r")


@functools.cache
def _balancer_controller() -> ca.Function:
    """The stand-up controller with every number an input, so that one function serves
    any settings and casadi's code generator writes it ahead (``python -m
    agents.kernels.generate``). It computes, bit for bit, what the same expressions with
    the settings as numbers computed: casadi's simplifications with numbers (1 * a into
    a, a number's negation) change no bit; its folding of c1 * (c2 * a) into (c1 c2) * a
    would, so ``cpg_switching_sx`` writes that product in the folded order. This holds
    for settings without a zero (docs/kernels.md; tests/arena/classic/test_balancer.py)."""
    x, noise = ca.SX.sym("x", 4), ca.SX.sym("noise", 4)
    c, theta = ca.SX.sym("c", 2), ca.SX.sym("theta", 7 + len(SETTINGS))
    dt_s, t_max_nm, obs_noise, q, r = theta[7], theta[8], theta[9], theta[10:14], theta[14]
    u, c_next = cpg_switching_sx(x + obs_noise * noise, c, theta[:7], dt_s, t_max_nm)
    reward = ca.exp(-(q[0] * x[0] ** 2 + q[1] * x[1] ** 2 + q[2] * x[2] ** 2 + q[3] * x[3] ** 2) - r * u**2)
    return ca.Function("pb_ctrl_balancer_standup", [x, noise, c, theta], [u, c_next, reward])


class BalancerStandUpEnv(gym.Env):
    """The smartphone balancer standing up from its bumper (thesis §3.3.2.3).

    ## Action Space
    ``Box(-T_max, T_max, (1,))`` with T_max = 0.1 N m: the total wheel torque u = T_L + T_R
    (this package's sign: positive drives the wheels forward, see :mod:`agents.model`).

    ## Observation Space
    ``Box(4)``: [phi (rad), phi_dot (rad/s), theta (rad), theta_dot (rad/s)] plus Gaussian
    noise of std 0.01 on each (the thesis's observation noise).

    ## Rewards
    ``exp(-x' Q x - u^2)`` with Q = diag(1e-4, 1e-3, 1, 1e-2) (eq. 3.13; see
    the module docstring for the choice).

    ## Episode End
    Truncated after 1000 steps of 0.02 s (20 s); it never terminates: the robot can
    always get up again.

    ## Starting State
    At rest on the front bumper, theta = 60 deg.

    ## Arguments
    ``params``: :class:`agents.BalancerParams` (default Table 3, k = 1000 N/m).
    """

    metadata = {"render_modes": []}

    def __init__(self, params=None) -> None:
        self.task = BalancerStandUp(params)
        t = self.task.t_max_nm
        self.action_space = spaces.Box(-t, t, (1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (4,), dtype=np.float64)
        self._x = None
        self._t = 0

    def _obs(self) -> np.ndarray:
        return self._x[0] + self.task.obs_noise * self.np_random.normal(size=4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._x = np.array([[0.0, 0.0, math.radians(self.task.start_deg), 0.0]])
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=float).reshape(1), -self.task.t_max_nm, self.task.t_max_nm)
        reward = float(self.task.reward(self._x, u)[0])
        self._x = self.task.step(self._x, u)
        self._t += 1
        return self._obs(), reward, False, self._t >= self.task.horizon, {"theta_rad": float(self._x[0, 2])}
