/* Batched evaluation, RK4 integration and closed loops of casadi functions: see
   integrate.h. A function is either generated C (casadi's code generator, model_*.c)
   or its instruction list, interpreted here with the C expression the code generator
   writes for each operation, so that both give the same numbers. */
#include <math.h>
#include <stddef.h>

#include "integrate.h"

typedef int (*pb_casadi_fn)(const double** arg, double** res, long long* iw, double* w, int mem);

#define ADDR(T, v) ((T)(size_t)(v))

/* casadi_sign of the generated code */
static double pb_sign(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }

/* fmax and fmin as the generated code calls them (casadi_fmax, casadi_fmin): through a
   function of external linkage, so that the arguments keep their order. The compiler
   takes fmax and fmin for commutative and may swap the arguments of a direct call, but
   on zeros of opposite signs they return their second argument. */
double integrate_fmax(double x, double y);
double integrate_fmin(double x, double y);
double integrate_fmax(double x, double y) { return fmax(x, y); }
double integrate_fmin(double x, double y) { return fmin(x, y); }

/* Run F's instruction list on the work vector w (integrate.h), threaded: each
   instruction jumps to the next one's code (GNU C's labels as values, in gcc and
   clang). code[] is in the order of the PB_OP_* codes; constants and inputs are read
   before the instructions, so PB_OP_CONST and PB_OP_INPUT never come. */
static int pb_interpret(const long long* F, const double** arg, double** res, double* w) {
  static const void* const code[] = {
    &&op_bad, &&op_bad, &&op_output, &&op_add, &&op_sub, &&op_mul, &&op_div, &&op_fmax, &&op_fmin, &&op_pow,
    &&op_atan2, &&op_lt, &&op_le, &&op_eq, &&op_ne, &&op_if_else_zero, &&op_neg, &&op_sq, &&op_twice, &&op_sin,
    &&op_cos, &&op_tan, &&op_exp, &&op_log, &&op_sqrt, &&op_fabs, &&op_sign, &&op_inv, &&op_assign, &&op_not};
  const unsigned long long* P = ADDR(const unsigned long long*, F[PB_F_PROGRAM]);
  const unsigned long long* const end = P + F[PB_F_N_INSTRUCTIONS];
  const double* K = ADDR(const double*, F[PB_F_CONSTANTS]);
  const unsigned long long* G = ADDR(const unsigned long long*, F[PB_F_GATHER]);
  double* wk = w + F[PB_F_CONSTANT_SLOT];
  double acc = 0;  /* the last instruction's result, also in w: the next one reads it from here */
  unsigned long long I;
  long long j;
  for (j = 0; j < F[PB_F_N_CONSTANTS]; ++j) wk[j] = K[j];
  for (j = 0; j < F[PB_F_N_GATHER]; ++j) {
    const double* in = arg[(G[j] >> 16) & 0xFFFF];
    w[G[j] & 0xFFFF] = in ? in[G[j] >> 32] : 0;
  }
#define A ((I & 0x100) ? acc : w[(I >> 32) & 0xFFFF])
#define B ((I & 0x200) ? acc : w[I >> 48])
#define SET(v) w[(I >> 16) & 0xFFFF] = acc = (v)
#define NEXT                                                        \
  do {                                                              \
    if (P == end) return 0;                                         \
    I = *P++;                                                       \
    if ((I & 0xFF) >= sizeof code / sizeof code[0]) return 1;       \
    goto *code[I & 0xFF];                                           \
  } while (0)
  NEXT;
  op_output: if (res[(I >> 16) & 0xFFFF]) res[(I >> 16) & 0xFFFF][(I >> 32) & 0xFFFF] = B; NEXT;
  op_add: SET(A + B); NEXT;
  op_sub: SET(A - B); NEXT;
  op_mul: SET(A * B); NEXT;
  op_div: SET(A / B); NEXT;
  op_fmax: SET(integrate_fmax(A, B)); NEXT;
  op_fmin: SET(integrate_fmin(A, B)); NEXT;
  op_pow: SET(pow(A, B)); NEXT;
  op_atan2: SET(atan2(A, B)); NEXT;
  op_lt: SET(A < B); NEXT;
  op_le: SET(A <= B); NEXT;
  op_eq: SET(A == B); NEXT;
  op_ne: SET(A != B); NEXT;
  op_if_else_zero: SET(A ? B : 0); NEXT;
  op_neg: SET(-A); NEXT;
  op_sq: SET(A * A); NEXT;
  op_twice: SET(2. * A); NEXT;
  op_sin: SET(sin(A)); NEXT;
  op_cos: SET(cos(A)); NEXT;
  op_tan: SET(tan(A)); NEXT;
  op_exp: SET(exp(A)); NEXT;
  op_log: SET(log(A)); NEXT;
  op_sqrt: SET(sqrt(A)); NEXT;
  op_fabs: SET(fabs(A)); NEXT;
  op_sign: SET(pb_sign(A)); NEXT;
  op_inv: SET(1. / A); NEXT;
  op_assign: SET(A); NEXT;
  op_not: SET(!A); NEXT;
  op_bad: return 1;
#undef NEXT
#undef SET
#undef A
#undef B
}

static int pb_call(const long long* F, const double** arg, double** res, long long* iw, double* w) {
  if (F[PB_F_FN]) return ADDR(pb_casadi_fn, F[PB_F_FN])(arg, res, iw, w, 0);
  return pb_interpret(F, arg, res, w);
}

int pb_batch(const long long* F, long long n, const double* const* ins, const long long* strides, double* out) {
  long long iw[F[PB_F_SZ_IW] + 1];
  double w[F[PB_F_SZ_W] + 1];
  const double* arg[F[PB_F_SZ_ARG] + 1];
  double* res[F[PB_F_SZ_RES] + 1];
  const long long n_out = F[PB_F_NNZ_OUT];
  long long i, j;
  for (j = 0; j < F[PB_F_SZ_RES]; ++j) res[j] = 0;
  for (i = 0; i < n; ++i) {
    for (j = 0; j < F[PB_F_SZ_ARG]; ++j) arg[j] = ins[j] + i * strides[j];
    res[0] = out + i * n_out;
    if (pb_call(F, arg, res, iw, w)) return 1;
  }
  return 0;
}

static int pb_rk4(const long long* F, const double* x, const double* u, const double* p, double h, double* xo,
                  long long* iw, double* w) {
  const double* arg[F[PB_F_SZ_ARG] + 1];
  double* res[F[PB_F_SZ_RES] + 1];
  long long j;
  for (j = 4; j < F[PB_F_SZ_ARG]; ++j) arg[j] = 0;
  for (j = 1; j < F[PB_F_SZ_RES]; ++j) res[j] = 0;
  arg[0] = x; arg[1] = u; arg[2] = p; arg[3] = &h; res[0] = xo;
  return pb_call(F, arg, res, iw, w);
}

/* Advance x by reps RK4 steps of length h with u held, into xo. A step that crosses the
   switching surface |x[gx]| = p[gp] is split at the crossing, located by the Illinois
   method on the RK4 step length, so no RK4 step integrates across the kink of the
   bumper force. */
static int pb_advance(const long long* F, const double* x, const double* u, const double* p, double h,
                      long long reps, double* xo, long long* iw, double* w) {
  const long long nx = F[PB_F_NNZ_OUT], gx = F[PB_F_GUARD_STATE], gp = F[PB_F_GUARD_PARAM];
  double xa[nx], xb[nx], xc[nx];
  long long r, e, it, side;
  for (e = 0; e < nx; ++e) xa[e] = x[e];
  for (r = 0; r < reps; ++r) {
    double g0, g1;
    if (pb_rk4(F, xa, u, p, h, xb, iw, w)) return 1;
    g0 = fabs(xa[gx]) - p[gp];
    g1 = fabs(xb[gx]) - p[gp];
    if ((g0 > 0) != (g1 > 0) && g0 != 0) {
      double a = 0, ga = g0, b = h, gb = g1, c = h, gc;
      /* First guess: the root of the cubic Hermite interpolant of theta on [0, h] built
         from theta and theta_dot (x[gx], x[gx + 1]) at both ends, by Newton from the
         secant; then Illinois on full RK4 steps keeps the bracket. */
      double ta = xa[gx], tb = xb[gx], da = h * xa[gx + 1], db = h * xb[gx + 1];
      double target = (fabs(tb) > p[gp]) ? copysign(p[gp], tb) : copysign(p[gp], ta);
      double tau = g0 / (g0 - g1), hc = 0;
      for (it = 0; it < 4; ++it) {
        double t2 = tau * tau, t3 = t2 * tau;
        double hv = (2 * t3 - 3 * t2 + 1) * ta + (t3 - 2 * t2 + tau) * da + (-2 * t3 + 3 * t2) * tb + (t3 - t2) * db;
        double dv = (6 * t2 - 6 * tau) * ta + (3 * t2 - 4 * tau + 1) * da + (-6 * t2 + 6 * tau) * tb + (3 * t2 - 2 * tau) * db;
        if (!(dv != 0)) break;
        tau -= (hv - target) / dv;
      }
      if (tau > 0 && tau < 1) hc = tau * h;
      side = 0;
      for (it = 0; it < 60; ++it) {
        c = (it == 0 && hc > 0) ? hc : (a * gb - b * ga) / (gb - ga);
        if (!(c > a && c < b)) c = 0.5 * (a + b);
        if (pb_rk4(F, xa, u, p, c, xc, iw, w)) return 1;
        gc = fabs(xc[gx]) - p[gp];
        if (fabs(gc) <= PB_SURFACE_TOL || b - a <= 1e-15 * h) break;
        if ((gc > 0) == (gb > 0)) { b = c; gb = gc; if (side == -1) ga *= 0.5; side = -1; }
        else { a = c; ga = gc; if (side == 1) gb *= 0.5; side = 1; }
      }
      /* xc is the state at the last c tried: on the surface within the tolerance */
      if (pb_rk4(F, xc, u, p, h - c, xb, iw, w)) return 1;
    }
    for (e = 0; e < nx; ++e) xa[e] = xb[e];
  }
  for (e = 0; e < nx; ++e) xo[e] = xa[e];
  return 0;
}

int pb_step(const long long* F, long long n, long long reps, const double* const* ins, const long long* strides,
            double* out) {
  long long iw[F[PB_F_SZ_IW] + 1];
  double w[F[PB_F_SZ_W] + 1];
  const long long nx = F[PB_F_NNZ_OUT];
  long long i;
  for (i = 0; i < n; ++i) {
    if (pb_advance(F, ins[0] + i * strides[0], ins[1] + i * strides[1], ins[2] + i * strides[2], ins[3][0], reps,
                   out + i * nx, iw, w)) return 1;
  }
  return 0;
}

int pb_loop(long long n, long long T, long long reps, double h, const double* x0, const double* c0,
            const double* loop, const double* noise, const double* p, long long p_stride, double* ret, double* trace,
            double* utrace, double* cfinal, double* rejected) {
  const long long* L = (const long long*)(const void*)loop;
  const long long* S = ADDR(const long long*, L[PB_L_STEP]);
  const long long* C = ADDR(const long long*, L[PB_L_CONTROLLER]);
  const double* theta = ADDR(const double*, L[PB_L_THETA]);
  const long long nx = S[PB_F_NNZ_OUT], nu = C[PB_F_NNZ_OUT];
  const long long nth = L[PB_L_N_THETA], nn = L[PB_L_N_NOISE], nc = L[PB_L_N_MEMORY];
  long long iw_s[S[PB_F_SZ_IW] + 1];
  double w_s[S[PB_F_SZ_W] + 1];
  long long iw[C[PB_F_SZ_IW] + 1];
  double w[C[PB_F_SZ_W] + 1];
  const double* arg[C[PB_F_SZ_ARG] + 1];
  double* res[C[PB_F_SZ_RES] + 1];
  double x[nx], xn[nx], c[nc + 1], cn[nc + 1], u[nu], r;
  long long i, t, e, j, finite;
  for (j = 4; j < C[PB_F_SZ_ARG]; ++j) arg[j] = 0;
  for (j = 3; j < C[PB_F_SZ_RES]; ++j) res[j] = 0;
  for (i = 0; i < n; ++i) {
    const double* pr = p + i * p_stride;
    for (e = 0; e < nx; ++e) x[e] = x0[i * nx + e];
    for (e = 0; e < nc; ++e) c[e] = c0[i * nc + e];
    ret[i] = 0;
    rejected[i] = 0;
    for (t = 0; t < T; ++t) {
      arg[0] = x; arg[1] = noise + (i * T + t) * nn; arg[2] = c; arg[3] = theta + i * nth;
      res[0] = u; res[1] = cn; res[2] = &r;
      if (pb_call(C, arg, res, iw, w)) return 1;
      ret[i] += r;
      if (pb_advance(S, x, u, pr, h, reps, xn, iw_s, w_s)) return 1;
      finite = 1;
      for (e = 0; e < nx; ++e) if (!isfinite(xn[e])) finite = 0;
      if (finite) for (e = 0; e < nx; ++e) x[e] = xn[e];
      else rejected[i] += 1;
      for (e = 0; e < nc; ++e) c[e] = cn[e];
      for (e = 0; e < nx; ++e) trace[(i * T + t) * nx + e] = x[e];
      for (e = 0; e < nu; ++e) utrace[(i * T + t) * nu + e] = u[e];
    }
    for (e = 0; e < nc; ++e) cfinal[i * nc + e] = c[e];
  }
  return 0;
}
