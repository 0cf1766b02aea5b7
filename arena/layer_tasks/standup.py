"""The stand-up task: the balance layer alone (thesis §3.4.3.1)."""

from __future__ import annotations

import math

import numpy as np

from arena.layer_tasks.base import ArenaLayerTask
from arena.world import standing

__all__ = ["StandUp"]


class StandUp(ArenaLayerTask):
    """Stand up from the bumper and balance (thesis §3.4.3.1): the balance layer alone.

    Reward +1 per period with ``|theta| < 5 deg`` and ``|theta_dot| < 173 deg/s``; 12 000
    periods (60 s). Start: lying on the bumper (forward or back, from the episode's
    generator), heading random. Initialization: the robot's (docs/scales.md: the LQR's
    gains, omega at the bumper's bounce frequency, beta = 0, so that the mean lies still
    and fails); the thesis's (eta0 = 0, sigma0 = [100, 200, 20, 20, 20]) with
    ``params = "eta0"``. Success: from 4 fixed starts the robot is within +-5 deg for the
    last 10 s of every episode."""

    name = "standup"
    horizon = 12_000
    #: a smoke run's episodes: 10 s to stand up, then the success window's 10 s
    quick_horizon = 4000
    default_stack = {"layers": [{"name": "balance", "params": "robot", "options": {"angle_unit": "rad"}}], "learned": "balance"}

    def reward(self, world, obs, stack):
        up = standing(world.x[self.learners])
        return up.astype(float), np.zeros(len(up), dtype=bool)

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = self.success_starts
        out = self.run(np.repeat(thetas, k, axis=0), self._fixed_rngs(len(thetas)))
        last = out["theta"][-int(10.0 / self.dt_s) :]
        ok = np.all(np.abs(last) < math.radians(5.0), axis=0)
        return ok.reshape(len(thetas), k).all(axis=1)
