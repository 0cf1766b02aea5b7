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

**Initialization** (``initialization=``; the thesis draws eta0 uniformly and fixes
sigma0 "from prior knowledge", §3.3.2.3, without the numbers):

* ``"robot"`` (the default): from the robot's scales (:mod:`behaviours.scales`, the
  same laws as the arena layers', here with the model's own input, the total wheel
  torque u in N m, ``|u| <= T_max``; docs/scales.md, "Chapter 3's balancer task").
  Reference scale and sign per parameter:

  - the gains ``k_phi, k_phi_dot, k_th, k_th_dot``: ``k = -K`` of the continuous LQR of
    the model linearized upright, chapter 2's weights ``Q = 0.01 I``, ``R = 500``
    (:func:`agents.control.lqr`'s defaults; the thesis's learned gains are of their
    size), :func:`behaviours.scales.feedback_gains`; scale ``|k|``, sign ``sgn k``;
  - ``th_thre_deg``: ``theta_sat = T_max / |k_th|`` (in degrees), the tilt at which the
    linear law reaches the torque limit: beyond it the law is a bang-bang and the CPG
    takes over; sign +;
  - ``omega``: the bumper bounce ``omega_b`` of the model resting on its bumper, and
    ``beta``: ``beta_s = omega_b / |H(j omega_b)|`` (``H`` the lying body's tilt rate per
    N m), omega with the sign for which the lying body and the CPG grow faster
    (:func:`behaviours.scales.bounce` with the torque input).

  Rules ``(a, b)`` in those scales, ``eta0 = a sign scale``, ``sigma0 = b scale``
  (:func:`behaviours.scales.from_rules`): the gains ``ROBOT_GAIN`` (1, 0.25), the
  threshold (1, 0.25), omega ``ROBOT_OMEGA`` (1, 0.25), beta ``ROBOT_BETA`` (0, 1)
  (:mod:`behaviours.contract`). The initial mean has beta = 0: its CPG's state stays 0,
  so it applies no torque on the bumper, where the lying body's linear modes all decay
  (:attr:`BalancerStandUp.figures`): it rests and fails (its linear law is the LQR,
  stabilizing upright, but it never gets there). The uniform box of ``init =
  "uniform"`` is ``eta0 +- sqrt(3) sigma0`` (a uniform of standard deviation sigma0).
* ``"box"``: the earlier choice in the thesis's units: each gain in ``[0, 2 |k|]``
  (the same chapter-2 LQR), th_thre in [10, 40] deg, omega in [10, 50] rad/s (1.6-8 Hz,
  chapter 2's working band), beta in [0, 20]; the mean the box's centre, sigma0 a
  quarter of its width. Half of its draws succeed at iteration 0 and its mean scores
  957 of 1000 (docs/reproduction.md).

PGPE's and FD's rates through the same scales: ``alpha = rate sigma0^2 / R_s``
(:func:`behaviours.scales.gradient_rate`, :data:`behaviours.scales.PGPE_RATES`,
:data:`behaviours.scales.FD_RATE`), ``R_s`` = :attr:`BalancerStandUp.return_scale`.

The environment (``phonebots/BalancerStandUp-v0``) steps the task's ``step`` and
``reward`` with a batch of one.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping

import casadi as ca
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents import BalancerParams, derive_balancer
from arena.task import Task
from behaviours.contract import ROBOT_BETA, ROBOT_GAIN, ROBOT_OMEGA
from behaviours.scales import bounce, feedback_gains, from_rules
from behaviours.standup import cpg_switching_sx

__all__ = ["BalancerStandUp", "BalancerStandUpEnv", "SETTINGS", "ROBOT_RULES"]

#: the switching threshold's rule (a, b) in its reference scale theta_sat: that tilt,
#: a quarter of it (the gains' spread)
THRESHOLD = (1.0, 0.25)
#: the robot's initialization rules (a, b) of the 7 parameters (module docstring)
ROBOT_RULES = (ROBOT_GAIN, ROBOT_GAIN, ROBOT_GAIN, ROBOT_GAIN, THRESHOLD, ROBOT_OMEGA, ROBOT_BETA)


class BalancerStandUp(Task):
    name = "balancer"
    dim = 7
    substeps = 2
    t_max_nm = 0.1
    obs_noise = 0.01
    start_deg = 60.0
    Q = np.array([1e-4, 1e-3, 1.0, 1e-2])
    R = 1.0

    def __init__(self, params: BalancerParams | None = None, initialization: str = "robot") -> None:
        self.params = params or BalancerParams(spring_n_per_m=1000.0)
        self.model = derive_balancer(self.params)
        A, B = self.model.linearize()
        k, _ = feedback_gains(A, B, None, None)  # chapter 2's LQR, u = k . x
        if initialization == "robot":
            b = bounce(self.params, None, self.t_max_nm)
            self.reference_scale = np.array([*np.abs(k), math.degrees(self.t_max_nm / abs(k[2])), b["bounce_rad_s"], b["beta"]])
            self.reference_sign = np.array([*np.sign(k), 1.0, b["omega_sign"], 1.0])
            # plain dicts (the scales' read-only mappings do not pickle: a process pool sends the task)
            self.figures = {"lqr_gains": k, **{key: dict(v) if isinstance(v, Mapping) else v for key, v in b.items()}}
            mean, sigma = from_rules(*zip(*ROBOT_RULES), self.reference_scale, self.reference_sign)
            self.initial_mean, self.initial_sigma = np.array(mean), np.array(sigma)
            low, high = self.initial_mean - math.sqrt(3.0) * self.initial_sigma, self.initial_mean + math.sqrt(3.0) * self.initial_sigma
        elif initialization == "box":
            low = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 10.0, 0.0])
            high = np.array([*(2 * np.abs(k)), 40.0, 50.0, 20.0])
            self.initial_mean = (low + high) / 2
            self.initial_sigma = (high - low) / 4
        else:
            raise ValueError(f"initialization must be 'robot' or 'box', got {initialization!r}")
        self.initial_low, self.initial_high = low, high

    @property
    def return_scale(self) -> float:
        """The most an episode returns (the reward (3.13) is at most 1 a step): the
        return scale of the gradient methods' rates."""
        return float(self.horizon)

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
