r"""The pixel renderer: each robot's camera frame, painted from the scene.

Rendered mode paints polygons far to near (painter's algorithm; the room is convex, so
walls never hide anything inside), clipped at the near plane (``NEAR_M``, 1 cm) and
projected by the camera model (:mod:`arena.sensors.camera`), with OpenCV's
``fillPoly``; the culling, clipping, projection and drawing order of all cameras' frames
are computed in one batch. Drawing order per camera: the static scene (floor circles,
plates, walls) in its own order, then obstacles' faces and other robots far to near; a
robot draws its far wheel, its front faces, its near wheel, its screen and its figure.
Everything above the horizon row ``H/2 - F tan(theta) - 1/2`` starts as sky, everything
below as floor (the room is closed, so the walls cover the rest).

Culling: a robot is drawn when it is in the camera's room, within ``view_range_m``,
not more than 0.2 m behind the camera, and its bounding sphere reaches into the
camera's left-right wedge (``|X| <= Z (W/2 + 2) / F`` widened by the sphere's radius);
faces turned away from the camera are not drawn.

:func:`arena.sensors.blobs.rendered_features` reads the frames, painted directly in HSV:
every pixel is a flat palette colour, so that equals converting the RGB frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from arena.sensors.camera import Camera, camera_poses, project
from arena.sensors.scene import FLOOR_RGB, K_PAD, OBSTACLE, PALETTE_HSV, PALETTE_TUPLES, SKY_RGB, RobotParts, to_hsv

__all__ = ["render", "render_many", "camera_frames"]


def _backgrounds(camera: Camera, hsv: bool) -> tuple[np.ndarray, np.ndarray]:
    """Whole sky and floor frames to copy rows from (faster than broadcasting a colour)."""
    if hsv not in camera.backgrounds:
        H, W = camera.params.height_px, camera.params.width_px
        sky, floor = np.empty((H, W, 3), dtype=np.uint8), np.empty((H, W, 3), dtype=np.uint8)
        sky[:], floor[:] = to_hsv([SKY_RGB, FLOOR_RGB]) if hsv else (SKY_RGB, FLOOR_RGB)
        sky.flags.writeable = floor.flags.writeable = False
        camera.backgrounds[hsv] = (sky, floor)
    return camera.backgrounds[hsv]


def _in_wedge(rel: np.ndarray, radii: np.ndarray, R: np.ndarray, W: int, F: float) -> np.ndarray:
    """Which bounding spheres (centres ``rel`` (p, 3) relative to their cameras, whose
    rotations are ``R`` (p, 3, 3)) reach into the camera's left-right wedge (a 2 px
    margin) and are not wholly behind it: the rest would be clipped away entirely."""
    xc, zc = np.einsum("pj,pj->p", rel, R[:, 0]), np.einsum("pj,pj->p", rel, R[:, 2])
    t = (W / 2 + 2) / F
    s = math.sqrt(1 + t * t)
    return ((xc - t * zc) / s <= radii) & ((-xc - t * zc) / s <= radii) & (zc >= -radii)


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


def render_many(camera: Camera, robots, parts: RobotParts | None = None, hsv: bool = False) -> dict[int, np.ndarray]:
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
    world, cam = camera.world, camera.params
    parts = parts or RobotParts(camera.templates, world.x, world.screens)
    n, m = world.n, len(robots)
    W, H, F = cam.width_px, cam.height_px, camera.focal_px
    Cs, Rs = camera_poses(world.x[robots], camera.body, cam)
    scene = camera.scene
    rooms = world.room
    mine = rooms[robots]
    # the static scene: own room, in the wedge, facing the camera; in the scene's order
    stat, stat_colour = scene.stacked
    sc, sj = np.nonzero(scene.stacked_room[None, :] == mine[:, None])
    keep = _in_wedge(scene.stacked_centres[sj] - Cs[sc], scene.stacked_radius[sj], Rs[sc], W, F)
    sc, sj = sc[keep], sj[keep]
    keep = np.einsum("kj,kj->k", scene.stacked_normals[sj], Cs[sc] - scene.stacked_centres[sj]) > 0
    sc, sj = sc[keep], sj[keep]
    s_pts, s_count, s_show = project(stat[sj], sc, Cs, Rs, F, W, H, scene.stacked_nverts[sj])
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
        colour.append(np.full(len(bj), OBSTACLE))
        # boxes come first among equal distances, as they were listed first
        item_cam.insert(0, bc)
        item_dist.insert(0, np.linalg.norm(centres[bj] - Cs[bc], axis=1))
        pad = np.full((len(bj), 10), -1)
        pad[:, 0] = n_parts + np.arange(len(bj))
        item_rows.insert(0, pad)
    P, nv, cam_of = np.concatenate(P), np.concatenate(nv), np.concatenate(cam_of)
    colour = np.concatenate(colour)
    item_cam, item_dist, item_rows = np.concatenate(item_cam), np.concatenate(item_dist), np.concatenate(item_rows)
    m_pts, m_count, m_show = project(P, cam_of, Cs, Rs, F, W, H, nv)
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
    sky, floor = _backgrounds(camera, hsv)
    palettes = (scene.palette_hsv, PALETTE_HSV) if hsv else (scene.palette_tuples, PALETTE_TUPLES)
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


def render(camera: Camera, i: int, parts: RobotParts | None = None) -> np.ndarray:
    """Robot ``i``'s camera frame, an (H, W, 3) uint8 RGB image."""
    return render_many(camera, [i], parts)[int(i)]


def camera_frames(camera: Camera, robots=None) -> dict[int, np.ndarray]:
    """Rendered frames of the given robots (default: every living robot)."""
    robots = np.flatnonzero(camera.world.alive) if robots is None else robots
    return render_many(camera, robots)
