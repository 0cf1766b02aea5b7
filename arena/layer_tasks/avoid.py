"""The collision-avoidance task: the avoid layer above a frozen forage layer, on the
infrared range sensor (:mod:`arena.sensors.range`), with dead robots between the robot
and the charger."""

from __future__ import annotations

import math

import numpy as np

from arena.layer_tasks.base import ArenaLayerTask
from arena.layer_tasks.forage import forage_reward
from agents.ranger import RangeParams
from arena.sensors.range import touching

__all__ = ["Avoid"]


class Avoid(ArenaLayerTask):
    """Reach the charger without touching anything: the avoid layer (learned) above the
    hand-written forage layer (:data:`arena.scenario.HAND_GENES`) and the frozen balance
    layer (:data:`arena.scenario.FROZEN_BALANCE`), analytic vision, the range sensor on.

    Room: 3 m x 3 m, the charger moved to its centre. Start (per episode, from its
    generator): upright, hungry (battery 0.2), 1.2 m from the plate at a random bearing,
    heading at the plate +- 15 deg; between them a row of ``tombs`` = 5 dead robots (their
    batteries empty: they die in the first period and stay as static circles, as the
    population's dead do), 0.15 m apart (no gap a robot passes: a barrier 0.74 m wide,
    wider than the side rays span at the activation distance), across the line to the
    plate at 0.55-0.75 m from it, shifted sideways by up to 0.1 m.

    Return (rules set before any run): per period without contact the forage task's
    reward (:class:`arena.layer_tasks.forage.Forage`: the thesis's approach reward on
    the green circle's delta and D, in [0, 1]); per period in contact
    (:func:`arena.sensors.range.touching`: within 1 mm of a wall, a box or a robot) -1,
    the most a period can earn, instead; and, when charging starts, which ends the
    episode, r_b = T/3 = 4000 plus 1 for each period left (what the remaining periods
    could have earned at most, so that arriving sooner always pays more than waiting
    near the plate; the forage task's fixed T/3 does not), paid only if the robot has
    not touched anything so far (reaching the plate without contact is the goal). 12 000 periods (60 s). Initialization: the
    spec's eta0 and sigma0 (:data:`behaviours.layers.LAYERS`). Success: from the 20
    fixed starts (:attr:`success_starts`), the plate reached without any contact in at
    least 18 (90 %); :meth:`success_rate` gives the fraction."""

    name = "avoid"
    horizon = 12_000
    vision = "analytic"
    n_chargers = 1
    battery_level = 0.2
    start_distance_m = 1.2
    tombs = 5
    success_starts = 20
    robots_per_room = 1 + tombs
    tomb_spacing_m = 0.15

    default_stack = {
        "layers": [
            {"name": "balance", "params": "hand"},
            {"name": "forage", "params": "hand"},
            {"name": "avoid", "params": "eta0", "options": {"angle_unit": "rad"}},
        ],
        "learned": "avoid",
    }

    def place(self, world, rngs) -> None:
        k = self.robots_per_room
        for i, g in enumerate(rngs):
            centre = world.room_origin[i] + np.array(self.size_m) / 2
            world.chargers[i] = centre
            a = g.uniform(-np.pi, np.pi)
            out = np.array([math.cos(a), math.sin(a)])
            side = np.array([-out[1], out[0]])
            learner = i * k
            world.x[learner, :] = 0.0
            world.x[learner, 6:8] = centre + self.start_distance_m * out
            world.x[learner, 4] = a + math.pi + math.radians(g.uniform(-15.0, 15.0))
            row = centre + g.uniform(0.55, 0.75) * out + g.uniform(-0.1, 0.1) * side
            offsets = (np.arange(self.tombs) - (self.tombs - 1) / 2) * self.tomb_spacing_m
            tombs = np.arange(learner + 1, learner + k)
            world.x[tombs, :] = 0.0
            world.x[tombs, 6:8] = row + offsets[:, None] * side
            world.batteries.energy_j[tombs] = 0.0  # they die in the first period, where they stand
        # the range sensor's noise, seeded from the episodes' generators (after the layout)
        self.ranging = RangeParams(seed=int(rngs[0].integers(2**31)))
        self._touched = np.zeros(len(rngs), dtype=bool)
        self._ended = np.zeros(len(rngs), dtype=bool)

    def reward(self, world, obs, stack):
        charging = world.charging[self.learners]
        contact = touching(world)[self.learners] & ~self._ended
        self._touched |= contact
        self._ended |= charging
        r = np.where(contact, -1.0, forage_reward(obs, self.stack_spec.layers[self.stack_spec.index("forage")].options))
        bonus = self.horizon / 3 + (self.horizon - world.steps)
        return r + np.where(charging & ~self._touched, bonus, 0.0), charging

    def run(self, thetas, rngs, on_step=None) -> dict:
        out = super().run(thetas, rngs, on_step)
        out["touched"] = self._touched.copy()
        return out

    def succeeded(self, out) -> np.ndarray:
        return out["done"] & ~out["touched"]

    def success_rate(self, thetas) -> np.ndarray:
        """For each row, the fraction of the fixed starts from which it reaches the plate
        without any contact."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = self.success_starts
        out = self.run(np.repeat(thetas, k, axis=0), self._fixed_rngs(len(thetas)))
        return self.succeeded(out).reshape(len(thetas), k).mean(axis=1)

    def successes(self, thetas) -> np.ndarray:
        return self.success_rate(thetas) >= 0.9 - 1e-9
