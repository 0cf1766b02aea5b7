r"""What the phone cameras can see: the static scene, the robots' parts and the palette.

The static scene (:class:`StaticScene`, one per world layout) is the chargers' green
circles (radius ``charger_radius_m``, 48 vertices, 0.1 mm above the floor) with their
plates (``plate_radius_m``, 16 vertices, 0.2 mm up), each room's walls (inward faces,
``wall_height_m`` high) and the box obstacles (side faces and top, ``obstacle_height_m``
high); every polygon is tagged with its room (a camera draws only its own room's). The
floor itself is the half-plane below the horizon.

Each robot (:class:`RobotParts`, placed from :class:`RobotTemplates` of its
:class:`agents.body.BodyGeometry`) is ten polygons: two dark wheel rims (10 vertices,
on its heading, lateral and vertical axes: they do not tilt with the body), the phone
slab's six faces and its screen (on its front normal, lateral and body axes), and the
screen's figure. The screen shows the robot's state: off (black), heart (a red heart),
blue (a blue square), QR (the code, drawn grey at the feature camera's resolution, where
its modules are below a pixel). The heart is the curve ``u = 16 sin^3 t``,
``v = 13 cos t - 5 cos 2t - 2 cos 3t - cos 4t`` (24 vertices) scaled into the unit
square and then to 0.9 screen widths; the blue square is 0.8 screen widths on a side.

Colours are flat RGB palette entries (no shading, no antialiasing), so a frame painted
in OpenCV's HSV (:func:`to_hsv`) equals the converted RGB frame. The tables here are
constants of the body or of nothing: read-only arrays.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import cv2
import numpy as np

from agents.body import BodyGeometry, axes
from agents.perception import COLOURS

__all__ = ["StaticScene", "RobotTemplates", "RobotParts", "FIGURES", "K_PAD", "to_hsv"]


FLOOR_RGB = (120, 120, 120)
SKY_RGB = (200, 200, 205)
WALL_RGB = (225, 220, 205)
OBSTACLE_RGB = (140, 100, 60)
PLATE_RGB = (240, 240, 240)
BODY_RGB = (60, 60, 60)
WHEEL_RGB = (30, 30, 30)
SCREEN_OFF_RGB = (10, 10, 10)
QR_GREY_RGB = (150, 150, 150)

K_PAD = 24  # vertices per polygon in the padded arrays (the heart has 24)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def to_hsv(rgb) -> tuple[tuple, ...]:
    """RGB colours (k, 3) as OpenCV HSV tuples, exactly as cvtColor converts a pixel."""
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(1, -1, 3)
    return tuple(tuple(int(v) for v in c) for c in cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[0])


#: the movers' palette: the robots' colours, then the obstacles'
PALETTE = _read_only(
    np.array([BODY_RGB, WHEEL_RGB, SCREEN_OFF_RGB, QR_GREY_RGB, COLOURS["red"].rgb, COLOURS["blue"].rgb], dtype=np.uint8)
)
_BODY, _WHEEL, _OFF, _QR, _RED, _BLUE = range(6)
OBSTACLE = 6
PALETTE_TUPLES = tuple(tuple(int(v) for v in rgb) for rgb in PALETTE) + (OBSTACLE_RGB,)
PALETTE_HSV = to_hsv(PALETTE_TUPLES)


def _pad(polys: np.ndarray, k: int = K_PAD) -> np.ndarray:
    """Pad polygons (..., m, 3) to k vertices by repeating the last (no area added)."""
    m = polys.shape[-2]
    return np.concatenate([polys, np.repeat(polys[..., -1:, :], k - m, axis=-2)], axis=-2) if m < k else polys


def _circle(cx, cy, r, k, z=0.0):
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(k, z)])


def _heart_uv(k: int = 24) -> np.ndarray:
    """A heart outline in screen units (across, up), inside [-0.5, 0.5]^2."""
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    u = 16 * np.sin(t) ** 3
    v = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return np.column_stack([u / 34.0, (v + 2.5) / 34.0])


_SQUARE = _read_only(np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]))
#: Screen figures in screen-width units: the heart (red) and the blue square.
FIGURES = MappingProxyType({"red": _read_only(0.9 * _heart_uv()), "blue": _read_only(0.8 * _SQUARE)})
_WHEEL_ANGLES = _read_only(np.linspace(0, 2 * np.pi, 10, endpoint=False))

# per screen state (off, heart, blue, QR): the figure template, the ten parts' colours
# and their own vertex counts
FIGURE_OF_STATE = _read_only(np.array([0, 1, 2, 0]))
COLOUR_OF_STATE = _read_only(
    np.array([[_WHEEL] * 2 + [_BODY] * 6 + [_QR if st == 3 else _OFF, _RED if st == 1 else _BLUE] for st in range(4)])
)
NVERTS_OF_STATE = _read_only(
    np.array([[10] * 2 + [4] * 7 + [len(FIGURES["red"]) if st == 1 else 4] for st in range(4)])
)


def _box_polygons(box, height, inward=False):
    """Side faces (and top) of an axis-aligned box with outward (or inward) normals."""
    x0, y0, x1, y1 = box
    p = [np.array(v, dtype=float) for v in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    mid = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    faces = []
    for a, b in zip(p, p[1:] + p[:1]):
        out = (a + b) / 2 - mid
        normal = np.array([*(out / np.linalg.norm(out)), 0.0]) * (-1 if inward else 1)
        faces.append((np.array([[*a, 0.0], [*b, 0.0], [*b, height], [*a, height]]), normal))
    if not inward:
        faces.append((np.array([[*v, height] for v in p]), np.array([0.0, 0.0, 1.0])))
    return faces


class StaticScene:
    """The chargers' circles and plates, the walls and the obstacles of every room, each
    polygon tagged with its room (a camera draws only its own room's); and the coloured
    targets among them (the green circles) as the blob features take them."""

    def __init__(self, world) -> None:
        config = world.config
        W, H = config.size_m
        up = np.array([0.0, 0.0, 1.0])
        chargers = np.asarray(world.chargers, dtype=float).reshape(-1, 2)
        charger_room = np.asarray(world.charger_room)
        origins = np.asarray(world.room_origin)
        circles = [_circle(cx, cy, config.charger_radius_m, 48, 1e-4) for cx, cy in chargers]
        self.circles = np.array(circles).reshape(-1, 48, 3)
        self.circle_room = charger_room
        flat, rooms = [], []
        for c, r in zip(circles, charger_room):
            flat.append((c, COLOURS["green"].rgb, up))
            rooms.append(r)
        for (cx, cy), r in zip(chargers, charger_room):
            flat.append((_circle(cx, cy, config.plate_radius_m, 16, 2e-4), PLATE_RGB, up))
            rooms.append(r)
        self.boxes, self.box_room = [], []
        for r, (ox, oy) in enumerate(origins):
            for q, nrm in _box_polygons((ox, oy, ox + W, oy + H), config.wall_height_m, inward=True):
                flat.append((q, WALL_RGB, nrm))
                rooms.append(r)
            for x0, y0, x1, y1 in config.obstacles:
                for q, nrm in _box_polygons((ox + x0, oy + y0, ox + x1, oy + y1), config.obstacle_height_m):
                    self.boxes.append((q, OBSTACLE_RGB, nrm))
                    self.box_room.append(r)
        # what the renderer draws before the movers, in order, padded to 48 vertices
        # (the floor itself is the half-plane below the horizon)
        self.palette = np.array([rgb for _, rgb, _ in flat], dtype=np.uint8).reshape(-1, 3)
        self.palette_tuples = [tuple(int(v) for v in rgb) for rgb in self.palette]
        self.palette_hsv = to_hsv(self.palette) if len(self.palette) else ()
        k = 48
        self.stacked = (np.array([_pad(q, k) for q, _, _ in flat]).reshape(-1, k, 3), np.arange(len(flat)))
        self.stacked_nverts = np.array([len(q) for q, _, _ in flat], dtype=np.int64)
        self.stacked_room = np.array(rooms, dtype=int)
        self.stacked_normals = np.array([nrm for _, _, nrm in flat]).reshape(-1, 3)
        self.stacked_centres = np.array([q.mean(axis=0) for q, _, _ in flat]).reshape(-1, 3)
        self.stacked_radius = np.sqrt(((self.stacked[0] - self.stacked_centres[:, None]) ** 2).sum(-1).max(axis=1))
        # the obstacles' faces, drawn by distance among the robots: padded to K_PAD
        self.box_polys = np.array([_pad(q, K_PAD) for q, _, _ in self.boxes]).reshape(-1, K_PAD, 3)
        self.box_centres = np.array([q.mean(axis=0) for q, _, _ in self.boxes]).reshape(-1, 3)
        self.box_normals = np.array([nrm for _, _, nrm in self.boxes]).reshape(-1, 3)
        self.box_nverts = np.array([len(q) for q, _, _ in self.boxes], dtype=np.int64)
        self.box_room = np.array(self.box_room, dtype=int)
        # the green circles as blob targets: colour index 0, no owner, vertices, normal
        # +z, room and vertex count (:func:`arena.sensors.blobs.analytic_features`)
        m = len(self.circles)
        self.targets = (
            np.zeros(m, dtype=np.int64),
            np.full(m, -1, dtype=np.int64),
            np.ascontiguousarray(self.circles, dtype=float),
            np.tile([0.0, 0.0, 1.0], (m, 1)),
            np.asarray(self.circle_room, dtype=np.int64),
            np.full(m, self.circles.shape[1], dtype=np.int64),
        )


class RobotTemplates:
    """A robot's drawable parts as fixed coefficients on its own axes from its axle
    (read-only arrays), for one :class:`agents.body.BodyGeometry`:

    * ``parts`` (7, K_PAD, 3): the slab's six faces and the screen, and ``figures``
      (3, K_PAD, 3): the three figure choices (none: the screen again, the heart, the
      blue square), on the (f, lat, b) axes; the faces' ``face_normals`` and
      ``face_centres`` (6, 3) and the ``screen_centre`` (3,) on the same axes;
    * ``wheels`` (2, K_PAD, 3): the two rims on the (h, lat, z) axes, ``rim_offset_m``
      to either side;
    * ``radius_m``: a bounding sphere around the slab's centre (``slab_centre_m`` along
      the body axis) that holds the slab's corners and the wheels' rims, which lie within
      ``sqrt(s^2 + r^2)`` of the axle."""

    def __init__(self, body: BodyGeometry) -> None:
        hw, ht, L = body.phone_width_m / 2, body.phone_thickness_m / 2, body.phone_length_m
        F_, S_, B_ = np.eye(3)
        centre = (L / 2) * B_
        faces, normals = [], []
        for normal, half, u, hu, v, hv in (
            (F_, ht, S_, hw, B_, L / 2),
            (-F_, ht, S_, hw, B_, L / 2),
            (S_, hw, F_, ht, B_, L / 2),
            (-S_, hw, F_, ht, B_, L / 2),
            (B_, L / 2, S_, hw, F_, ht),
            (-B_, L / 2, S_, hw, F_, ht),
        ):
            c = centre + half * normal
            faces.append(
                _pad(np.array([c - hu * u - hv * v, c + hu * u - hv * v, c + hu * u + hv * v, c - hu * u + hv * v]))
            )
            normals.append(normal)
        screen_centre = centre + body.screen_offset_m * F_

        def on_screen(uv, scale_v, lift=0.0):
            return _pad(screen_centre + lift * F_ + uv[:, :1] * body.screen_width_m * S_ + uv[:, 1:2] * scale_v * B_)

        screen = on_screen(_SQUARE, body.screen_length_m)
        lift = body.figure_gap_m
        figures = [screen, on_screen(FIGURES["red"], body.screen_width_m, lift)]
        figures.append(on_screen(FIGURES["blue"], body.screen_width_m, lift))
        self.parts = _read_only(np.array([*faces, screen]))
        self.figures = _read_only(np.array(figures))
        self.face_normals = _read_only(np.array(normals))
        self.face_centres = _read_only(self.parts[:6, :4].mean(axis=1))
        self.screen_centre = _read_only(np.array([body.screen_offset_m, 0.0, body.screen_centre_m]))
        s, r = body.rim_offset_m, body.wheel_radius_m
        ring = np.column_stack([r * np.cos(_WHEEL_ANGLES), np.zeros(10), r * np.sin(_WHEEL_ANGLES)])
        self.wheels = _read_only(np.array([_pad(ring + [0.0, side * s, 0.0]) for side in (-1, 1)]))
        self.rim_offset_m = s
        self.slab_centre_m = L / 2
        corner = np.sqrt((hw) ** 2 + (body.screen_offset_m) ** 2 + (L / 2) ** 2)
        self.radius_m = max(corner, math.hypot(s, r) + L / 2) + 1e-6
        self.body = body


class RobotParts:
    """Every robot's ten drawable parts in the world, padded: slots 0-1 the wheels, 2-7
    the slab's faces, 8 the screen, 9 its figure (heart or blue square; an empty slot
    otherwise), for states ``x`` (n, 8) and screen states ``screens`` (n,).

    The templates' coefficients on each robot's axes are placed by one batched product
    per group (the wheels do not tilt with the body)."""

    def __init__(self, templates: RobotTemplates, x: np.ndarray, screens) -> None:
        n = len(x)
        h, lat, b, f = axes(x)
        axle = templates.body.axles(x)
        body_axes = np.empty((n, 3, 3))  # rows f, lat, b
        body_axes[:, 0], body_axes[:, 1], body_axes[:, 2] = f, lat, b
        wheel_axes = np.empty((n, 3, 3))  # rows h, lat, z
        wheel_axes[:, 0], wheel_axes[:, 1], wheel_axes[:, 2] = h, lat, (0.0, 0.0, 1.0)
        s = templates.rim_offset_m
        state = np.asarray(screens)
        figure = FIGURE_OF_STATE[state]
        parts = np.empty((n, 10, K_PAD, 3))
        parts[:, 0:2] = (templates.wheels.reshape(1, -1, 3) @ wheel_axes).reshape(n, 2, K_PAD, 3)
        parts[:, 2:9] = (templates.parts.reshape(1, -1, 3) @ body_axes).reshape(n, 7, K_PAD, 3)
        parts[:, 9] = templates.figures[figure] @ body_axes
        parts += axle[:, None, None, :]
        self.parts, self.colour, self.has_figure = parts, COLOUR_OF_STATE[state], figure > 0
        self.nverts = NVERTS_OF_STATE[state]  # each part's own vertices
        self.wheel_centres = axle[:, None, :] + np.array([-s, s])[None, :, None] * lat[:, None, :]  # (n, 2, 3)
        self.face_normals = templates.face_normals[None] @ body_axes
        self.face_centres = axle[:, None, :] + templates.face_centres[None] @ body_axes
        self.f, self.screen_centre = f, axle + templates.screen_centre @ body_axes
        # a bounding sphere per robot around the slab's centre, for culling
        self.centre = axle + templates.slab_centre_m * b
        self.radius = np.full(n, templates.radius_m)
