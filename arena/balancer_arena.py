r"""The arena as a PettingZoo parallel environment (and a gymnasium one-robot wrapper)."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agents.motor import MAX_COMMAND
from agents.observation import CORE_NAMES, TARGET_COLOURS
from arena.sensors.blobs import distance_scale
from arena.sensors.camera import CameraParams
from arena.sensors.observer import Observer, qr_reader
from arena.sensors.render import camera_frames
from arena.topdown import top_down
from arena.world import SCREEN_STATES, ArenaConfig, World

_SCREEN_VALUES = frozenset(range(len(SCREEN_STATES)))

__all__ = ["BalancerArena", "parallel_env", "SingleRobotEnv"]


class BalancerArena(ParallelEnv):
    """Smartphone balancers in a room with chargers, batteries and cameras.

    ## Agents
    ``robot_0 ... robot_{n-1}``, one per balancer. A robot whose battery runs empty is
    terminated and removed from ``agents``; it is never revived and its id is never
    reused (its body stays in the room as an obstacle).

    ## Action Space
    ``Dict(motors=Box(-1000, 1000, (2,), float32), screen=Discrete(4))``: the left and
    right motor commands (thesis §2.2: sign = direction, magnitude = PWM duty x 1000),
    held for one control period; the screen shows nothing (0), a red heart (1), a blue
    figure (2) or a QR code (3) of the robot's payload text (``set_payload``).

    ## Observation Space
    ``Box(float32, (21,))``, in :data:`agents.observation.CORE_NAMES` order:
    ``theta`` (rad, body tilt, + forward), ``theta_dot`` (rad/s), ``phi_dot_L``,
    ``phi_dot_R`` (rad/s, the encoders: wheel speed relative to the body),
    ``battery_leds`` (lit LEDs / 4, the only level the phone can read), ``charging``
    (0/1), then for each target colour green (charger circle), red (heart on a screen)
    and blue (blue figure on a screen): ``visible`` (0/1), ``c_x``, ``c_y`` (blob
    centre in [-0.3, 0.3], + right / down), ``D`` (dm, ``a / sqrt(area)``) and ``delta``
    (the steering cue). Vision updates once per camera frame (``frame_period_s``,
    default 30 ms) and holds in between. An invisible target reads ``c_x = delta =
    +-0.4`` (sign of the last visible value) and ``D = 15`` (thesis §6), with ``c_y = 0``.
    ``vision="camera"`` renders each robot's frame and reads it with OpenCV
    (:mod:`agents.perception`); ``vision="analytic"`` computes the same features from
    geometry (no occlusion); ``vision="none"`` leaves them at the invisible values.

    ## Rewards
    The stand-up-and-balance reward of thesis §6: 1 for every control period with
    ``|theta| < 5 deg`` and ``|theta_dot| < 173 deg/s``, else 0. Behaviour layers and
    scenarios define their own rewards from ``infos``.

    ## Episode End
    A robot is terminated when its battery is empty. Every remaining robot is truncated
    after ``max_cycles`` steps. ``infos[agent]`` holds ``battery_level`` (0..1),
    ``position`` (m, in the robot's room), ``heading`` (rad), ``contact`` (pymunk changed its motion),
    ``diverged`` (the integration failed; the state was kept), and ``qr`` (a decoded
    payload ``{"from": agent, "text": ...}`` or None, when ``read_qr`` is on and the
    robot's camera read another robot's QR code this frame).

    ## Arguments
    ``n_robots``, ``n_chargers`` (per room), ``size_m``, ``obstacles``, ``n_rooms``
    (independent copies of the room side by side, the robots split evenly: robots in
    different rooms never meet or see each other), ``dt_s`` (control period,
    default 0.005 s), ``substeps`` (RK4 per period), ``start`` ("lying" or "upright"),
    ``battery_level`` and the rest of :class:`arena.world.ArenaConfig` through
    ``config``; ``vision`` ("camera", "analytic" or "none"), ``camera``
    (:class:`arena.sensors.camera.CameraParams`), ``read_qr`` (read QR screens each frame:
    "decode" renders the receiver's crop and decodes it with ``cv2.QRCodeDetector``,
    "geometry" applies that decoder's fitted envelope to the code's projection, True, the
    default, picks "decode" with cameras and "geometry" otherwise, False turns reading
    off), ``max_cycles`` (default 2000), ``render_mode``
    ("rgb_array": top-down frames; ``camera_frames()`` gives the robots' own views).
    """

    metadata = {"render_modes": ["rgb_array"], "name": "phonebots_arena_v0", "is_parallelizable": True}

    def __init__(
        self,
        n_robots: int = 4,
        n_chargers: int = 1,
        vision: str = "analytic",
        render_mode: str | None = None,
        max_cycles: int = 2000,
        config: ArenaConfig | None = None,
        camera: CameraParams | None = None,
        read_qr: bool | str = True,
        **config_fields,
    ) -> None:
        if vision not in ("camera", "analytic", "none"):
            raise ValueError(f"vision must be 'camera', 'analytic' or 'none', got {vision!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        base = config or ArenaConfig()
        fields = {
            **{f: getattr(base, f) for f in base.__dataclass_fields__},
            "n_robots": n_robots,
            "n_chargers": n_chargers,
            **config_fields,
        }
        if "size_m" in fields:
            fields["size_m"] = tuple(fields["size_m"])
        if "obstacles" in fields:
            fields["obstacles"] = tuple(tuple(b) for b in fields["obstacles"])
        self.config = ArenaConfig(**fields)
        self.vision = vision
        self.camera = camera or CameraParams()
        qr_reader(read_qr, vision)  # validated here, used by the observer
        self.read_qr = read_qr
        self.render_mode = render_mode
        self.max_cycles = max_cycles
        self.possible_agents = [f"robot_{i}" for i in range(self.config.n_robots)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._living: set[str] = set()
        self.world: World | None = None
        self._scales = {
            c: distance_scale(self.camera, c, self.config.robot, self.config.charger_radius_m)
            for c in TARGET_COLOURS
        }
        self._seed_rng = np.random.default_rng()
        high = np.full(len(CORE_NAMES), np.inf, dtype=np.float32)
        self._obs_space = spaces.Box(-high, high, dtype=np.float32)
        self._act_space = spaces.Dict(
            {
                "motors": spaces.Box(-MAX_COMMAND, MAX_COMMAND, (2,), dtype=np.float32),
                "screen": spaces.Discrete(len(SCREEN_STATES)),
            }
        )

    # PettingZoo: the same space object on every call
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self._act_space

    # -- episode --------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed_rng = np.random.default_rng(seed)
        rng = np.random.default_rng(self._seed_rng.integers(2**63))
        self.world = World(self.config, rng)
        self.agents = list(self.possible_agents)
        self._cycles = 0
        self.observer = Observer(self.world, self.camera, self.vision, self.read_qr, self._scales)
        self._rooms = self.world.room.tolist()
        obs = self.observer.observe()
        self._living = set(self.agents)
        infos = self._infos()
        return {a: obs[self.agent_name_mapping[a]] for a in self.agents}, {
            a: infos[self.agent_name_mapping[a]] for a in self.agents
        }

    def set_payload(self, agent: str, text: str) -> None:
        """The text a robot's screen encodes as a QR code when its screen state is 3."""
        if not isinstance(text, str) or not text or len(text) > 2000:
            raise ValueError("a payload must be a non-empty string of at most 2000 characters")
        self.world.payloads[self.agent_name_mapping[agent]] = text

    def step(self, actions):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        w = self.world
        agents = self.agents
        if len(agents) == w.n and list(actions) == agents:  # every robot acts, in index order
            commands, screens = self._parse_all(actions)
        else:
            living, rows = self._living, []
            for agent in actions:
                i = self.agent_name_mapping.get(agent)
                if i is None or agent not in living:
                    raise ValueError(f"{agent!r} is not a living agent of this environment")
                rows.append(i)
            # the others get zero commands and keep their screens
            commands, screens = np.zeros((w.n, 2)), w.screens.copy()
            if rows:
                commands[rows], screens[rows] = self._parse(actions)
        w.advance(commands, screens)
        self._cycles += 1
        self.observer.after_step()
        obs = self.observer.observe()
        trunc_all = self._cycles >= self.max_cycles
        infos_all = self._infos()
        if len(agents) == w.n and w.n_alive == w.n:  # nobody has died yet
            reward = w.stands.astype(float).tolist()
            out = (
                dict(zip(agents, obs)),
                dict(zip(agents, reward)),
                dict.fromkeys(agents, False),
                dict.fromkeys(agents, trunc_all),
                dict(zip(agents, infos_all)),
            )
            if trunc_all:
                self.agents, self._living = [], set()
            return out
        alive = w.alive.tolist()
        reward = (w.stands & w.alive).astype(float).tolist()
        observations, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in agents:
            i = self.agent_name_mapping[agent]
            observations[agent] = obs[i]
            rewards[agent] = reward[i]
            terms[agent] = not alive[i]
            truncs[agent] = trunc_all and alive[i]
            infos[agent] = infos_all[i]
        self.agents = [a for a in agents if not (terms[a] or truncs[a])]
        self._living = set(self.agents)
        return observations, rewards, terms, truncs, infos

    def _parse_all(self, actions: dict) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_parse` for every robot acting in index order: the motor commands go
        into the world's command buffer; anything unusual takes :meth:`_parse`."""
        buf = self.world.backend.command_buffer
        try:
            vals = actions.values()
            buf[...] = [a["motors"] for a in vals]
            screens = [a["screen"] for a in vals]
            screen = np.array(screens)
        except (TypeError, KeyError, ValueError, IndexError):
            return self._parse(actions)
        if self.world.backend.commands_finite() and screen.dtype.kind in "iu" and set(screens) <= _SCREEN_VALUES:
            return buf, screen  # the motor model saturates commands beyond ±MAX_COMMAND
        return self._parse(actions)

    def _parse(self, actions: dict) -> tuple[np.ndarray, np.ndarray]:
        """All agents' actions as arrays, validated together; an error names the agent."""
        try:
            motors = np.array([a["motors"] for a in actions.values()], dtype=float).reshape(len(actions), 2)
            screen = np.array([a["screen"] for a in actions.values()])
            if screen.dtype.kind not in "iub":  # integers (a bool counts as 0 or 1, as in gymnasium)
                raise ValueError
            screen = screen.astype(np.int64, copy=False)
        except (TypeError, KeyError, ValueError, IndexError):
            for agent, act in actions.items():
                try:
                    np.asarray(act["motors"], dtype=float).reshape(2)
                    if np.asarray(act["screen"]).dtype.kind not in "iub":
                        raise ValueError("the screen state must be an integer")
                except (TypeError, KeyError, ValueError, IndexError) as exc:
                    raise ValueError(
                        f"action of {agent!r} must be {{'motors': [c_L, c_R], 'screen': 0..3}}, got {act!r}"
                    ) from exc
            raise ValueError("actions must be {'motors': [c_L, c_R], 'screen': 0..3} per agent") from None
        bad = ~np.all(np.isfinite(motors), axis=1) | (screen < 0) | (screen >= len(SCREEN_STATES))
        if not bad.any():
            return motors, screen  # the motor model saturates commands beyond ±MAX_COMMAND
        k = int(np.flatnonzero(bad)[0])
        agent = list(actions)[k]
        if not np.all(np.isfinite(motors[k])):
            raise ValueError(f"motor commands of {agent!r} must be finite, got {motors[k].tolist()}")
        raise ValueError(f"screen of {agent!r} must be 0..{len(SCREEN_STATES) - 1}, got {int(screen[k])}")

    # -- observation --------------------------------------------------------------
    def _infos(self) -> list[dict]:
        w = self.world
        level = (w.batteries.energy_j / w.batteries.params.capacity_j).tolist()
        pos = (w.x[:, 6:8] - w.robot_origin).tolist()
        heading = w.x[:, 4].tolist()
        contact, diverged = w.contact.tolist(), w.diverged.tolist()
        names = self.possible_agents
        qr = [None if q is None else {"from": names[q[0]], "text": q[1]} for q in self.observer.qr]
        return [
            {
                "room": r,
                "battery_level": b,
                "position": (p[0], p[1]),
                "heading": h,
                "contact": c,
                "diverged": d,
                "qr": q,
            }
            for r, b, p, h, c, d, q in zip(self._rooms, level, pos, heading, contact, diverged, qr)
        ]

    # -- rendering ------------------------------------------------------------------
    def camera_frames(self) -> dict[str, np.ndarray]:
        """Each living robot's camera frame (RGB, ``camera.height_px x width_px``)."""
        frames = camera_frames(self.observer.camera)
        return {self.possible_agents[i]: img for i, img in frames.items()}

    def render(self, scale_px_per_m: float = 150.0):
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode; pass render_mode='rgb_array'")
            return None
        return top_down(self.world, scale_px_per_m)

    def close(self) -> None:
        self.world = None


def parallel_env(**kwargs) -> BalancerArena:
    """``arena.parallel_env(n_robots=4, n_chargers=1, vision="camera", ...)``."""
    return BalancerArena(**kwargs)


class SingleRobotEnv(gym.Env):
    """One robot of a :class:`BalancerArena` as a gymnasium environment.

    Same spaces, rewards and observations as the parallel env's ``robot_0``; the other
    robots (``n_robots - 1``, default 0) stand still with their screens off unless
    ``others`` gives a function ``obs -> action`` for them. Terminated when the battery
    is empty, truncated at ``max_cycles``.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, n_robots: int = 1, others=None, render_mode: str | None = None, **kwargs) -> None:
        self.arena = BalancerArena(n_robots=n_robots, render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.others = others
        self.observation_space = self.arena.observation_space("robot_0")
        self.action_space = self.arena.action_space("robot_0")
        self._obs = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**31))
        obs, infos = self.arena.reset(seed=seed)
        self._obs = obs
        return obs["robot_0"], infos["robot_0"]

    def step(self, action):
        if "robot_0" not in self.arena.agents:
            raise RuntimeError("the episode has ended; call reset()")
        actions = {"robot_0": action}
        for a in self.arena.agents[1:]:
            actions[a] = (
                self.others(self._obs[a]) if self.others else {"motors": np.zeros(2, dtype=np.float32), "screen": 0}
            )
        obs, rew, term, trunc, info = self.arena.step(actions)
        self._obs = obs
        return obs["robot_0"], rew["robot_0"], term["robot_0"], trunc["robot_0"], info["robot_0"]

    def render(self):
        return self.arena.render()
