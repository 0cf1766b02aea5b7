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
All run in C (compiled once with the system compiler, cached like the model,
:func:`agents._compiled.compile_source`) or, without a compiler, in numpy; both give
the same numbers (tested to 1e-9).
"""

from __future__ import annotations

import ctypes

import numpy as np

from agents import _compiled

__all__ = ["polygons", "points", "AnalyticKernel", "QrKernel", "Addresses", "analytic_numpy", "backend_name"]

_SOURCE = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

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

/* Transform polygon v (m vertices) into camera cm (C, then R row-major), clip it to the
   planes and project it: uv (cap x 2, the first *count rows) and st (area, cx, cy,
   v_left, v_right). A and B are 3 * cap work arrays each. Returns 1 on overflow. */
static int poly_stats(const double* v, long m, const double* cm, long n_pl, const double* planes, double F,
                      double W, double H, long cap, double* A, double* B, double* uv, long* count, double* st) {
  const double* R = cm + 3;
  long i, j;
  double area = 0, sx = 0, sy = 0, xmin = INFINITY, xmax = -INFINITY, yl = INFINITY, yr = INFINITY;
  for (i = 0; i < m; ++i) {
    double d0 = v[3 * i] - cm[0], d1 = v[3 * i + 1] - cm[1], d2 = v[3 * i + 2] - cm[2];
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
  *count = m;
  for (i = 0; i < m; ++i) {
    double u = W / 2 + F * A[3 * i] / A[3 * i + 2];
    double w = H / 2 + F * A[3 * i + 1] / A[3 * i + 2];
    uv[2 * i] = u;
    uv[2 * i + 1] = w;
    if (u < xmin) xmin = u;
    if (u > xmax) xmax = u;
  }
  for (i = 0; i < m; ++i) {
    double u0 = uv[2 * i], v0 = uv[2 * i + 1];
    double u1 = uv[2 * ((i + 1) % m)], v1 = uv[2 * ((i + 1) % m) + 1];
    double cr = u0 * v1 - u1 * v0;
    area += cr; sx += (u0 + u1) * cr; sy += (v0 + v1) * cr;
    if (u0 <= xmin + 1e-6 && v0 < yl) yl = v0;
    if (u0 >= xmax - 1e-6 && v0 < yr) yr = v0;
  }
  area *= 0.5;
  st[0] = m >= 3 ? fabs(area) : 0;
  st[1] = (m >= 3 && area != 0) ? sx / (6 * area) : 0;
  st[2] = (m >= 3 && area != 0) ? sy / (6 * area) : 0;
  st[3] = yl;
  st[4] = yr;
  return 0;
}

/* verts: n x k x 3, of which polygon p uses its first nv[p]; cam_of: n; cams: n_cam x 12
   (C, then R row-major); planes: n_pl x 4.
   Out: uv n x cap x 2 (the first count[p] rows set), count n, stats n x 5 (area, cx, cy,
   v_left, v_right). */
int pb_polygons(long n, long k, const double* verts, const long* nv, const long* cam_of, const double* cams,
                long n_pl, const double* planes, double F, double W, double H, long cap,
                double* uv, long* count, double* stats, double* work) {
  long p;
  for (p = 0; p < n; ++p) {
    if (poly_stats(verts + 3 * p * k, nv[p], cams + 12 * cam_of[p], n_pl, planes, F, W, H, cap, work,
                   work + 3 * cap, uv + 2 * p * cap, count + p, stats + 5 * p))
      return 1;
  }
  return 0;
}

/* The analytic blob features of the cameras on robots cam_robot (n_cam) of n robots with
   states x (n x 8: phi, phi_dot, theta, theta_dot, psi, psi_dot, p_x, p_y), screens,
   alive (0/1) and room. Targets: n_static green floor circles (static_verts n_static x
   k_static x 3, normal +z, static_room), then, in robot order, the figure of every living
   robot whose screen shows 1 (red template red_uv, k_red x 2) or 2 (blue, k_blue x 2),
   in screen-width metres on the screen's lateral and body axes. geom: wheel radius,
   camera mount along the body, camera offset along the optical axis, screen centre
   along the body, screen offset along the optical axis, figure offset in front of the
   screen (all m). A target counts for a camera when it is in the camera's room, not on
   the camera's robot, faces it, and its bounding sphere (centre: the mean of its
   vertices) is not wholly behind the camera nor beyond view_range; per colour the
   largest clipped area (the later on a tie) is reported when it is >= 2 px^2:
   out[c][colour] = (1, 0.6 (cx/W - 1/2), 0.6 (cy/H - 1/2), area, scale / sqrt(area),
   0.3 (v_left - v_right) / H), else zeros. col: the colour indices of green, red, blue.
   work: 8 cap + 4 n_static + n (3 kf + 8) doubles, kf = max(k_red, k_blue).
   Returns 1 on a bad argument or an overflowing clip. */
static void robot_axes(const double* x, double* lat, double* b, double* f) {
  double c = cos(x[4]), s = sin(x[4]), ct = cos(x[2]), st = sin(x[2]);
  lat[0] = -s; lat[1] = c; lat[2] = 0.0;
  b[0] = st * c; b[1] = st * s; b[2] = ct;
  f[0] = ct * c; f[1] = ct * s; f[2] = -st;
}

static void bounding_sphere(const double* v, long m, double* sp) {
  double sx = 0, sy = 0, sz = 0, r2 = 0;
  long i;
  for (i = 0; i < m; ++i) { sx += v[3 * i]; sy += v[3 * i + 1]; sz += v[3 * i + 2]; }
  if (m > 0) { sx /= m; sy /= m; sz /= m; }
  for (i = 0; i < m; ++i) {
    double a = v[3 * i] - sx, b = v[3 * i + 1] - sy, d = v[3 * i + 2] - sz;
    double q = a * a + b * b + d * d;
    if (q > r2) r2 = q;
  }
  sp[0] = sx; sp[1] = sy; sp[2] = sz; sp[3] = sqrt(r2);
}

int pb_analytic(long n, const double* x, const long* screens, const unsigned char* alive, const long* room,
                long n_cam, const long* cam_robot, long n_static, long k_static, const double* static_verts,
                const long* static_room, const double* geom, long k_red, const double* red_uv, long k_blue,
                const double* blue_uv, const long* col, long n_pl, const double* planes, double F, double W,
                double H, double view_range, long n_col, const double* scales, long cap, double* out,
                double* work) {
  const long kf = k_red > k_blue ? k_red : k_blue;
  double* A = work;
  double* B = work + 3 * cap;
  double* uv = work + 6 * cap;
  double* s_sphere = work + 8 * cap;               /* n_static x 4 */
  double* fig = s_sphere + 4 * n_static;           /* n x kf x 3 */
  double* f_sphere = fig + 3 * kf * n;             /* n x 4 */
  double* f_normal = f_sphere + 4 * n;             /* n x 3 */
  long* f_robot = (long*)(f_normal + 3 * n);       /* n, then the figures' vertex counts */
  long* f_nv = f_robot + n;
  long* f_col = f_nv + n;
  long c, j, i, e, colr, cnt, n_fig = 0;
  double st[5], best[5 * 16], lat[3], bb[3], ff[3];
  const double up[3] = {0.0, 0.0, 1.0};
  if (n_col > 16 || cap < 2 * (k_static > kf ? k_static : kf) + 4 * n_pl + 4) return 1;
  for (j = 0; j < 3; ++j) if (col[j] < 0 || col[j] >= n_col) return 1;
  for (j = 0; j < n_static; ++j) bounding_sphere(static_verts + 3 * j * k_static, k_static, s_sphere + 4 * j);
  for (i = 0; i < n; ++i) {
    const double* xi = x + 8 * i;
    const double* t;
    double sc[3];
    long kk;
    if (!alive[i] || (screens[i] != 1 && screens[i] != 2)) continue;
    robot_axes(xi, lat, bb, ff);
    sc[0] = xi[6] + geom[3] * bb[0]; sc[1] = xi[7] + geom[3] * bb[1]; sc[2] = geom[0] + geom[3] * bb[2];
    for (e = 0; e < 3; ++e) { sc[e] = sc[e] + geom[4] * ff[e]; sc[e] = sc[e] + geom[5] * ff[e]; }
    t = screens[i] == 1 ? red_uv : blue_uv;
    kk = screens[i] == 1 ? k_red : k_blue;
    for (j = 0; j < kk; ++j)
      for (e = 0; e < 3; ++e) fig[3 * (kf * n_fig + j) + e] = sc[e] + t[2 * j] * lat[e] + t[2 * j + 1] * bb[e];
    bounding_sphere(fig + 3 * kf * n_fig, kk, f_sphere + 4 * n_fig);
    for (e = 0; e < 3; ++e) f_normal[3 * n_fig + e] = ff[e];
    f_robot[n_fig] = i; f_nv[n_fig] = kk; f_col[n_fig] = screens[i] == 1 ? col[1] : col[2];
    ++n_fig;
  }
  for (c = 0; c < n_cam; ++c) {
    const long ri = cam_robot[c];
    const double* xi;
    double cm[12];
    if (ri < 0 || ri >= n) return 1;
    xi = x + 8 * ri;
    robot_axes(xi, lat, bb, ff);
    cm[0] = xi[6] + geom[1] * bb[0]; cm[1] = xi[7] + geom[1] * bb[1]; cm[2] = geom[0] + geom[1] * bb[2];
    for (e = 0; e < 3; ++e) {
      cm[e] = cm[e] + geom[2] * ff[e];
      cm[3 + e] = -lat[e]; cm[6 + e] = -bb[e]; cm[9 + e] = ff[e];
    }
    for (colr = 0; colr < n_col; ++colr) best[5 * colr] = -1;
    for (j = 0; j < n_static + n_fig; ++j) {
      const int is_fig = j >= n_static;
      const long q = j - n_static;
      const double* sp = is_fig ? f_sphere + 4 * q : s_sphere + 4 * j;
      const double* nrm = is_fig ? f_normal + 3 * q : up;
      const double* v = is_fig ? fig + 3 * kf * q : static_verts + 3 * j * k_static;
      double r0 = sp[0] - cm[0], r1 = sp[1] - cm[1], r2 = sp[2] - cm[2], dist, fwd;
      if (is_fig ? (room[f_robot[q]] != room[ri] || f_robot[q] == ri) : static_room[j] != room[ri]) continue;
      if (!(nrm[0] * -r0 + nrm[1] * -r1 + nrm[2] * -r2 > 0)) continue;
      fwd = r0 * cm[9] + r1 * cm[10] + r2 * cm[11];
      if (!(fwd > -sp[3])) continue;
      dist = sqrt(r0 * r0 + r1 * r1 + r2 * r2);
      if (!(dist < view_range + sp[3])) continue;
      if (poly_stats(v, is_fig ? f_nv[q] : k_static, cm, n_pl, planes, F, W, H, cap, A, B, uv, &cnt, st)) return 1;
      colr = is_fig ? f_col[q] : col[0];
      if (st[0] >= best[5 * colr]) memcpy(best + 5 * colr, st, sizeof st);
    }
    for (colr = 0; colr < n_col; ++colr) {
      double* o = out + 6 * (n_col * c + colr);
      const double* bs = best + 5 * colr;
      if (bs[0] >= 2.0) {
        o[0] = 1.0;
        o[1] = 0.6 * (bs[1] / W - 0.5);
        o[2] = 0.6 * (bs[2] / H - 0.5);
        o[3] = bs[0];
        o[4] = scales[colr] / sqrt(bs[0]);
        o[5] = 0.3 * (bs[3] - bs[4]) / H;
      } else {
        for (e = 0; e < 6; ++e) o[e] = 0.0;
      }
    }
  }
  return 0;
}

/* QR reading geometry for receivers rec (n_rec) of n robots (x and room as for
   pb_analytic) and senders snd (n_snd), of which those whose screen shows 3 count.
   Camera and screen poses from geom (pb_analytic's lengths). cam: F, W, H of the feature
   camera, Fq, Wq, Hq of the full-resolution view, the range limit, the cosine limit of
   the screen's angle, the near plane, the code's side (m). Per (receiver, sender) pair,
   row-major: ok (the screen centre in the feature view, within range, facing the
   receiver within the angle limit, another robot in the same room, showing a code),
   dist (m), the screen's angle (deg) from the line of sight, and where ok, for the
   geometric reader: inside (the whole code in front of and inside the full-resolution
   view) and pitch (px per module of its shortest projected side, modules from
   mods[robot]; both 0 elsewhere); per receiver, best: the
   nearest sender (the first on a tie) that is ok, inside, with pitch >= cam[10] and
   angle <= cam[11], or -1. */
int pb_qr(long n, const double* x, const long* room, const long* screens, long n_rec, const long* rec,
          long n_snd, const long* snd, const long* mods, const double* geom, const double* cam,
          unsigned char* ok, double* dist, unsigned char* inside, double* pitch, double* angle, long* best) {
  static const double corner[4][2] = {{-0.5, 0.5}, {0.5, 0.5}, {0.5, -0.5}, {-0.5, -0.5}};
  const double F = cam[0], W = cam[1], H = cam[2], Fq = cam[3], Wq = cam[4], Hq = cam[5];
  const double range = cam[6], cos_min = cam[7], near = cam[8], side = cam[9];
  const double min_pitch = cam[10], max_angle = cam[11];
  long a, q, e, k;
  double* frames = (double*)malloc((n_snd > 0 ? n_snd : 1) * 12 * sizeof(double)); /* sc, sl, sb, sf */
  if (!frames) return 1;
  for (q = 0; q < n_snd; ++q) {
    const long si = snd[q];
    const double* xs;
    double* fr = frames + 12 * q;
    if (si < 0 || si >= n) { free(frames); return 1; }
    xs = x + 8 * si;
    robot_axes(xs, fr + 3, fr + 6, fr + 9);
    fr[0] = xs[6] + geom[3] * fr[6]; fr[1] = xs[7] + geom[3] * fr[7]; fr[2] = geom[0] + geom[3] * fr[8];
    for (e = 0; e < 3; ++e) fr[e] = fr[e] + geom[4] * fr[9 + e];
  }
  for (a = 0; a < n_rec; ++a) {
    const long ri = rec[a];
    const double* xr;
    double lat[3], bb[3], ff[3], cm[3], R[9];
    if (ri < 0 || ri >= n) { free(frames); return 1; }
    xr = x + 8 * ri;
    robot_axes(xr, lat, bb, ff);
    cm[0] = xr[6] + geom[1] * bb[0]; cm[1] = xr[7] + geom[1] * bb[1]; cm[2] = geom[0] + geom[1] * bb[2];
    for (e = 0; e < 3; ++e) { cm[e] = cm[e] + geom[2] * ff[e]; R[e] = -lat[e]; R[3 + e] = -bb[e]; R[6 + e] = ff[e]; }
    best[a] = -1;
    for (q = 0; q < n_snd; ++q) {
      const long si = snd[q], o = a * n_snd + q;
      const double* sc = frames + 12 * q;
      const double *sl = sc + 3, *sb = sc + 6, *sf = sc + 9;
      double rel[3], X[3], d, fdot, cs, minedge = INFINITY, u[4], v[4];
      int in = 1;
      for (e = 0; e < 3; ++e) rel[e] = sc[e] - cm[e];
      for (e = 0; e < 3; ++e) X[e] = rel[0] * R[3 * e] + rel[1] * R[3 * e + 1] + rel[2] * R[3 * e + 2];
      d = sqrt(rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2]);
      fdot = -(sf[0] * rel[0] + sf[1] * rel[1] + sf[2] * rel[2]);
      dist[o] = d;
      ok[o] = screens[si] == 3 && X[2] > near && fabs(X[0] / X[2]) < W / 2 / F && fabs(X[1] / X[2]) < H / 2 / F
              && fdot > cos_min * d && d <= range && si != ri && room[si] == room[ri];
      cs = d > 0 ? fdot / d : 1.0;
      if (cs > 1) cs = 1;
      if (cs < -1) cs = -1;
      angle[o] = acos(cs) * (180.0 / M_PI);
      inside[o] = 0;
      pitch[o] = 0.0;
      if (!ok[o]) continue;
      for (k = 0; k < 4; ++k) {
        double P[3], Y[3];
        for (e = 0; e < 3; ++e) P[e] = sc[e] + side * (corner[k][0] * sl[e] + corner[k][1] * sb[e]) - cm[e];
        for (e = 0; e < 3; ++e) Y[e] = P[0] * R[3 * e] + P[1] * R[3 * e + 1] + P[2] * R[3 * e + 2];
        if (!(Y[2] >= near)) in = 0;
        u[k] = Wq / 2 + Fq * Y[0] / Y[2];
        v[k] = Hq / 2 + Fq * Y[1] / Y[2];
        if (!(u[k] >= 0 && u[k] <= Wq && v[k] >= 0 && v[k] <= Hq)) in = 0;
      }
      for (k = 0; k < 4; ++k) {
        double du = u[(k + 1) % 4] - u[k], dv = v[(k + 1) % 4] - v[k], len = sqrt(du * du + dv * dv);
        if (len < minedge) minedge = len;
      }
      inside[o] = in;
      pitch[o] = in && mods[si] > 0 ? minedge / mods[si] : 0.0;
      if (ok[o] && in && pitch[o] >= min_pitch && angle[o] <= max_angle
          && (best[a] < 0 || d < dist[a * n_snd + best[a]]))
        best[a] = q;
    }
  }
  free(frames);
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

_LIB = None  # None: not tried yet; False: unavailable


_L, _D, _P = ctypes.c_long, ctypes.c_double, ctypes.c_void_p
_SIGNATURES = {
    "pb_polygons": (ctypes.c_int, [_L, _L, _P, _P, _P, _P, _L, _P, _D, _D, _D, _L, _P, _P, _P, _P]),
    "pb_points": (None, [_L, _L, _P, _P, _D, _D, _P, _P]),
    "pb_analytic": (ctypes.c_int, [_L, _P, _P, _P, _P, _L, _P, _L, _L, _P, _P, _P, _L, _P, _L, _P, _P, _L, _P, _D, _D,
                                   _D, _D, _L, _P, _L, _P, _P]),
    "pb_qr": (ctypes.c_int, [_L, _P, _P, _P, _L, _P, _L, _P, _P, _P, _P, _P, _P, _P, _P, _P, _P]),
}  # fmt: skip


def _lib():
    """The compiled kernels ``(pb_polygons, pb_points, pb_analytic, pb_qr)``, or None."""
    global _LIB
    if _LIB is None:
        lib = _compiled.optional_library(_SOURCE, "pb_geometry", _SIGNATURES, "camera geometry")
        _LIB = False if lib is None else tuple(getattr(lib, name) for name in _SIGNATURES)
    return _LIB or None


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
