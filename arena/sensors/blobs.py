r"""Colour-blob features of the phone cameras: analytic (from geometry) or read from
rendered frames.

The features per robot and target colour (green chargers, red hearts, blue squares) are
those of :func:`agents.perception.blob_features`: ``visible``, ``c_x = 0.6 (x_c / W -
1/2)``, ``c_y = 0.6 (y_c / H - 1/2)``, ``area`` (px^2), ``D = a / sqrt(area)`` (dm,
``a`` from :func:`distance_scale`) and ``delta = 0.3 (y_L - y_R) / H``.

Rendered mode (:func:`rendered_features`) reads frames of :mod:`arena.sensors.render`
(painted in HSV) with the contour pipeline of :mod:`agents.perception`.
Analytic mode (:func:`analytic_features`) takes the same target polygons (the chargers'
green circles and the screens' figures ``figure_gap_m`` in front of the screens), clips
them to the view frustum and computes the features from the polygon's exact area,
centroid and extreme points, for all cameras at once; it ignores occlusion (a target
behind another robot is still seen), and where several targets of a colour are in view
it reports the largest, as the contour pipeline does (a blob counts from 2 px^2). It
runs in C (``pb_analytic``, :class:`arena.sensors._geometry.AnalyticKernel`, bound once
per scene and scales and kept by the :class:`arena.sensors.camera.Camera`), or in numpy
(:func:`arena.sensors._geometry.analytic_numpy`) under ``agents.backend.use("numpy")``
or without a compiler (tested equal).
"""

from __future__ import annotations

import math

import numpy as np

from agents.observation import TARGET_COLOURS
from agents.perception import COLOURS, blob_features_hsv
from arena.sensors import _geometry
from arena.sensors.camera import Camera, CameraParams, camera_poses
from arena.sensors.render import render_many
from arena.sensors.scene import FIGURES

__all__ = ["analytic_features", "rendered_features", "distance_scale", "charger_distance_fit"]


def rendered_features(camera: Camera, scales: dict[str, float], robots=None) -> np.ndarray:
    """Blob features (n, 3 colours, 6) read by OpenCV from rendered frames (painted in
    HSV, which is what the pipeline converts an RGB frame to first)."""
    world = camera.world
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    colours = [COLOURS[name] for name in TARGET_COLOURS]
    a = [scales[name] for name in TARGET_COLOURS]
    robots = np.flatnonzero(world.alive) if robots is None else robots
    for i, img in render_many(camera, robots, hsv=True).items():
        out[i] = [b.as_array() for b in blob_features_hsv(img, colours, a)]
    return out


def _figures(sc: np.ndarray, lat: np.ndarray, b: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The figure ``uv`` (k, 2; m on the screen's axes) centred at ``sc`` (m, 3) on
    screens with lateral and body axes ``lat``, ``b``: vertices (m, k, 3)."""
    return sc[:, None, :] + uv[None, :, :1] * lat[:, None, :] + uv[None, :, 1:2] * b[:, None, :]


def _targets(camera: Camera):
    """All coloured target polygons padded to one vertex count: colour index (m,),
    owner robot or -1 (m,), vertices (m, k, 3), normals (m, 3), room (m,) and each
    polygon's own vertex count (m,); None when there are none. The chargers' circles
    come first (kept with the static scene), then the screens' figures."""
    world, body = camera.world, camera.body
    static = camera.scene.targets
    showing = np.flatnonzero(((world.screens == 1) | (world.screens == 2)) & world.alive)
    if showing.size == 0:
        return static if len(static[0]) else None
    sc, lat, b, f = body.screen_frames(world.x[showing])
    sc = sc + body.figure_gap_m * f  # the figure just in front of the screen
    state = world.screens[showing]
    figure_uv = _figure_uv(body)
    k = max(static[2].shape[1], *(uv.shape[0] for uv in figure_uv))
    m0 = len(static[0])
    V = np.empty((m0 + showing.size, k, 3))
    V[:m0] = static[2]
    nverts = np.empty(m0 + showing.size, dtype=np.int64)
    nverts[:m0] = static[5]
    colour = np.concatenate([static[0], np.where(state == 1, _RED_TARGET, _BLUE_TARGET)])
    for st, uv in ((1, figure_uv[0]), (2, figure_uv[1])):
        sel = np.flatnonzero(state == st)
        if sel.size:
            fig = _figures(sc[sel], lat[sel], b[sel], uv)
            rows = m0 + sel
            V[rows, : fig.shape[1]] = fig
            V[rows, fig.shape[1] :] = fig[:, -1:]
            nverts[rows] = fig.shape[1]
    return (
        colour,
        np.concatenate([static[1], showing]),
        V,
        np.concatenate([static[3], f]),
        np.concatenate([static[4], world.room[showing]]),
        nverts,
    )


_RED_TARGET, _BLUE_TARGET = TARGET_COLOURS.index("red"), TARGET_COLOURS.index("blue")
#: the target colours' indices of green, red and blue (the order pb_analytic takes)
_TARGET_INDEX = tuple(TARGET_COLOURS.index(c) for c in ("green", "red", "blue"))


def _figure_uv(body) -> tuple[np.ndarray, np.ndarray]:
    """The red and blue screen figures in metres on the screen's (lateral, body) axes."""
    return FIGURES["red"] * body.screen_width_m, FIGURES["blue"] * body.screen_width_m


def analytic_features(camera: Camera, scales: dict[str, float], robots=None) -> np.ndarray:
    """Blob features (n, 3 colours, 6) of the given robots (default: the living) from
    geometry: exact polygon area, centroid and extreme points inside the frame, in one
    call of the C kernel or, under the numpy backend, in numpy."""
    world, cam = camera.world, camera.params
    if robots is None:
        robots = world.indices if world.n_alive == world.n else np.flatnonzero(world.alive)
    else:
        robots = np.asarray(robots, dtype=np.int64)
    scale_list = [scales[c] for c in TARGET_COLOURS]
    if robots is world.indices and _geometry.backend_name() == "compiled":
        kernel = _kernel(camera, tuple(scale_list))
        return kernel(world.x, world.screens, world.alive, world.room, robots, world.backend.address)
    out = np.zeros((world.n, len(TARGET_COLOURS), 6))
    if robots.size == 0:
        return out
    rooms = world.room
    frustum, F = camera.frustum, camera.focal_px
    if _geometry.backend_name() == "compiled":
        out[robots] = _kernel(camera, tuple(scale_list))(world.x, world.screens, world.alive, rooms, robots)
        return out
    targets = _targets(camera)
    if targets is None:
        return out
    colour, owner, V, normals, target_room, nverts = targets
    C, R = camera_poses(world.x[robots], camera.body, cam)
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


def _kernel(camera: Camera, scales: tuple) -> _geometry.AnalyticKernel:
    """The compiled analytic features of the camera's scene for these scales (kept by the
    camera with its scene)."""
    scene = camera.scene
    key = ("analytic", scales)
    kernel = camera.kernels.get(key)
    if kernel is None:
        cam = camera.params
        kernel = camera.kernels[key] = _geometry.AnalyticKernel(
            scene.circles,
            scene.circle_room,
            camera.lengths,
            _figure_uv(camera.body),
            _TARGET_INDEX,
            camera.frustum,
            camera.focal_px,
            cam.width_px,
            cam.height_px,
            cam.view_range_m,
            scales,
        )
    return kernel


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
    camera = Camera(probe, cam)
    if colour == "green":
        probe.chargers = np.array([[3.0, 3.0]])
    else:
        c0, _ = camera_poses(probe.x[:1], camera.body, cam)
        probe.x[1, 6:8] = (c0[0, 0] + 1.0 + camera.body.phone_thickness_m / 2, 3.0)
        probe.x[1, 4] = np.pi
        probe.screens[1] = 1 if colour == "red" else 2
    area = analytic_features(camera, {c: 1.0 for c in TARGET_COLOURS}, robots=np.array([0]))[
        0, TARGET_COLOURS.index(colour), 3
    ]
    if not area > 0:
        raise ValueError(f"the reference view of {colour!r} shows no blob with this camera")
    return 10.0 * math.sqrt(area)


#: the grid the charger's distance regression is fitted on (:func:`charger_distance_fit`)
FIT_DISTANCES_M = tuple(np.linspace(0.0, 1.0, 21))
FIT_HEADINGS_DEG = (-30.0, -15.0, 0.0, 15.0, 30.0)
FIT_TILTS_RAD = (-0.1, -0.05, 0.0, 0.05, 0.1)
FIT_RATES_RAD_S = (-1.0, 0.0, 1.0)


def charger_distance_fit(cam: CameraParams, robot=None, charger_radius_m: float = 0.44) -> tuple:
    r"""The thesis's charger distance ``D = b0 + b1 theta + b2 c_y + b3 theta_dot c_y``
    (dm; thesis §4.2.2, fitted by regression), least squares for this camera and robot.

    Samples: an upright-ish robot whose axle is ``r`` from the plate (:data:`FIT_DISTANCES_M`,
    0-1 m: D = 0-10 dm) with its heading :data:`FIT_HEADINGS_DEG` off the plate, tilt
    :data:`FIT_TILTS_RAD` and rate :data:`FIT_RATES_RAD_S`, as the observer gives them:
    the frame is taken half a frame period before the tilt is read, so it shows the body
    at ``theta - theta_dot T_frame / 2``. Only samples where the circle is seen enter.
    Returns ``(b0, b1, b2, b3)`` and the fit's RMS error (dm)."""
    from arena.world import ARENA_ROBOT, ArenaConfig, World

    cfg = ArenaConfig(n_robots=1, n_chargers=1, size_m=(6.0, 6.0), robot=robot or ARENA_ROBOT,
                      charger_radius_m=charger_radius_m, start="upright")
    probe = World(cfg, np.random.default_rng(0))
    probe.chargers = np.array([[3.0, 3.0]])
    camera = Camera(probe, cam)
    lag_s = cam.frame_period_s / 2.0
    grid = [(r, h, t, w) for r in FIT_DISTANCES_M for h in FIT_HEADINGS_DEG for t in FIT_TILTS_RAD for w in FIT_RATES_RAD_S]
    rows, target = [], []
    green = TARGET_COLOURS.index("green")
    for r, h, t, w in grid:
        probe.x[:] = 0.0
        probe.x[0, 2] = t - w * lag_s
        probe.x[0, 6:8] = (3.0 - r, 3.0)
        probe.x[0, 4] = math.radians(h)
        f = analytic_features(camera, {c: 1.0 for c in TARGET_COLOURS}, robots=np.array([0]))[0, green]
        if f[0] > 0:
            cy = f[2]
            rows.append((1.0, t, cy, w * cy))
            target.append(10.0 * r)
    A, y = np.asarray(rows), np.asarray(target)
    b, *_ = np.linalg.lstsq(A, y, rcond=None)
    rms = float(np.sqrt(np.mean((A @ b - y) ** 2)))
    return tuple(float(v) for v in b), rms
