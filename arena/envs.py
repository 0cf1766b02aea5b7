"""The chapter-3 tasks as gymnasium environments (one robot or pendulum, torque actions).

Registered on ``import arena`` as ``phonebots/PendulumSwingUp-v0``,
``phonebots/CartPole-v0`` and ``phonebots/BalancerStandUp-v0``. Each environment steps
the same dynamics and reward as its batched task in :mod:`arena.tasks` (the task's
``step`` and ``reward`` with a batch of one), so a policy trained here and one learned
with :mod:`learning` on the task see the same problem.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from arena.tasks import BalancerStandUp, CartPole, PendulumSwingUp

__all__ = ["PendulumSwingUpEnv", "CartPoleEnv", "BalancerStandUpEnv", "register_envs"]


class PendulumSwingUpEnv(gym.Env):
    """Pendulum swing-up with limited torque (thesis §3.3.2.1).

    ## Action Space
    ``Box(-5, 5, (1,))``: the torque u in N m (the thesis's policy is 5 tanh(theta' Phi)).

    ## Observation Space
    ``Box((-pi, -4 pi), (pi, 4 pi))``: [phi (rad, 0 upright, wrapped), phi_dot (rad/s)].

    ## Rewards
    ``exp(-(phi^2 + phi_dot^2) - u^2)`` per step (eq. 3.13, Q = I2, R = 1).

    ## Episode End
    Terminated when |phi_dot| >= 4 pi; truncated after 1000 steps of 0.02 s.

    ## Starting State
    phi ~ U[-pi, pi], phi_dot = 0.

    ## Arguments
    None; the task's constants are :class:`arena.tasks.PendulumSwingUp`'s.
    """

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.task = PendulumSwingUp()
        r = self.task.max_rate
        self.action_space = spaces.Box(-self.task.u_max, self.task.u_max, (1,), dtype=np.float64)
        self.observation_space = spaces.Box(np.array([-math.pi, -r]), np.array([math.pi, r]), dtype=np.float64)
        self._phi = self._rate = None
        self._t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.task.wrap(self._phi[0]), np.clip(self._rate[0], -self.task.max_rate, self.task.max_rate)])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._phi = np.array([self.np_random.uniform(-math.pi, math.pi)])
        self._rate = np.zeros(1)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=float).reshape(1), -self.task.u_max, self.task.u_max)
        reward = float(self.task.reward(self._phi, self._rate, u)[0])
        self._phi, self._rate = self.task.step(self._phi, self._rate, u)
        self._t += 1
        terminated = bool(abs(self._rate[0]) >= self.task.max_rate)
        return self._obs(), reward, terminated, self._t >= self.task.horizon, {}


class CartPoleEnv(gym.Env):
    """Cart-pole balancing with dynamics noise (thesis §3.3.2.2).

    ## Action Space
    ``Box(-10, 10, (1,))``: the force F on the cart in N.

    ## Observation Space
    ``Box(4)``: [x (m), x_dot (m/s), theta (rad, 0 upright), theta_dot (rad/s)].

    ## Rewards
    ``exp(-|s|^2 - F^2)`` per step (eq. 3.13, Q = I4, R = 1).

    ## Episode End
    Terminated at |x| >= 2.4 m or |theta| >= 0.7 rad; truncated after 1000 steps of 0.02 s.

    ## Starting State
    x ~ U[-0.5, 0.5] m, theta ~ U[-0.2, 0.2] rad, velocities 0. Gaussian noise (std
    0.01 m/s, 0.001 rad/s) is added to the velocities every step.
    """

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.task = CartPole()
        high = np.array([2.4, np.inf, 0.7, np.inf])
        self.action_space = spaces.Box(-self.task.f_max, self.task.f_max, (1,), dtype=np.float64)
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self._s = None
        self._t = 0

    def _obs(self) -> np.ndarray:
        return np.clip(self._s[0], self.observation_space.low, self.observation_space.high)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        r = self.np_random
        self._s = np.array([[r.uniform(-0.5, 0.5), 0.0, r.uniform(-0.2, 0.2), 0.0]])
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        F = np.clip(np.asarray(action, dtype=float).reshape(1), -self.task.f_max, self.task.f_max)
        reward = float(self.task.reward(self._s, F)[0])
        self._s = self.task.step(self._s, F, self.np_random.normal(size=(1, 2)))
        self._t += 1
        terminated = bool(self.task.failed(self._s)[0])
        return self._obs(), reward, terminated, self._t >= self.task.horizon, {}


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
    :mod:`arena.tasks` for the choice).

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


def register_envs() -> None:
    for env_id, cls in (
        ("phonebots/PendulumSwingUp-v0", PendulumSwingUpEnv),
        ("phonebots/CartPole-v0", CartPoleEnv),
        ("phonebots/BalancerStandUp-v0", BalancerStandUpEnv),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"arena.envs:{cls.__name__}")
    if "phonebots/Arena-v0" not in gym.registry:
        gym.register(id="phonebots/Arena-v0", entry_point="arena.balancer_arena:SingleRobotEnv", max_episode_steps=None)
