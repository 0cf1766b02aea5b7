r"""Cart-pole balancing with dynamics noise (thesis §3.3.2.2): the batched task and its
gymnasium environment.

The standard model (Barto et al. 1983; the thesis's printed equations have typos):
``theta'' = (g sin th (m_c + m_p) - (F + m_p l th'^2 sin th) cos th) /
((4/3) l (m_c + m_p) - m_p l cos^2 th)``,
``x'' = (F - m_p l (th'' cos th - th'^2 sin th)) / (m_c + m_p)``, m_c = 1, m_p = 0.1,
l = 0.5, g = 9.81, |F| <= 10; linear policy ``F = theta' [x, x', th, th']``; Gaussian
dynamics noise std 0.01 m/s on x' and 0.001 rad/s on th' each step; start
x ~ U[-0.5, 0.5] m, th ~ U[-0.2, 0.2] rad; terminal at |x| >= 2.4 or |th| >= 0.7;
dt 0.02 s (Euler), T = 1000; reward (3.13) with Q = I4, R = 1. Success: the mean
policy balances all 1000 steps from 10 fixed random starts.

The environment (``phonebots/CartPole-v0``) steps the task's ``step`` and ``reward``
with a batch of one.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from arena.task import Task

__all__ = ["CartPole", "CartPoleEnv"]


class CartPole(Task):
    name = "cartpole"
    dim = 4
    m_cart, m_pole, half_length, gravity = 1.0, 0.1, 0.5, 9.81
    f_max = 10.0
    noise_x_dot, noise_th_dot = 0.01, 0.001

    def __init__(self) -> None:
        self.initial_mean = np.zeros(self.dim)
        self.initial_sigma = np.full(self.dim, 35.0)
        self.initial_low = self.initial_high = self.initial_mean

    @staticmethod
    def reward(s, F):
        return np.exp(-np.sum(s * s, axis=1) - F**2)  # (3.13), Q = I4, R = 1

    def step(self, s, F, noise):
        """One Euler step of dt with force F; ``noise`` (n, 2) standard normal draws."""
        mt, mp, l, g = self.m_cart + self.m_pole, self.m_pole, self.half_length, self.gravity
        x, xd, th, thd = s.T
        sin, cos = np.sin(th), np.cos(th)
        thdd = (g * sin * mt - (F + mp * l * thd**2 * sin) * cos) / ((4.0 / 3.0) * l * mt - mp * l * cos**2)
        xdd = (F - mp * l * (thdd * cos - thd**2 * sin)) / mt
        return np.stack(
            [
                x + self.dt_s * xd,
                xd + self.dt_s * xdd + self.noise_x_dot * noise[:, 0],
                th + self.dt_s * thd,
                thd + self.dt_s * thdd + self.noise_th_dot * noise[:, 1],
            ],
            axis=1,
        )

    @staticmethod
    def failed(s):
        return (np.abs(s[:, 0]) >= 2.4) | (np.abs(s[:, 2]) >= 0.7)

    def run(self, thetas, rngs, starts=None) -> dict:
        n = len(thetas)
        if starts is None:
            starts = np.array([[r.uniform(-0.5, 0.5), 0.0, r.uniform(-0.2, 0.2), 0.0] for r in rngs])
        noise = np.stack([r.normal(size=(self.horizon, 2)) for r in rngs], axis=1)  # (T, n, 2)
        s = np.array(starts, dtype=float)
        alive = np.ones(n, dtype=bool)
        ret = np.zeros(n)
        for t in range(self.horizon):
            F = np.clip(np.einsum("nk,nk->n", thetas, s), -self.f_max, self.f_max)
            ret += np.where(alive, self.reward(s, F), 0.0)
            s = np.where(alive[:, None], self.step(s, F, noise[t]), s)
            alive &= ~self.failed(s)
        return {"returns": ret, "alive": alive}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        starts = np.random.default_rng(0).spawn(10)
        rngs = [np.random.Generator(type(g.bit_generator)(g.bit_generator.seed_seq)) for _ in thetas for g in starts]
        out = self.run(np.repeat(thetas, 10, axis=0), rngs)
        return out["alive"].reshape(len(thetas), 10).all(axis=1)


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
