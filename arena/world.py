r"""The arena: many balancers on a floor with walls, obstacles and chargers (pymunk 7).

Everything is SI (metres, seconds, radians) in a world frame with ``x`` to the east,
``y`` to the north and ``z`` up; the floor is ``[0, W] x [0, H]``.

Robots
    Each robot is the foundation's yaw model (:mod:`agents.model`, state ``[phi,
    phi_dot, theta, theta_dot, psi, psi_dot, p_x, p_y]``), all robots integrated as one
    batch with RK4 (``substeps`` per control period ``dt_s``). The wheel torques come
    from the motor model (:mod:`agents.motor`) driven by the commands ``[c_L, c_R]``
    (±1000) and the wheels' speeds relative to the body, held over the period.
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
Compiled bookkeeping
    With a C compiler, a period is two calls of ``arena/kernels/world_step.c`` around pymunk's step
    (the kernel's inputs, the kernel and pymunk's body records; then the contact rule,
    encoders, batteries, charging and the stand-up predicate). The numpy lines of
    :meth:`World.advance` are the same computation and the fallback (tested bit for bit).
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
    (:mod:`arena.camera`).
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import pymunk
import pymunk.batch as pmb

from agents import BalancerParams, derive_balancer
from agents.params import ARENA_ROBOT, check_numbers
from agents.snapshot import load_attrs, pack, save_attrs, unpack
from agents.battery import Batteries, BatteryParams
from agents.motor import DCMotor, MotorParams
from arena._geometry import Addresses

__all__ = ["ArenaConfig", "World", "ARENA_ROBOT", "SCREEN_STATES", "standing"]


SCREEN_STATES = ("off", "heart", "blue", "qr")

#: the stand-up reward's limits (thesis §6): |theta| < 5 deg and |theta_dot| < 173 deg/s
_UP_RAD, _UP_RATE_RAD_S = math.radians(5.0), math.radians(173.0)


def standing(x: np.ndarray) -> np.ndarray:
    """Which robots of states ``x`` (n, 8) earn the stand-up reward (thesis §6)."""
    return (np.abs(x[:, 2]) < _UP_RAD) & (np.abs(x[:, 3]) < _UP_RATE_RAD_S)


_FIELDS = pmb.BodyFields.ANGLE | pmb.BodyFields.POSITION | pmb.BodyFields.VELOCITY | pmb.BodyFields.ANGULAR_VELOCITY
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
    footprint_radius_m: float = 0.07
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
    """One control period of the robot's electrics as a casadi function for
    ``BalancerModel.closed_loop``: inputs ``[c_L, c_R, charging]`` through the 'noise'
    row, the battery energy (J) as memory; out the wheel torques, the next energy and
    the motors' supply power (W) as the 'reward'. The lines are :class:`DCMotor`'s and
    :class:`Batteries`'s own equations, evaluated on casadi symbols."""
    x, inp, energy, unused = ca.SX.sym("x", 8), ca.SX.sym("inputs", 3), ca.SX.sym("energy", 1), ca.SX.sym("unused", 1)
    rate_l = x[1] - half_track * x[5] - x[3]
    rate_r = x[1] + half_track * x[5] - x[3]
    m = DCMotor(motor)
    tau_l, _, p_l = m.equations(inp[0], rate_l, ca.fmin, ca.fmax)
    tau_r, _, p_r = m.equations(inp[1], rate_r, ca.fmin, ca.fmax)
    watts = p_l + p_r
    e_next = Batteries.next_energy(battery, energy, dt_s, watts, inp[2], ca.fmin, ca.fmax)
    return ca.Function("pb_ctrl_arena_period", [x, inp, energy, unused], [ca.vertcat(tau_l, tau_r), e_next, watts])




def _step_lib():
    """The compiled bookkeeping of :meth:`World.step` and the observation readout of
    :class:`arena.observer.Observer` (``arena/kernels/world_step.c``; None without a
    compiler, or with ``PHONEBOTS_BACKEND=numpy``: then numpy does the same)."""
    from agents import _compiled

    return _compiled.kernel_library(Path(__file__).parent / "kernels", "world_step", "world step")


class _BodyIO:
    """pymunk's batched body records in and out of one space: ``put()`` writes the records
    of ``source`` (a float64 array, pymunk's native body order) to the bodies, ``take()``
    copies the bodies' records into ``target``. Through ``pymunk.batch``, or, when
    pymunk's cffi internals are as pymunk 7 lays them out, through the same C iterator
    functions called directly (the batch functions' Python wrapping costs 2 µs a call;
    tested to give the same records)."""

    def __init__(self, space, source: np.ndarray, target: np.ndarray, direct: bool = True) -> None:
        self.space, self.source, self.target = space, source, target
        self._in = pmb.Buffer()
        self._in.set_float_buf(source.reshape(-1))
        self._out = pmb.Buffer()
        self._target_bytes = memoryview(target).cast("B")
        self.direct = False
        if direct:
            try:
                from pymunk._chipmunk_cffi import ffi, lib

                put, take = ffi.new("pmBatchedData *"), ffi.new("pmBatchedData *")
                for data, buf in ((put, self._in), (take, self._out)):
                    data.fields = _FIELDS.value
                    data.floatArray, data.intArray = buf._float_arr, buf._int_arr
                self._fns = (
                    lib.cpSpaceEachBody,
                    space._space,
                    ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched"),
                    ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched"),
                    put,
                    take,
                    ffi,
                )
                self.direct = True
            except (ImportError, AttributeError, TypeError, KeyError):  # another pymunk layout
                self.direct = False

    def put(self) -> None:
        if self.direct:
            each, sp, f_set, _, put, _, _ = self._fns
            arr = self._in._float_arr
            num, arr.num = arr.num, 0
            each(sp, f_set, put)
            arr.num = num
        else:
            pmb.set_space_bodies(self.space, _FIELDS, self._in)

    def take(self) -> None:
        if self.direct:
            each, sp, _, f_get, _, take, ffi = self._fns
            arr = self._out._float_arr
            arr.num = 0
            each(sp, f_get, take)
            ffi.memmove(self.target, arr.arr, 8 * min(arr.num, self.target.size))
        else:
            self._out.clear()
            pmb.get_space_bodies(self.space, _FIELDS, self._out)
            got = self._out.float_buf()
            self._target_bytes[: len(got)] = got


def _empty_space(space: pymunk.Space) -> None:
    """Remove every constraint, shape and body from ``space``, in that order, so that the
    space, its bodies and its shapes can be freed in any order afterwards."""
    space.remove(*list(space.constraints), *list(space.shapes), *list(space.bodies))


class _StateAddresses(Addresses):
    """:class:`Addresses` that knows the state arrays the world's last compiled step
    wrote (:meth:`World.state_addresses`)."""

    _ROLES = {"x": 0, "wheel_rates": 1, "energy": 2, "charging": 3, "alive": 4}

    def __init__(self, world) -> None:
        super().__init__()
        self._world = world

    def __call__(self, role: str, arr, dtype, writable: bool = False) -> int:
        hit = self._memo.get(role)
        if hit is not None and hit[0] is arr:
            return hit[2]
        st = self._world._state
        k = self._ROLES.get(role)
        if st is not None and k is not None and st[k] is arr:
            return st[5][k]
        return super().__call__(role, arr, dtype, writable)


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
        self._p = np.asarray(cfg.robot.vector(), dtype=float)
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
                self.x[rows, 2] = np.where(g.random(per_room) < 0.5, -1.0, 1.0) * cfg.robot.bumper_angle_rad
        self.chargers = np.concatenate(chargers).reshape(-1, 2)
        self.batteries = Batteries(cfg.battery, n, cfg.battery_level)
        self.screens = np.zeros(n, dtype=int)
        #: where the environment parses the motor commands of a step (n, 2)
        self.command_buffer = np.zeros((n, 2))
        self._command_ptr = self.command_buffer.ctypes.data
        self.payloads = [f'{{"id": "robot_{i}"}}' for i in range(n)]
        self.charging = np.zeros(n, dtype=bool)
        self.diverged = np.zeros(n, dtype=bool)
        self.contact = np.zeros(n, dtype=bool)
        self.motor_w = np.zeros(n)
        self.wheel_rates = np.zeros((n, 2))
        self._period = _period_function(
            cfg.motor, cfg.battery, cfg.dt_s, cfg.robot.wheel_separation_m / (2 * cfg.robot.wheel_radius_m)
        )
        self._no_theta = np.zeros((n, 1))
        self._inputs = np.zeros((n, 1, 3))
        self._x_in = np.zeros((n, 8))
        self._e_in = np.zeros((n, 1))
        self._p_row = np.ascontiguousarray(self._p.reshape(1, -1))
        self._run_kernel = self.model.loop_backend(self._period).bind_loop(
            self._x_in, self._e_in, self._no_theta, self._inputs, self._p_row, cfg.dt_s / cfg.substeps, cfg.substeps
        )
        self._half = cfg.robot.wheel_separation_m / (2 * cfg.robot.wheel_radius_m)
        self._lib = _step_lib()
        #: data addresses of the state arrays for the compiled calls
        self.address = _StateAddresses(self)
        c_loop = getattr(self._run_kernel, "c_loop", None)
        if c_loop is None:  # a numpy model kernel: the world's bookkeeping goes numpy too
            self._lib = None
        else:
            self._loop = c_loop
            self._memory_ptr = int(c_loop[3][8])
        self._chunk, self._chunk_next, self._const_for, self._state = None, self._CHUNK, (None, None), None
        self._upright_rad = math.radians(cfg.upright_deg)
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
        self._state, self._const_for = None, (None, None)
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
        self._reindex()

    def _reindex(self) -> None:
        """Map pymunk's native body order to robot indices (it changes on removal)."""
        buf = pmb.Buffer()
        pmb.get_space_bodies(self.space, pmb.BodyFields.BODY_ID | _FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        records = np.frombuffer(buf.float_buf(), dtype=float).reshape(len(ids), 6)
        where = {b.id: i for i, b in enumerate(self.bodies)}
        robots = np.array([int(k) in where for k in ids], dtype=bool)
        # pymunk iterates the dynamic bodies first, then the static body; a batched set
        # writes every body in that order, so the static body's own record is kept
        if not np.all(robots[: robots.sum()]):
            raise RuntimeError("pymunk's body order changed: robots are expected before static bodies")
        self._order = np.array([where[int(k)] for k in ids[robots]], dtype=int)
        # the batched record buffer: robots first, then the static body's own record
        self._pm_array = np.empty((len(ids), 6))
        self._pm_array[robots.sum() :] = records[~robots]
        # pymunk's records of a step are copied here
        self._pm_got = np.empty(self._pm_array.size)
        self._pm_got_ptr = self._pm_got.ctypes.data
        self._bodies = _BodyIO(self.space, self._pm_array, self._pm_got)
        self._pose_cols = np.array([4, 6, 7])
        self._identity = len(self._order) == self.n and np.array_equal(self._order, np.arange(self.n))
        self._inv_dt = 1.0 / self.config.dt_s
        self._order = np.ascontiguousarray(self._order, dtype=np.int64)
        self._order_ptr = self._order.ctypes.data
        self._const_for = (None, None)  # the packed constants need the new order and buffers
        self._pm_ptr = self._pm_array.ctypes.data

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
        if self._n_alive and self._lib is not None:
            return self._advance_compiled(commands)
        if self._n_alive:
            # every robot goes through the kernel (arrays of fixed shape); the dead keep their state
            inputs = self._inputs
            inputs[:, 0, :2] = commands
            inputs[:, 0, 2] = self.charging
            self._x_in[:] = self.x
            self._e_in[:, 0] = self.batteries.energy_j
            ret, states, _, memory, rejected = self._run_kernel()
            x_old = self._x_in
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

    def _advance_compiled(self, commands) -> np.ndarray:
        """:meth:`advance` for living robots in two compiled calls around pymunk's step:
        the kernel's inputs, the kernel and the bookkeeping before pymunk in the first,
        the contacts, encoders, batteries, charging and the stand-up predicate in the
        second. The numpy lines of :meth:`advance` and :meth:`_contacts` are the same
        computation (tested bit for bit). The arrays of a step are views of fresh
        chunks, so arrays handed out earlier are never overwritten."""
        lib, n, bat, addr = self._lib, self.n, self.batteries, self.address
        if commands is self.command_buffer:
            p_cmd = self._command_ptr
        else:
            if not (isinstance(commands, np.ndarray) and commands.shape == (n, 2)):
                commands = np.broadcast_to(np.asarray(commands, dtype=float), (n, 2))
            p_cmd = addr("commands", commands, float)
        if self._const_for[0] is not self.diverged or self._const_for[1] is not self.contact:
            self._pack_constants()
        I, D = self._const_ptrs
        p_x, _, p_energy, p_charging, p_alive = self.state_addresses()
        x, motor_w, energy, rates, flags, (px, pm, pe, pr, pflags) = self._outputs()
        alive, died, charging, stands = flags
        if lib.pb_world_before(I, D, p_cmd, p_charging, p_x, p_energy, p_alive, px, pm, pflags):
            raise RuntimeError("compiled closed loop failed")
        bodies = self._bodies
        bodies.put()
        self.space.step(self.config.dt_s)
        bodies.take()
        deaths = lib.pb_world_after(
            I, D, px, pr, p_energy, pflags, pe, pflags + n, pflags + 2 * n, pflags + 3 * n, len(self.chargers),
            addr("chargers", self.chargers, float),
        )  # fmt: skip
        self.x, self.motor_w, self.wheel_rates, self.charging, self.stands = x, motor_w, rates, charging, stands
        bat.energy_j, bat.alive = energy, alive
        self._state = (x, rates, energy, charging, alive, (px, pr, pe, pflags + 2 * n, pflags))
        return self._end_step(died, deaths)

    def commands_finite(self) -> bool:
        """Whether every value in :attr:`command_buffer` is finite."""
        if self._lib is not None:
            return bool(self._lib.pb_all_finite(2 * self.n, self._command_ptr))
        return bool(np.isfinite(self.command_buffer).all())

    def state_addresses(self) -> tuple[int, int, int, int, int]:
        """Data addresses of ``x``, ``wheel_rates``, the batteries' energy, ``charging``
        and ``alive``: those the last compiled step wrote while the arrays are still the
        same objects, else looked up (and copied to C-contiguous arrays if needed)."""
        st, bat = self._state, self.batteries
        if (
            st is not None
            and st[0] is self.x
            and st[1] is self.wheel_rates
            and st[2] is bat.energy_j
            and st[3] is self.charging
            and st[4] is bat.alive
        ):
            return st[5]
        a = self.address
        return (
            a("x", self.x, float),
            a("wheel_rates", self.wheel_rates, float),
            a("energy", bat.energy_j, float),
            a("charging", self.charging, np.bool_),
            a("alive", bat.alive, np.bool_),
        )

    def _pack_constants(self) -> None:
        """The constant arguments of the compiled step (``I_*``, ``D_*`` in the C source)."""
        cfg = self.config
        loop, li, h, lp = self._loop
        ints = np.array(
            [self.n, len(self._order), self._order_ptr, loop, li.ctypes.data, lp.ctypes.data,
             self.diverged.ctypes.data, self.contact.ctypes.data, self._pm_ptr, self._pm_got_ptr, self._memory_ptr],
            dtype=np.int64,
        )  # fmt: skip
        reals = np.array(
            [h, self._inv_dt, cfg.robot.wheel_radius_m, self._half, cfg.plate_radius_m, self._upright_rad, _UP_RAD,
             _UP_RATE_RAD_S],
        )  # fmt: skip
        self._const = (ints, reals)
        self._const_ptrs = (ints.ctypes.data, reals.ctypes.data)
        self._const_for = (self.diverged, self.contact)

    #: steps whose output arrays are carved from one allocation per field
    _CHUNK = 16

    def _outputs(self):
        """Fresh arrays for one step (x (n, 8), motor power, energy, encoder rates (n, 2),
        flags (4, n): alive, died, charging, stands) and their addresses: rows of chunks
        allocated every ``_CHUNK`` steps."""
        k = self._chunk_next
        if k >= self._CHUNK:
            S, n = self._CHUNK, self.n
            arrays = (np.empty((S, n, 8)), np.empty((S, n)), np.empty((S, n)), np.empty((S, n, 2)))
            flags = np.empty((S, 4, n), dtype=bool)
            self._chunk = (*arrays, flags)
            bases = [(a.ctypes.data, a[0].nbytes) for a in self._chunk]
            self._chunk_ptrs = [tuple(b + j * s for b, s in bases) for j in range(S)]
            k = 0
        self._chunk_next = k + 1
        c = self._chunk
        return c[0][k], c[1][k], c[2][k], c[3][k], c[4][k], self._chunk_ptrs[k]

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
        rows, cols, nb = self._order, self._pose_cols, len(self._order)
        if self._identity:
            old, new = x_old[:, cols], x_new[:, cols]  # heading, p_x, p_y
        else:
            old, new = x_old[rows[:, None], cols], x_new[rows[:, None], cols]
        buf = self._pm_array
        buf[:nb, :3] = old
        buf[:nb, 3:5] = new[:, 1:3] - old[:, 1:3]
        buf[:nb, 5] = new[:, 0] - old[:, 0]
        buf[:nb, 3:] *= self._inv_dt
        self._bodies.put()
        self.space.step(self.config.dt_s)
        self._bodies.take()
        got = self._pm_got.reshape(-1, 6)[:nb]
        moved = (np.abs(got[:, :3] - new) > 1e-9).any(axis=1)
        x = x_new
        if self._identity:
            x[:, 4], x[:, 6:8] = got[:, 0], got[:, 1:3]
        else:
            x[rows[:, None], cols] = got[:, :3]
        self.contact[:] = False
        if moved.any():
            hit = rows[moved]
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
        self._reindex()

    def _add_tomb(self, i: int) -> None:
        tomb = pymunk.Circle(self._static, self.config.footprint_radius_m, offset=tuple(self.x[i, 6:8]))
        tomb.elasticity, tomb.friction = 0.0, 0.5
        self.space.add(tomb)
