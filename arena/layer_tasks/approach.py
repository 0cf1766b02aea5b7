"""The approach task: the approach layer on a partner's figure (thesis §3.4.3.2)."""

from __future__ import annotations

import numpy as np

from agents.observation import INDEX
from arena.layer_tasks.base import _approach_reward, _PairTask
from behaviours.stack import Masked

__all__ = ["Approach"]


class Approach(_PairTask):
    """Approach a visual target (thesis §3.4.3.2): the 14-parameter approach layer on a
    partner robot's blue figure, to D = 5 dm, above a frozen balance layer. The learned
    layer is the learner's alone: the partner runs the others.

    Starts X1..X4, lying (as the thesis's: "The robot lies down and faces straight ahead
    ... and faces back to the target with initial state X4"): 0.2 m facing it, 1 m facing
    it, 1 m turned 30 deg away, 1 m facing away. Reward: :func:`_approach_reward` (Z_D = 5 dm); a forced stop at D <= 1 ends the
    episode. 12 000 periods. The robot's
    initialization (behaviours.scales). Success: from each start the mean
    policy ends (last 5 s) seeing the target at |D - 5| <= 1.5 with |c_x| <= 0.1, in at
    least 3 of the 4 starts, lying forward and back in turn."""

    name = "approach"
    horizon = 12_000
    starts = ((0.2, 0.0), (1.0, 0.0), (1.0, 30.0), (1.0, 180.0))
    default_stack = {
        "layers": [
            {"name": "balance", "params": "hand"},
            {"name": "approach", "params": "robot", "options": {"angle_unit": "rad", "colour": "blue", "d_target": 5.0}},
        ],
        "learned": "approach",
    }

    def make_layer(self, use, params, n):
        layer = super().make_layer(use, params, n)
        if use.name == self.stack_spec.learned:
            return Masked(layer, np.arange(n) % self.robots_per_room == 0)
        return layer

    def screens(self, screen):
        screen = screen.copy()
        screen[1::2] = 2  # the partner shows the blue figure
        return screen

    def reward(self, world, obs, stack):
        stop = (obs[:, INDEX["blue_visible"]] > 0) & (obs[:, INDEX["blue_D"]] <= 1.0)
        return _approach_reward(obs, "blue", 5.0, 5.0), stop

    def final_ok(self, obs) -> np.ndarray:
        seen = obs[:, INDEX["blue_visible"]] > 0
        return seen & (np.abs(obs[:, INDEX["blue_D"]] - 5.0) <= 1.5) & (np.abs(obs[:, INDEX["blue_c_x"]]) <= 0.1)

    def succeeded(self, out) -> np.ndarray:
        return out["final_fraction"] >= 0.8
