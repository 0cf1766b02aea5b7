r"""Polygon kernel of the cameras: transform, clip, project, measure.

For each polygon ``p`` (``k`` vertices in world coordinates) seen by camera ``c``
(centre ``C``, rotation ``R`` whose rows are the camera's right, down and forward axes):

1. ``X = R (P - C)`` (camera coordinates);
2. Sutherland-Hodgman clipping against half-spaces ``n . X >= d`` (the near plane
   ``Z >= 0.01 m``, and for the analytic features the four sides of the view frustum);
3. the pinhole projection ``u = W/2 + F X/Z``, ``v = H/2 + F Y/Z`` (pixel units, pixel
   ``i`` spanning ``[i, i+1)``);
4. the clipped polygon's area (shoelace), centroid, and the heights ``v`` of its leftmost
   and rightmost vertices (the topmost where several lie within 1e-6 px of the extreme).

:func:`points` turns the projected polygons into OpenCV ``fillPoly`` points.
:class:`AnalyticKernel` does all of a frame's analytic vision in one call: the screen
figures and camera poses from the robots' states, culling by bounding spheres, the
steps above, and the largest blob per colour with its features (``D = a / sqrt(area)``,
``c_x``, ``c_y`` and ``delta`` scaled as :mod:`agents.perception` defines them).
:class:`QrKernel` gives, per (receiver, sender) pair, whether a QR screen is a
candidate, its distance, whether the whole code lies in the full-resolution view, its
pitch in px per module and its angle, and per receiver the nearest geometric read.
All run in C (``arena/sensors/kernels/geometry.c``, its signatures read from ``geometry.h``,
built with the package, :func:`agents._compiled.kernel_library`) or, under
``agents.backend.use("numpy")`` or where it was not built, in numpy; both give the same
numbers (tested to 1e-9).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents import _compiled, backend

__all__ = ["polygons", "points", "AnalyticKernel", "QrKernel", "Addresses", "analytic_numpy", "backend_name"]


_LIB = None  # None: not tried yet; False: unavailable


#: the kernels of arena/sensors/kernels/geometry.c, in the order _lib() returns them
_KERNELS = ("pb_polygons", "pb_points", "pb_analytic", "pb_qr")


def _lib():
    """The compiled kernels ``(pb_polygons, pb_points, pb_analytic, pb_qr)``, or None."""
    global _LIB
    if not backend.compiled_allowed():
        return None
    if _LIB is None:
        lib = _compiled.kernel_library(Path(__file__).parent / "kernels", "geometry", "camera geometry")
        _LIB = False if lib is None else tuple(getattr(lib, name) for name in _KERNELS)
    return _LIB or None


def backend_name() -> str:
    return "compiled" if _lib() is not None else "numpy"


def polygons(verts, cam_of, C, R, planes, F: float, W: float, H: float, nverts=None):
    """Clip and project polygons (see the module docstring).

    ``verts`` (n, k, 3), of which polygon ``j`` uses its first ``nverts[j]`` (default
    all k), ``cam_of`` (n,) camera index of each polygon, ``C`` (n_cam, 3),
    ``R`` (n_cam, 3, 3), ``planes`` a list of ``(normal (3,), offset)``. Returns ``uv``
    (n, cap, 2) (polygon ``j``'s first ``count[j]`` rows), ``count`` (n,) vertices after
    clipping and ``stats`` (n, 5): area (px^2), centroid u, v, and the heights v of the
    leftmost and rightmost vertices."""
    verts = np.ascontiguousarray(verts, dtype=float)
    n, k = verts.shape[:2]
    cap = 2 * k + 4 * len(planes) + 4
    pl = np.array([[*nv, d] for nv, d in planes], dtype=float).reshape(-1, 4)
    nverts = np.full(n, k, dtype=np.int64) if nverts is None else np.ascontiguousarray(nverts, dtype=np.int64)
    if n and not (nverts.min() >= 0 and nverts.max() <= k):
        raise ValueError(f"nverts must lie in [0, {k}]")
    fn = None if _lib() is None else _lib()[0]
    if fn is None or n == 0:
        return _polygons_numpy(verts, nverts, np.asarray(cam_of), C, R, planes, F, W, H, cap)
    cams = np.ascontiguousarray(
        np.concatenate([np.asarray(C, dtype=float).reshape(-1, 3), np.asarray(R, dtype=float).reshape(-1, 9)], axis=1)
    )
    cam_of = np.ascontiguousarray(cam_of, dtype=np.int64)
    uv = np.empty((n, cap, 2))
    count = np.empty(n, dtype=np.int64)
    stats = np.empty((n, 5))
    work = np.empty(6 * cap)
    if fn(
        n,
        k,
        verts.ctypes.data,
        nverts.ctypes.data,
        cam_of.ctypes.data,
        cams.ctypes.data,
        len(pl),
        pl.ctypes.data,
        F,
        W,
        H,
        cap,
        uv.ctypes.data,
        count.ctypes.data,
        stats.ctypes.data,
        work.ctypes.data,
    ):
        raise RuntimeError("camera geometry: a clipped polygon outgrew its buffer")
    return uv, count, stats


def points(uv: np.ndarray, count: np.ndarray, W: float, H: float):
    """OpenCV ``fillPoly`` points of projected polygons (``uv``, ``count`` from
    :func:`polygons`): ``pts`` (n, cap, 2) int32, ``round(16 (uv - 1/2))`` for a shift of
    4 bits with pixel centres at integers (u clipped to [-8W, 9W], v to [-8H, 9H]), the
    rows past ``count`` repeating the last vertex (so a whole row fills the same
    pixels), and ``show`` (n,): at least 3 vertices and a bounding box reaching into
    [-1, W] x [-1, H]."""
    n, cap = uv.shape[:2]
    if _lib() is None or n == 0:
        return _points_numpy(uv, count, W, H)
    uv = np.ascontiguousarray(uv, dtype=float)
    count = np.ascontiguousarray(count, dtype=np.int64)
    pts = np.empty((n, cap, 2), dtype=np.int32)
    show = np.empty(n, dtype=np.uint8)
    _lib()[1](n, cap, uv.ctypes.data, count.ctypes.data, W, H, pts.ctypes.data, show.ctypes.data)
    return pts, show.view(bool)


class Addresses:
    """Data addresses of arrays by role, remembered while the same array object comes
    back (a numpy ``.ctypes.data`` costs about a microsecond); an array that is not
    C-contiguous of the role's dtype is copied first (and the copy kept alive)."""

    def __init__(self) -> None:
        self._memo: dict = {}

    def __call__(self, role: str, arr, dtype, writable: bool = False) -> int:
        """The address of ``arr`` (or of its C-contiguous copy; a ``writable`` array, which
        the C code writes into, must not need one)."""
        hit = self._memo.get(role)
        if hit is not None and hit[0] is arr:
            return hit[2]
        held = np.ascontiguousarray(arr, dtype=dtype)
        if writable and held is not arr:
            raise TypeError(f"{role} must be a C-contiguous {np.dtype(dtype).name} array")
        self._memo[role] = (arr, held, held.ctypes.data)
        return self._memo[role][2]

    def know(self, role: str, arr: np.ndarray, address: int) -> None:
        """Remember the address of an array made here (C-contiguous, the role's dtype)."""
        self._memo[role] = (arr, arr, address)


class AnalyticKernel:
    """The analytic blob features of ``pb_analytic`` (see the C source) for one scene and
    camera, with its constant arguments bound once. Targets: the green floor circles
    ``static_verts`` (m, k, 3) in rooms ``static_room``, then the screen figures of the
    living robots showing 1 (red) or 2 (blue), ``figures = (red_uv, blue_uv)`` in metres
    on the screen's lateral and body axes. ``geom``: wheel radius, camera mount along
    the body, camera offset along the optical axis, screen centre along the body, screen
    offset along it, figure offset in front of the screen (m). ``colours``: the indices
    of green, red and blue. :func:`analytic_numpy` is the same computation in numpy.
    Raises RuntimeError without the compiled kernel (check :func:`backend_name`)."""

    def __init__(self, static_verts, static_room, geom, figures, colours, planes, F, W, H, view_range, scales):
        lib = _lib()
        if lib is None:
            raise RuntimeError("the compiled camera geometry is unavailable")
        self._fn = lib[2]
        self._keep = [
            np.ascontiguousarray(static_verts, dtype=float),
            np.ascontiguousarray(static_room, dtype=np.int64),
            np.ascontiguousarray(geom, dtype=float),
            *(np.ascontiguousarray(f, dtype=float) for f in figures),
            np.ascontiguousarray(colours, dtype=np.int64),
            np.array([[*nv, d] for nv, d in planes], dtype=float).reshape(-1, 4),
            np.ascontiguousarray(scales, dtype=float),
        ]
        verts, room, g, red, blue, cols, pl, sc = self._keep
        self.n_col = len(sc)
        m, k = verts.shape[:2]
        self._kf = max(len(red), len(blue))
        self._cap = 2 * max(k, self._kf) + 4 * len(pl) + 4
        self._m = m
        self._const = (m, k, verts.ctypes.data, room.ctypes.data, g.ctypes.data, len(red), red.ctypes.data,
                       len(blue), blue.ctypes.data, cols.ctypes.data, len(pl), pl.ctypes.data, F, W, H, view_range,
                       self.n_col, sc.ctypes.data, self._cap)  # fmt: skip
        self._work = np.empty(0)
        self._work_ptr = 0
        self.address = Addresses()

    def __call__(self, x, screens, alive, room, cam_robot, address: Addresses | None = None) -> np.ndarray:
        """Features (len(cam_robot), n_col, 6) of the cameras on robots ``cam_robot``
        from the states ``x`` (n, 8), ``screens``, ``alive`` and ``room`` (n,);
        ``address``: whose remembered addresses to use for the arrays."""
        n, n_cam = len(x), len(cam_robot)
        size = 8 * self._cap + 4 * self._m + n * (3 * self._kf + 11)
        if self._work.size < size:
            self._work = np.empty(size)
            self._work_ptr = self._work.ctypes.data
        out = np.empty((n_cam, self.n_col, 6))
        a = address or self.address
        if self._fn(
            n, a("x", x, float), a("screens", screens, np.int64), a("alive", alive, np.bool_),
            a("room", room, np.int64), n_cam, a("cams", cam_robot, np.int64), *self._const, out.ctypes.data,
            self._work_ptr,
        ):  # fmt: skip
            raise RuntimeError("camera geometry: bad analytic arguments or a clipped polygon outgrew its buffer")
        return out


class QrKernel:
    """The per-pair QR geometry of ``pb_qr`` (see the C source) for one camera:
    ``geom`` as for :class:`AnalyticKernel`; ``cam``: F, W, H of the feature camera, Fq,
    Wq, Hq of the full-resolution view, the range limit, the cosine limit of the screen's
    angle, the near plane, the code's side (m), the least pitch (px per module) and the
    largest angle (deg) of a geometric read."""

    def __init__(self, geom, cam) -> None:
        lib = _lib()
        if lib is None:
            raise RuntimeError("the compiled camera geometry is unavailable")
        self._fn = lib[3]
        self._keep = (np.ascontiguousarray(geom, dtype=float), np.ascontiguousarray(cam, dtype=float))
        self._ptrs = tuple(k.ctypes.data for k in self._keep)
        self.address = Addresses()
        self._scratch = None

    def __call__(self, x, room, screens, receivers, senders, modules, address: Addresses | None = None, scratch=False):
        """``(ok, dist, inside, pitch, angle)``, each (receivers, senders), and ``best``
        (receivers,): the index into ``senders`` of the nearest geometric read, or -1.
        ``modules`` (n,): modules across each robot's code; ``address``: whose remembered
        addresses to use for ``x``, ``room``, ``screens`` and the index arrays;
        ``scratch``: return only ``best`` (a view of a buffer the next call reuses)."""
        a = address or self.address
        n_rec, n_snd = len(receivers), len(senders)
        cells = n_rec * n_snd
        if scratch:  # the tables into a kept buffer; only best is read
            if self._scratch is None or self._scratch[0].size < 3 * cells + n_rec:
                f64, u8 = np.empty(3 * cells + n_rec), np.empty(2 * cells, dtype=bool)
                self._scratch = (f64, u8, f64.ctypes.data, u8.ctypes.data)
            f64, u8, pf, pu = self._scratch
        else:
            f64 = np.empty(3 * cells + n_rec)
            u8 = np.empty(2 * cells, dtype=bool)
            pf, pu = f64.ctypes.data, u8.ctypes.data
        if self._fn(
            len(x), a("x", x, float), a("room", room, np.int64), a("screens", screens, np.int64), n_rec,
            a("qr_receivers", receivers, np.int64), n_snd, a("qr_senders", senders, np.int64),
            a("qr_modules", modules, np.int64), *self._ptrs, pu, pf, pu + cells, pf + 8 * cells, pf + 16 * cells,
            pf + 24 * cells,
        ):  # fmt: skip
            raise RuntimeError("camera geometry: a QR receiver or sender index is out of range")
        shape = (n_rec, n_snd)
        best = f64[3 * cells : 3 * cells + n_rec].view(np.int64)  # the buffer may be longer
        if scratch:
            return best
        return (u8[:cells].reshape(shape), f64[:cells].reshape(shape), u8[cells:].reshape(shape),
                f64[cells : 2 * cells].reshape(shape), f64[2 * cells : 3 * cells].reshape(shape), best)  # fmt: skip


def analytic_numpy(
    C, R, cam_room, cam_robot, verts, nverts, colour, owner, normals, room, planes, F, W, H, view_range, scales
):
    """:class:`AnalyticKernel` in numpy, from camera poses ``C``, ``R`` and target polygons
    (``verts`` (m, k, 3) with own vertex counts, colour index, owner robot or -1, normal,
    room) in the order the C kernel takes them."""
    cap = 2 * verts.shape[1] + 4 * len(planes) + 4
    n_cam, n_col = len(C), len(scales)
    out = np.zeros((n_cam, n_col, 6))
    own = np.arange(verts.shape[1])[None, :] < nverts[:, None]
    centres = np.where(own[..., None], verts, 0.0).sum(axis=1) / np.maximum(nverts, 1)[:, None]
    radius = np.sqrt(np.where(own, ((verts - centres[:, None, :]) ** 2).sum(-1), 0.0).max(axis=1))
    rel = centres[None, :, :] - np.asarray(C)[:, None, :]  # (n_cam, m, 3)
    dist = np.sqrt((rel**2).sum(-1))
    fwd = np.einsum("nmj,nj->nm", rel, np.asarray(R)[:, 2])
    facing = np.einsum("mj,nmj->nm", normals, -rel) > 0
    ok = (
        (np.asarray(room)[None, :] == np.asarray(cam_room)[:, None])
        & facing
        & (np.asarray(owner)[None, :] != np.asarray(cam_robot)[:, None])
        & (fwd > -radius[None, :])
        & (dist < view_range + radius[None, :])
    )
    cam_i, tgt_j = np.nonzero(ok)
    if cam_i.size == 0:
        return out
    _, _, st = _polygons_numpy(verts[tgt_j], nverts[tgt_j], cam_i, C, R, planes, F, W, H, cap)
    area, cx, cy, y_left, y_right = st.T
    pair_colour = np.asarray(colour)[tgt_j]
    for ci in range(n_col):
        sel_pairs = np.flatnonzero(pair_colour == ci)
        if sel_pairs.size == 0:
            continue
        # the largest blob of this colour per camera: later writes win, so write ascending
        order = sel_pairs[np.argsort(area[sel_pairs], kind="stable")]
        best = np.full(n_cam, -1)
        best[cam_i[order]] = order
        has = best >= 0
        seen = np.zeros(n_cam, dtype=bool)
        seen[has] = area[best[has]] >= 2.0
        sel = best[seen]
        f = out[:, ci]
        f[seen, 0] = 1.0
        f[seen, 1] = 0.6 * (cx[sel] / W - 0.5)
        f[seen, 2] = 0.6 * (cy[sel] / H - 0.5)
        f[seen, 3] = area[sel]
        f[seen, 4] = scales[ci] / np.sqrt(area[sel])
        f[seen, 5] = 0.3 * (y_left[sel] - y_right[sel]) / H
    return out


# ---------------------------------------------------------------- numpy fallback
def _points_numpy(uv, count, W, H):
    cols = np.arange(uv.shape[1])[None, :] < count[:, None]
    u, v = uv[..., 0] - 0.5, uv[..., 1] - 0.5
    show = count >= 3
    show &= (np.where(cols, u, -np.inf).max(axis=1) >= -1) & (np.where(cols, u, np.inf).min(axis=1) <= W)
    show &= (np.where(cols, v, -np.inf).max(axis=1) >= -1) & (np.where(cols, v, np.inf).min(axis=1) <= H)
    pts = np.round(np.stack([np.clip(u, -8 * W, 9 * W), np.clip(v, -8 * H, 9 * H)], axis=-1) * 16).astype(np.int32)
    last = np.take_along_axis(pts, np.maximum(count - 1, 0)[:, None, None], axis=1)
    pts = np.where(cols[..., None], pts, np.where(count[:, None, None] > 0, last, 0))
    return pts, show


def _clip_planes(P: np.ndarray, valid: np.ndarray, planes) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized Sutherland-Hodgman over polygons (m, k, 3) with vertex masks: each
    stage keeps the inside vertices, inserts the edge intersections and compacts the
    valid vertices to the front in order."""
    for n_vec, c in planes:
        m, k, _ = P.shape
        d = P @ n_vec - c
        count = valid.sum(axis=1)
        idx = np.arange(k)[None, :]
        nxt_idx = np.where(idx + 1 < count[:, None], idx + 1, 0)
        nxt = np.take_along_axis(P, nxt_idx[..., None], axis=1)
        dn = np.take_along_axis(d, nxt_idx, axis=1)
        inside = valid & (d >= 0)
        cross = valid & ((d >= 0) != (dn >= 0))
        with np.errstate(all="ignore"):
            t = np.where(cross, d / np.where(cross, d - dn, 1.0), 0.0)
        X = P + t[..., None] * (nxt - P)
        Q = np.empty((m, 2 * k, 3))
        Q[:, 0::2], Q[:, 1::2] = P, X
        vq = np.empty((m, 2 * k), dtype=bool)
        vq[:, 0::2], vq[:, 1::2] = inside, cross
        keep = max(int(vq.sum(axis=1).max()), 1)
        order = np.argsort(~vq, axis=1, kind="stable")[:, :keep]
        P = np.take_along_axis(Q, order[..., None], axis=1)
        valid = np.take_along_axis(vq, order, axis=1)
    return P, valid


def _polygons_numpy(verts, nverts, cam_of, C, R, planes, F, W, H, cap):
    n = len(verts)
    uv_out = np.zeros((n, cap, 2))
    count = np.zeros(n, dtype=np.int64)
    stats = np.zeros((n, 5))
    if n == 0:
        return uv_out, count, stats
    C, R = np.asarray(C, dtype=float).reshape(-1, 3), np.asarray(R, dtype=float).reshape(-1, 3, 3)
    X = np.einsum("pij,pkj->pki", R[cam_of], verts - C[cam_of][:, None, :])
    P, valid = _clip_planes(X, np.arange(X.shape[1])[None, :] < nverts[:, None], planes)
    m = valid.sum(axis=1)
    with np.errstate(all="ignore"):
        z = np.where(valid, P[..., 2], 1.0)
        uv = np.stack([W / 2 + F * P[..., 0] / z, H / 2 + F * P[..., 1] / z], axis=-1)
    U = np.where(valid[..., None], uv, uv[:, :1])  # padding repeats the first vertex: no area
    nxt = np.roll(U, -1, axis=1)
    cr = U[..., 0] * nxt[..., 1] - nxt[..., 0] * U[..., 1]
    A = 0.5 * cr.sum(axis=1)
    with np.errstate(all="ignore"):
        cx = np.where((m >= 3) & (A != 0), ((U[..., 0] + nxt[..., 0]) * cr).sum(axis=1) / (6 * A), 0.0)
        cy = np.where((m >= 3) & (A != 0), ((U[..., 1] + nxt[..., 1]) * cr).sum(axis=1) / (6 * A), 0.0)
    x_lo = np.where(valid, U[..., 0], np.inf)
    x_hi = np.where(valid, U[..., 0], -np.inf)
    left = np.where(x_lo <= x_lo.min(axis=1, keepdims=True) + 1e-6, U[..., 1], np.inf).min(axis=1)
    right = np.where(x_hi >= x_hi.max(axis=1, keepdims=True) - 1e-6, U[..., 1], np.inf).min(axis=1)
    stats[:, 0] = np.where(m >= 3, np.abs(A), 0.0)
    stats[:, 1], stats[:, 2], stats[:, 3], stats[:, 4] = cx, cy, left, right
    width = min(P.shape[1], cap)
    uv_out[:, :width] = np.where(valid[:, :width, None], uv[:, :width], 0.0)
    count[:] = m
    return uv_out, count, stats
