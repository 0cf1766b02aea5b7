r"""The infrared range sensor of every robot of a world: K rays per robot toward walls,
obstacles and robots.

The ranger itself (its rays from the footprint's edge, the walls' and boxes' geometry,
the noise ``z = clip(d + (s0 + s1 d) n, r_min, r_max)``, the 38.3 ms hold and the
figures, :class:`agents.ranger.RangeParams`) is :mod:`agents.ranger`'s, shared with the
hardware-in-the-loop board (:mod:`hw.hil`). Here it meets a world:

* room walls: the room's rectangle ``(0, 0, W, H)``, whose pymunk segments have a radius
  of ``WALL_RADIUS_M`` = 1 cm, so their surface is that far inside the floor's edge
  (the ``inset`` of :func:`agents.ranger.surface_distances`);
* obstacles: the world's axis-aligned boxes;
* robots of the same room, alive or dead (a dead robot's tomb is its circle where it
  died): circles of radius ``r_f`` at ``c``, ``t = b - sqrt(b^2 - (|c - o|^2 - r_f^2))``
  with ``b = (c - o) . u``, a hit where the root is real and ``t >= 0``; ``t = 0``
  where the origin is inside the circle (a robot pressed against another).

Chargers are flat (a floor circle and a plate) and do not block.

The contact test (:func:`clearance`, :func:`touching`): the distance from each robot's
axle point to the nearest surface (wall surfaces, boxes, other robots' circles of its
room), in all directions, and ``touching = clearance <= r_f + 1 mm``
(:data:`agents.ranger.CONTACT_MARGIN_M`).

Everything is numpy over all robots and rays at once (robots of one room compared with
each other as a (rooms, per room, K, per room) array); no Python loop over robots.
"""

from __future__ import annotations

import numpy as np

from agents.observation import RANGE_NAMES
from agents.ranger import CONTACT_MARGIN_M, RangeParams, next_reading_s, rays, reading, surface_clearance, surface_distances
from agents.snapshot import load_attrs, save_attrs

__all__ = ["RangeSensor", "WALL_RADIUS_M", "true_ranges", "clearance", "touching"]

#: the radius of the world's wall segments (arena.world builds them so), m
WALL_RADIUS_M = 0.01


def _room(world) -> tuple:
    """The room's rectangle in room coordinates: the floor, (0, 0, W, H)."""
    W, H = world.config.size_m
    return (0.0, 0.0, W, H)


def true_ranges(world) -> np.ndarray:
    """The distance (m) along each robot's rays to the first surface, (n, K); inf where
    nothing is hit (module docstring)."""
    cfg = world.config
    o, u = rays(world.local_positions(), world.x[:, 4], cfg.footprint_radius_m)
    t = surface_distances(o, u, _room(world), WALL_RADIUS_M, cfg.obstacles)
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
    p = world.local_positions()
    d = surface_clearance(p, _room(world), WALL_RADIUS_M, cfg.obstacles)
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
    """The ranger of every robot of ``world`` (module docstring; the figures and the
    noise generator's seed are ``params``, :class:`agents.ranger.RangeParams`): ``reading`` (n, K) in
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
        self._next_s = next_reading_s(self.world.time_s, self.params.period_s)
        self.reading = reading(true_ranges(self.world), self.params, self.rng)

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
