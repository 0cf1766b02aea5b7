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
with OpenCV's ``fillPoly``; :func:`agents.perception.blob_features` then reads the
frame. Analytic mode (:func:`analytic_features`) takes the same polygons, clips them to
the view frustum and computes the blob features from the polygon's exact area, centroid
and extreme points, for all cameras at once; it ignores occlusion (a target behind
another robot is still seen), and where several targets of a colour are in view it
reports the largest, as the contour pipeline does.

QR codes (:func:`read_qr`) are decoded with ``cv2.QRCodeDetector`` from a crop of the
receiver's view rendered at the phone camera's own resolution (default 1280 x 960, the
Nexus 4 front camera's 1.3 MP), with the screen's code warped into it by its homography
and a Gaussian blur of 0.8 px for the lens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from agents.perception import COLOURS, NO_BLOB, Blob, blob_features, decode_qr, qr_modules

__all__ = ["CameraParams", "camera_frames", "render", "analytic_features", "read_qr", "distance_scale", "TARGET_COLOURS"]

TARGET_COLOURS = ("green", "red", "blue")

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
    qr_max_range_m: float = 1.5
    qr_blur_px: float = 0.8

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "qr_width_px", "qr_height_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 8:
                raise ValueError(f"CameraParams.{name} must be an integer >= 8, got {v!r}")
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"CameraParams.fov_deg must lie in [1, 170], got {self.fov_deg!r}")
        for name in ("frame_period_s", "mount_m", "qr_max_range_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"CameraParams.{name} must be positive, got {v!r}")

    def focal_px(self, width_px: int | None = None) -> float:
        return (width_px or self.width_px) / 2 / math.tan(math.radians(self.fov_deg) / 2)


# ------------------------------------------------------------------------ geometry
def _frames(x: np.ndarray):
    """Heading h, lateral s and body axis b (n, 3) of robot states x (n, 8)."""
    psi, theta = x[:, 4], x[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    zero = np.zeros_like(psi)
    h = np.stack([c, s, zero], axis=1)
    lat = np.stack([-s, c, zero], axis=1)
    b = np.sin(theta)[:, None] * h + np.cos(theta)[:, None] * np.array([0.0, 0.0, 1.0])
    f = np.cos(theta)[:, None] * h - np.sin(theta)[:, None] * np.array([0.0, 0.0, 1.0])
    return h, lat, b, f


def camera_poses(x: np.ndarray, wheel_radius_m: float, cam: CameraParams):
    """Camera centres (n, 3) and rotations (n, 3, 3) whose rows are the camera axes."""
    h, lat, b, f = _frames(x)
    axle = np.column_stack([x[:, 6], x[:, 7], np.full(len(x), wheel_radius_m)])
    centre = axle + cam.mount_m * b + (PHONE_THICK_M / 2 + 1e-3) * f
    R = np.stack([-lat, -b, f], axis=1)
    return centre, R


def _circle(cx, cy, r, k, z=0.0):
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(k, z)])


_HEART = None


def _heart_uv(k: int = 24) -> np.ndarray:
    """A heart outline in screen coordinates (u across, v up), within [-0.5, 0.5]^2."""
    global _HEART
    if _HEART is None:
        t = np.linspace(0, 2 * np.pi, k, endpoint=False)
        u = 16 * np.sin(t) ** 3
        v = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
        _HEART = np.column_stack([u / 34.0, (v + 2.5) / 34.0])
    return _HEART


def _robot_polygons(x_i, wheel_radius_m, wheel_sep_m, screen_state):
    """One robot's polygons ``(vertices (k, 3), rgb, kind, outward normal or None)``;
    kind is 'body', 'screen' or 'target:<colour>'. Also returns the screen's normal and
    centre."""
    h, lat, b, f = (a[0] for a in _frames(x_i[None]))
    axle = np.array([x_i[6], x_i[7], wheel_radius_m])
    hw, ht, L = PHONE_WIDTH_M / 2, PHONE_THICK_M / 2, PHONE_LENGTH_M
    centre = axle + (L / 2) * b
    # the slab's six faces: centre offset along each axis, and the two in-face half axes
    polys = []
    for normal, half, u, hu, v, hv in (
        (f, ht, lat, hw, b, L / 2),
        (-f, ht, lat, hw, b, L / 2),
        (lat, hw, f, ht, b, L / 2),
        (-lat, hw, f, ht, b, L / 2),
        (b, L / 2, lat, hw, f, ht),
        (-b, L / 2, lat, hw, f, ht),
    ):
        c = centre + half * normal
        quad = np.array([c - hu * u - hv * v, c + hu * u - hv * v, c + hu * u + hv * v, c - hu * u + hv * v])
        polys.append((quad, BODY_RGB, "body", normal))
    a = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    for side in (-1, 1):
        wc = axle + side * (wheel_sep_m / 2 + 0.008) * lat
        ring = wc + wheel_radius_m * (np.cos(a)[:, None] * h + np.sin(a)[:, None] * np.array([0.0, 0.0, 1.0]))
        polys.append((ring, WHEEL_RGB, "body", side * lat))
    sc = centre + (ht + 5e-4) * f

    def on_screen(uv, scale_u, scale_v, lift=0.0):
        return sc + lift * f + uv[:, :1] * scale_u * (-lat) + uv[:, 1:2] * scale_v * b

    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    state = int(screen_state)
    polys.append((on_screen(square, SCREEN_WIDTH_M, SCREEN_LENGTH_M), QR_GREY_RGB if state == 3 else SCREEN_OFF_RGB, "screen", f))
    if state == 1:
        polys.append((on_screen(_heart_uv() * 0.9, SCREEN_WIDTH_M, SCREEN_WIDTH_M, 2e-4), COLOURS["red"].rgb, "target:red", f))
    elif state == 2:
        polys.append((on_screen(square * 0.8, SCREEN_WIDTH_M, SCREEN_WIDTH_M, 2e-4), COLOURS["blue"].rgb, "target:blue", f))
    return polys, f, sc


def _box_polygons(box, height, inward=False):
    """The side faces (and top) of an axis-aligned box with outward (or inward) normals."""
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


def _static_scene(world):
    """Floor-level and wall polygons, shared by every camera of a world (cached)."""
    cached = getattr(world, "_pb_static_scene", None)
    if cached is not None:
        return cached
    cfg = world.config
    W, H = cfg.size_m
    up = np.array([0.0, 0.0, 1.0])
    floor = [(np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], dtype=float), FLOOR_RGB, "floor", up)]
    for cx, cy in world.chargers:
        floor.append((_circle(cx, cy, cfg.charger_radius_m, 48, 1e-4), COLOURS["green"].rgb, "target:green", up))
        floor.append((_circle(cx, cy, cfg.plate_radius_m, 16, 2e-4), PLATE_RGB, "floor", up))
    walls = [(q, WALL_RGB, "wall", nrm) for q, nrm in _box_polygons((0, 0, W, H), cfg.wall_height_m, inward=True)]
    boxes = [(q, OBSTACLE_RGB, "obstacle", nrm) for box in cfg.obstacles for q, nrm in _box_polygons(box, cfg.obstacle_height_m)]
    world._pb_static_scene = (floor, walls, boxes)
    return world._pb_static_scene


def _clip_near(cam_pts: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of one polygon (k, 3) in camera coordinates to Z >= NEAR."""
    out = []
    k = len(cam_pts)
    for i in range(k):
        a, b = cam_pts[i], cam_pts[(i + 1) % k]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


# ------------------------------------------------------------------------ rendering
def render(world, i: int, cam: CameraParams) -> np.ndarray:
    """Robot ``i``'s camera frame, an (H, W, 3) uint8 RGB image."""
    Wpx, Hpx = cam.width_px, cam.height_px
    F = cam.focal_px()
    centre, R = camera_poses(world.x[i : i + 1], world.config.robot.wheel_radius_m, cam)
    C, Rm = centre[0], R[0]
    img = np.empty((Hpx, Wpx, 3), dtype=np.uint8)
    img[:] = SKY_RGB
    floor, walls, boxes = _static_scene(world)
    polys = list(floor) + list(walls)
    movers = []
    for q in boxes:
        movers.append((np.linalg.norm(q[0].mean(axis=0) - C), q))
    others = np.flatnonzero(np.arange(world.n) != i)
    if others.size:
        d = np.hypot(world.x[others, 6] - C[0], world.x[others, 7] - C[1])
        for j, dj in zip(others, d):
            rp, _, _ = _robot_polygons(world.x[j], world.config.robot.wheel_radius_m, world.config.robot.wheel_separation_m, world.screens[j])
            for q in rp:
                movers.append((np.linalg.norm(q[0].mean(axis=0) - C), q))
    movers.sort(key=lambda t: -t[0])
    polys += [q for _, q in movers]
    for verts, rgb, kind, normal in polys:
        if np.dot(normal, C - verts.mean(axis=0)) <= 0:
            continue  # back face
        cam_pts = (verts - C) @ Rm.T
        if np.all(cam_pts[:, 2] < NEAR_M):
            continue
        if np.any(cam_pts[:, 2] < NEAR_M):
            cam_pts = _clip_near(cam_pts)
            if len(cam_pts) < 3:
                continue
        uv = np.empty((len(cam_pts), 2))
        uv[:, 0] = Wpx / 2 + F * cam_pts[:, 0] / cam_pts[:, 2]
        uv[:, 1] = Hpx / 2 + F * cam_pts[:, 1] / cam_pts[:, 2]
        if uv[:, 0].max() < 0 or uv[:, 0].min() > Wpx or uv[:, 1].max() < 0 or uv[:, 1].min() > Hpx:
            continue
        pts = np.round(np.clip(uv, -4 * Wpx, 5 * Wpx) * 16).astype(np.int32)
        cv2.fillPoly(img, [pts], rgb, lineType=cv2.LINE_8, shift=4)
    return img


def camera_frames(world, cam: CameraParams, robots=None) -> dict[int, np.ndarray]:
    """Rendered frames of the given robots (default: every living robot)."""
    robots = np.flatnonzero(world.alive) if robots is None else robots
    return {int(i): render(world, int(i), cam) for i in robots}


def rendered_features(world, cam: CameraParams, scales: dict[str, float]) -> np.ndarray:
    """Blob features (n, 3 colours, 6) from rendered frames of the living robots."""
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    for i in np.flatnonzero(world.alive):
        img = render(world, int(i), cam)
        for k, name in enumerate(TARGET_COLOURS):
            out[i, k] = blob_features(img, COLOURS[name], scales[name]).as_array()
    return out


# ------------------------------------------------------------------------ analytic
def _clip_planes(P: np.ndarray, valid: np.ndarray, planes: np.ndarray):
    """Clip polygons (m, k, 3) with vertex masks against half-spaces ``n . X >= c``.

    Vectorized Sutherland-Hodgman: each stage keeps inside vertices and inserts edge
    intersections, then compacts the valid vertices to the front (stable order)."""
    for n_vec, c in planes:
        m, k, _ = P.shape
        # fill invalid slots with the previous valid vertex so edges are well defined
        d = P @ n_vec - c
        nxt = np.roll(P, -1, axis=1)
        dn = np.roll(d, -1, axis=1)
        vn = np.roll(valid, -1, axis=1)
        inside = valid & (d >= 0)
        cross = valid & vn & ((d >= 0) != (dn >= 0))
        with np.errstate(all="ignore"):
            t = np.where(cross, d / np.where(cross, d - dn, 1.0), 0.0)
        X = P + t[..., None] * (nxt - P)
        Q = np.empty((m, 2 * k, 3))
        Q[:, 0::2], Q[:, 1::2] = P, X
        vq = np.empty((m, 2 * k), dtype=bool)
        vq[:, 0::2], vq[:, 1::2] = inside, cross
        order = np.argsort(~vq, axis=1, kind="stable")[:, : k + 1]
        P = np.take_along_axis(Q, order[..., None], axis=1)
        valid = np.take_along_axis(vq, order, axis=1)
    return P, valid


def _polygon_stats(uv: np.ndarray, valid: np.ndarray):
    """Area, centroid and extreme points of compacted polygons (m, k, 2) with masks."""
    first = uv[:, :1]
    U = np.where(valid[..., None], uv, first)  # padding repeats the first vertex: zero area
    nxt = np.roll(U, -1, axis=1)
    cross = U[..., 0] * nxt[..., 1] - nxt[..., 0] * U[..., 1]
    A = 0.5 * cross.sum(axis=1)
    with np.errstate(all="ignore"):
        cx = ((U[..., 0] + nxt[..., 0]) * cross).sum(axis=1) / (6 * A)
        cy = ((U[..., 1] + nxt[..., 1]) * cross).sum(axis=1) / (6 * A)
    big = np.where(valid, U[..., 0], np.inf)
    small = np.where(valid, U[..., 0], -np.inf)
    i_left = np.argmin(big, axis=1)
    i_right = np.argmax(small, axis=1)
    rows = np.arange(len(uv))
    return np.abs(A), cx, cy, U[rows, i_left, 1], U[rows, i_right, 1]


def _targets(world):
    """Every coloured target polygon: (colour index, owner robot or -1, vertices (k, 3))."""
    floor, _, _ = _static_scene(world)
    out = [(TARGET_COLOURS.index(kind.split(":")[1]), -1, v, nrm) for v, _, kind, nrm in floor if kind.startswith("target:")]
    r, d = world.config.robot.wheel_radius_m, world.config.robot.wheel_separation_m
    for j in np.flatnonzero((world.screens == 1) | (world.screens == 2)):
        polys, f, sc = _robot_polygons(world.x[j], r, d, world.screens[j])
        for v, _, kind, nrm in polys:
            if kind.startswith("target:"):
                out.append((TARGET_COLOURS.index(kind.split(":")[1]), int(j), v, nrm))
    return out


def analytic_features(world, cam: CameraParams, scales: dict[str, float], robots=None) -> np.ndarray:
    """Blob features (n, 3 colours, 6) of every living robot from geometry."""
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    robots = np.flatnonzero(world.alive) if robots is None else np.asarray(robots)
    targets = _targets(world)
    if not targets or robots.size == 0:
        return out
    k = max(len(v) for _, _, v, _ in targets)
    V = np.array([np.vstack([v, np.repeat(v[-1:], k - len(v), axis=0)]) for _, _, v, _ in targets])  # (T, k, 3)
    colour = np.array([c for c, _, _, _ in targets])
    owner = np.array([o for _, o, _, _ in targets])
    normal = np.array([nrm for _, _, _, nrm in targets])
    C, R = camera_poses(world.x[robots], world.config.robot.wheel_radius_m, cam)
    facing = np.einsum("tj,ntj->nt", normal, C[:, None, :] - V.mean(axis=1)[None]) > 0
    # every (camera, target) pair: camera coordinates
    rel = V[None, :, :, :] - C[:, None, None, :]  # (n, T, k, 3)
    X = np.einsum("ntkj,nij->ntki", rel, R)
    n_cam, n_t = X.shape[:2]
    X = X.reshape(n_cam * n_t, k, 3)
    own = ((owner[None, :] == robots[:, None]) | ~facing).reshape(-1)
    F = cam.focal_px()
    tx, ty = (cam.width_px / 2) / F, (cam.height_px / 2) / F
    planes = [
        (np.array([0.0, 0.0, 1.0]), NEAR_M),
        (np.array([1.0, 0.0, tx]), 0.0),  # X >= -tx Z
        (np.array([-1.0, 0.0, tx]), 0.0),  # X <= tx Z
        (np.array([0.0, 1.0, ty]), 0.0),
        (np.array([0.0, -1.0, ty]), 0.0),
    ]
    valid = np.ones(X.shape[:2], dtype=bool)
    valid[own] = False
    P, valid = _clip_planes(X, valid, planes)
    with np.errstate(all="ignore"):
        uv = np.stack([cam.width_px / 2 + F * P[..., 0] / P[..., 2], cam.height_px / 2 + F * P[..., 1] / P[..., 2]], axis=-1)
    enough = valid.sum(axis=1) >= 3
    uv = np.where(valid[..., None], uv, 0.0)
    area, cx, cy, y_left, y_right = _polygon_stats(uv, valid)
    area = np.where(enough, area, 0.0).reshape(n_cam, n_t)
    cx, cy = cx.reshape(n_cam, n_t), cy.reshape(n_cam, n_t)
    y_left, y_right = y_left.reshape(n_cam, n_t), y_right.reshape(n_cam, n_t)
    for ci, name in enumerate(TARGET_COLOURS):
        cols = np.flatnonzero(colour == ci)
        if cols.size == 0:
            continue
        a = area[:, cols]
        best = np.argmax(a, axis=1)
        rows = np.arange(n_cam)
        A = a[rows, best]
        seen = A >= 2.0
        sel = cols[best]
        feats = np.zeros((n_cam, 6))
        feats[:, 0] = seen
        with np.errstate(all="ignore"):
            feats[:, 1] = np.where(seen, 0.6 * (cx[rows, sel] / cam.width_px - 0.5), 0.0)
            feats[:, 2] = np.where(seen, 0.6 * (cy[rows, sel] / cam.height_px - 0.5), 0.0)
            feats[:, 3] = np.where(seen, A, 0.0)
            feats[:, 4] = np.where(seen, scales[name] / np.sqrt(np.where(seen, A, 1.0)), 0.0)
            feats[:, 5] = np.where(seen, 0.6 * (y_left[rows, sel] - y_right[rows, sel]) / cam.height_px, 0.0)
        out[robots, ci] = feats
    return out


def distance_scale(cam: CameraParams, colour: str, robot=None, charger_radius_m: float = 0.44) -> float:
    """The ``a`` of ``D = a / sqrt(area)`` that makes D the distance in dm for the target's
    reference view: an upright robot looking straight at it from 1 m (a charger: its
    centre 1 m ahead; a red or blue figure: the screen of a facing upright robot)."""
    from arena.world import ARENA_ROBOT, ArenaConfig, World

    cfg = ArenaConfig(n_robots=2, n_chargers=1 if colour == "green" else 0, size_m=(6.0, 6.0),
                      robot=robot or ARENA_ROBOT, charger_radius_m=charger_radius_m, start="upright")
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
    area = analytic_features(probe, cam, {c: 1.0 for c in TARGET_COLOURS}, robots=np.array([0]))[0, TARGET_COLOURS.index(colour), 3]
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
    h, lat, b, f = (a[0] for a in _frames(world.x[j : j + 1]))
    axle = np.array([world.x[j, 6], world.x[j, 7], world.config.robot.wheel_radius_m])
    sc = axle + (PHONE_LENGTH_M / 2) * b + (PHONE_THICK_M / 2 + 5e-4) * f
    if np.dot(C - sc, f) <= 0 or np.linalg.norm(C - sc) > cam.qr_max_range_m:
        return None
    side = SCREEN_WIDTH_M  # a square code as wide as the screen, centred on it
    corners = np.array([sc + u * side * (-lat) + v * side * b for u, v in ((-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5))])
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
    H = cv2.getPerspectiveTransform(src, (uv - [x0, y0]).astype(np.float32))
    crop = cv2.warpPerspective(tex, H, (int(x1 - x0), int(y1 - y0)), flags=cv2.INTER_AREA, borderValue=40)
    if cam.qr_blur_px > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), cam.qr_blur_px)
    return crop


def read_qr(world, i: int, cam: CameraParams) -> tuple[int, str] | None:
    """The nearest QR screen robot ``i`` can decode: ``(robot j, text)``, or None."""
    shows = np.flatnonzero((world.screens == 3) & (np.arange(world.n) != i))
    if shows.size == 0:
        return None
    d = np.hypot(world.x[shows, 6] - world.x[i, 6], world.x[shows, 7] - world.x[i, 7])
    for j in shows[np.argsort(d)]:
        crop = qr_view(world, i, int(j), cam)
        if crop is None:
            continue
        text = decode_qr(crop)
        if text is not None:
            return int(j), text
    return None


__all__ += ["rendered_features", "qr_view", "camera_poses", "Blob", "NO_BLOB"]
