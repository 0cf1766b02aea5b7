r"""The robot's infrared ranger, without a world: its rays, what they hit among a room's
walls and boxes, its noise and its hold. The arena's sensor (:mod:`arena.sensors.range`,
which adds the other robots of a room) and the hardware-in-the-loop board
(:mod:`hw.hil`) both read it through these functions, so the two simulate one law.

The robot carries a Sharp GP2Y0A21-class analog infrared ranger (10-80 cm, one reading
every 38.3 +- 9.6 ms by its data sheet), read on an IOIO analog pin (the phone side's
calibration curve is :func:`hw.phone.range_from_volts`, its inverse
:func:`hw.phone.volts_from_range`). Simulated as K rays
(:data:`agents.observation.RANGE_ANGLES_DEG`: +40, 0, -40 deg about the heading
``psi = x[4]``, + to the left) from the footprint's edge, in the floor plane
(:func:`rays`):

* origin ``o = p + r_f u`` and direction ``u = (cos(psi + a), sin(psi + a))``, with
  ``p = x[6:8]`` the axle's floor point and ``r_f`` the footprint radius (m);
* a room's walls (:func:`surface_distances`): the rectangle ``(x0, y0, x1, y1)`` with
  the walls' surfaces ``inset`` inside it (the arena's wall segments have a radius);
  for a ray from inside, the first wall hit is the rectangle's exit, ``t = min over the
  axes of (bound - o) / u`` with the bound the far side along the ray's sign;
* obstacles (axis-aligned boxes ``(x_min, y_min, x_max, y_max)``): the slab test,
  ``t_near = max over the axes of min(t_1, t_2)``, ``t_far = min of max(t_1, t_2)``, a
  hit where ``t_far >= max(t_near, 0)`` at ``max(t_near, 0)``.

The beam is taken as a line in the floor plane: the body's pitch (|theta| < 20 deg when
upright) and the beam's cone (a few degrees) are neglected, and so is the Sharp's
fold-back below 10 cm (its voltage falls again closer than r_min; a reading is clipped
to r_min instead).

The true distance ``d`` (m, the nearest hit, ``inf`` for none) becomes a reading
(:func:`reading`)

    z = clip(d + sigma(d) n,  r_min, r_max)  for d < r_max,   sigma(d) = s0 + s1 d,
    z = r_max                                for d >= r_max (nothing in range)

with ``n ~ N(0, 1)`` drawn from the sensor's own generator (``numpy.random.
default_rng(seed)``, so a run is reproducible and its noise does not touch any other
generator). Figures (:class:`RangeParams`): r_min = 0.10 m and r_max = 0.80 m (the data
sheet's span); s0 = 2 mm, s1 = 0.03: our assumption from 10 mV of output noise (ripple
and the ADC's step) through the calibration curve's slope ``dV/dL = -a / (L + l0)^2``
(a = 22.74 V cm, l0 = 0.42 cm), which gives about 0.5 mm at 10 cm and 2.8 cm at 80 cm,
fitted by a line; period 38.3 ms, the data sheet's typical measuring period: a reading
is taken at ``t = k period`` (the first at the start, :func:`next_reading_s`) and held
between readings (zero-order hold).

Contact (:func:`surface_clearance`): the distance from a floor point to the nearest
wall surface or box, in all directions; a robot touches a surface when its axle point
is within ``r_f + CONTACT_MARGIN_M`` (1 mm) of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.observation import RANGE_ANGLES_DEG, RANGE_MAX_M, RANGE_MIN_M, RANGE_NAMES
from agents.params import check_numbers

__all__ = [
    "RangeParams",
    "CONTACT_MARGIN_M",
    "rays",
    "surface_distances",
    "surface_clearance",
    "reading",
    "next_reading_s",
]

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


def rays(p: np.ndarray, psi: np.ndarray, footprint_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and directions (n, K, 2) of robots at floor points ``p`` (n, 2) with
    headings ``psi`` (n,)."""
    ang = psi[:, None] + np.radians(RANGE_ANGLES_DEG)[None, :]
    u = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    o = p[:, None, :] + footprint_radius_m * u
    return o, u


def surface_distances(o: np.ndarray, u: np.ndarray, room, inset: float, boxes) -> np.ndarray:
    """The distance (m) along rays ``(o, u)`` (n, K, 2) to the first wall of ``room``
    (``(x0, y0, x1, y1)``, the walls' surfaces ``inset`` inside it; None: no walls) or
    box of ``boxes`` ((B, 4) or empty), (n, K); inf where nothing is hit."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u  # +-inf along an axis the ray does not move in
        if room is None:
            t = np.full(o.shape[:2], np.inf)
        else:
            # walls: the exit of the room's rectangle, inset by the walls' surfaces
            room = np.asarray(room, dtype=float)
            lo, hi = room[:2] + inset, room[2:] - inset
            bound = np.where(u > 0, hi, lo)
            t_wall = np.where(u != 0, (bound - o) * inv, np.inf).min(axis=-1)
            t = np.maximum(t_wall, 0.0)
        # obstacles: slabs, (n, K, B)
        if len(boxes):
            boxes = np.asarray(boxes, dtype=float)  # (B, 4)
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
    return t


def surface_clearance(p: np.ndarray, room, inset: float, boxes) -> np.ndarray:
    """The distance (m) from floor points ``p`` (n, 2) to the nearest wall surface of
    ``room`` (as in :func:`surface_distances`; None: no walls) or box, (n,)."""
    if room is None:
        d = np.full(len(p), np.inf)
    else:
        room = np.asarray(room, dtype=float)
        d = np.minimum(p - room[:2], room[2:] - p).min(axis=1) - inset
    if len(boxes):
        boxes = np.asarray(boxes, dtype=float)
        gap = np.maximum(np.maximum(boxes[None, :, :2] - p[:, None], p[:, None] - boxes[None, :, 2:]), 0.0)
        d = np.minimum(d, np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2).min(axis=1))
    return d


def reading(d: np.ndarray, params: RangeParams, rng: np.random.Generator) -> np.ndarray:
    """The readings (m) of true distances ``d`` (module docstring), one standard normal
    draw of ``rng`` per element of ``d``."""
    p = params
    with np.errstate(invalid="ignore"):  # inf + inf n is nan where n < 0: replaced by r_max
        noisy = d + (p.sigma0_m + p.sigma1 * d) * rng.standard_normal(d.shape)
    return np.where(d < p.r_max_m, np.clip(noisy, p.r_min_m, p.r_max_m), p.r_max_m)


def next_reading_s(t_s: float, period_s: float) -> float:
    """When the reading after one taken at ``t_s`` is due: the next ``k period``."""
    return (math.floor(t_s / period_s + 1e-9) + 1) * period_s
