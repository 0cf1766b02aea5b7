r"""The arena: many balancers on a floor with walls, obstacles and chargers (pymunk 7).

Everything is SI (metres, seconds, radians) in a world frame with ``x`` to the east,
``y`` to the north and ``z`` up; the floor is ``[0, W] x [0, H]``.

Robots
    Each robot is the foundation's yaw model (:mod:`agents.model`, state ``[phi,
    phi_dot, theta, theta_dot, psi, psi_dot, p_x, p_y]``), all robots integrated as one
    batch with RK4 (``substeps`` per control period ``dt_s``). The wheel torques come
    from the motor model (:mod:`agents.motor`) driven by the commands ``[c_L, c_R]``
    (±1000, held over the period) and the wheels' speeds relative to the body,
    evaluated inside every RK4 stage: the model's motor step
    (``functions["motor_step"]`` of :mod:`agents.model`), the one the
    hardware-in-the-loop robot (:mod:`hw.hil`) steps with. (Before, the torque was
    computed once per period and held, an explicit Euler step of the motor's back-EMF
    damping, which made a stiff wheel-speed feedback unstable in the arena where it is
    stable on the robot: ``docs/arena.md``.)
Contacts (pymunk)
    In pymunk each robot is a dynamic circle of radius ``footprint_radius_m`` (it covers
    the wheels and the body lying on its bumper). Every period the model proposes a
    motion; the robot's pymunk body gets the velocity and spin that realize it
    (``v = (p_new - p_old) / dt``, ``w = (psi_new - psi_old) / dt``) and one
    ``space.step(dt)`` resolves contacts with walls, obstacles and other robots
    (inelastic). The positions and headings pymunk returns are authoritative; where a
    contact changed a robot's motion, its forward wheel speed becomes
    ``phi_dot = (v_pymunk . heading) / r`` and its yaw rate pymunk's spin (an impulsive
    change of the wheel state; the impulse's effect on pitch is neglected).
Lying robots
    The arena's robot has bumper-floor friction (``bumper_friction`` mu = 0.4, a plastic
    bumper on a floor): while the bumper touches, the wheels still drive, but the
    bumper's Coulomb drag ``mu N`` (``N`` the bumper's normal force, about a third of the
    robot's weight at rest) opposes the motion of the contact point, so a lying robot
    crawls and turns sluggishly instead of driving like an upright one, and wheel torque
    goes partly into pitching it up (see ``docs/arena.md`` for the measured speeds).
Rooms
    ``n_rooms`` copies of the floor, with their own walls, obstacles and chargers, side by
    side ``room_gap_m`` apart; the robots are split evenly (``room``). Nothing crosses a
    room's walls, and a camera sees only its own room, so one world can step many
    independent episodes as one batch (the learning evaluators do).
Chargers (thesis §4.2.1)
    A green floor circle of radius 0.44 m with the charging plate (radius 0.035 m) at its
    centre. A robot charges while its charging sheet is over the plate, taken as: the
    sheet's centre (the axle's floor point) within ``plate_radius_m`` of the plate centre
    and the robot upright enough (``|theta| <= upright_deg``, the switching threshold of
    §6).
Batteries
    :mod:`agents.battery`; the motors' supply power plus the phone's baseline drain it;
    an empty battery ends the robot's life: its body stays where it died as a static
    obstacle and it never moves again. The motors, the model and the batteries of all
    robots advance in one compiled call per period.
State and backend
    The world's state is its public numpy arrays, and the numpy lines of
    :meth:`World.advance` are its laws. Buffers, data addresses, output chunks, pymunk's
    batched body records and the compiled bookkeeping (with a C compiler, a period is
    two calls of ``arena/kernels/world_step.c`` around pymunk's step, tested bit for bit
    against the numpy lines) are the world's :attr:`World.backend`
    (:mod:`arena.world_backend`), chosen once when the world is built by
    :mod:`agents.backend`.
pymunk's lifetime
    Chipmunk does not survive every order in which a space, its bodies and its shapes
    are freed, and pymunk leaves that order to the garbage collector (pymunk's shapes and
    bodies sit in reference cycles through their own handles). So nothing here is left to
    it: a world's space holds its own static body (never pymunk's lazily made one), and
    before a space is dropped, by :meth:`World.sync`, :meth:`World.close` or the world's
    own end (a ``weakref.finalize``), every shape and body is removed from it
    (:func:`_empty_space`). Each object is then alone, and frees in any order.
Screens
    Each robot's phone screen shows nothing (0), a red heart (1), a blue figure (2) or a
    QR code of the robot's payload text (3); other robots' cameras see it
    (:mod:`arena.sensors`).
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pymunk

from agents import BalancerParams, derive_balancer
from agents.body import BodyGeometry
from agents.params import ARENA_ROBOT, check_numbers
from agents.snapshot import load_attrs, pack, save_attrs, unpack
from agents.battery import Batteries, BatteryParams
from agents.motor import DCMotor, MotorParams
from arena.world_backend import WorldBackend

__all__ = ["ArenaConfig", "World", "ARENA_ROBOT", "SCREEN_STATES", "standing"]


SCREEN_STATES = ("off", "heart", "blue", "qr")

#: the stand-up reward's limits (thesis §6): |theta| < 5 deg and |theta_dot| < 173 deg/s
_UP_RAD, _UP_RATE_RAD_S = math.radians(5.0), math.radians(173.0)


def standing(x: np.ndarray) -> np.ndarray:
    """Which robots of states ``x`` (n, 8) earn the stand-up reward (thesis §6)."""
    return (np.abs(x[:, 2]) < _UP_RAD) & (np.abs(x[:, 3]) < _UP_RATE_RAD_S)


_ROBOT = 1  # pymunk collision type of robots (walls and obstacles use 0)


@dataclass(frozen=True)
class ArenaConfig:
    """The world's configuration (validated on construction)."""

    n_robots: int = 4
    n_chargers: int = 1  # per room
    size_m: tuple = (3.0, 3.0)
    n_rooms: int = 1  # independent copies of the floor; the robots are split evenly
    room_gap_m: float = 1.0
    room_layout: str = "plain"  # or "exact": every room computes with the same rounding
    obstacles: tuple = ()  # axis-aligned boxes (x_min, y_min, x_max, y_max) in m
    dt_s: float = 0.005
    substeps: int = 2
    robot: BalancerParams = ARENA_ROBOT
    motor: MotorParams = field(default_factory=MotorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    battery_level: float = 1.0
    start: str = "lying"  # "lying" (on the bumper, as the thesis's robots start) or "upright"
    charger_radius_m: float = 0.44
    plate_radius_m: float = 0.035
    upright_deg: float = 20.0
    footprint_radius_m: float = BodyGeometry.footprint_radius_m
    wall_height_m: float = 0.3
    obstacle_height_m: float = 0.2

    def __post_init__(self) -> None:
        def fail(name, msg):
            raise ValueError(f"ArenaConfig.{name}: {msg}")

        check_numbers(self, ("n_robots", "substeps", "n_rooms"), minimum=1, strict=False, integer=True)
        check_numbers(self, ("n_chargers",), strict=False, integer=True)
        if len(self.size_m) != 2 or not all(
            isinstance(s, (int, float)) and math.isfinite(s) and s > 0 for s in self.size_m
        ):
            fail("size_m", f"must be two positive lengths, got {self.size_m!r}")
        names = (
            "dt_s",
            "charger_radius_m",
            "plate_radius_m",
            "footprint_radius_m",
            "wall_height_m",
            "obstacle_height_m",
        )
        check_numbers(self, names)
        if not 0 <= self.battery_level <= 1:
            fail("battery_level", f"must lie in [0, 1], got {self.battery_level!r}")
        if self.room_layout not in ("plain", "exact"):
            fail("room_layout", f"must be 'plain' or 'exact', got {self.room_layout!r}")
        if self.start not in ("lying", "upright"):
            fail("start", f"must be 'lying' or 'upright', got {self.start!r}")
        if not 0 < self.upright_deg < 90:
            fail("upright_deg", f"must lie in (0, 90), got {self.upright_deg!r}")
        if self.n_robots % self.n_rooms:
            fail("n_rooms", f"must divide n_robots ({self.n_robots}), got {self.n_rooms}")
        if not (math.isfinite(self.room_gap_m) and self.room_gap_m >= 0.5):
            fail("room_gap_m", f"must be at least 0.5 m, got {self.room_gap_m!r}")
        W, H = self.size_m
        for box in self.obstacles:
            if (
                len(box) != 4
                or not all(math.isfinite(v) for v in box)
                or not (0 <= box[0] < box[2] <= W and 0 <= box[1] < box[3] <= H)
            ):
                fail("obstacles", f"each obstacle is (x_min, y_min, x_max, y_max) inside the floor, got {box!r}")


#: "exact" rooms lie in the binade [2^20, 2^21) m of both coordinates, at multiples of a
#: power of two at least a room plus its gap: a room's coordinates are then its local
#: ones plus high bits that never take part in rounding (the grid is 2^-32 m, 0.23 nm),
#: so every room computes bit for bit what a room alone would.
EXACT_BASE_M = 2.0**20


def _room_origins(cfg: ArenaConfig) -> np.ndarray:
    k = np.arange(cfg.n_rooms, dtype=float)
    if cfg.room_layout == "exact":
        pitch = 2.0 ** math.ceil(math.log2(cfg.size_m[0] + cfg.room_gap_m))
        if cfg.n_rooms * pitch >= EXACT_BASE_M or cfg.size_m[1] >= EXACT_BASE_M:
            raise ValueError(f"ArenaConfig: {cfg.n_rooms} exact rooms of {cfg.size_m} m do not fit the layout")
        return np.column_stack([EXACT_BASE_M + k * pitch, np.full(cfg.n_rooms, EXACT_BASE_M)])
    return np.column_stack([k * (cfg.size_m[0] + cfg.room_gap_m), np.zeros(cfg.n_rooms)])


@functools.lru_cache(maxsize=None)
def _period_function(motor: MotorParams, battery: BatteryParams, dt_s: float, half_track: float) -> ca.Function:
    """One control period of the robot's electrics as a casadi function for the closed
    loop of the model's motor step (``BalancerModel.loop_backend(..., "motor_step")``):
    inputs ``[c_L, c_R, charging]`` through the 'noise' row, the battery energy (J) as
    memory; out the commands (the motor step evaluates the motors inside its RK4
    stages), the next energy and the motors' supply power (W) as the 'reward', taken at
    the period's start (the battery's bookkeeping; the torques are the step's). The
    lines are :class:`DCMotor`'s and :class:`Batteries`'s own equations, evaluated on
    casadi symbols."""
    x, inp, energy, unused = ca.SX.sym("x", 8), ca.SX.sym("inputs", 3), ca.SX.sym("energy", 1), ca.SX.sym("unused", 1)
    rate_l = x[1] - half_track * x[5] - x[3]
    rate_r = x[1] + half_track * x[5] - x[3]
    m = DCMotor(motor)
    _, _, p_l = m.equations(inp[0], rate_l, ca.fmin, ca.fmax)
    _, _, p_r = m.equations(inp[1], rate_r, ca.fmin, ca.fmax)
    watts = p_l + p_r
    e_next = Batteries.next_energy(battery, energy, dt_s, watts, inp[2], ca.fmin, ca.fmax)
    return ca.Function("pb_ctrl_arena_period", [x, inp, energy, unused], [inp[0:2], e_next, watts])


def _empty_space(space: pymunk.Space) -> None:
    """Remove every constraint, shape and body from ``space``, in that order, so that the
    space, its bodies and its shapes can be freed in any order afterwards."""
    space.remove(*list(space.constraints), *list(space.shapes), *list(space.bodies))


class World:
    """The batched simulation core; :class:`arena.BalancerArena` is its PettingZoo facade.

    Arrays are indexed by robot ``0 .. n-1`` for the world's whole life; a dead robot
    keeps its index (``alive[i]`` False). ``step(commands, screens)`` advances one
    control period and returns the robots that died in it.
    """

    def __init__(self, config: ArenaConfig, rng: np.random.Generator, room_rngs=None) -> None:
        self.config = cfg = config
        self.model = derive_balancer(cfg.robot, yaw=True)
        self.motor = DCMotor(cfg.motor)
        n = cfg.n_robots
        self.n = n
        #: the robots' indices 0 .. n-1 (read-only)
        self.indices = np.arange(n)
        self.indices.flags.writeable = False
        self.time_s = 0.0
        self.steps = 0
        per_room = n // cfg.n_rooms
        #: each robot's room, and each room's south-west corner (rooms side by side in x)
        self.room = np.repeat(np.arange(cfg.n_rooms), per_room)
        self.room_origin = _room_origins(cfg)
        #: the south-west corner of each robot's room (n, 2)
        self.robot_origin = self.room_origin[self.room]
        self.charger_room = np.repeat(np.arange(cfg.n_rooms), cfg.n_chargers)
        # each room is laid out from its own generator when room_rngs is given (so a
        # room's episode does not depend on the other rooms), else all from rng
        gens = list(room_rngs) if room_rngs is not None else [rng] * cfg.n_rooms
        if len(gens) != cfg.n_rooms:
            raise ValueError(f"room_rngs must hold one generator per room ({cfg.n_rooms}), got {len(gens)}")
        chargers, self.x = [], np.zeros((n, 8))
        for k, (g, o) in enumerate(zip(gens, self.room_origin)):
            chargers.append(self._place_chargers(g) + o)
            rows = slice(k * per_room, (k + 1) * per_room)
            self.x[rows, 6:8] = self._place_robots(g, per_room) + o
            self.x[rows, 4] = g.uniform(-np.pi, np.pi, per_room)
            if cfg.start == "lying":
                self.x[rows, 2] = self.lying_tilts(g, per_room)
        self.chargers = np.concatenate(chargers).reshape(-1, 2)
        self.batteries = Batteries(cfg.battery, n, cfg.battery_level)
        self.screens = np.zeros(n, dtype=int)
        self.payloads = [f'{{"id": "robot_{i}"}}' for i in range(n)]
        self.charging = np.zeros(n, dtype=bool)
        self.diverged = np.zeros(n, dtype=bool)
        self.contact = np.zeros(n, dtype=bool)
        self.motor_w = np.zeros(n)
        self.wheel_rates = np.zeros((n, 2))
        self._half = cfg.robot.wheel_separation_m / (2 * cfg.robot.wheel_radius_m)
        self._upright_rad = math.radians(cfg.upright_deg)
        #: the step's plumbing (:mod:`arena.world_backend`): compiled where
        #: :mod:`agents.backend` allows it now, else the numpy lines of :meth:`advance`
        self.backend = WorldBackend(
            self,
            _period_function(cfg.motor, cfg.battery, cfg.dt_s, self._half),
            (cfg.robot.wheel_radius_m, self._half, cfg.plate_radius_m, self._upright_rad, _UP_RAD, _UP_RATE_RAD_S),
        )
        self._n_alive = int(self.batteries.alive.sum())
        self.sync()

    def sync(self) -> None:
        """Rebuild the contact space and the derived state from ``x`` (call it after
        placing robots or chargers by hand)."""
        self._build_space()
        self.wheel_rates = self.relative_wheel_rates()
        self.charging = (
            self.alive
            & (self.plate_distance() <= self.config.plate_radius_m)
            & (np.abs(self.x[:, 2]) <= self._upright_rad)
        )
        #: which robots earn the stand-up reward now (:func:`standing`)
        self.stands = standing(self.x)

    # -- construction --------------------------------------------------------------
    def lying_tilts(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Tilts (rad) of ``count`` robots lying on their bumpers, forward or back by
        ``rng``: the arena's ``start = "lying"``, where the thesis's robots start."""
        return np.where(rng.random(count) < 0.5, -1.0, 1.0) * self.config.robot.bumper_angle_rad

    def _free(self, rng, radius, taken, tries=2000):
        W, H = self.config.size_m
        for _ in range(tries):
            p = np.array([rng.uniform(radius, W - radius), rng.uniform(radius, H - radius)])
            if all(np.hypot(*(p - q)) >= radius + r for q, r in taken) and not self._in_obstacle(p, radius):
                return p
        return None

    def _in_obstacle(self, p, radius):
        for x0, y0, x1, y1 in self.config.obstacles:
            if x0 - radius < p[0] < x1 + radius and y0 - radius < p[1] < y1 + radius:
                return True
        return False

    def _place_chargers(self, rng) -> np.ndarray:
        cfg = self.config
        taken, out = [], []
        for k in range(cfg.n_chargers):
            p = self._free(rng, cfg.charger_radius_m, taken)
            if p is None:
                raise ValueError(
                    f"ArenaConfig: {cfg.n_chargers} chargers of radius {cfg.charger_radius_m} m do not fit a {cfg.size_m} m floor"
                )
            taken.append((p, cfg.charger_radius_m))
            out.append(p)
        return np.array(out).reshape(-1, 2)

    def _place_robots(self, rng, count: int) -> np.ndarray:
        cfg = self.config
        r = cfg.footprint_radius_m
        taken = []
        for i in range(count):
            p = self._free(rng, r, taken)
            if p is None:
                raise ValueError(
                    f"ArenaConfig: {cfg.n_robots} robots do not fit a {cfg.size_m} m floor with its obstacles"
                )
            taken.append((p, r))
        return np.array([p for p, _ in taken])

    #: the world's runtime state (with the batteries' energy and alive flags)
    _STATE = ("x", "screens", "payloads", "charging", "diverged", "contact", "motor_w", "wheel_rates", "stands",
              "time_s", "steps")  # fmt: skip

    def snapshot(self) -> dict:
        """The world's state as JSON data (:mod:`agents.snapshot`); pymunk's contact
        caches are not in it, so a world restored from it continues exactly as one
        that called :meth:`sync` at the same moment."""
        return {**save_attrs(self, self._STATE), "energy_j": pack(self.batteries.energy_j),
                "alive": pack(self.batteries.alive)}  # fmt: skip

    def restore(self, data: dict) -> None:
        """Continue from a :meth:`snapshot` of a world of the same configuration."""
        load_attrs(self, self._STATE, data)
        energy, alive = unpack(data["energy_j"]), unpack(data["alive"])
        if self.x.shape != (self.n, 8) or energy.shape != (self.n,) or alive.shape != (self.n,):
            raise ValueError(f"the snapshot is of a world of another size than {self.n} robots")
        self.batteries.energy_j, self.batteries.alive = energy, alive
        self.payloads = list(self.payloads)
        self._n_alive = int(alive.sum())
        self.backend.forget()
        self.sync()

    def set_payloads(self, mask: np.ndarray, texts) -> None:
        """The robots ``mask`` (n,) selects show ``texts`` (one per selected robot, in
        index order) as their QR codes from now on; one array assignment, no loop."""
        shown = np.array(self.payloads, dtype=object)
        shown[mask] = texts
        self.payloads = shown.tolist()

    def close(self) -> None:
        """Empty the contact space now (see "pymunk's lifetime" in the module
        docstring); the world cannot step after this. Dropping a world does the same."""
        self._release_space()

    def _release_space(self) -> None:
        release = getattr(self, "_space_release", None)
        if release is not None:
            release()  # runs _empty_space once, and never again at the world's end
        self._space_release = None

    def _build_space(self) -> None:
        cfg = self.config
        W, H = cfg.size_m
        self._release_space()
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = 1e-3  # m: pymunk's default 0.1 assumes pixels, not metres
        # the space's own static body, added like any other so that it is removed like one
        static = pymunk.Body(body_type=pymunk.Body.STATIC)
        space.add(static)
        self._static = static
        walls, boxes = [], []
        for ox, oy in self.room_origin:
            corners = ((ox, oy), (ox + W, oy), (ox + W, oy + H), (ox, oy + H))
            walls += [pymunk.Segment(static, a, b, 0.01) for a, b in zip(corners, corners[1:] + corners[:1])]
            boxes += [
                pymunk.Poly(static, [(ox + x0, oy + y0), (ox + x1, oy + y0), (ox + x1, oy + y1), (ox + x0, oy + y1)])
                for x0, y0, x1, y1 in cfg.obstacles
            ]
        for s in walls + boxes:
            s.elasticity, s.friction = 0.0, 0.5
        space.add(*walls, *boxes)
        mass = cfg.robot.body_mass_kg + 2 * cfg.robot.wheel_mass_kg
        self.bodies = []
        alive = self.batteries.alive
        for i in range(self.n):
            body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, cfg.footprint_radius_m))
            body.position = tuple(self.x[i, 6:8])
            body.angle = float(self.x[i, 4])
            shape = pymunk.Circle(body, cfg.footprint_radius_m)
            shape.elasticity, shape.friction, shape.collision_type = 0.0, 0.5, _ROBOT
            if alive[i]:
                space.add(body, shape)
            self.bodies.append(body)
        self.space = space
        self._space_release = weakref.finalize(self, _empty_space, space)
        for i in np.flatnonzero(~alive):
            self._add_tomb(i)
        self.backend.bind_bodies(space, self.bodies)

    # -- derived -------------------------------------------------------------------
    @property
    def alive(self) -> np.ndarray:
        return self.batteries.alive

    @property
    def n_alive(self) -> int:
        return self._n_alive

    def relative_wheel_rates(self, x: np.ndarray | None = None) -> np.ndarray:
        """Encoder rates ``phi_L,R_dot - theta_dot`` in rad/s, shape (n, 2):
        ``(phi_dot - theta_dot) -/+ (b / 2r) psi_dot``."""
        x = self.x if x is None else x
        rel = x[:, 1] - x[:, 3]
        out = np.empty((len(x), 2))
        out[:, 0] = rel - self._half * x[:, 5]
        out[:, 1] = rel + self._half * x[:, 5]
        return out

    def local_positions(self) -> np.ndarray:
        """Each robot's position (m) in its room's frame, (n, 2)."""
        return self.x[:, 6:8] - self.robot_origin

    def plate_distance(self) -> np.ndarray:
        """Distance (m) from each robot's axle floor point to the nearest plate centre."""
        if len(self.chargers) == 0:
            return np.full(self.n, np.inf)
        d = self.x[:, None, 6:8] - self.chargers[None, :, :]
        return np.sqrt((d**2).sum(-1)).min(axis=1)

    # -- stepping ------------------------------------------------------------------
    def step(self, commands: np.ndarray, screens: np.ndarray | None = None) -> np.ndarray:
        """Advance one control period with motor commands (n, 2) in [-1000, 1000].

        The motors, the model and the batteries of all living robots advance in one
        compiled call (:func:`_period_function` through ``BalancerModel.closed_loop``);
        then pymunk resolves contacts. ``charging`` is decided from the positions at the
        end of the previous period (5 ms earlier). Returns the robots that died."""
        if screens is not None:
            screens = np.array(screens, dtype=int).reshape(self.n)
            if screens.min() < 0 or screens.max() >= len(SCREEN_STATES):
                raise ValueError(f"screen states must be 0..{len(SCREEN_STATES) - 1}, got {screens.tolist()}")
        return self.advance(commands, screens)

    def advance(self, commands: np.ndarray, screens: np.ndarray | None = None) -> np.ndarray:
        """:meth:`step` with screen states already checked: ``screens`` an integer array
        (n,) in 0..3, or None (as the environment parses them)."""
        cfg = self.config
        alive = self.batteries.alive
        everyone = self._n_alive == self.n
        if screens is not None:
            self.screens = screens if everyone else np.where(alive, screens, self.screens)
        if self._n_alive and self.backend.lib is not None:
            # the compiled step (WorldBackend.advance): the numpy lines below and those of
            # _contacts computed in two C calls around pymunk's (tested bit for bit), into
            # fresh arrays, so that arrays handed out earlier are never overwritten
            x, motor_w, rates, energy, (alive, died, charging, stands), deaths = self.backend.advance(commands)
            self.x, self.motor_w, self.wheel_rates, self.charging, self.stands = x, motor_w, rates, charging, stands
            self.batteries.energy_j, self.batteries.alive = energy, alive
            return self._end_step(died, deaths)
        if self._n_alive:
            # every robot goes through the kernel (arrays of fixed shape); the dead keep their state
            ret, states, memory, rejected = self.backend.run_model(
                commands, self.charging, self.x, self.batteries.energy_j
            )
            x_old = self.x
            x_new = states[:, 0].copy()
            self.motor_w = ret.copy()
            if not everyone:
                dead = ~alive
                x_new[dead] = x_old[dead]
                self.motor_w[dead] = 0.0
            if np.count_nonzero(rejected):
                self.diverged |= rejected > 0
            self.x = self._contacts(x_old, x_new)
            energy = memory[:, 0]
        else:
            energy = self.batteries.energy_j
        self.wheel_rates = self.relative_wheel_rates()
        died = self.batteries.set_energy(energy)
        alive = self.batteries.alive
        self.charging = (
            alive & (self.plate_distance() <= cfg.plate_radius_m) & (np.abs(self.x[:, 2]) <= self._upright_rad)
        )
        self.stands = standing(self.x)
        return self._end_step(died, int(np.count_nonzero(died)))

    def _end_step(self, died, deaths: int) -> np.ndarray:
        if deaths:
            for i in np.flatnonzero(died):
                self._bury(i)
            self._n_alive = int(self.batteries.alive.sum())
        self.time_s += self.config.dt_s
        self.steps += 1
        return died

    def _contacts(self, x_old, x_new) -> np.ndarray:
        """pymunk moves every living robot's body by the model's proposal and resolves
        contacts; see the module docstring."""
        be = self.backend
        old, new = be.poses(x_old), be.poses(x_new)  # heading, p_x, p_y of each body record
        rec = be.records  # heading, p_x, p_y, v_x, v_y, w
        rec[:, :3] = old
        rec[:, 3:5] = new[:, 1:3] - old[:, 1:3]
        rec[:, 5] = new[:, 0] - old[:, 0]
        rec[:, 3:] *= 1.0 / self.config.dt_s
        be.put_records()
        self.space.step(self.config.dt_s)
        got = be.take_records()
        moved = (np.abs(got[:, :3] - new) > 1e-9).any(axis=1)
        x = x_new
        be.set_poses(x, got[:, :3])
        self.contact[:] = False
        if moved.any():
            hit = be.rows[moved]
            v = got[moved, 3:5]
            x[hit, 1] = (v[:, 0] * np.cos(x[hit, 4]) + v[:, 1] * np.sin(x[hit, 4])) / self.config.robot.wheel_radius_m
            x[hit, 5] = got[moved, 5]
            self.contact[hit] = True
        return x

    def _bury(self, i: int) -> None:
        """A dead robot's body becomes a static obstacle where it lies."""
        body = self.bodies[i]
        for s in list(body.shapes):
            self.space.remove(s)
        self.space.remove(body)
        self._add_tomb(i)
        self.x[i, [1, 3, 5]] = 0.0
        self.backend.bind_bodies(self.space, self.bodies)

    def _add_tomb(self, i: int) -> None:
        tomb = pymunk.Circle(self._static, self.config.footprint_radius_m, offset=tuple(self.x[i, 6:8]))
        tomb.elasticity, tomb.friction = 0.0, 0.5
        self.space.add(tomb)
