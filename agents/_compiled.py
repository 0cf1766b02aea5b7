"""Batch evaluation backends for the casadi-derived model functions.

Two backends evaluate the same casadi expression graphs over a batch of rows:

* ``compiled``: casadi's C code generator writes the functions; a short C wrapper
  (written here) loops over the rows and over RK4 substeps; the system C compiler
  (``$CC``, else ``cc``/``gcc``) builds a shared library, cached under
  ``$PHONEBOTS_CACHE_DIR`` (default ``~/.cache/phonebots``) by a hash of the source and
  the compiler command, and ``ctypes`` calls it with numpy buffers. One call advances the
  whole batch, so the Python cost per step is a few microseconds.
* ``numpy``: the same expression graphs replayed instruction by instruction as
  vectorized numpy operations over the batch (:class:`NumpyBackend`); no compiler needed.

:mod:`agents.backend` is the one switch (``PHONEBOTS_BACKEND``, or ``backend.use`` in a
process): ``auto`` (default: compiled when a compiler works), ``compiled`` (fail loudly
without a compiler) or ``numpy``. The C is compiled without
``-ffast-math`` or machine-specific flags, so every row's arithmetic is the same whatever
the batch size or its position in the batch.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from agents import backend as backend_switch
from agents.params import PARAM_NAMES

__all__ = ["backend", "CompiledBackend", "NumpyBackend", "compile_source", "optional_library", "kernel_library",
           "header_signatures", "KERNEL_WARNINGS"]

#: The bumper's switching surface |x[GUARD_STATE_INDEX]| = p[GUARD_PARAM_INDEX]
#: (|theta| = theta_0): integration steps are split where a trajectory crosses it.
GUARD_STATE_INDEX = 2
GUARD_PARAM_INDEX = PARAM_NAMES.index("bumper_angle_rad")

#: How close to the switching surface (rad) a split step must land.
SURFACE_TOL = 1e-12

_FLAGS = ["-O3", "-fPIC", "-shared", "-fno-fast-math", "-ffp-contract=off"]

_WRAPPER = """
/* phonebots batch wrapper: row i of each input starts at ins[j] + i * strides[j]. */
CASADI_SYMBOL_EXPORT int pb_batch_{name}(casadi_int n, casadi_int reps,
        const casadi_real** ins, const casadi_int* strides, casadi_real* out) {{
  casadi_int iw[{sz_iw} + 1];
  casadi_real w[{sz_w} + 1];
  const casadi_real* arg[{sz_arg} + 1];
  casadi_real* res[{sz_res} + 1];
  casadi_int i, j;
  (void)reps;
  for (i = 0; i < n; ++i) {{
    for (j = 0; j < {n_in}; ++j) arg[j] = ins[j] + i * strides[j];
    res[0] = out + i * {n_out};
    if ({name}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""

# The RK4 step with substeps and the bumper's switching surface |x[GX]| = p[GP]: a
# substep that crosses it is split at the crossing, located by the Illinois method on
# the RK4 step length, so no RK4 step integrates across the kink of the bumper force.
_STEP_WRAPPER = """
#define PB_SURFACE_TOL {surface_tol!r}  /* rad: how close to |theta| = theta_0 a split lands */
static int pb_rk4_{name}(const casadi_real* x, const casadi_real* u, const casadi_real* p,
        casadi_real h, casadi_real* xo, casadi_int* iw, casadi_real* w) {{
  const casadi_real* arg[{sz_arg} + 1];
  casadi_real* res[{sz_res} + 1];
  arg[0] = x; arg[1] = u; arg[2] = p; arg[3] = &h; res[0] = xo;
  return {name}(arg, res, iw, w, 0);
}}

/* Advance x by reps RK4 steps of length h with u held, into xo (may alias nothing). */
static int pb_advance_{name}(const casadi_real* x, const casadi_real* u, const casadi_real* p,
        casadi_real h, casadi_int reps, casadi_real* xo, casadi_int* iw, casadi_real* w) {{
  casadi_real xa[{n_out}], xb[{n_out}], xc[{n_out}];
  casadi_int r, e, it, side;
  for (e = 0; e < {n_out}; ++e) xa[e] = x[e];
  for (r = 0; r < reps; ++r) {{
    casadi_real g0, g1;
    if (pb_rk4_{name}(xa, u, p, h, xb, iw, w)) return 1;
    g0 = fabs(xa[{gx}]) - p[{gp}];
    g1 = fabs(xb[{gx}]) - p[{gp}];
    if ((g0 > 0) != (g1 > 0) && g0 != 0) {{
      casadi_real a = 0, ga = g0, b = h, gb = g1, c = h, gc;
      /* First guess: the root of the cubic Hermite interpolant of theta on [0, h] built
         from theta and theta_dot (x[{gx}], x[{gx} + 1]) at both ends, by Newton from the
         secant; then Illinois on full RK4 steps keeps the bracket. */
      casadi_real ta = xa[{gx}], tb = xb[{gx}], da = h * xa[{gx} + 1], db = h * xb[{gx} + 1];
      casadi_real target = (fabs(tb) > p[{gp}]) ? copysign(p[{gp}], tb) : copysign(p[{gp}], ta);
      casadi_real tau = g0 / (g0 - g1), hc = 0;
      for (it = 0; it < 4; ++it) {{
        casadi_real t2 = tau * tau, t3 = t2 * tau;
        casadi_real hv = (2 * t3 - 3 * t2 + 1) * ta + (t3 - 2 * t2 + tau) * da + (-2 * t3 + 3 * t2) * tb + (t3 - t2) * db;
        casadi_real dv = (6 * t2 - 6 * tau) * ta + (3 * t2 - 4 * tau + 1) * da + (-6 * t2 + 6 * tau) * tb + (3 * t2 - 2 * tau) * db;
        if (!(dv != 0)) break;
        tau -= (hv - target) / dv;
      }}
      if (tau > 0 && tau < 1) hc = tau * h;
      side = 0;
      for (it = 0; it < 60; ++it) {{
        c = (it == 0 && hc > 0) ? hc : (a * gb - b * ga) / (gb - ga);
        if (!(c > a && c < b)) c = 0.5 * (a + b);
        if (pb_rk4_{name}(xa, u, p, c, xc, iw, w)) return 1;
        gc = fabs(xc[{gx}]) - p[{gp}];
        if (fabs(gc) <= PB_SURFACE_TOL || b - a <= 1e-15 * h) break;
        if ((gc > 0) == (gb > 0)) {{ b = c; gb = gc; if (side == -1) ga *= 0.5; side = -1; }}
        else {{ a = c; ga = gc; if (side == 1) gb *= 0.5; side = 1; }}
      }}
      /* xc is the state at the last c tried: on the surface within the tolerance */
      if (pb_rk4_{name}(xc, u, p, h - c, xb, iw, w)) return 1;
    }}
    for (e = 0; e < {n_out}; ++e) xa[e] = xb[e];
  }}
  for (e = 0; e < {n_out}; ++e) xo[e] = xa[e];
  return 0;
}}

CASADI_SYMBOL_EXPORT int pb_batch_{name}(casadi_int n, casadi_int reps,
        const casadi_real** ins, const casadi_int* strides, casadi_real* out) {{
  casadi_int iw[{sz_iw} + 1];
  casadi_real w[{sz_w} + 1];
  casadi_int i;
  for (i = 0; i < n; ++i) {{
    if (pb_advance_{name}(ins[0] + i * strides[0], ins[1] + i * strides[1], ins[2] + i * strides[2],
                          ins[3][0], reps, out + i * {n_out}, iw, w)) return 1;
  }}
  return 0;
}}
"""

# The closed loop of a controller function ctrl(x, noise, c, theta) -> (u, c_next, r):
# per row and control period, the controller sees the true state and this period's
# noise row, its reward r is summed, and the model advances by pb_advance; a state
# that turns non-finite is not taken (the robot keeps its last finite state).
_LOOP_WRAPPER = """
CASADI_SYMBOL_EXPORT int pb_loop_{name}(casadi_int n, casadi_int T, casadi_int reps, casadi_real h,
        const casadi_real* x0, const casadi_real* c0, const casadi_real* theta, const casadi_real* noise,
        const casadi_real* p, casadi_int p_stride, casadi_real* ret, casadi_real* trace, casadi_real* utrace,
        casadi_real* cfinal, casadi_real* rejected) {{
  casadi_int iw_s[{step_iw} + 1];
  casadi_real w_s[{step_w} + 1];
  casadi_int iw[{sz_iw} + 1];
  casadi_real w[{sz_w} + 1];
  const casadi_real* arg[{sz_arg} + 1];
  casadi_real* res[{sz_res} + 1];
  casadi_real x[{nx}], xn[{nx}], c[{nc} + 1], cn[{nc} + 1], u[{nu}], r;
  casadi_int i, t, e, finite;
  for (i = 0; i < n; ++i) {{
    const casadi_real* pr = p + i * p_stride;
    for (e = 0; e < {nx}; ++e) x[e] = x0[i * {nx} + e];
    for (e = 0; e < {nc}; ++e) c[e] = c0[i * {nc} + e];
    ret[i] = 0;
    rejected[i] = 0;
    for (t = 0; t < T; ++t) {{
      arg[0] = x; arg[1] = noise + (i * T + t) * {nn}; arg[2] = c; arg[3] = theta + i * {nth};
      res[0] = u; res[1] = cn; res[2] = &r;
      if ({name}(arg, res, iw, w, 0)) return 1;
      ret[i] += r;
      if (pb_advance_{step}(x, u, pr, h, reps, xn, iw_s, w_s)) return 1;
      finite = 1;
      for (e = 0; e < {nx}; ++e) if (!isfinite(xn[e])) finite = 0;
      if (finite) for (e = 0; e < {nx}; ++e) x[e] = xn[e];
      else rejected[i] += 1;
      for (e = 0; e < {nc}; ++e) c[e] = cn[e];
      for (e = 0; e < {nx}; ++e) trace[(i * T + t) * {nx} + e] = x[e];
      for (e = 0; e < {nu}; ++e) utrace[(i * T + t) * {nu} + e] = u[e];
    }}
    for (e = 0; e < {nc}; ++e) cfinal[i * {nc} + e] = c[e];
  }}
  return 0;
}}
"""


def _cache_dir() -> Path:
    root = os.environ.get("PHONEBOTS_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "phonebots"


def _compiler() -> str | None:
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


_BINARY = {
    "OP_ADD": np.add,
    "OP_SUB": np.subtract,
    "OP_MUL": np.multiply,
    "OP_DIV": np.divide,
    "OP_FMAX": np.fmax,
    "OP_FMIN": np.fmin,
    "OP_POW": np.power,
    "OP_ATAN2": np.arctan2,
    "OP_LT": lambda a, b: (a < b).astype(float),
    "OP_LE": lambda a, b: (a <= b).astype(float),
    "OP_EQ": lambda a, b: (a == b).astype(float),
    "OP_NE": lambda a, b: (a != b).astype(float),
    "OP_IF_ELSE_ZERO": lambda c, x: np.where(c != 0, x, 0.0),
}
_UNARY = {
    "OP_NEG": np.negative,
    "OP_SQ": lambda a: a * a,
    "OP_TWICE": lambda a: 2.0 * a,
    "OP_SIN": np.sin,
    "OP_COS": np.cos,
    "OP_TAN": np.tan,
    "OP_EXP": np.exp,
    "OP_LOG": np.log,
    "OP_SQRT": np.sqrt,
    "OP_FABS": np.abs,
    "OP_SIGN": np.sign,
    "OP_INV": lambda a: 1.0 / a,
    "OP_ASSIGN": lambda a: a,
    "OP_NOT": lambda a: (a == 0).astype(float),
}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


class _NumpyProgram:
    """A casadi SX function replayed instruction by instruction on numpy columns.

    Every instruction of the function's algorithm becomes one vectorized numpy
    operation over the batch, in casadi's order, so a batch of n rows costs one pass
    of ~hundreds of numpy calls instead of n interpreted evaluations.
    """

    def __init__(self, fn: ca.Function) -> None:
        self.n_work = fn.sz_w()
        self.n_out = [fn.nnz_out(i) for i in range(fn.n_out())]
        prog = []
        for k in range(fn.n_instructions()):
            name = _OP_NAMES[fn.instruction_id(k)]
            ins, outs = fn.instruction_input(k), fn.instruction_output(k)
            if name == "OP_CONST":
                prog.append(("const", outs[0], fn.instruction_constant(k)))
            elif name == "OP_INPUT":
                prog.append(("input", outs[0], ins[0], ins[1]))
            elif name == "OP_OUTPUT":
                prog.append(("output", outs[0], outs[1], ins[0]))
            elif name in _BINARY:
                prog.append(("binary", outs[0], _BINARY[name], ins[0], ins[1]))
            elif name in _UNARY:
                prog.append(("unary", outs[0], _UNARY[name], ins[0]))
            else:
                raise RuntimeError(f"numpy backend: casadi operation {name} is not supported")
        self.prog = prog

    def __call__(self, args: list[np.ndarray], n: int) -> np.ndarray:
        """``args``: input arrays of shape (n or 1, nnz_i); returns output 0, (n, nnz)."""
        return self.outputs(args, n)[0]

    def outputs(self, args: list[np.ndarray], n: int) -> list[np.ndarray]:
        """Every output, each of shape (n, nnz_k)."""
        w: list = [None] * self.n_work
        outs = [np.empty((n, k)) for k in self.n_out]
        for ins in self.prog:
            kind = ins[0]
            if kind == "binary":
                w[ins[1]] = ins[2](w[ins[3]], w[ins[4]])
            elif kind == "unary":
                w[ins[1]] = ins[2](w[ins[3]])
            elif kind == "input":
                w[ins[1]] = args[ins[2]][:, ins[3]]
            elif kind == "const":
                w[ins[1]] = ins[2]
            else:  # output
                outs[ins[1]][:, ins[2]] = w[ins[3]]
        return outs


class NumpyBackend:
    """Evaluate with numpy by replaying casadi's instruction list; no compiler needed."""

    name = "numpy"

    def __init__(self, functions: dict[str, ca.Function]) -> None:
        self.functions = functions
        self._prog = {key: _NumpyProgram(fn) for key, fn in functions.items()}

    def call(self, fname: str, x: np.ndarray, u: np.ndarray | None, p: np.ndarray) -> np.ndarray:
        args = [x] + ([u] if u is not None else []) + [p]
        return self._prog[fname](args, len(x))

    def step(self, x, u, p, h: float, substeps: int) -> np.ndarray:
        """Same algorithm as the C wrapper: RK4 substeps split at the bumper surface."""
        n = len(x)
        prog = self._prog["step"]

        def rk4(xa: np.ndarray, uu: np.ndarray, pp: np.ndarray, dt: np.ndarray) -> np.ndarray:
            return prog([xa, uu, pp, dt.reshape(-1, 1)], len(xa))

        theta0 = np.broadcast_to(p[:, GUARD_PARAM_INDEX], (n,))
        hv = np.full(n, h)
        xa = np.array(x, dtype=float)
        for _ in range(substeps):
            xb = rk4(xa, u, p, hv)
            g0 = np.abs(xa[:, GUARD_STATE_INDEX]) - theta0
            g1 = np.abs(xb[:, GUARD_STATE_INDEX]) - theta0
            rows = np.flatnonzero(((g0 > 0) != (g1 > 0)) & (g0 != 0))
            if rows.size:
                pr = p[rows] if len(p) == n else p
                xb[rows] = self._split(rk4, xa[rows], xb[rows], u[rows], pr, theta0[rows], g0[rows], g1[rows], h)
            xa = xb
        return xa

    def bind_loop(self, x0, c0, theta, noise, p, h: float, substeps: int):
        """As :meth:`CompiledBackend.bind_loop`, with numpy."""

        def run():
            return self.closed_loop(x0, c0, theta, noise, p, h, substeps)

        return run

    def closed_loop(self, x0, c0, theta, noise, p, h: float, substeps: int):
        """Same algorithm as the C closed loop (``_LOOP_WRAPPER``), one period at a time."""
        n, T = noise.shape[0], noise.shape[1]
        prog = self._prog["loop"]
        x, c = np.array(x0, dtype=float), np.array(c0, dtype=float)
        ret = np.zeros(n)
        trace = np.empty((n, T, x.shape[1]))
        utrace = np.empty((n, T, self.functions["step"].nnz_in(1)))
        rejected = np.zeros(n)
        for t in range(T):
            u, c_next, r = prog.outputs([x, noise[:, t], c, theta], n)
            ret += r[:, 0]
            with np.errstate(all="ignore"):
                xn = self.step(x, u, p, h, substeps)
            finite = np.all(np.isfinite(xn), axis=1)
            rejected += ~finite
            x = np.where(finite[:, None], xn, x)
            c = c_next
            trace[:, t], utrace[:, t] = x, u
        return ret, trace, utrace, c, rejected

    @staticmethod
    def _split(rk4, xa, xb, u, p, theta0, g0, g1, h):
        """The C wrapper's split, row-wise: the Hermite first guess, Illinois on RK4 to
        within ``SURFACE_TOL`` of the surface, then RK4 from there on to ``h``."""
        m = len(xa)
        gx = GUARD_STATE_INDEX
        ta, tb, da, db = xa[:, gx], xb[:, gx], h * xa[:, gx + 1], h * xb[:, gx + 1]
        target = np.where(np.abs(tb) > theta0, np.copysign(theta0, tb), np.copysign(theta0, ta))
        with np.errstate(all="ignore"):
            tau = g0 / (g0 - g1)
            newton = np.ones(m, dtype=bool)
            for _ in range(4):
                t2 = tau * tau
                t3 = t2 * tau
                hv = (2 * t3 - 3 * t2 + 1) * ta + (t3 - 2 * t2 + tau) * da + (-2 * t3 + 3 * t2) * tb + (t3 - t2) * db
                dv = (
                    (6 * t2 - 6 * tau) * ta
                    + (3 * t2 - 4 * tau + 1) * da
                    + (-6 * t2 + 6 * tau) * tb
                    + (3 * t2 - 2 * tau) * db
                )
                newton &= dv != 0
                tau = np.where(newton, tau - (hv - target) / np.where(newton, dv, 1.0), tau)
        hc = np.where((tau > 0) & (tau < 1), tau * h, 0.0)
        a, ga = np.zeros(m), g0.copy()
        b, gb = np.full(m, h), g1.copy()
        c = np.full(m, h)
        xc = np.empty_like(xa)
        side = np.zeros(m)
        active = np.ones(m, dtype=bool)
        for it in range(60):
            if not active.any():
                break
            cand = (a * gb - b * ga) / np.where(active, gb - ga, 1.0)
            if it == 0:
                cand = np.where(hc > 0, hc, cand)
            cand = np.where((cand > a) & (cand < b), cand, 0.5 * (a + b))
            c = np.where(active, cand, c)
            rows = np.flatnonzero(active)
            pr = p[rows] if len(p) == m else p
            xc[rows] = rk4(xa[rows], u[rows], pr, c[rows])
            gc = np.abs(xc[:, GUARD_STATE_INDEX]) - theta0
            done = active & ((np.abs(gc) <= SURFACE_TOL) | (b - a <= 1e-15 * h))
            upd = active & ~done
            same = (gc > 0) == (gb > 0)
            lo, hi = upd & ~same, upd & same
            ga = np.where(hi & (side == -1), ga * 0.5, ga)
            gb = np.where(lo & (side == 1), gb * 0.5, gb)
            b, gb = np.where(hi, c, b), np.where(hi, gc, gb)
            a, ga = np.where(lo, c, a), np.where(lo, gc, ga)
            side = np.where(hi, -1.0, np.where(lo, 1.0, side))
            active = upd
        return rk4(xc, u, p, h - c)


class CompiledBackend:
    """Evaluate through a C library generated by casadi and built here."""

    name = "compiled"

    def __init__(self, functions: dict[str, ca.Function], library: Path) -> None:
        self.functions = functions
        self.library = library
        self._lib = ctypes.CDLL(str(library))
        self._fn = {}
        self._n_out = {}
        for key, fn in functions.items():
            if key == "loop":
                self._loop = getattr(self._lib, f"pb_loop_{fn.name()}")
                self._loop.restype = ctypes.c_int
                i64, dbl, ptr = ctypes.c_longlong, ctypes.c_double, ctypes.c_void_p
                self._loop.argtypes = [i64, i64, i64, dbl, ptr, ptr, ptr, ptr, ptr, i64, ptr, ptr, ptr, ptr, ptr]
                continue
            c_fn = getattr(self._lib, f"pb_batch_{fn.name()}")
            c_fn.restype = ctypes.c_int
            c_fn.argtypes = [
                ctypes.c_longlong,
                ctypes.c_longlong,
                ctypes.POINTER(ctypes.c_void_p),
                ctypes.POINTER(ctypes.c_longlong),
                ctypes.c_void_p,
            ]
            self._fn[key] = c_fn
            self._n_out[key] = fn.nnz_out(0)

    def _run(self, key: str, n: int, reps: int, inputs: list[np.ndarray]) -> np.ndarray:
        out = np.empty((n, self._n_out[key]))
        ptrs = (ctypes.c_void_p * len(inputs))(*[a.ctypes.data for a in inputs])
        strides = (ctypes.c_longlong * len(inputs))(
            *[0 if a.shape[0] == 1 and n != 1 else (a.shape[1] if a.ndim == 2 else 0) for a in inputs]
        )
        if self._fn[key](n, reps, ptrs, strides, out.ctypes.data):
            raise RuntimeError(f"compiled model function {key!r} failed")
        return out

    def call(self, fname: str, x: np.ndarray, u: np.ndarray | None, p: np.ndarray) -> np.ndarray:
        inputs = [x] + ([u] if u is not None else []) + [p]
        return self._run(fname, len(x), 1, inputs)

    def step(self, x, u, p, h: float, substeps: int) -> np.ndarray:
        h_arr = np.array([h], dtype=float)
        return self._run("step", len(x), substeps, [x, u, p, h_arr])

    def bind_loop(self, x0, c0, theta, noise, p, h: float, substeps: int):
        """A zero-argument callable that runs the closed loop on these persistent arrays
        (read again at every call) and returns views of persistent result arrays
        ``(returns, states, inputs, memory, rejected)``: for a caller that steps the same
        buffers many times. The arrays must stay alive and C-contiguous float64."""
        n, T = noise.shape[0], noise.shape[1]
        nx, nu = x0.shape[1], self.functions["step"].nnz_in(1)
        for a in (x0, c0, theta, noise, p):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("bind_loop needs C-contiguous float64 arrays")
        ret, trace, utrace = np.empty(n), np.empty((n, T, nx)), np.empty((n, T, nu))
        cfinal, rejected = np.empty((n, max(c0.shape[1], 1))), np.empty(n)
        p_stride = 0 if p.shape[0] == 1 else p.shape[1]
        args = (
            n,
            T,
            substeps,
            h,
            *[a.ctypes.data for a in (x0, c0, theta, noise, p)],
            p_stride,
            *[a.ctypes.data for a in (ret, trace, utrace, cfinal, rejected)],
        )
        fn, keep = self._loop, (x0, c0, theta, noise, p)
        out = (ret, trace, utrace, cfinal[:, : c0.shape[1]], rejected)

        def run():
            if fn(*args):
                raise RuntimeError("compiled closed loop failed")
            return out

        run.keep = keep  # the buffers live as long as the callable
        # for compiled callers: the loop's address, its integer arguments (n, T, substeps,
        # p_stride), h, and its ten array addresses (x0, c0, theta, noise, p, returns,
        # states, inputs, memory, rejected)
        run.c_loop = (
            ctypes.cast(fn, ctypes.c_void_p).value,
            np.array([n, T, substeps, p_stride], dtype=np.int64),
            float(h),
            np.array(list(args[4:9]) + list(args[10:15]), dtype=np.uint64),
        )
        return run

    def closed_loop(self, x0, c0, theta, noise, p, h: float, substeps: int):
        """The whole closed loop in one C call; see ``_LOOP_WRAPPER``."""
        n, T = noise.shape[0], noise.shape[1]
        nx, nu = x0.shape[1], self.functions["step"].nnz_in(1)
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (x0, c0, theta, noise, p)]
        ret, trace, utrace = np.empty(n), np.empty((n, T, nx)), np.empty((n, T, nu))
        cfinal, rejected = np.empty((n, max(c0.shape[1], 1))), np.empty(n)
        p_stride = 0 if arrays[4].shape[0] == 1 else arrays[4].shape[1]
        rc = self._loop(
            n,
            T,
            substeps,
            h,
            *[a.ctypes.data for a in arrays[:5]],
            p_stride,
            ret.ctypes.data,
            trace.ctypes.data,
            utrace.ctypes.data,
            cfinal.ctypes.data,
            rejected.ctypes.data,
        )
        if rc:
            raise RuntimeError("compiled closed loop failed")
        return ret, trace, utrace, cfinal[:, : c0.shape[1]], rejected


def _source(functions: dict[str, ca.Function]) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("pb_model.c", {"with_header": False})
        for fn in functions.values():
            cg.add(fn)
        path = Path(tmp) / "pb_model.c"
        cg.generate(tmp + os.sep)
        code = path.read_text()
    code += "\n#include <math.h>\n"
    step = functions["step"]
    for key, fn in functions.items():
        template = {"step": _STEP_WRAPPER, "loop": _LOOP_WRAPPER}.get(key, _WRAPPER)
        code += template.format(
            name=fn.name(),
            sz_iw=fn.sz_iw(),
            sz_w=fn.sz_w(),
            sz_arg=fn.sz_arg(),
            sz_res=fn.sz_res(),
            n_out=fn.nnz_out(0),
            n_in=fn.n_in(),
            gx=GUARD_STATE_INDEX,
            gp=GUARD_PARAM_INDEX,
            surface_tol=SURFACE_TOL,
            step=step.name(),
            step_iw=step.sz_iw(),
            step_w=step.sz_w(),
            nx=step.nnz_out(0),
            nu=step.nnz_in(1),
            nn=fn.nnz_in(1) if key == "loop" else 0,
            nc=fn.nnz_in(2) if key == "loop" else 0,
            nth=fn.nnz_in(3) if key == "loop" else 0,
        )
    return code


#: the compiler's warnings for each kernel built with ``warn=True`` in this process
#: (empty text: none); tests assert every kernel builds without one
KERNEL_WARNINGS: dict[str, str] = {}

_WARN = ["-Wall", "-Wextra"]


def compile_source(code: str, stem: str, warn: bool = False) -> Path:
    """Compile C source into a shared library (or find it in the cache); its path.
    ``warn``: build with ``-Wall -Wextra`` and keep what the compiler says in
    :data:`KERNEL_WARNINGS` (the casadi-generated model code is built without them)."""
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, cc, gcc, clang)")
    flags = _FLAGS + (_WARN if warn else [])
    digest = hashlib.sha256((code + cc + " ".join(flags) + ca.__version__).encode()).hexdigest()[:16]
    cache = _cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    lib = cache / f"{stem}_{digest}.so"
    said = cache / f"{stem}_{digest}.warnings"
    if lib.exists():
        if warn:
            KERNEL_WARNINGS[stem] = said.read_text() if said.exists() else ""
        return lib
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        src = Path(tmp) / f"{stem}.c"
        src.write_text(code)
        tmp_lib = Path(tmp) / lib.name
        proc = subprocess.run([cc, *flags, "-o", str(tmp_lib), str(src), "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"C compiler failed: {proc.stderr.strip()[:2000]}")
        if warn:
            KERNEL_WARNINGS[stem] = proc.stderr.strip()
            said.write_text(proc.stderr.strip())
        os.replace(tmp_lib, lib)  # atomic: concurrent builders agree on the result
    return lib


_C_TYPES = {"void": None, "int": ctypes.c_int, "long": ctypes.c_long, "long long": ctypes.c_longlong,
            "double": ctypes.c_double}  # fmt: skip
_PROTOTYPE = re.compile(r"^(\w[\w ]*?)\s+(pb_\w+)\s*\(([^)]*)\)\s*;", re.M)


def header_signatures(header: str) -> dict[str, tuple]:
    """ctypes ``(restype, argtypes)`` of every ``pb_*`` prototype in a kernel header:
    pointers are addresses (``c_void_p``), scalars ``int``, ``long``, ``long long`` or
    ``double``; anything else is an error, so a prototype and its call cannot drift."""
    text = re.sub(r"/\*.*?\*/", " ", header, flags=re.S)
    text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))
    out = {}
    for m in _PROTOTYPE.finditer(" ".join(text.split()).replace("; ", ";\n")):
        ret, name, args = m.group(1).strip(), m.group(2), m.group(3)

        def ctype(decl: str, where: str):
            decl = " ".join(decl.replace("const ", " ").split())
            if "*" in decl:
                return ctypes.c_void_p
            base = decl.rsplit(" ", 1)[0] if where == "argument" else decl
            if base not in _C_TYPES:
                raise ValueError(f"{name}: unsupported {where} type {base!r} in the header")
            return _C_TYPES[base]

        out[name] = (ctype(ret, "return"), [ctype(a, "argument") for a in args.split(",") if a.strip() != "void"])
    declared = set(re.findall(r"\b(pb_\w+)\s*\(", text))
    if declared != set(out):  # e.g. a pointer return type, which the pattern does not read
        raise ValueError(f"unsupported prototypes in the header: {', '.join(sorted(declared - set(out)))}")
    return out


def kernel_library(folder: Path, name: str, what: str):
    """The kernel ``folder/name.c`` (which includes ``name.h``) compiled with warnings on,
    its functions declared from the header's prototypes; None as for
    :func:`optional_library` (no compiler, or ``PHONEBOTS_BACKEND=numpy``)."""
    header = (folder / f"{name}.h").read_text()
    source = (folder / f"{name}.c").read_text().replace(f'#include "{name}.h"', header)
    return optional_library(source, f"pb_{name}", header_signatures(header), what, warn=True)


def build_library(functions: dict[str, ca.Function]) -> Path:
    """Generate, compile (or find in the cache) and return the model library's path."""
    return compile_source(_source(functions), "pb_model")


_OPTIONAL: dict[str, object] = {}


def optional_library(source: str, stem: str, signatures: dict, what: str, warn: bool = False):
    """A C helper library compiled from ``source`` (cached as :func:`compile_source`
    does), its functions declared by ``signatures`` (name: (restype, argtypes)), or
    None when the numpy path is to run: under :func:`agents.backend.use` ``numpy`` (or
    ``PHONEBOTS_BACKEND=numpy``), or when no compiler works (said once, see
    :func:`agents.backend.unavailable`). Built once per ``stem`` and process."""
    if not backend_switch.compiled_allowed():
        return None
    if stem not in _OPTIONAL:
        try:
            lib = ctypes.CDLL(str(compile_source(source, stem, warn=warn)))
            for name, (restype, argtypes) in signatures.items():
                fn = getattr(lib, name)
                fn.restype, fn.argtypes = restype, argtypes
            _OPTIONAL[stem] = lib
        except (RuntimeError, OSError) as exc:
            _OPTIONAL[stem] = exc
    lib = _OPTIONAL[stem]
    if isinstance(lib, Exception):
        backend_switch.unavailable(what, str(lib))
        return None
    return lib


_BACKENDS: dict[int, object] = {}


def backend(functions: dict[str, ca.Function], choice: str | None = None):
    """The backend for one set of model functions: ``choice``, else the switch of
    :mod:`agents.backend`."""
    choice = backend_switch.requested() if choice is None else backend_switch._check(choice, "backend")
    key = (id(functions), choice)
    if key in _BACKENDS:
        return _BACKENDS[key]
    if choice == "numpy":
        made = NumpyBackend(functions)
    else:
        try:
            made = CompiledBackend(functions, build_library(functions))
        except (RuntimeError, OSError) as exc:
            if choice == "compiled":
                raise
            backend_switch.unavailable("model", str(exc))
            made = NumpyBackend(functions)
    _BACKENDS[key] = made
    return made
