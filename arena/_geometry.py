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
Both run in C (compiled once with the system compiler, cached like the model,
:func:`agents._compiled.compile_source`) or, without a compiler, in numpy; both give
the same numbers (tested to 1e-9).
"""

from __future__ import annotations

import ctypes
import os
import warnings

import numpy as np

from agents import _compiled

__all__ = ["polygons", "points", "backend_name"]

_SOURCE = r"""
#include <math.h>
#include <string.h>

/* Clip polygon a (m vertices, xyz) to n.X >= d into b; returns the new count. */
static long clip(const double* a, long m, double* b, const double* pl, long cap) {
  long i, o = 0;
  for (i = 0; i < m; ++i) {
    const double* p = a + 3 * i;
    const double* q = a + 3 * ((i + 1) % m);
    double dp = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] - pl[3];
    double dq = pl[0] * q[0] + pl[1] * q[1] + pl[2] * q[2] - pl[3];
    if (dp >= 0) {
      if (o >= cap) return -1;
      memcpy(b + 3 * o, p, 3 * sizeof(double)); ++o;
    }
    if ((dp >= 0) != (dq >= 0)) {
      double t = dp / (dp - dq);
      if (o >= cap) return -1;
      b[3 * o] = p[0] + t * (q[0] - p[0]);
      b[3 * o + 1] = p[1] + t * (q[1] - p[1]);
      b[3 * o + 2] = p[2] + t * (q[2] - p[2]);
      ++o;
    }
  }
  return o;
}

/* verts: n x k x 3, of which polygon p uses its first nv[p]; cam_of: n; cams: n_cam x 12
   (C, then R row-major); planes: n_pl x 4.
   Out: uv n x cap x 2 (the first count[p] rows set), count n, stats n x 5 (area, cx, cy,
   v_left, v_right). */
int pb_polygons(long n, long k, const double* verts, const long* nv, const long* cam_of, const double* cams,
                long n_pl, const double* planes, double F, double W, double H, long cap,
                double* uv, long* count, double* stats, double* work) {
  long p, i, j;
  double* A = work;
  double* B = work + 3 * cap;
  for (p = 0; p < n; ++p) {
    const double* cm = cams + 12 * cam_of[p];
    const double* R = cm + 3;
    long m = nv[p];
    double area = 0, sx = 0, sy = 0, xmin = INFINITY, xmax = -INFINITY, yl = INFINITY, yr = INFINITY;
    for (i = 0; i < m; ++i) {
      const double* v = verts + 3 * (p * k + i);
      double d0 = v[0] - cm[0], d1 = v[1] - cm[1], d2 = v[2] - cm[2];
      A[3 * i] = R[0] * d0 + R[1] * d1 + R[2] * d2;
      A[3 * i + 1] = R[3] * d0 + R[4] * d1 + R[5] * d2;
      A[3 * i + 2] = R[6] * d0 + R[7] * d1 + R[8] * d2;
    }
    for (j = 0; j < n_pl && m > 0; ++j) {
      double* t;
      m = clip(A, m, B, planes + 4 * j, cap);
      if (m < 0) return 1;
      t = A; A = B; B = t;
    }
    count[p] = m;
    for (i = 0; i < m; ++i) {
      double u = W / 2 + F * A[3 * i] / A[3 * i + 2];
      double v = H / 2 + F * A[3 * i + 1] / A[3 * i + 2];
      uv[2 * (p * cap + i)] = u;
      uv[2 * (p * cap + i) + 1] = v;
      if (u < xmin) xmin = u;
      if (u > xmax) xmax = u;
    }
    for (i = 0; i < m; ++i) {
      double u0 = uv[2 * (p * cap + i)], v0 = uv[2 * (p * cap + i) + 1];
      double u1 = uv[2 * (p * cap + (i + 1) % m)], v1 = uv[2 * (p * cap + (i + 1) % m) + 1];
      double cr = u0 * v1 - u1 * v0;
      area += cr; sx += (u0 + u1) * cr; sy += (v0 + v1) * cr;
      if (u0 <= xmin + 1e-6 && v0 < yl) yl = v0;
      if (u0 >= xmax - 1e-6 && v0 < yr) yr = v0;
    }
    area *= 0.5;
    stats[5 * p] = m >= 3 ? fabs(area) : 0;
    stats[5 * p + 1] = (m >= 3 && area != 0) ? sx / (6 * area) : 0;
    stats[5 * p + 2] = (m >= 3 && area != 0) ? sy / (6 * area) : 0;
    stats[5 * p + 3] = yl;
    stats[5 * p + 4] = yr;
  }
  return 0;
}

/* Fill-polygon points of projected polygons: pts = round(16 clip(uv - 1/2)) (OpenCV's
   shift of 4 bits, pixel centres at integers; u clipped to [-8W, 9W], v to [-8H, 9H]),
   the rows past count[p] repeating the last vertex (zero-length edges, which fillPoly
   skips); show = at least 3 vertices and the bounding box reaches into [-1, W] x [-1, H]. */
void pb_points(long n, long cap, const double* uv, const long* count, double W, double H,
               int* pts, unsigned char* show) {
  long p, i;
  for (p = 0; p < n; ++p) {
    double umin = INFINITY, umax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
    for (i = 0; i < count[p]; ++i) {
      double u = uv[2 * (p * cap + i)] - 0.5, v = uv[2 * (p * cap + i) + 1] - 0.5;
      if (u < umin) umin = u;
      if (u > umax) umax = u;
      if (v < vmin) vmin = v;
      if (v > vmax) vmax = v;
      if (u < -8 * W) u = -8 * W;
      if (u > 9 * W) u = 9 * W;
      if (v < -8 * H) v = -8 * H;
      if (v > 9 * H) v = 9 * H;
      pts[2 * (p * cap + i)] = (int)nearbyint(u * 16);
      pts[2 * (p * cap + i) + 1] = (int)nearbyint(v * 16);
    }
    for (i = count[p]; i < cap; ++i) {
      pts[2 * (p * cap + i)] = count[p] ? pts[2 * (p * cap + count[p] - 1)] : 0;
      pts[2 * (p * cap + i) + 1] = count[p] ? pts[2 * (p * cap + count[p] - 1) + 1] : 0;
    }
    show[p] = count[p] >= 3 && umax >= -1 && umin <= W && vmax >= -1 && vmin <= H;
  }
}
"""

_LIB = None
_TRIED = False


def _lib():
    global _LIB, _TRIED
    if not _TRIED:
        _TRIED = True
        if os.environ.get("PHONEBOTS_BACKEND", "auto").lower() != "numpy":
            try:
                lib = ctypes.CDLL(str(_compiled.compile_source(_SOURCE, "pb_geometry")))
                fn = lib.pb_polygons
                fn.restype = ctypes.c_int
                L, D, P = ctypes.c_long, ctypes.c_double, ctypes.c_void_p
                fn.argtypes = [L, L, P, P, P, P, L, P, D, D, D, L, P, P, P, P]
                pts = lib.pb_points
                pts.restype = None
                pts.argtypes = [L, L, P, P, D, D, P, P]
                _LIB = (fn, pts)
            except (RuntimeError, OSError) as exc:
                warnings.warn(f"phonebots: compiled camera geometry unavailable ({exc}); using numpy", stacklevel=3)
    return _LIB


def backend_name() -> str:
    return "compiled" if _lib() is not None else "numpy"


def polygons(verts, cam_of, C, R, planes, F: float, W: float, H: float, nverts=None, force_numpy: bool = False):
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
    fn = None if force_numpy or _lib() is None else _lib()[0]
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


def points(uv: np.ndarray, count: np.ndarray, W: float, H: float, force_numpy: bool = False):
    """OpenCV ``fillPoly`` points of projected polygons (``uv``, ``count`` from
    :func:`polygons`): ``pts`` (n, cap, 2) int32, ``round(16 (uv - 1/2))`` for a shift of
    4 bits with pixel centres at integers (u clipped to [-8W, 9W], v to [-8H, 9H]), the
    rows past ``count`` repeating the last vertex (so a whole row fills the same
    pixels), and ``show`` (n,): at least 3 vertices and a bounding box reaching into
    [-1, W] x [-1, H]."""
    n, cap = uv.shape[:2]
    if force_numpy or _lib() is None or n == 0:
        return _points_numpy(uv, count, W, H)
    uv = np.ascontiguousarray(uv, dtype=float)
    count = np.ascontiguousarray(count, dtype=np.int64)
    pts = np.empty((n, cap, 2), dtype=np.int32)
    show = np.empty(n, dtype=np.uint8)
    _lib()[1](n, cap, uv.ctypes.data, count.ctypes.data, W, H, pts.ctypes.data, show.ctypes.data)
    return pts, show.view(bool)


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
