r"""QR screens seen by the phone cameras: geometry, candidates and reading.

A robot showing screen state 3 shows the QR code of its payload text: a square as wide
as the screen (``screen_width_m``), centred on it. A (receiver, sender) pair is a
candidate (:func:`qr_candidates`) when the sender shows a code, the screen's centre lies
in the receiver's feature-camera view within ``qr_max_range_m``, the screen faces the
receiver, turned at most ``qr_max_angle_deg`` from the line of sight (the angle between
its normal and the line from the screen to the camera), both are in one room and they
are two robots.

Codes are read (:func:`read_all_qr`) with ``reader="decode"``: ``cv2.QRCodeDetector``
decodes a crop of the receiver's view rendered at the phone camera's own resolution
(:func:`qr_view`; default 1280 x 960), with the screen's code warped into it by its
homography (at 4x the resolution, then averaged over 4 x 4 blocks as a sensor integrates
light) and a Gaussian blur of ``qr_blur_px`` (0.8 px) for the lens; or with
``reader="geometry"``, that decoder's envelope fitted to it: the whole code inside the
full-resolution view, its shortest projected side at least ``QR_MIN_PITCH_PX`` pixels
per module (quiet zone included), the screen turned at most ``QR_MAX_DECODE_DEG`` from
the line of sight (docs/arena.md gives the fit and its agreement with the decoder).
Each receiver reads its nearest readable sender.

The pair geometry runs in C (``pb_qr``, :class:`arena.sensors._geometry.QrKernel`, kept
by the :class:`arena.sensors.camera.Camera`) or in numpy under
``agents.backend.use("numpy")`` or without a compiler (tested equal).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from agents.perception import decode_qr, qr_modules
from arena.sensors import _geometry
from arena.sensors.camera import NEAR_M, Camera, camera_poses

__all__ = [
    "qr_view",
    "qr_candidates",
    "qr_geometry",
    "read_qr",
    "read_all_qr",
    "code_modules",
    "QR_MIN_PITCH_PX",
    "QR_MAX_DECODE_DEG",
]

#: The decode envelope of ``cv2.QRCodeDetector`` on :func:`qr_view` crops, for
#: ``reader="geometry"``: the code's shortest projected side spans at least
#: ``QR_MIN_PITCH_PX`` pixels per module (quiet zone included) of the full-resolution view,
#: and the screen is turned at most ``QR_MAX_DECODE_DEG`` from the line of sight. Fitted
#: to 500 random views decoded by OpenCV; it agrees with the decoder on 92 % of 500 others
#: (docs/arena.md, ``python benchmarks/qr_range.py --agreement``).
QR_MIN_PITCH_PX = 2.85
QR_MAX_DECODE_DEG = 52.5

_QR_ALNUM = frozenset("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ $%*+-./:")
_QR_CORNERS = np.array([(-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)])
_QR_CORNERS.flags.writeable = False


def _qr_texture(camera: Camera, text: str, px_per_module: int = 8) -> np.ndarray:
    textures = camera.qr_textures
    tex = textures.get(text)
    if tex is None:
        mod = qr_modules(text)
        tex = np.where(np.kron(mod, np.ones((px_per_module, px_per_module), dtype=bool)), 0, 255).astype(np.uint8)
        if len(textures) > 256:
            textures.clear()
        textures[text] = tex
    return tex


def qr_view(camera: Camera, i: int, j: int) -> np.ndarray | None:
    """The crop of robot ``i``'s full-resolution view that holds robot ``j``'s screen
    (grey uint8), or None when the screen is out of view, edge-on or behind."""
    world, cam, body = camera.world, camera.params, camera.body
    Wq, Hq = cam.qr_width_px, cam.qr_height_px
    F = cam.focal_px(Wq)
    centre, R = camera_poses(world.x[i : i + 1], body, cam)
    C, Rm = centre[0], R[0]
    sc, lat, b, f = (a[0] for a in body.screen_frames(world.x[j : j + 1]))
    if np.dot(C - sc, f) <= 0 or np.linalg.norm(C - sc) > cam.qr_max_range_m:
        return None
    side = body.screen_width_m  # a square code as wide as the screen, centred on it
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
    tex = _qr_texture(camera, world.payloads[j])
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


def _qr_pairs(camera: Camera, receivers=None, best_only: bool = False):
    """The QR geometry of every (receiver, sender) pair: ``(receivers, senders, ok, dist,
    inside, pitch, angle, best)``. Receivers: the living (or those given); senders: the
    living, of which only those showing a code can be ``ok`` (:func:`qr_candidates`);
    ``inside`` and ``pitch`` (:func:`qr_geometry`) where ok, else False and 0; ``angle``
    (:func:`qr_geometry`); ``best`` per receiver the index into ``senders`` of its nearest
    geometric read, or -1. In one C call or in numpy; None when no screen shows a code.
    ``best_only``: just ``(receivers, senders, best)`` (the compiled tables then go to a
    reused buffer)."""
    world, cam, body = camera.world, camera.params, camera.body
    if not (world.screens == 3).any():
        return None
    living = world.indices if world.n_alive == world.n else np.flatnonzero(world.alive)
    receivers = living if receivers is None else np.asarray(receivers, dtype=np.int64)
    senders = living
    if senders.size == 0 or receivers.size == 0:
        return None
    rooms = world.room
    modules = code_modules(camera)
    if _geometry.backend_name() == "compiled":
        got = _kernel(camera)(world.x, rooms, world.screens, receivers, senders, modules, world.backend.address,
                              scratch=best_only)  # fmt: skip
        return (receivers, senders, got) if best_only else (receivers, senders, *got)
    C, R = camera_poses(world.x[receivers], body, cam)
    sc, lat, b, f = body.screen_frames(world.x[senders])
    rel = sc[None, :, :] - C[:, None, :]  # (receivers, senders, 3)
    X = np.einsum("rsj,rij->rsi", rel, R)
    F = camera.focal_px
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
    inside, pitch, angle = qr_geometry(camera, pairs, modules=modules[pairs[:, 1]])
    inside, pitch, angle = inside.reshape(shape) & ok, pitch.reshape(shape), angle.reshape(shape)
    pitch = np.where(inside, pitch, 0.0)
    readable = inside & (pitch >= QR_MIN_PITCH_PX) & (angle <= QR_MAX_DECODE_DEG)
    best = np.where(readable, dist, np.inf).argmin(axis=1)  # the nearest (the first on a tie)
    best = np.where(readable[np.arange(len(best)), best], best, -1)
    if best_only:
        return receivers, senders, best
    return receivers, senders, ok, dist, inside, pitch, angle, best


def _kernel(camera: Camera) -> _geometry.QrKernel:
    """The compiled QR pair geometry of this camera (kept by the camera)."""
    kernel = camera.kernels.get("qr")
    if kernel is None:
        cam = camera.params
        qr_cam = (
            camera.focal_px, cam.width_px, cam.height_px, cam.focal_px(cam.qr_width_px), cam.qr_width_px,
            cam.qr_height_px, cam.qr_max_range_m, max(math.cos(math.radians(cam.qr_max_angle_deg)), 0.0), NEAR_M,
            camera.body.screen_width_m, QR_MIN_PITCH_PX, QR_MAX_DECODE_DEG,
        )  # fmt: skip
        kernel = camera.kernels["qr"] = _geometry.QrKernel(camera.lengths, qr_cam)
    return kernel


def code_modules(camera: Camera) -> np.ndarray:
    """Modules across each robot's QR code (n,), kept by the camera while the world's
    payloads stay the same."""
    payloads = camera.world.payloads
    kept = camera.qr_modules
    if kept is None or kept[0] != payloads:
        sizes = camera.qr_sizes
        kept = camera.qr_modules = (list(payloads), np.array([_qr_size(p, sizes) for p in payloads], dtype=np.int64))
    return kept[1]


def qr_candidates(camera: Camera, receivers=None) -> list[tuple[int, int]]:
    """(receiver, sender) pairs, nearest first per receiver, where a QR screen could be
    read: the sender shows a QR code, its screen centre lies in the receiver's field of
    view within ``qr_max_range_m`` and the screen faces the receiver, turned at most
    ``qr_max_angle_deg`` from the line of sight."""
    table = _qr_pairs(camera, receivers)
    if table is None:
        return []
    receivers, senders, ok, dist = table[:4]
    ri, si = np.nonzero(ok)
    order = np.lexsort((dist[ri, si], ri))
    return list(zip(receivers[ri[order]].tolist(), senders[si[order]].tolist()))


def _qr_size(text: str, sizes: dict) -> int:
    """Modules across the code of ``text``, quiet zone included. OpenCV's encoder picks
    one mode for the whole text (numeric, alphanumeric or bytes) and the smallest
    version that holds it, so the size depends only on the mode and the byte length
    (tested against the encoder); one real encoding per (mode, length) is kept in
    ``sizes``."""
    data = text.encode()
    mode = "numeric" if text.isdigit() and text.isascii() else "alnum" if set(text) <= _QR_ALNUM else "bytes"
    key = (mode, len(data))
    size = sizes.get(key)
    if size is None:
        size = qr_modules(text).shape[0]
        if len(sizes) > 4096:
            sizes.clear()
        sizes[key] = size
    return size


def qr_geometry(camera: Camera, pairs, modules=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For (receiver, sender) pairs: whether the sender's whole code lies in front of and
    inside the receiver's full-resolution view (the crop :func:`qr_view` renders), its
    pitch (px per module of its shortest projected side) and the screen's angle (deg)
    from the receiver's line of sight."""
    world, cam, body = camera.world, camera.params, camera.body
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    C, R = camera_poses(world.x[pairs[:, 0]], body, cam)
    sc, lat, b, f = body.screen_frames(world.x[pairs[:, 1]])
    side = body.screen_width_m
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
        modules = [_qr_size(world.payloads[j], camera.qr_sizes) for j in pairs[:, 1]]
    modules = np.asarray(modules, dtype=float)
    to_cam = C - sc
    cos = (f * to_cam).sum(axis=1) / np.linalg.norm(to_cam, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return inside, np.where(inside, edges / modules, 0.0), angle


def read_qr(camera: Camera, i: int, reader: str = "decode") -> tuple[int, str] | None:
    """The nearest QR screen robot ``i`` can decode: ``(robot j, text)``, or None."""
    return read_all_qr(camera, receivers=[i], reader=reader).get(i)


def read_all_qr(camera: Camera, receivers=None, reader: str = "decode") -> dict[int, tuple[int, str]]:
    """For every receiver that reads a QR code this frame: ``{i: (sender j, text)}``, the
    nearest readable sender. ``reader="decode"``: the receiver's crop (:func:`qr_view`)
    decoded by ``cv2.QRCodeDetector``; ``"geometry"``: the decoder's fitted envelope
    (``QR_MIN_PITCH_PX``, ``QR_MAX_DECODE_DEG``) applied to the code's projection, with no
    rendering."""
    if reader not in ("decode", "geometry"):
        raise ValueError(f"reader must be 'decode' or 'geometry', got {reader!r}")
    world = camera.world
    got: dict[int, tuple[int, str]] = {}
    if reader == "geometry":
        table = _qr_pairs(camera, receivers, best_only=True)
        if table is None:
            return got
        receivers, senders, best = table
        for k in np.flatnonzero(best >= 0).tolist():
            j = int(senders[best[k]])
            got[int(receivers[k])] = (j, world.payloads[j])
        return got
    pairs = qr_candidates(camera, receivers)
    for i, j in pairs:
        if i in got:
            continue
        crop = qr_view(camera, i, j)
        if crop is None:
            continue
        text = decode_qr(crop)
        if text is not None:
            got[i] = (j, text)
    return got
