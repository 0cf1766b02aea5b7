r"""Pendulum swing-up with limited torque (thesis §3.3.2.1): the batched task and its
gymnasium environment.

``m l^2 phi'' = -mu phi' + m g l sin phi + u`` (phi = 0 upright), m = l = 1, mu = 0.01,
g = 9.81; ``u = 5 tanh(theta' Phi(x))`` with ``Phi`` 16 x 16 normalized Gaussian RBFs
over (phi in [-pi, pi), phi' in [-4 pi, 4 pi]) (256 parameters); start
(phi0 ~ U[-pi, pi], 0); terminal when |phi'| >= 4 pi; dt 0.02 s (RK4), T = 1000;
reward (3.13) with Q = I2, R = 1. Success: from hanging down (phi0 = pi) the mean
policy is within 0.2 rad of upright for the last 5 s.

The environment (``phonebots/PendulumSwingUp-v0``) steps the task's ``step`` and
``reward`` with a batch of one.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from arena.task import Task

__all__ = ["PendulumSwingUp", "PendulumSwingUpEnv"]


class PendulumSwingUp(Task):
    name = "pendulum"
    dim = 256
    mass_kg, length_m, friction, gravity = 1.0, 1.0, 0.01, 9.81
    u_max = 5.0
    max_rate = 4 * math.pi

    def __init__(self) -> None:
        self.initial_mean = np.zeros(self.dim)
        self.initial_sigma = np.ones(self.dim)
        self.initial_low = self.initial_high = self.initial_mean
        phi_c = np.linspace(-math.pi, math.pi, 16, endpoint=False) + math.pi / 16
        rate_c = np.linspace(-self.max_rate, self.max_rate, 16)
        self.centers = np.array([(a, b) for a in phi_c for b in rate_c])  # (256, 2)
        self.widths = np.array([2 * math.pi / 16, 2 * self.max_rate / 15])

    def features(self, phi: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Normalized Gaussian RBFs, shape (n, 256); phi is wrapped to [-pi, pi)."""
        phi = (phi + math.pi) % (2 * math.pi) - math.pi
        d_phi = (phi[:, None] - self.centers[None, :, 0] + math.pi) % (2 * math.pi) - math.pi
        d_rate = rate[:, None] - self.centers[None, :, 1]
        g = np.exp(-0.5 * ((d_phi / self.widths[0]) ** 2 + (d_rate / self.widths[1]) ** 2))
        return g / g.sum(axis=1, keepdims=True)

    def _accel(self, phi, rate, u):
        ml2 = self.mass_kg * self.length_m**2
        return (-self.friction * rate + self.mass_kg * self.gravity * self.length_m * np.sin(phi) + u) / ml2

    @staticmethod
    def wrap(phi):
        return (phi + math.pi) % (2 * math.pi) - math.pi

    def reward(self, phi, rate, u):
        return np.exp(-(self.wrap(phi) ** 2 + rate**2) - u**2)  # (3.13), Q = I2, R = 1

    def step(self, phi, rate, u):
        """One RK4 step of dt with the torque u held."""
        dt = self.dt_s
        k1p, k1r = rate, self._accel(phi, rate, u)
        k2p, k2r = rate + dt / 2 * k1r, self._accel(phi + dt / 2 * k1p, rate + dt / 2 * k1r, u)
        k3p, k3r = rate + dt / 2 * k2r, self._accel(phi + dt / 2 * k2p, rate + dt / 2 * k2r, u)
        k4p, k4r = rate + dt * k3r, self._accel(phi + dt * k3p, rate + dt * k3r, u)
        return phi + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), rate + dt / 6 * (k1r + 2 * k2r + 2 * k3r + k4r)

    def run(self, thetas, rngs, phi0=None) -> dict:
        n = len(thetas)
        phi = np.array([r.uniform(-math.pi, math.pi) for r in rngs]) if phi0 is None else np.full(n, float(phi0))
        rate = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        ret = np.zeros(n)
        trace = np.zeros((self.horizon, n))
        for t in range(self.horizon):
            u = self.u_max * np.tanh(np.einsum("nk,nk->n", thetas, self.features(phi, rate)))
            ret += np.where(alive, self.reward(phi, rate, u), 0.0)
            phi_n, rate_n = self.step(phi, rate, u)
            phi, rate = np.where(alive, phi_n, phi), np.where(alive, rate_n, rate)
            alive &= np.abs(rate) < self.max_rate
            trace[t] = self.wrap(phi)
        return {"returns": ret, "phi": trace, "alive": alive}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        out = self.run(thetas, [np.random.default_rng(0) for _ in thetas], phi0=math.pi)
        last = out["phi"][-int(5.0 / self.dt_s) :]
        return out["alive"] & np.all(np.abs(last) < 0.2, axis=0)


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
    None; the task's constants are :class:`PendulumSwingUp`'s.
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
