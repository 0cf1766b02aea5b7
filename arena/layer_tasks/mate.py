"""The mating task: the sender's mate layer with a fixed receiver (thesis §4.3)."""

from __future__ import annotations

import numpy as np

from arena.layer_tasks.base import _approach_reward, _PairTask, goal_bonus
from behaviours.genome import Genome, encode
from behaviours.stack import LAYER_CLASSES

__all__ = ["Mate"]


class Mate(_PairTask):
    """Mate with a fixed receiver (thesis §4.3): the sender's mate layer (the approach law
    to D = 3 dm on the receiver's heart, then the QR handshake) above a frozen balance
    layer; the receiver runs the mate layer's receiver role. Each robot's QR code is its
    mate genes as a genome.

    Starts, lying (the thesis's sender "could stand up"): 1 m from the receiver facing it,
    turned 10 or -20 deg, or facing away. The thesis starts face to face only; the
    facing-away start is the approach task's X4, so that the layer meets the cue of a
    receiver out of view (c_x = +-0.4, D = 10), which is all that the HIL and a robot
    without a partner in sight ever see: the layers learned from face-to-face starts
    alone spun and fell there (docs/behaviours.md). Reward: the approach
    reward toward D = 3 (Z_D = 10, the thesis's invisible D) plus r_m = 2T/3 and 1 per period left (:func:`goal_bonus`) when the
    mating completes, which ends the episode. T = 3000 (15 s). The robot's initialization
    (behaviours.scales). Success: the mean policy completes from at least 3 of the 4
    starts, lying forward and back in turn."""

    name = "mate"
    horizon = 3000
    read_qr = True
    needs = ("mate",)
    starts = ((1.0, 0.0), (1.0, 10.0), (1.0, -20.0), (1.0, 180.0))
    default_stack = {
        "layers": [{"name": "balance", "params": "hand"}, {"name": "mate", "params": "robot", "options": {"angle_unit": "rad"}}],
        "learned": "mate",
    }

    def make_layer(self, use, params, n):
        if use.name != "mate":
            return super().make_layer(use, params, n)
        mate = LAYER_CLASSES["mate"]
        genes = np.broadcast_to(np.atleast_2d(np.asarray(params, dtype=float)), (n, mate.spec.dim))
        roles = np.tile([mate.SENDER, mate.RECEIVER], n // 2)
        payloads = [encode(Genome(f"robot_{j}", "mate", tuple(float(v) for v in genes[j]))) for j in range(n)]
        return mate(params, roles=roles, payload=payloads, **use.options)

    def reward(self, world, obs, stack):
        done = self.layer(stack, "mate").completed[self.learners]
        bonus = goal_bonus(2 * self.horizon / 3, self.horizon, world.steps)
        return _approach_reward(obs, "red", 3.0, 10.0) + np.where(done, bonus, 0.0), done

    def succeeded(self, out) -> np.ndarray:
        return out["done"]
