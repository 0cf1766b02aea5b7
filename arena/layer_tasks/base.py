"""What the layer-learning tasks share (thesis §3.4.3, §4): :class:`ArenaLayerTask`, one
robot learning one behaviour layer of a stack in its own room of one world, a
:class:`arena.scenario.Scenario` whose stack is data; :class:`_PairTask`, a learner with
a fixed partner robot per room; and the thesis's approach reward.
"""

from __future__ import annotations

import math

import numpy as np

from agents.imu import ImuParams
from agents.observation import INDEX
from arena.scenario import Scenario, StackError, run_stack
from arena.task import Task
from arena.world import ArenaConfig
from behaviours.layers import spec
from behaviours.scales import with_balance_below

__all__ = ["ArenaLayerTask", "goal_bonus"]


def _approach_reward(obs, colour: str, d_target: float, z_d: float, cue: str = "c_x", distance=None) -> np.ndarray:
    """The thesis's approach reward (§6) while the target is seen, 0 otherwise:
    ``exp(-1.2 (theta_dot / Z_thd)^2 - 1.2 (c / Z_c)^2 - 0.6 ((D - d) / Z_D)^2)`` with
    Z_thd = 173 deg/s, the steering cue c (c_x, or delta) over Z_c = 0.3 (its range) and
    Z_D the distance cue's span; D is the observation's, or ``distance`` (dm) where
    given (the forage layer's regression)."""
    seen = obs[:, INDEX[f"{colour}_visible"]] > 0
    r = np.exp(
        -1.2 * (obs[:, INDEX["theta_dot"]] / math.radians(173.0)) ** 2
        - 1.2 * (obs[:, INDEX[f"{colour}_{cue}"]] / 0.3) ** 2
        - 0.6 * (((obs[:, INDEX[f"{colour}_D"]] if distance is None else distance) - d_target) / z_d) ** 2
    )
    return np.where(seen, r, 0.0)


def goal_bonus(bonus: float, horizon: int, steps: int) -> float:
    """What an episode earns when its goal event (charging, a completed mating) ends it:
    the thesis's ``bonus`` plus 1 for each of the ``horizon - steps`` periods left, the
    most those periods could have earned (a period's reward is at most 1). Ours, not the
    thesis's: with its fixed bonus alone (T/3 = 4000 for foraging) a robot that keeps the
    target in view without reaching it (up to 12 000 over 60 s) earns more than one that
    arrives, so arriving would not pay; with the periods left added, arriving sooner
    always pays more than waiting (docs/behaviours.md, "Rewards")."""
    return bonus + (horizon - steps)


class ArenaLayerTask(Task, Scenario):
    """Learn one behaviour layer of a stack in the arena (thesis §3.4.3, §4).

    Every episode of a batch is one robot in its own room of one :class:`arena.world.World` (rooms
    never interact), stepped together at dt = 5 ms by :func:`arena.scenario.run_stack`;
    each episode's room is laid out from its own generator. The stack is
    ``default_stack`` (data) or the one given (``stack``: a scenario file's
    ``[stack]``); its learned layer is the task's parameter vector, and that layer's
    parameters in the description are the search's initial mean. Subclasses give the
    ``name``, ``horizon``, ``default_stack``, the reward and the success criterion, and
    where needed the start (``place``), ``screens`` and ``final_ok``.

    The observation's tilt and rate are the phone IMU's (:attr:`imu`, the HIL's model
    :mod:`agents.imu`, each episode's IMU derived from its generator), so a learned
    bundle meets in the HIL the sensor it learned with; ``imu = None`` (on the class or
    an instance) gives exact ones.
    """

    dt_s = 0.005
    vision = "none"
    size_m = (3.0, 3.0)
    n_chargers = 0
    battery_level = 1.0
    success_starts = 4
    robots_per_room = 1  # the learner is each room's first robot; the others are partners
    read_qr = False
    #: tilt and rate as the phone's IMU gives them (the HIL's model); None: exact
    imu = ImuParams()

    def __init__(self, horizon: int | None = None, stack=None) -> None:
        Scenario.__init__(self, stack)
        if horizon is not None:
            if int(horizon) != horizon or horizon < 1:
                raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
            self.horizon = int(horizon)
        learned = self.stack_spec.learned_use
        layer = spec(learned.name)
        self.dim = layer.dim
        self.initial_mean = np.asarray(self._initial_params(learned), dtype=float)
        self.initial_sigma = np.asarray(learned.sigma0, dtype=float)  # the named set's spread, or the spec's
        self.initial_low = self.initial_high = self.initial_mean

    def _initial_params(self, learned) -> tuple:
        """The learned layer's initial mean: its params, and with the robot's
        initialization (``params = "robot"``) above a balance layer of the same angle
        unit, that layer's genes in its balance places
        (:func:`behaviours.scales.with_balance_below`, the thesis's procedure)."""
        names = self.stack_spec.names
        below = [u for u in self.stack_spec.layers[: names.index(learned.name)] if u.name == "balance"]
        if learned.named != "robot" or learned.name == "balance" or not below:
            return learned.params
        unit = spec(learned.name).resolve(learned.options)["angle_unit"]
        if spec("balance").resolve(below[-1].options)["angle_unit"] != unit:
            return learned.params
        return with_balance_below(learned.name, learned.params, below[-1].params)

    @classmethod
    def check_stack(cls, stack) -> None:
        super().check_stack(stack)
        if stack.learned is None:
            raise StackError("learned", f"missing: the {cls.name} task learns one layer of its stack (its layers: {', '.join(stack.names)})")

    def config(self, n_rooms: int) -> ArenaConfig:
        return ArenaConfig(
            n_robots=n_rooms * self.robots_per_room,
            n_rooms=n_rooms,
            n_chargers=self.n_chargers,
            size_m=self.size_m,
            start="lying",
            battery_level=self.battery_level,
            dt_s=self.dt_s,
            room_layout="exact",
        )

    def bundle_layers(self, theta):
        """The learned stack as bundle layers (:mod:`behaviours.bundle`)."""
        return self.stack_spec.bundle_layers(theta)

    def record(self, theta, path, seed: int = 0, fps: float = 5.0, scale_px_per_m: float = 150.0):
        """Write a GIF of one episode of ``theta``: the room from above with the
        learner's camera frame as an inset."""
        from arena.sensors.camera import Camera, CameraParams
        from arena.sensors.render import render
        from arena.topdown import top_down, with_inset, write_gif

        frames = []
        every = max(1, int(round(1.0 / (fps * self.dt_s))))
        cam = CameraParams()

        def grab(t, world):
            if t % every == 0:
                frames.append(
                    with_inset(top_down(world, scale_px_per_m, rooms=[0]), render(Camera(world, cam), 0), scale=1)
                )

        self.run(np.atleast_2d(np.asarray(theta, dtype=float)), [np.random.default_rng(seed)], on_step=grab)
        return write_gif(frames, path, fps)

    def run(self, thetas, rngs, on_step=None) -> dict:
        """One episode per row of ``thetas`` (the learned layer's parameters), each with
        its generator of ``rngs``: the returns, the learners' tilt trace, which episodes
        ended and the fraction of the last 5 s where :meth:`final_ok` held.
        ``on_step(t, world)`` is called after every period (recording)."""
        n, k = len(thetas), self.robots_per_room
        world, observer, stack = self.start(np.repeat(thetas, k, axis=0), rngs)
        learners = self.learners = np.arange(n) * k
        ret = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        trace = np.zeros((self.horizon, n))
        window = min(self.horizon, int(round(5.0 / self.dt_s)))
        final = np.zeros(n)

        reward, last_window = self.reward, self.horizon - window

        def observed(t, obs):
            seen = obs[learners]
            r, end = reward(world, seen, stack)
            np.add(ret, np.where(done, 0.0, r), out=ret)
            np.logical_or(done, end, out=done)
            trace[t] = world.x[learners, 2]
            if t >= last_window:
                np.add(final, self.final_ok(seen), out=final)
            if on_step is not None:
                on_step(t, world)

        run_stack(world, observer, stack, self.horizon, screens=self.screens, on_observe=observed)
        return {"returns": ret, "theta": trace, "done": done, "final_fraction": final / window}

    def final_ok(self, obs) -> np.ndarray:
        """Whether each learner is where the task wants it, counted over the last 5 s."""
        return np.zeros(len(obs), dtype=bool)

    #: while a success check runs: each episode's lying side (+1 or -1 times the bumper
    #: angle), alternating over the fixed starts, so that a policy that stands up from one
    #: side only cannot pass (the thesis's success: "stand up regardless of its initial
    #: position", §3.4.3.2); None: the side is the episode generator's
    forced_sides = None

    def lie(self, world, row: int, i: int, g) -> None:
        """Lay robot ``row`` (episode ``i``, generator ``g``) on its bumper: the side
        :meth:`World.lying_tilts` draws, or the success check's (:attr:`forced_sides`; the
        draw is still made, so the episode's other draws are the same)."""
        tilt = world.lying_tilts(g, 1)[0]
        world.x[row, 2] = tilt if self.forced_sides is None else self.forced_sides[i] * abs(tilt)

    def _alternating_sides(self, n_rows: int, k: int) -> list:
        return [1.0 if j % 2 == 0 else -1.0 for _ in range(n_rows) for j in range(k)]

    def _fixed_rngs(self, n_rows: int) -> list:
        seeds = np.random.SeedSequence(12345).spawn(self.success_starts)
        return [np.random.default_rng(seeds[k]) for _ in range(n_rows) for k in range(self.success_starts)]


class _PairTask(ArenaLayerTask):
    """A learner and a fixed partner per room; the partner stands at the room's centre
    facing the learner's start. Start poses (distance from the partner's screen in m,
    the learner's heading off the line to the partner in degrees) are drawn per episode
    from its generator (the thesis cycled them every 5 episodes). The learner starts
    lying on its bumper, forward or back by its generator (:meth:`lie`; in the success
    check the sides alternate over the starts), as
    the thesis's do ("The robot lies down", §3.4.3.2; "the sender could stand up",
    §4.3.2), so the layer's stand-up genes (omega, beta) are learned with the rest, as
    the HIL and a robot at rest need them; the partner stands upright."""

    robots_per_room = 2
    vision = "analytic"
    starts = ((1.0, 0.0),)

    def __init__(self, horizon: int | None = None, stack=None) -> None:
        super().__init__(horizon, stack)
        self.forced_starts = None

    def place(self, world, rngs) -> None:
        for i, g in enumerate(rngs):
            k = self.forced_starts[i] if self.forced_starts is not None else int(g.integers(len(self.starts)))
            dist, off = self.starts[k]
            a = g.uniform(-np.pi, np.pi)
            target, learner = 2 * i + 1, 2 * i
            centre = world.room_origin[i] + np.array(self.size_m) / 2
            facing = np.array([math.cos(a), math.sin(a)])
            world.x[target, :] = 0.0
            world.x[target, 6:8], world.x[target, 4] = centre, a
            world.x[learner, :] = 0.0
            world.x[learner, 6:8] = centre + (dist + 0.17) * facing  # axle behind the camera and screen
            world.x[learner, 4] = a + math.pi + math.radians(off)
            self.lie(world, learner, i, g)  # lying, as the thesis's robots start (§3.4.3.2, §4.3.2)

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = len(self.starts)
        self.forced_starts = [j for _ in range(len(thetas)) for j in range(k)]
        self.forced_sides = self._alternating_sides(len(thetas), k)
        try:
            out = self.run(
                np.repeat(thetas, k, axis=0), [np.random.default_rng(j) for _ in range(len(thetas)) for j in range(k)]
            )
        finally:
            self.forced_starts = self.forced_sides = None
        ok = self.succeeded(out)
        return ok.reshape(len(thetas), k).sum(axis=1) >= k - 1
