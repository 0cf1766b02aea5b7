/* The camera geometry kernels: see geometry.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "geometry.h"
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
