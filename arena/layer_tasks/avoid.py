"""The collision-avoidance task: the avoid layer above a frozen forage layer, on the
infrared range sensor (:mod:`arena.sensors.range`): find and pass a narrow gap in a
barrier of dead robots between the robot and the charger."""

from __future__ import annotations

import math

import numpy as np

from arena.layer_tasks.base import ArenaLayerTask, goal_bonus
from arena.layer_tasks.forage import forage_reward
from agents.ranger import RangeParams
from arena.sensors.range import touching

__all__ = ["Avoid"]


class Avoid(ArenaLayerTask):
    """Reach the charger through a gap without touching anything: the avoid layer
    (learned) above the hand-written forage layer (:data:`arena.scenario.HAND_FORAGE`)
    and the frozen balance layer (:data:`arena.scenario.FROZEN_BALANCE`), analytic
    vision, the range sensor on.

    Room: 3 m x 3 m, the charger moved to its centre. Start (per episode, from its
    generator): upright, hungry (battery 0.2), 1.2 m from the plate at a random bearing,
    heading at the plate +- 15 deg. Between them a barrier: a row of ``tombs`` = 8 dead
    robots (their batteries empty: they die in the first period and stay as static
    circles of r_f = 0.07 m, as the population's dead do) across the line to the plate at
    0.55-0.75 m from it, 0.15 m apart (1 cm between surfaces: no robot passes), 4 on each
    side of one gap of ``gap_m`` = 0.30 m between surfaces (the robot's 0.14 m and 8 cm
    to spare on each side); the gap's centre is shifted sideways off the line by up to
    ``gap_shift_m`` = 0.25 m. The row spans 1.48 m, so the robot heading at the plate
    meets it beside the gap or in its mouth off centre, and must move sideways by up to
    about 0.25 m (plus its heading error) while the row is within d_act = 0.30 m.

    Why the rule-derived eta0 fails (stated before any learning run): its k_turn = 200
    cmd/m was derived from a wall's face (turn pi/2 while covering d_act, a yaw rate of
    0.23 rad/s at a range difference of d_act / 2 = 0.15 m). Between a gap's edges the
    left and right readings differ by a few centimetres only (the offset's geometry,
    about 2 e / sin 40 deg for an offset e), so the turn that should centre the robot in
    the gap is two to five times too slow; the robot reaches the row still off centre
    and scrapes an edge tomb. Measured while designing (no learning run): eta0 reaches
    the plate without contact from 4-5 of the 20 fixed starts; the same mean with k_turn
    300 cmd/m (+1 sigma0) from 18, so a learner can pass.

    Return (rules set before any run): per period without contact the forage task's
    reward (:class:`arena.layer_tasks.forage.Forage`: the thesis's approach reward on
    the green circle's delta and D, in [0, 1]); per period in contact
    (:func:`arena.sensors.range.touching`: within 1 mm of a wall, a box or a robot) -1,
    the most a period can earn, instead; and, when charging starts, which ends the
    episode, r_b = T/3 = 4000 plus 1 for each period left (what the remaining periods
    could have earned at most, so that arriving sooner always pays more than waiting
    near the plate; the forage task's fixed T/3 does not), paid only if the robot has
    not touched anything so far (reaching the plate without contact is the goal).
    12 000 periods (60 s). Initialization: the spec's eta0 and sigma0
    (:data:`behaviours.layers.LAYERS`). Success: from the 20 fixed starts
    (:attr:`success_starts`), the plate reached without any contact in at least 18
    (90 %); :meth:`success_rate` gives the fraction."""

    name = "avoid"
    horizon = 12_000
    vision = "analytic"
    n_chargers = 1
    battery_level = 0.2
    start_distance_m = 1.2
    tombs = 8
    success_starts = 20
    robots_per_room = 1 + tombs
    tomb_spacing_m = 0.15
    gap_m = 0.30
    gap_shift_m = 0.25

    default_stack = {
        "layers": [
            {"name": "balance", "params": "hand"},
            {"name": "forage", "params": "hand"},
            {"name": "avoid", "params": "eta0", "options": {"angle_unit": "rad"}},
        ],
        "learned": "avoid",
    }

    def tomb_offsets(self, world, shift_m: float) -> np.ndarray:
        """The tombs' sideways offsets (m) along the row from the line to the plate: half
        on each side of the gap, whose centre is at ``shift_m``."""
        edge = self.gap_m / 2 + world.config.footprint_radius_m  # the first tomb's centre
        side = edge + self.tomb_spacing_m * np.arange(self.tombs // 2)
        return shift_m + np.concatenate([side, -side])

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
            row = centre + g.uniform(0.55, 0.75) * out
            offsets = self.tomb_offsets(world, g.uniform(-self.gap_shift_m, self.gap_shift_m))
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
        bonus = goal_bonus(self.horizon / 3, self.horizon, world.steps)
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
