"""The foraging task: the forage layer above a frozen balance layer (thesis §4.2)."""

from __future__ import annotations

import numpy as np

from agents.observation import vision_index
from arena.layer_tasks.base import ArenaLayerTask, _approach_reward, goal_bonus
from behaviours.layers import forage, spec
from behaviours.stack import Arrays

__all__ = ["Forage", "forage_reward"]


def forage_reward(obs, options: dict) -> np.ndarray:
    """The forage task's reward per period (:class:`Forage`) on the cues of a forage layer
    with ``options``: its steering cue and its distance regression."""
    opts = spec("forage").resolve(options)
    fit = tuple(opts[f"d_b{k}"] for k in range(4))
    d = forage.charger_distance(Arrays, obs, vision_index("green", "c_y"), vision_index("green", "visible"), fit)
    return _approach_reward(obs, "green", 0.0, 10.0, cue=opts["steer"], distance=d)


class Forage(ArenaLayerTask):
    """Find the charger and start charging (thesis §4.2): the forage layer above a frozen
    balance layer (the hand-tuned :data:`arena.scenario.FROZEN_BALANCE`), analytic vision.

    Start: lying on its bumper on the green circle's edge (0.44 m from the plate), heading random, the
    battery at one LED (hungry). Reward per period while the circle is seen:
    ``exp(-1.2 (theta_dot / Z_thd)^2 - 1.2 (s / Z_s)^2 - 0.6 (D / Z_D)^2)`` on the forage
    layer's cues (its steering cue s, c_x by default, and its distance regression D) with
    Z_thd = 173 deg/s (the balance limit), Z_s = 0.3 and Z_D = 10 dm (the ranges of
    the cues, so each term spans [-1, 1] before squaring); 0 while it is not; plus
    r_b = T/3 = 4000 plus 1 per period left (:func:`goal_bonus`) when charging starts, which ends the episode. 12 000 periods. The robot's
    initialization (behaviours.scales). Success: from 4 fixed starts (lying forward and back
    in turn), charging starts in at least 3."""

    name = "forage"
    horizon = 12_000
    vision = "analytic"
    n_chargers = 1
    battery_level = 0.2
    start_distance_m = 0.44
    default_stack = {
        "layers": [
            {"name": "balance", "params": "hand"},
            {"name": "forage", "params": "robot", "options": {"angle_unit": "rad"}},
        ],
        "learned": "forage",
    }

    def place(self, world, rngs) -> None:
        for i, g in enumerate(rngs):
            a = g.uniform(-np.pi, np.pi)
            world.x[i, 6:8] = world.chargers[i] + self.start_distance_m * np.array([np.cos(a), np.sin(a)])
            world.x[i, 3] = 0.0
            self.lie(world, i, i, g)  # lying, as every goal task starts

    def reward(self, world, obs, stack):
        charging = world.charging[self.learners]
        r = forage_reward(obs, self.stack_spec.layers[self.stack_spec.index("forage")].options)
        return r + np.where(charging, goal_bonus(self.horizon / 3, self.horizon, world.steps), 0.0), charging

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = self.success_starts
        self.forced_sides = self._alternating_sides(len(thetas), k)
        try:
            out = self.run(np.repeat(thetas, k, axis=0), self._fixed_rngs(len(thetas)))
        finally:
            self.forced_sides = None
        return out["done"].reshape(len(thetas), k).sum(axis=1) >= 3
