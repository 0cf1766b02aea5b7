r"""Phone cameras in the arena: rendered frames, the analytic shortcut, QR reading.

Camera model
------------
Each robot's phone camera is a pinhole on the screen side of the phone (the front
camera, so a robot sees the screens of robots that face it), ``mount_m`` along the body
from the axle. With heading ``h = (cos psi, sin psi, 0)``, lateral ``s = (-sin psi,
cos psi, 0)`` and tilt ``theta``, the body axis is ``b = sin(theta) h + cos(theta) z``
and the optical axis ``f = cos(theta) h - sin(theta) z``: leaning forward tilts the view
down. A world point ``P`` relative to the camera centre ``C`` has camera coordinates
``(X, Y, Z) = ((P - C).(-s), (P - C).(-b), (P - C).f)`` and lands on pixel
``u = W/2 + F X / Z``, ``v = H/2 + F Y / Z`` with ``F = (W/2) / tan(fov/2)``.
Defaults: 160 x 120 pixels, 60 deg horizontal field of view, a frame every 30 ms (the
thesis's camera thread), mounted 0.125 m along the body (near the phone's top).

What it sees: the grey floor, the chargers' green circles and their plates, the walls,
box obstacles, and other robots: a phone-sized slab (0.069 x 0.134 x 0.009 m) with its
screen (0.061 x 0.102 m) on the front face showing its state (off: black, heart: a red
heart, blue: a blue square, QR: the code, drawn grey at the feature camera's resolution
where its modules are below a pixel) and two dark wheels.

Rendered mode (:func:`render`) paints polygons far to near (painter's algorithm; the
room is convex, so walls never hide anything inside), clipped at a near plane of 1 cm,
with OpenCV's ``fillPoly``; the culling, clipping, projection and drawing order of all
cameras' frames are computed in one batch. :func:`agents.perception.blob_features`
then reads the frame; for the features the frames are painted directly in HSV, which
equals converting the RGB frame since every pixel is a flat palette colour.
Analytic mode (:func:`analytic_features`) takes the same polygons, clips them to
the view frustum and computes the blob features from the polygon's exact area, centroid
and extreme points, for all cameras at once; it ignores occlusion (a target behind
another robot is still seen), and where several targets of a colour are in view it
reports the largest, as the contour pipeline does.

QR codes (:func:`read_qr`) are decoded with ``cv2.QRCodeDetector`` from a crop of the
receiver's view rendered at the phone camera's own resolution (default 1280 x 960, the
Nexus 4 front camera's 1.3 MP), with the screen's code warped into it by its homography
and a Gaussian blur of 0.8 px for the lens (``reader="decode"``), or read by that
decoder's envelope fitted to it (``reader="geometry"``): the whole code inside the
full-resolution view, its shortest projected side at least ``QR_MIN_PITCH_PX`` pixels
per module, the screen turned at most ``QR_MAX_DECODE_DEG`` from the line of sight
(docs/arena.md gives the fit and its agreement with the decoder).

The analytic features and the QR geometry run in C (:mod:`arena._geometry`), with the
same computations in numpy as the fallback (tested equal).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from agents.observation import TARGET_COLOURS
from agents.params import check_numbers
from agents.perception import COLOURS, NO_BLOB, Blob, blob_features_hsv, decode_qr, qr_modules
from arena import _geometry

__all__ = [
    "CameraParams",
    "camera_frames",
    "render",
    "analytic_features",
    "read_qr",
    "distance_scale",
    "TARGET_COLOURS",
]


PHONE_WIDTH_M, PHONE_LENGTH_M, PHONE_THICK_M = 0.069, 0.134, 0.009
SCREEN_WIDTH_M, SCREEN_LENGTH_M = 0.061, 0.102
NEAR_M = 0.01

FLOOR_RGB = (120, 120, 120)
SKY_RGB = (200, 200, 205)
WALL_RGB = (225, 220, 205)
OBSTACLE_RGB = (140, 100, 60)
PLATE_RGB = (240, 240, 240)
BODY_RGB = (60, 60, 60)
WHEEL_RGB = (30, 30, 30)
SCREEN_OFF_RGB = (10, 10, 10)
QR_GREY_RGB = (150, 150, 150)


@dataclass(frozen=True)
class CameraParams:
    width_px: int = 160
    height_px: int = 120
    fov_deg: float = 60.0
    frame_period_s: float = 0.03
    mount_m: float = 0.125
    qr_width_px: int = 1280
    qr_height_px: int = 960
    qr_max_range_m: float = 0.6  # no decode beyond 0.45 m in `python -m arena.qr_range`
    #: no decode is attempted where the screen is turned further than this from the
    #: receiver (the normal against the line of sight); docs/arena.md: none beyond 57°
    qr_max_angle_deg: float = 70.0
    qr_blur_px: float = 0.8
    view_range_m: float = 5.0

    def __post_init__(self) -> None:
        check_numbers(
            self, ("width_px", "height_px", "qr_width_px", "qr_height_px"), minimum=8, strict=False, integer=True
        )
        check_numbers(self, ("frame_period_s", "mount_m", "qr_max_range_m", "view_range_m"))
        check_numbers(self, ("qr_blur_px",), strict=False)
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"CameraParams.fov_deg must lie in [1, 170], got {self.fov_deg!r}")
        if not 0.0 < self.qr_max_angle_deg <= 90.0:
            raise ValueError(f"CameraParams.qr_max_angle_deg must lie in (0, 90], got {self.qr_max_angle_deg!r}")

    def focal_px(self, width_px: int | None = None) -> float:
        return (width_px or self.width_px) / 2 / math.tan(math.radians(self.fov_deg) / 2)


# ------------------------------------------------------------------------ geometry
def _frames(x: np.ndarray):
    """Heading h, lateral s, body axis b and optical axis f (n, 3) of states x (n, 8)."""
    psi, theta = x[:, 4], x[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    ct, st = np.cos(theta), np.sin(theta)
    h, lat, b, f = np.empty((4, len(x), 3))
    h[:, 0], h[:, 1], h[:, 2] = c, s, 0.0
    lat[:, 0], lat[:, 1], lat[:, 2] = -s, c, 0.0
    b[:, 0], b[:, 1], b[:, 2] = st * c, st * s, ct
    f[:, 0], f[:, 1], f[:, 2] = ct * c, ct * s, -st
    return h, lat, b, f


def _axles(x: np.ndarray, wheel_radius_m: float) -> np.ndarray:
    axle = np.empty((len(x), 3))
    axle[:, :2], axle[:, 2] = x[:, 6:8], wheel_radius_m
    return axle


_POSE_MEMO: dict = {}
_POSE_COLS = [2, 4, 6, 7]  # what a pose depends on: tilt, heading, position


def camera_poses(x: np.ndarray, wheel_radius_m: float, cam: CameraParams):
    """Camera centres (n, 3) and rotations (n, 3, 3) whose rows are the camera axes
    (right, down, forward); read-only arrays, remembered for the last few states (a
    frame's features, its QR search and its rendering ask for the same poses)."""
    key = (len(x), x[:, _POSE_COLS].tobytes(), float(wheel_radius_m), cam)
    hit = _POSE_MEMO.get(key)
    if hit is not None:
        return hit
    h, lat, b, f = _frames(x)
    centre = _axles(x, wheel_radius_m) + cam.mount_m * b + (PHONE_THICK_M / 2 + 1e-3) * f
    R = np.empty((len(x), 3, 3))
    R[:, 0], R[:, 1], R[:, 2] = -lat, -b, f
    centre.flags.writeable = R.flags.writeable = False
    if len(_POSE_MEMO) >= 8:
        _POSE_MEMO.clear()
    _POSE_MEMO[key] = (centre, R)
    return centre, R


def screen_frames(x: np.ndarray, wheel_radius_m: float):
    """Screen centres (n, 3), just in front of the phone's front face, with the robots'
    lateral and body axes and the screens' normals (n, 3 each)."""
    h, lat, b, f = _frames(x)
    return _axles(x, wheel_radius_m) + (PHONE_LENGTH_M / 2) * b + (PHONE_THICK_M / 2 + 5e-4) * f, lat, b, f


def _circle(cx, cy, r, k, z=0.0):
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(k, z)])


def _heart_uv(k: int = 24) -> np.ndarray:
    """A heart outline in screen units (across, up), inside [-0.5, 0.5]^2."""
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    u = 16 * np.sin(t) ** 3
    v = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return np.column_stack([u / 34.0, (v + 2.5) / 34.0])


_SQUARE = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
#: Screen figures in screen-width units: the heart (red) and the blue square.
FIGURES = {"red": 0.9 * _heart_uv(), "blue": 0.8 * _SQUARE}
_WHEEL_ANGLES = np.linspace(0, 2 * np.pi, 10, endpoint=False)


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
    polygon tagged with its room (a camera draws only its own room's)."""

    def __init__(self, world) -> None:
        config = world.config
        W, H = config.size_m
        up = np.array([0.0, 0.0, 1.0])
        chargers = np.asarray(world.chargers, dtype=float).reshape(-1, 2)
        charger_room = np.asarray(getattr(world, "charger_room", np.zeros(len(chargers), dtype=int)))
        origins = np.asarray(getattr(world, "room_origin", np.zeros((1, 2))))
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
        self.palette_hsv = _to_hsv(self.palette) if len(self.palette) else []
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


def _room(world) -> np.ndarray:
    return getattr(world, "room", np.zeros(world.n, dtype=int))


def _static(world) -> StaticScene:
    key = (world.chargers.tobytes(), int(getattr(world.config, "n_rooms", 1)))
    cached = getattr(world, "_camera_static", None)
    if cached is None or cached[0] != key:
        cached = (key, StaticScene(world))
        world._camera_static = cached
    return cached[1]


# ------------------------------------------------------------------------ rendering
K_PAD = 24  # vertices per polygon in the padded arrays (the heart has 24)
_PALETTE = np.array(
    [BODY_RGB, WHEEL_RGB, SCREEN_OFF_RGB, QR_GREY_RGB, COLOURS["red"].rgb, COLOURS["blue"].rgb], dtype=np.uint8
)
_BODY, _WHEEL, _OFF, _QR, _RED, _BLUE = range(6)
_OBSTACLE = 6  # the movers' palette: the robots' colours and the obstacles'
_PALETTE_TUPLES = [tuple(int(v) for v in rgb) for rgb in _PALETTE] + [OBSTACLE_RGB]


def _pad(polys: np.ndarray, k: int = K_PAD) -> np.ndarray:
    """Pad polygons (..., m, 3) to k vertices by repeating the last (no area added)."""
    m = polys.shape[-2]
    return np.concatenate([polys, np.repeat(polys[..., -1:, :], k - m, axis=-2)], axis=-2) if m < k else polys


def _body_templates() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slab's six faces, the screen and the three figure choices (none: the screen
    again, the heart, the blue square) as coefficients on each robot's (f, lat, b) axes
    from its axle, padded to K_PAD vertices: ``parts`` (7, K_PAD, 3), ``figures``
    (3, K_PAD, 3); and the faces' normals (6, 3)."""
    hw, ht, L = PHONE_WIDTH_M / 2, PHONE_THICK_M / 2, PHONE_LENGTH_M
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
    screen_centre = centre + (ht + 5e-4) * F_

    def on_screen(uv, scale_v, lift=0.0):
        return _pad(screen_centre + lift * F_ + uv[:, :1] * SCREEN_WIDTH_M * S_ + uv[:, 1:2] * scale_v * B_)

    screen = on_screen(_SQUARE, SCREEN_LENGTH_M)
    figures = np.array(
        [screen, on_screen(FIGURES["red"], SCREEN_WIDTH_M, 2e-4), on_screen(FIGURES["blue"], SCREEN_WIDTH_M, 2e-4)]
    )
    return np.array([*faces, screen]), figures, np.array(normals)


_BODY_PARTS, _FIGURE_PARTS, _FACE_NORMALS = _body_templates()
_FACE_CENTRES = _BODY_PARTS[:6, :4].mean(axis=1)
# per screen state (off, heart, blue, QR): the figure template, the ten parts' colours
# and their own vertex counts
_FIGURE_OF_STATE = np.array([0, 1, 2, 0])
_COLOUR_OF_STATE = np.array(
    [[_WHEEL] * 2 + [_BODY] * 6 + [_QR if st == 3 else _OFF, _RED if st == 1 else _BLUE] for st in range(4)]
)
_NVERTS_OF_STATE = np.array([[10] * 2 + [4] * 7 + [len(FIGURES["red"]) if st == 1 else 4] for st in range(4)])
_SCREEN_CENTRE = np.array([PHONE_THICK_M / 2 + 5e-4, 0.0, PHONE_LENGTH_M / 2])  # on (f, lat, b)


@functools.lru_cache(maxsize=8)
def _wheel_template(s: float, r: float) -> np.ndarray:
    """The two wheels' rims (2, K_PAD, 3) on a robot's (h, lat, z) axes from its axle:
    radius ``r``, ``s`` to either side."""
    ring = np.column_stack([r * np.cos(_WHEEL_ANGLES), np.zeros(10), r * np.sin(_WHEEL_ANGLES)])
    return np.array([_pad(ring + [0.0, side * s, 0.0]) for side in (-1, 1)])


class _RobotParts:
    """Every robot's ten drawable parts, padded: slots 0-1 the wheels, 2-7 the slab's
    faces, 8 the screen, 9 its figure (heart or blue square; an empty slot otherwise).

    The slab, screen and figure are fixed coefficients on the robot's (f, lat, b) axes
    (:func:`_body_templates`), the wheels on its (h, lat, z) axes (the wheels do not tilt
    with the body); one batched product per group places them all."""

    def __init__(self, world) -> None:
        robot = world.config.robot
        x = world.x
        n = len(x)
        h, lat, b, f = _frames(x)
        axle = _axles(x, robot.wheel_radius_m)
        body_axes = np.empty((n, 3, 3))  # rows f, lat, b
        body_axes[:, 0], body_axes[:, 1], body_axes[:, 2] = f, lat, b
        wheel_axes = np.empty((n, 3, 3))  # rows h, lat, z
        wheel_axes[:, 0], wheel_axes[:, 1], wheel_axes[:, 2] = h, lat, (0.0, 0.0, 1.0)
        s, r = robot.wheel_separation_m / 2 + 0.008, robot.wheel_radius_m
        wheel_tpl = _wheel_template(s, r)
        state = np.asarray(world.screens)
        figure = _FIGURE_OF_STATE[state]
        parts = np.empty((n, 10, K_PAD, 3))
        parts[:, 0:2] = (wheel_tpl.reshape(1, -1, 3) @ wheel_axes).reshape(n, 2, K_PAD, 3)
        parts[:, 2:9] = (_BODY_PARTS.reshape(1, -1, 3) @ body_axes).reshape(n, 7, K_PAD, 3)
        parts[:, 9] = _FIGURE_PARTS[figure] @ body_axes
        parts += axle[:, None, None, :]
        self.parts, self.colour, self.has_figure = parts, _COLOUR_OF_STATE[state], figure > 0
        self.nverts = _NVERTS_OF_STATE[state]  # each part's own vertices
        self.wheel_centres = axle[:, None, :] + np.array([-s, s])[None, :, None] * lat[:, None, :]  # (n, 2, 3)
        self.face_normals = _FACE_NORMALS[None] @ body_axes
        self.face_centres = axle[:, None, :] + _FACE_CENTRES[None] @ body_axes
        self.f, self.screen_centre = f, axle + _SCREEN_CENTRE @ body_axes
        # a bounding sphere per robot around the slab's centre, for culling: the slab's
        # corners, and the wheels' rims, which lie within sqrt(s^2 + r^2) of the axle
        self.centre = axle + (PHONE_LENGTH_M / 2) * b
        corner = np.sqrt((PHONE_WIDTH_M / 2) ** 2 + (PHONE_THICK_M / 2 + 5e-4) ** 2 + (PHONE_LENGTH_M / 2) ** 2)
        self.radius = np.full(n, max(corner, math.hypot(s, r) + PHONE_LENGTH_M / 2) + 1e-6)


_NEAR_PLANE = [(np.array([0.0, 0.0, 1.0]), NEAR_M)]
_BACKGROUNDS: dict = {}


def _to_hsv(rgb) -> list[tuple]:
    """RGB colours (k, 3) as OpenCV HSV tuples, exactly as cvtColor converts a pixel."""
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(1, -1, 3)
    return [tuple(int(v) for v in c) for c in cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[0]]


_PALETTE_HSV = _to_hsv(_PALETTE_TUPLES)


def _backgrounds(H: int, W: int, hsv: bool) -> tuple[np.ndarray, np.ndarray]:
    """Whole sky and floor frames to copy rows from (faster than broadcasting a colour)."""
    if (H, W, hsv) not in _BACKGROUNDS:
        sky, floor = np.empty((H, W, 3), dtype=np.uint8), np.empty((H, W, 3), dtype=np.uint8)
        sky[:], floor[:] = _to_hsv([SKY_RGB, FLOOR_RGB]) if hsv else (SKY_RGB, FLOOR_RGB)
        _BACKGROUNDS[(H, W, hsv)] = (sky, floor)
    return _BACKGROUNDS[(H, W, hsv)]


def _in_wedge(rel: np.ndarray, radii: np.ndarray, R: np.ndarray, W: int, F: float) -> np.ndarray:
    """Which bounding spheres (centres ``rel`` (p, 3) relative to their cameras, whose
    rotations are ``R`` (p, 3, 3)) reach into the camera's left-right wedge (a 2 px
    margin) and are not wholly behind it: the rest would be clipped away entirely."""
    xc, zc = np.einsum("pj,pj->p", rel, R[:, 0]), np.einsum("pj,pj->p", rel, R[:, 2])
    t = (W / 2 + 2) / F
    s = math.sqrt(1 + t * t)
    return ((xc - t * zc) / s <= radii) & ((-xc - t * zc) / s <= radii) & (zc >= -radii)


def _project(P: np.ndarray, cam_of: np.ndarray, C: np.ndarray, R: np.ndarray, F, w, h, nverts=None):
    """Polygons (p, k, 3) in world coordinates, polygon ``j`` seen by camera
    ``cam_of[j]`` (centres ``C`` (m, 3), rotations ``R`` (m, 3, 3)), to OpenCV fillPoly
    points (shift 4, pixel centres at integers): ``pts`` (p, cap, 2) int32, ``count``
    (p,) vertices after the near-plane clip, and ``show`` (p,): the polygon reaches into
    the frame."""
    uv, count, _ = _geometry.polygons(P, cam_of, C, R, _NEAR_PLANE, F, w, h, nverts)
    pts, show = _geometry.points(uv, count, w, h)
    return pts, count, show


def _runs(cam_of: np.ndarray, group: np.ndarray, colour: np.ndarray, count: np.ndarray, n_cams: int):
    """Runs of consecutive drawn polygons with the same camera, group and colour (one
    fillPoly call each): run starts (r + 1,) into the rows, each run's colour and its
    longest polygon's vertex count (the padding past it is not passed to fillPoly), and
    each camera's first run (n_cams + 1,)."""
    m = len(cam_of)
    if m == 0:
        empty = np.zeros(0, dtype=int)
        return np.zeros(1, dtype=int), empty, empty, np.zeros(n_cams + 1, dtype=int)
    change = np.ones(m, dtype=bool)
    change[1:] = (cam_of[1:] != cam_of[:-1]) | (group[1:] != group[:-1]) | (colour[1:] != colour[:-1])
    starts = np.flatnonzero(change)
    longest = np.maximum.reduceat(count, starts)
    return np.append(starts, m), colour[starts], longest, np.searchsorted(cam_of[starts], np.arange(n_cams + 1))


def _render_many(
    world, robots, cam: CameraParams, parts: _RobotParts | None = None, hsv: bool = False
) -> dict[int, np.ndarray]:
    """The camera frames of ``robots``: every (camera, polygon) pair of all the cameras
    is culled, clipped, projected and put in drawing order in one batch; then each frame
    is painted with one fillPoly call per run of polygons of one colour.

    Drawing order per camera: the static scene (floor circles, plates, walls) in its
    own order, then obstacles' faces and other robots far to near; a robot draws its
    far wheel, its front faces, its near wheel, its screen and its figure.

    ``hsv``: paint in OpenCV's HSV instead of RGB. Every pixel is one flat palette colour
    (no antialiasing), so the frame equals ``cvtColor(RGB frame, RGB2HSV)`` exactly."""
    robots = np.asarray(robots, dtype=int).reshape(-1)
    if robots.size == 0:
        return {}
    robot = world.config.robot
    parts = parts or _RobotParts(world)
    n, m = world.n, len(robots)
    W, H, F = cam.width_px, cam.height_px, cam.focal_px()
    Cs, Rs = camera_poses(world.x[robots], robot.wheel_radius_m, cam)
    scene = _static(world)
    rooms = _room(world)
    mine = rooms[robots]
    # the static scene: own room, in the wedge, facing the camera; in the scene's order
    stat, stat_colour = scene.stacked
    sc, sj = np.nonzero(scene.stacked_room[None, :] == mine[:, None])
    keep = _in_wedge(scene.stacked_centres[sj] - Cs[sc], scene.stacked_radius[sj], Rs[sc], W, F)
    sc, sj = sc[keep], sj[keep]
    keep = np.einsum("kj,kj->k", scene.stacked_normals[sj], Cs[sc] - scene.stacked_centres[sj]) > 0
    sc, sj = sc[keep], sj[keep]
    s_pts, s_count, s_show = _project(stat[sj], sc, Cs, Rs, F, W, H, scene.stacked_nverts[sj])
    s_pts, sc, s_col, s_count = s_pts[s_show], sc[s_show], stat_colour[sj[s_show]], s_count[s_show]
    s_runs = _runs(sc, np.zeros(len(sc), dtype=int), s_col, s_count, m)
    # movers: other robots of the room within view range, not behind, in the wedge ...
    rel = world.x[None, :, 6:8] - Cs[:, None, :2]  # (cameras, robots, 2)
    dist = np.hypot(rel[..., 0], rel[..., 1])
    ahead = np.einsum("mnj,mj->mn", rel, Rs[:, 2, :2]) > -0.2
    ok = (
        (dist < cam.view_range_m)
        & ahead
        & (np.arange(n)[None, :] != robots[:, None])
        & (rooms[None, :] == mine[:, None])
    )
    pc, pr = np.nonzero(ok)
    keep = _in_wedge(parts.centre[pr] - Cs[pc], parts.radius[pr], Rs[pc], W, F)
    pc, pr = pc[keep], pr[keep]
    p = pc.size
    Cp = Cs[pc]
    wd = np.linalg.norm(parts.wheel_centres[pr] - Cp[:, None, :], axis=2)
    far = np.argmax(wd, axis=1)
    order = np.empty((p, 10), dtype=int)
    order[:, 0], order[:, 7] = far, 1 - far
    order[:, 1:7] = np.arange(2, 8)
    order[:, 8], order[:, 9] = 8, 9
    flat = (pr[:, None] * 10 + order).ravel()  # (pair, part) rows in drawing order
    vis = np.ones((p, 10), dtype=bool)
    vis[:, 1:7] = np.einsum("mkj,mkj->mk", parts.face_normals[pr], Cp[:, None, :] - parts.face_centres[pr]) > 0
    screen_vis = np.einsum("mj,mj->m", parts.f[pr], Cp - parts.screen_centre[pr]) > 0
    vis[:, 8] = screen_vis
    vis[:, 9] = screen_vis & parts.has_figure[pr]
    # only the parts facing the camera are projected
    vis = vis.reshape(-1)
    flat = flat[vis]
    n_parts = len(flat)
    row_of = np.full(10 * p, -1)
    row_of[vis] = np.arange(n_parts)
    P = [parts.parts.reshape(-1, K_PAD, 3)[flat]]
    nv, cam_of = [parts.nverts.reshape(-1)[flat]], [np.repeat(pc, 10)[vis]]
    colour = [parts.colour.reshape(-1)[flat]]
    item_cam, item_dist, item_rows = [pc], [dist[pc, pr]], [row_of.reshape(p, 10)]
    # ... and obstacles' faces that face the camera (one polygon per item)
    if len(scene.box_polys):
        centres = scene.box_centres
        bc, bj = np.nonzero(scene.box_room[None, :] == mine[:, None])
        facing = np.einsum("kj,kj->k", scene.box_normals[bj], Cs[bc] - centres[bj]) > 0
        bc, bj = bc[facing], bj[facing]
        P.append(scene.box_polys[bj])
        nv.append(scene.box_nverts[bj])
        cam_of.append(bc)
        colour.append(np.full(len(bj), _OBSTACLE))
        # boxes come first among equal distances, as they were listed first
        item_cam.insert(0, bc)
        item_dist.insert(0, np.linalg.norm(centres[bj] - Cs[bc], axis=1))
        pad = np.full((len(bj), 10), -1)
        pad[:, 0] = n_parts + np.arange(len(bj))
        item_rows.insert(0, pad)
    P, nv, cam_of = np.concatenate(P), np.concatenate(nv), np.concatenate(cam_of)
    colour = np.concatenate(colour)
    item_cam, item_dist, item_rows = np.concatenate(item_cam), np.concatenate(item_dist), np.concatenate(item_rows)
    m_pts, m_count, m_show = _project(P, cam_of, Cs, Rs, F, W, H, nv)
    # items far to near per camera (stable), then their drawn polygons in order
    item_order = np.lexsort((-item_dist, item_cam))
    rows = item_rows[item_order]
    group = np.broadcast_to(np.arange(len(rows))[:, None], rows.shape)
    sel = rows >= 0
    rows, group = rows[sel], group[sel]
    drawn = m_show[rows]
    rows, group = rows[drawn], group[drawn]
    m_pts, m_cam, m_col, m_count = m_pts[rows], cam_of[rows], colour[rows], m_count[rows]
    m_runs = _runs(m_cam, group, m_col, m_count, m)
    sky, floor = _backgrounds(H, W, hsv)
    palettes = (scene.palette_hsv, _PALETTE_HSV) if hsv else (scene.palette_tuples, _PALETTE_TUPLES)
    frames = {}
    for c, i in enumerate(robots):
        img = np.empty((H, W, 3), dtype=np.uint8)
        # the floor: everything below the horizon (the room is closed, the walls cover the rest)
        horizon = H / 2 - F * math.tan(world.x[i, 2]) - 0.5
        row = max(0, min(H, int(math.ceil(horizon))))
        img[:row], img[row:] = sky[:row], floor[row:]
        for pts, (starts, run_col, longest, cam_runs), palette in (
            (s_pts, s_runs, palettes[0]),
            (m_pts, m_runs, palettes[1]),
        ):
            for r in range(cam_runs[c], cam_runs[c + 1]):
                cv2.fillPoly(img, pts[starts[r] : starts[r + 1], : longest[r]], palette[run_col[r]], cv2.LINE_8, 4)
        frames[int(i)] = img
    return frames


def render(world, i: int, cam: CameraParams, parts: _RobotParts | None = None) -> np.ndarray:
    """Robot ``i``'s camera frame, an (H, W, 3) uint8 RGB image."""
    return _render_many(world, [i], cam, parts)[int(i)]


def camera_frames(world, cam: CameraParams, robots=None) -> dict[int, np.ndarray]:
    """Rendered frames of the given robots (default: every living robot)."""
    robots = np.flatnonzero(world.alive) if robots is None else robots
    return _render_many(world, robots, cam)


def rendered_features(world, cam: CameraParams, scales: dict[str, float], robots=None) -> np.ndarray:
    """Blob features (n, 3 colours, 6) read by OpenCV from rendered frames (painted in
    HSV, which is what the pipeline converts an RGB frame to first)."""
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    colours = [COLOURS[name] for name in TARGET_COLOURS]
    a = [scales[name] for name in TARGET_COLOURS]
    robots = np.flatnonzero(world.alive) if robots is None else robots
    for i, img in _render_many(world, robots, cam, hsv=True).items():
        out[i] = [b.as_array() for b in blob_features_hsv(img, colours, a)]
    return out


# ------------------------------------------------------------------------ analytic
def _figures(sc: np.ndarray, lat: np.ndarray, b: np.ndarray, colour: str) -> np.ndarray:
    """The heart (red) or blue square centred at ``sc`` (m, 3) on screens with lateral
    and body axes ``lat``, ``b``: vertices (m, k, 3)."""
    uv = FIGURES[colour] * SCREEN_WIDTH_M
    return sc[:, None, :] + uv[None, :, :1] * lat[:, None, :] + uv[None, :, 1:2] * b[:, None, :]


def _targets(world):
    """All coloured target polygons padded to one vertex count: colour index (m,),
    owner robot or -1 (m,), vertices (m, k, 3), normals (m, 3), room (m,) and each
    polygon's own vertex count (m,); None when there are none. The chargers' circles
    come first (kept with the static scene), then the screens' figures."""
    scene = _static(world)
    static = getattr(scene, "targets", None)
    if static is None:
        m = len(scene.circles)
        static = scene.targets = (
            np.zeros(m, dtype=np.int64),
            np.full(m, -1, dtype=np.int64),
            np.ascontiguousarray(scene.circles, dtype=float),
            np.tile([0.0, 0.0, 1.0], (m, 1)),
            np.asarray(scene.circle_room, dtype=np.int64),
            np.full(m, scene.circles.shape[1], dtype=np.int64),
        )
    showing = np.flatnonzero(((world.screens == 1) | (world.screens == 2)) & world.alive)
    if showing.size == 0:
        return static if len(static[0]) else None
    sc, lat, b, f = screen_frames(world.x[showing], world.config.robot.wheel_radius_m)
    sc = sc + 2e-4 * f  # the figure just in front of the screen
    state = world.screens[showing]
    k = max(static[2].shape[1], *(FIGURES[c].shape[0] for c in ("red", "blue")))
    m0 = len(static[0])
    V = np.empty((m0 + showing.size, k, 3))
    V[:m0] = static[2]
    nverts = np.empty(m0 + showing.size, dtype=np.int64)
    nverts[:m0] = static[5]
    colour = np.concatenate([static[0], np.where(state == 1, _RED_TARGET, _BLUE_TARGET)])
    for st, name in ((1, "red"), (2, "blue")):
        sel = np.flatnonzero(state == st)
        if sel.size:
            fig = _figures(sc[sel], lat[sel], b[sel], name)
            rows = m0 + sel
            V[rows, : fig.shape[1]] = fig
            V[rows, fig.shape[1] :] = fig[:, -1:]
            nverts[rows] = fig.shape[1]
    return (
        colour,
        np.concatenate([static[1], showing]),
        V,
        np.concatenate([static[3], f]),
        np.concatenate([static[4], _room(world)[showing]]),
        nverts,
    )


_RED_TARGET, _BLUE_TARGET = TARGET_COLOURS.index("red"), TARGET_COLOURS.index("blue")


def analytic_features(world, cam: CameraParams, scales: dict[str, float], robots=None, force_numpy=False) -> np.ndarray:
    """Blob features (n, 3 colours, 6) of the given robots (default: the living) from
    geometry: exact polygon area, centroid and extreme points inside the frame, in one
    call of the C kernel (:func:`arena._geometry.analytic`) or, without it, in numpy."""
    if robots is None:
        robots = world.indices if world.n_alive == world.n else np.flatnonzero(world.alive)
    else:
        robots = np.asarray(robots, dtype=np.int64)
    scale_list = [scales[c] for c in TARGET_COLOURS]
    if not force_numpy and robots is world.indices and _geometry.backend_name() == "compiled":
        kernel = _kernels(world, cam, tuple(scale_list))[0]
        return kernel(world.x, world.screens, world.alive, _room(world), robots, world.backend.address)
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    if robots.size == 0:
        return out
    rooms = _room(world)
    frustum, F = _frustum(cam), cam.focal_px()
    if not force_numpy and _geometry.backend_name() == "compiled":
        out[robots] = _kernels(world, cam, tuple(scale_list))[0](world.x, world.screens, world.alive, rooms, robots)
        return out
    targets = _targets(world)
    if targets is None:
        return out
    colour, owner, V, normals, target_room, nverts = targets
    C, R = camera_poses(world.x[robots], world.config.robot.wheel_radius_m, cam)
    out[robots] = _geometry.analytic_numpy(
        C,
        R,
        rooms[robots],
        robots,
        V,
        nverts,
        colour,
        owner,
        normals,
        target_room,
        frustum,
        F,
        cam.width_px,
        cam.height_px,
        cam.view_range_m,
        scale_list,
    )
    return out


#: the screen figures in metres on the screen's axes, and the target colours' indices
_FIGURE_UV = (FIGURES["red"] * SCREEN_WIDTH_M, FIGURES["blue"] * SCREEN_WIDTH_M)
_TARGET_INDEX = tuple(TARGET_COLOURS.index(c) for c in ("green", "red", "blue"))


def _kernels(world, cam: CameraParams, scales: tuple | None = None):
    """The compiled vision kernels of the world's scene and this camera (kept with the
    scene): the analytic features for these scales (None when not asked) and the QR
    geometry."""
    scene = _static(world)
    last = scene.__dict__.setdefault("last_kernels", {}).get(scales)  # the last camera asked, per scales
    if last is not None and last[0] is cam:
        return last[1]
    memo = scene.__dict__.setdefault("kernels", {})
    key = (cam, scales, world.config.robot.wheel_radius_m)
    hit = memo.get(key)
    if hit is None and scales is not None:  # the QR kernel does not depend on the scales
        geom = _analytic_geometry(world.config.robot.wheel_radius_m, cam)
        hit = memo[key] = (
            _geometry.AnalyticKernel(
                scene.circles,
                scene.circle_room,
                geom,
                _FIGURE_UV,
                _TARGET_INDEX,
                _frustum(cam),
                cam.focal_px(),
                cam.width_px,
                cam.height_px,
                cam.view_range_m,
                scales,
            ),
            _kernels(world, cam)[1],
        )
    elif hit is None:
        geom = _analytic_geometry(world.config.robot.wheel_radius_m, cam)
        qr_cam = (
            cam.focal_px(), cam.width_px, cam.height_px, cam.focal_px(cam.qr_width_px), cam.qr_width_px,
            cam.qr_height_px, cam.qr_max_range_m, max(math.cos(math.radians(cam.qr_max_angle_deg)), 0.0), NEAR_M,
            SCREEN_WIDTH_M, QR_MIN_PITCH_PX, QR_MAX_DECODE_DEG,
        )  # fmt: skip
        hit = memo[key] = (None, _geometry.QrKernel(geom, qr_cam))
    scene.last_kernels[scales] = (cam, hit)
    return hit


def _analytic_geometry(wheel_radius_m: float, cam: CameraParams) -> tuple:
    """The lengths of :func:`camera_poses` and of the figures on :func:`screen_frames`
    (the order ``pb_analytic`` takes them)."""
    return (wheel_radius_m, cam.mount_m, PHONE_THICK_M / 2 + 1e-3, PHONE_LENGTH_M / 2, PHONE_THICK_M / 2 + 5e-4, 2e-4)


@functools.lru_cache(maxsize=16)
def _frustum(cam: CameraParams) -> tuple:
    """The near plane and the four sides of the camera's view frustum, as (normal, offset)."""
    F = cam.focal_px()
    tx, ty = (cam.width_px / 2) / F, (cam.height_px / 2) / F
    return (
        (np.array([0.0, 0.0, 1.0]), NEAR_M),
        (np.array([1.0, 0.0, tx]), 0.0),
        (np.array([-1.0, 0.0, tx]), 0.0),
        (np.array([0.0, 1.0, ty]), 0.0),
        (np.array([0.0, -1.0, ty]), 0.0),
    )


def distance_scale(cam: CameraParams, colour: str, robot=None, charger_radius_m: float = 0.44) -> float:
    """The ``a`` of ``D = a / sqrt(area)`` that makes D the distance in dm for the target's
    reference view: an upright robot looking straight at it from 1 m (a charger: its
    centre 1 m ahead; a red or blue figure: the screen of a facing upright robot)."""
    from arena.world import ARENA_ROBOT, ArenaConfig, World

    cfg = ArenaConfig(
        n_robots=2,
        n_chargers=1 if colour == "green" else 0,
        size_m=(6.0, 6.0),
        robot=robot or ARENA_ROBOT,
        charger_radius_m=charger_radius_m,
        start="upright",
    )
    probe = World(cfg, np.random.default_rng(0))
    probe.x[:] = 0.0
    probe.x[0, 6:8] = (2.0, 3.0)
    probe.x[1, 6:8] = (5.5, 5.5)
    if colour == "green":
        probe.chargers = np.array([[3.0, 3.0]])
    else:
        c0, _ = camera_poses(probe.x[:1], cfg.robot.wheel_radius_m, cam)
        probe.x[1, 6:8] = (c0[0, 0] + 1.0 + PHONE_THICK_M / 2, 3.0)
        probe.x[1, 4] = np.pi
        probe.screens[1] = 1 if colour == "red" else 2
    area = analytic_features(probe, cam, {c: 1.0 for c in TARGET_COLOURS}, robots=np.array([0]))[
        0, TARGET_COLOURS.index(colour), 3
    ]
    if not area > 0:
        raise ValueError(f"the reference view of {colour!r} shows no blob with this camera")
    return 10.0 * math.sqrt(area)


# ------------------------------------------------------------------------ QR codes
_QR_CACHE: dict[str, np.ndarray] = {}


def _qr_texture(text: str, px_per_module: int = 8) -> np.ndarray:
    tex = _QR_CACHE.get(text)
    if tex is None:
        mod = qr_modules(text)
        tex = np.where(np.kron(mod, np.ones((px_per_module, px_per_module), dtype=bool)), 0, 255).astype(np.uint8)
        if len(_QR_CACHE) > 256:
            _QR_CACHE.clear()
        _QR_CACHE[text] = tex
    return tex


def qr_view(world, i: int, j: int, cam: CameraParams) -> np.ndarray | None:
    """The crop of robot ``i``'s full-resolution view that holds robot ``j``'s screen
    (grey uint8), or None when the screen is out of view, edge-on or behind."""
    Wq, Hq = cam.qr_width_px, cam.qr_height_px
    F = cam.focal_px(Wq)
    centre, R = camera_poses(world.x[i : i + 1], world.config.robot.wheel_radius_m, cam)
    C, Rm = centre[0], R[0]
    sc, lat, b, f = (a[0] for a in screen_frames(world.x[j : j + 1], world.config.robot.wheel_radius_m))
    if np.dot(C - sc, f) <= 0 or np.linalg.norm(C - sc) > cam.qr_max_range_m:
        return None
    side = SCREEN_WIDTH_M  # a square code as wide as the screen, centred on it
    # the viewer's right on a screen facing it is the robot's left, +lat
    corners = np.array(
        [sc + u * side * lat + v * side * b for u, v in ((-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5))]
    )
    cam_pts = (corners - C) @ Rm.T
    if np.any(cam_pts[:, 2] < NEAR_M):
        return None
    uv = np.column_stack([Wq / 2 + F * cam_pts[:, 0] / cam_pts[:, 2], Hq / 2 + F * cam_pts[:, 1] / cam_pts[:, 2]])
    if uv[:, 0].min() < 0 or uv[:, 0].max() > Wq or uv[:, 1].min() < 0 or uv[:, 1].max() > Hq:
        return None
    margin = 12
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - margin
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + margin
    tex = _qr_texture(world.payloads[j])
    t = tex.shape[0]
    src = np.array([[0, 0], [t, 0], [t, t], [0, t]], dtype=np.float32)
    # warp at 4x the camera's resolution, then average 4x4 blocks: each camera pixel
    # integrates the light of its area, as a sensor does
    ss = 4
    H = cv2.getPerspectiveTransform(src, (ss * (uv - [x0, y0])).astype(np.float32))
    size = (int(x1 - x0), int(y1 - y0))
    fine = cv2.warpPerspective(tex, H, (ss * size[0], ss * size[1]), flags=cv2.INTER_LINEAR, borderValue=40)
    crop = cv2.resize(fine, size, interpolation=cv2.INTER_AREA)
    if cam.qr_blur_px > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), cam.qr_blur_px)
    return crop


def _qr_pairs(world, cam: CameraParams, receivers=None, force_numpy: bool = False, best_only: bool = False):
    """The QR geometry of every (receiver, sender) pair: ``(receivers, senders, ok, dist,
    inside, pitch, angle, best)``. Receivers: the living (or those given); senders: the
    living, of which only those showing a code can be ``ok`` (:func:`qr_candidates`);
    ``inside`` and ``pitch`` (:func:`qr_geometry`) where ok, else False and 0; ``angle``
    (:func:`qr_geometry`); ``best`` per receiver the index into ``senders`` of its nearest
    geometric read, or -1. In one C call or in numpy; None when no screen shows a code.
    ``best_only``: just ``(receivers, senders, best)`` (the compiled tables then go to a
    reused buffer)."""
    if not (world.screens == 3).any():
        return None
    living = world.indices if world.n_alive == world.n else np.flatnonzero(world.alive)
    receivers = living if receivers is None else np.asarray(receivers, dtype=np.int64)
    senders = living
    if senders.size == 0 or receivers.size == 0:
        return None
    rooms = _room(world)
    modules = _modules(world)
    if not force_numpy and _geometry.backend_name() == "compiled":
        got = _kernels(world, cam)[1](
            world.x, rooms, world.screens, receivers, senders, modules, world.backend.address, scratch=best_only
        )
        return (receivers, senders, got) if best_only else (receivers, senders, *got)
    r = world.config.robot.wheel_radius_m
    C, R = camera_poses(world.x[receivers], r, cam)
    sc, lat, b, f = screen_frames(world.x[senders], r)
    rel = sc[None, :, :] - C[:, None, :]  # (receivers, senders, 3)
    X = np.einsum("rsj,rij->rsi", rel, R)
    F = cam.focal_px()
    with np.errstate(all="ignore"):
        in_view = (
            (X[..., 2] > NEAR_M)
            & (np.abs(X[..., 0] / X[..., 2]) < cam.width_px / 2 / F)
            & (np.abs(X[..., 1] / X[..., 2]) < cam.height_px / 2 / F)
        )
    dist = np.linalg.norm(rel, axis=2)
    cos_min = max(math.cos(math.radians(cam.qr_max_angle_deg)), 0.0)
    facing = np.einsum("sj,rsj->rs", f, -rel) > cos_min * dist
    ok = in_view & facing & (dist <= cam.qr_max_range_m) & (receivers[:, None] != senders[None, :])
    ok &= (rooms[receivers][:, None] == rooms[senders][None, :]) & (world.screens[senders] == 3)[None, :]
    shape = ok.shape
    pairs = np.stack(np.meshgrid(receivers, senders, indexing="ij"), axis=-1).reshape(-1, 2)
    inside, pitch, angle = qr_geometry(world, cam, pairs, modules=modules[pairs[:, 1]])
    inside, pitch, angle = inside.reshape(shape) & ok, pitch.reshape(shape), angle.reshape(shape)
    pitch = np.where(inside, pitch, 0.0)
    readable = inside & (pitch >= QR_MIN_PITCH_PX) & (angle <= QR_MAX_DECODE_DEG)
    best = np.where(readable, dist, np.inf).argmin(axis=1)  # the nearest (the first on a tie)
    best = np.where(readable[np.arange(len(best)), best], best, -1)
    if best_only:
        return receivers, senders, best
    return receivers, senders, ok, dist, inside, pitch, angle, best


def _modules(world) -> np.ndarray:
    """Modules across each robot's QR code (n,), kept while the payloads stay the same."""
    key = tuple(world.payloads)
    cached = getattr(world, "_qr_modules", None)
    if cached is None or cached[0] != key:
        cached = world._qr_modules = (key, np.array([_qr_size(p) for p in key], dtype=np.int64))
    return cached[1]


def qr_candidates(world, cam: CameraParams, receivers=None, force_numpy: bool = False) -> list[tuple[int, int]]:
    """(receiver, sender) pairs, nearest first per receiver, where a QR screen could be
    read: the sender shows a QR code, its screen centre lies in the receiver's field of
    view within ``qr_max_range_m`` and the screen faces the receiver, turned at most
    ``qr_max_angle_deg`` from the line of sight."""
    table = _qr_pairs(world, cam, receivers, force_numpy)
    if table is None:
        return []
    receivers, senders, ok, dist = table[:4]
    ri, si = np.nonzero(ok)
    order = np.lexsort((dist[ri, si], ri))
    return list(zip(receivers[ri[order]].tolist(), senders[si[order]].tolist()))


#: The decode envelope of ``cv2.QRCodeDetector`` on :func:`qr_view` crops, for
#: ``reader="geometry"``: the code's shortest projected side spans at least
#: ``QR_MIN_PITCH_PX`` pixels per module (quiet zone included) of the full-resolution view,
#: and the screen is turned at most ``QR_MAX_DECODE_DEG`` from the line of sight. Fitted
#: to 500 random views decoded by OpenCV; it agrees with the decoder on 92 % of 500 others
#: (docs/arena.md, ``python -m arena.qr_range --agreement``).
QR_MIN_PITCH_PX = 2.85
QR_MAX_DECODE_DEG = 52.5

_QR_SIZE: dict[tuple, int] = {}
_QR_ALNUM = frozenset("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ $%*+-./:")


def _qr_size(text: str) -> int:
    """Modules across the code of ``text``, quiet zone included. OpenCV's encoder picks
    one mode for the whole text (numeric, alphanumeric or bytes) and the smallest
    version that holds it, so the size depends only on the mode and the byte length
    (tested against the encoder); one real encoding per (mode, length) is kept."""
    data = text.encode()
    mode = "numeric" if text.isdigit() and text.isascii() else "alnum" if set(text) <= _QR_ALNUM else "bytes"
    key = (mode, len(data))
    size = _QR_SIZE.get(key)
    if size is None:
        size = qr_modules(text).shape[0]
        if len(_QR_SIZE) > 4096:
            _QR_SIZE.clear()
        _QR_SIZE[key] = size
    return size


def qr_geometry(world, cam: CameraParams, pairs, modules=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For (receiver, sender) pairs: whether the sender's whole code lies in front of and
    inside the receiver's full-resolution view (the crop :func:`qr_view` renders), its
    pitch (px per module of its shortest projected side) and the screen's angle (deg)
    from the receiver's line of sight."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    r = world.config.robot.wheel_radius_m
    C, R = camera_poses(world.x[pairs[:, 0]], r, cam)
    sc, lat, b, f = screen_frames(world.x[pairs[:, 1]], r)
    side = SCREEN_WIDTH_M
    corners = sc[:, None, :] + side * (
        _QR_CORNERS[None, :, :1] * lat[:, None, :] + _QR_CORNERS[None, :, 1:] * b[:, None, :]
    )
    X = np.einsum("pkj,pij->pki", corners - C[:, None, :], R)
    Wq, Hq, F = cam.qr_width_px, cam.qr_height_px, cam.focal_px(cam.qr_width_px)
    with np.errstate(all="ignore"):
        u = Wq / 2 + F * X[..., 0] / X[..., 2]
        v = Hq / 2 + F * X[..., 1] / X[..., 2]
    inside = (X[..., 2] >= NEAR_M).all(axis=1) & (u >= 0).all(axis=1) & (u <= Wq).all(axis=1)
    inside &= (v >= 0).all(axis=1) & (v <= Hq).all(axis=1)
    edges = np.hypot(np.roll(u, -1, axis=1) - u, np.roll(v, -1, axis=1) - v).min(axis=1)
    if modules is None:
        modules = [_qr_size(world.payloads[j]) for j in pairs[:, 1]]
    modules = np.asarray(modules, dtype=float)
    to_cam = C - sc
    cos = (f * to_cam).sum(axis=1) / np.linalg.norm(to_cam, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return inside, np.where(inside, edges / modules, 0.0), angle


_QR_CORNERS = np.array([(-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)])


def read_qr(world, i: int, cam: CameraParams, reader: str = "decode") -> tuple[int, str] | None:
    """The nearest QR screen robot ``i`` can decode: ``(robot j, text)``, or None."""
    return read_all_qr(world, cam, receivers=[i], reader=reader).get(i)


def read_all_qr(world, cam: CameraParams, receivers=None, reader: str = "decode") -> dict[int, tuple[int, str]]:
    """For every receiver that reads a QR code this frame: ``{i: (sender j, text)}``, the
    nearest readable sender. ``reader="decode"``: the receiver's crop (:func:`qr_view`)
    decoded by ``cv2.QRCodeDetector``; ``"geometry"``: the decoder's fitted envelope
    (``QR_MIN_PITCH_PX``, ``QR_MAX_DECODE_DEG``) applied to the code's projection, with no
    rendering."""
    if reader not in ("decode", "geometry"):
        raise ValueError(f"reader must be 'decode' or 'geometry', got {reader!r}")
    got: dict[int, tuple[int, str]] = {}
    if reader == "geometry":
        table = _qr_pairs(world, cam, receivers, best_only=True)
        if table is None:
            return got
        receivers, senders, best = table
        for k in np.flatnonzero(best >= 0).tolist():
            j = int(senders[best[k]])
            got[int(receivers[k])] = (j, world.payloads[j])
        return got
    pairs = qr_candidates(world, cam, receivers)
    for i, j in pairs:
        if i in got:
            continue
        crop = qr_view(world, i, j, cam)
        if crop is None:
            continue
        text = decode_qr(crop)
        if text is not None:
            got[i] = (j, text)
    return got


__all__ += [
    "rendered_features",
    "qr_view",
    "qr_candidates",
    "read_all_qr",
    "qr_geometry",
    "QR_MIN_PITCH_PX",
    "QR_MAX_DECODE_DEG",
    "camera_poses",
    "Blob",
    "NO_BLOB",
]
