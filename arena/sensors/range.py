r"""The infrared range sensor: K rays per robot toward walls, obstacles and robots.

The robot carries a Sharp GP2Y0A21-class analog infrared ranger (10-80 cm, one reading
every 38.3 +- 9.6 ms by its data sheet), read on an IOIO analog pin (the phone side's
calibration curve is :func:`hw.phone.range_from_volts`). Simulated here as K rays
(:data:`agents.observation.RANGE_ANGLES_DEG`: +40, 0, -40 deg about the heading
``psi = x[4]``, + to the left) from the footprint's edge, in the floor plane:

* origin ``o = p + r_f u`` and direction ``u = (cos(psi + a), sin(psi + a))``, with
  ``p = x[6:8]`` the axle's floor point and ``r_f`` the footprint radius (m);
* room walls: the segments of the room's rectangle, whose pymunk segments have a radius
  of ``WALL_RADIUS_M`` = 1 cm, so their surface is that far inside the floor's edge; for
  a ray from inside, the first wall hit is the rectangle's exit, ``t = min over the axes
  of (bound - o) / u`` with the bound the far side along the ray's sign;
* obstacles (axis-aligned boxes): the slab test, ``t_near = max over the axes of
  min(t_1, t_2)``, ``t_far = min of max(t_1, t_2)``, a hit where ``t_far >= max(t_near,
  0)`` at ``max(t_near, 0)``;
* robots of the same room, alive or dead (a dead robot's tomb is its circle where it
  died): circles of radius ``r_f`` at ``c``, ``t = b - sqrt(b^2 - (|c - o|^2 - r_f^2))``
  with ``b = (c - o) . u``, a hit where the root is real and ``t >= 0``; ``t = 0``
  where the origin is inside the circle (a robot pressed against another).

Chargers are flat (a floor circle and a plate) and do not block. The beam is taken as a
line in the floor plane: the body's pitch (|theta| < 20 deg when upright) and the
beam's cone (a few degrees) are neglected, and so is the Sharp's fold-back below 10 cm
(its voltage falls again closer than r_min; a reading is clipped to r_min instead).

The true distance ``d`` (m, the nearest hit, ``inf`` for none) becomes a reading

    z = clip(d + sigma(d) n,  r_min, r_max)  for d < r_max,   sigma(d) = s0 + s1 d,
    z = r_max                                for d >= r_max (nothing in range)

with ``n ~ N(0, 1)`` drawn from the sensor's own generator (``numpy.random.
default_rng(seed)``, so a run is reproducible and its noise does not touch the
world's generators). Figures (:class:`RangeParams`): r_min = 0.10 m and r_max =
0.80 m (the data sheet's span); s0 = 2 mm, s1 = 0.03: our assumption from 10 mV of
output noise (ripple and the ADC's step) through the calibration curve's slope
``dV/dL = -a / (L + l0)^2`` (a = 22.74 V cm, l0 = 0.42 cm), which gives about 0.5 mm
at 10 cm and 2.8 cm at 80 cm, fitted by a line; period 38.3 ms, the data sheet's
typical measuring period: a reading is taken at ``t = k period`` (the first at
construction) and held between readings (zero-order hold).

The contact test (:func:`clearance`, :func:`touching`): the distance from each robot's
axle point to the nearest surface (wall surfaces, boxes, other robots' circles of its
room), in all directions, and ``touching = clearance <= r_f + 1 mm``.

Everything is numpy over all robots and rays at once (robots of one room compared with
each other as a (rooms, per room, K, per room) array); no Python loop over robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.observation import RANGE_ANGLES_DEG, RANGE_MAX_M, RANGE_MIN_M, RANGE_NAMES
from agents.params import check_numbers
from agents.snapshot import load_attrs, save_attrs

__all__ = ["RangeParams", "RangeSensor", "WALL_RADIUS_M", "CONTACT_MARGIN_M", "true_ranges", "clearance", "touching"]

#: the radius of the world's wall segments (arena.world builds them so), m
WALL_RADIUS_M = 0.01
#: a robot touches a surface within this of its footprint, m
CONTACT_MARGIN_M = 0.001


@dataclass(frozen=True)
class RangeParams:
    """The ranger's figures (module docstring) and its noise generator's ``seed``."""

    r_min_m: float = RANGE_MIN_M
    r_max_m: float = RANGE_MAX_M
    sigma0_m: float = 0.002
    sigma1: float = 0.03
    period_s: float = 0.0383
    seed: int = 0

    def __post_init__(self) -> None:
        check_numbers(self, ("r_min_m", "r_max_m", "period_s"))
        check_numbers(self, ("sigma0_m", "sigma1"), strict=False)
        check_numbers(self, ("seed",), strict=False, integer=True)
        if not self.r_min_m < self.r_max_m:
            raise ValueError(f"RangeParams: r_min_m ({self.r_min_m}) must be below r_max_m ({self.r_max_m})")

    @property
    def names(self) -> tuple:
        return RANGE_NAMES


def _rays(world) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and directions (n, K, 2) in room coordinates."""
    r = world.config.footprint_radius_m
    ang = world.x[:, 4, None] + np.radians(RANGE_ANGLES_DEG)[None, :]
    u = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    o = world.local_positions()[:, None, :] + r * u
    return o, u


def true_ranges(world) -> np.ndarray:
    """The distance (m) along each robot's rays to the first surface, (n, K); inf where
    nothing is hit (module docstring)."""
    cfg = world.config
    W, H = cfg.size_m
    o, u = _rays(world)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u  # +-inf along an axis the ray does not move in
        # walls: the exit of the room's rectangle, inset by the segments' radius
        lo, hi = WALL_RADIUS_M, np.array([W, H]) - WALL_RADIUS_M
        bound = np.where(u > 0, hi, lo)
        t_wall = np.where(u != 0, (bound - o) * inv, np.inf).min(axis=-1)
        t = np.maximum(t_wall, 0.0)
        # obstacles: slabs, (n, K, B)
        if cfg.obstacles:
            boxes = np.asarray(cfg.obstacles, dtype=float)  # (B, 4)
            b_lo, b_hi = boxes[:, :2], boxes[:, 2:]
            t1 = (b_lo[None, None] - o[:, :, None]) * inv[:, :, None]
            t2 = (b_hi[None, None] - o[:, :, None]) * inv[:, :, None]
            # a ray parallel to a slab: inside it the slab does not bound t, outside it misses
            par = u[:, :, None] == 0
            inside = (o[:, :, None] >= b_lo) & (o[:, :, None] <= b_hi)
            near = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(axis=-1)
            far = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=-1)
            hit = far >= np.maximum(near, 0.0)
            t = np.minimum(t, np.where(hit, np.maximum(near, 0.0), np.inf).min(axis=-1))
    # robots of the same room (alive, or dead where they lie): (rooms, P, K, P)
    per_room = world.n // cfg.n_rooms
    if per_room > 1:
        R, K = cfg.n_rooms, o.shape[1]
        c = world.local_positions().reshape(R, 1, 1, per_room, 2)
        oo, uu = o.reshape(R, per_room, K, 1, 2), u.reshape(R, per_room, K, 1, 2)
        dx, dy = c[..., 0] - oo[..., 0], c[..., 1] - oo[..., 1]  # (R, P, K, P), by component
        b = dx * uu[..., 0] + dy * uu[..., 1]
        c2 = dx * dx + dy * dy - cfg.footprint_radius_m**2
        disc = b * b - c2
        with np.errstate(invalid="ignore"):
            root = b - np.sqrt(disc)
        t_rob = np.where(c2 <= 0, 0.0, np.where((disc >= 0) & (root >= 0), root, np.inf))
        t_rob[:, np.arange(per_room), :, np.arange(per_room)] = np.inf  # not its own circle
        t = np.minimum(t, t_rob.min(axis=-1).reshape(world.n, K))
    return t


def clearance(world) -> np.ndarray:
    """The distance (m) from each robot's axle point to the nearest surface of its room
    (wall surfaces, obstacles, the other robots' circles), (n,)."""
    cfg = world.config
    W, H = cfg.size_m
    p = world.local_positions()
    d = np.minimum(p, np.array([W, H]) - p).min(axis=1) - WALL_RADIUS_M
    if cfg.obstacles:
        boxes = np.asarray(cfg.obstacles, dtype=float)
        gap = np.maximum(np.maximum(boxes[None, :, :2] - p[:, None], p[:, None] - boxes[None, :, 2:]), 0.0)
        d = np.minimum(d, np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2).min(axis=1))
    per_room = world.n // cfg.n_rooms
    if per_room > 1:
        q = p.reshape(cfg.n_rooms, per_room, 2)
        dx, dy = q[:, :, None, 0] - q[:, None, :, 0], q[:, :, None, 1] - q[:, None, :, 1]
        cc = np.sqrt(dx * dx + dy * dy) - cfg.footprint_radius_m
        cc[:, np.arange(per_room), np.arange(per_room)] = np.inf
        d = np.minimum(d, cc.min(axis=-1).ravel())
    return d


def touching(world) -> np.ndarray:
    """Which robots touch a wall, an obstacle or another robot: clearance <= r_f + 1 mm."""
    return clearance(world) <= world.config.footprint_radius_m + CONTACT_MARGIN_M


class RangeSensor:
    """The ranger of every robot of ``world`` (module docstring): ``reading`` (n, K) in
    metres, taken every ``params.period_s`` and held between; :meth:`after_step` takes a
    reading when one is due. Reads only the world's state (``x``, its configuration), so
    a :meth:`World.sync` or a restored world needs nothing from it."""

    def __init__(self, world, params: RangeParams | None = None) -> None:
        self.world = world
        self.params = params or RangeParams()
        self.rng = np.random.default_rng(self.params.seed)
        self.reading = np.full((world.n, len(RANGE_NAMES)), self.params.r_max_m)
        self._next_s = 0.0
        self.refresh()

    def refresh(self) -> None:
        """Take a reading now."""
        p, w = self.params, self.world
        self._next_s = (math.floor(w.time_s / p.period_s + 1e-9) + 1) * p.period_s
        d = true_ranges(w)
        noisy = d + (p.sigma0_m + p.sigma1 * d) * self.rng.standard_normal(d.shape)
        self.reading = np.where(d < p.r_max_m, np.clip(noisy, p.r_min_m, p.r_max_m), p.r_max_m)

    def after_step(self) -> None:
        if self.world.time_s + 1e-12 >= self._next_s:
            self.refresh()

    _STATE = ("reading", "_next_s")

    def snapshot(self) -> dict:
        """The held reading, when the next is due and the generator's state, as JSON data."""
        st = self.rng.bit_generator.state  # PCG64: two 128-bit integers and a buffered word
        rng = [st["bit_generator"], hex(st["state"]["state"]), hex(st["state"]["inc"]), st["has_uint32"], st["uinteger"]]
        return {**save_attrs(self, self._STATE), "rng": rng}

    def restore(self, data: dict) -> None:
        load_attrs(self, self._STATE, data)
        name, state, inc, has_uint32, uinteger = data["rng"]
        self.rng.bit_generator.state = {
            "bit_generator": name,
            "state": {"state": int(state, 16), "inc": int(inc, 16)},
            "has_uint32": has_uint32,
            "uinteger": uinteger,
        }
