"""Closed-loop balancer rollouts: phonebots vs scipy's solve_ivp vs a compiled C reference.

All three run the same model (the casadi-derived planar balancer, Table 3, k = 1000 N/m)
under the same controller (LQR stabilizer inside 12 deg, sine destabilizer outside 40 deg,
T_max = 0.1 Nm, f = 5 Hz) from a batch of start tilts spread over [-60, 60] deg, with the
command held over each control period of 5 ms:

* ``phonebots``: :func:`agents.simulate.rollout` with the behaviours' controller -- the
  public API, numpy controller, the model stepped by the compiled backend (and, for
  reference, by the numpy fallback used where no C compiler exists);
* ``solve_ivp``: scipy's RK45 episode by episode, one ``solve_ivp`` call per control
  period, on the same model's ``f`` (a subset of episodes, scaled per env-step);
* ``C reference``: the whole closed loop in C -- casadi's generated RK4 step
  (``agents/kernels/model_planar.c``, stepped by ``integrate.c``'s ``pb_step``) and the
  controller written in C, compiled here into one library with the package build's
  command, one call for everything.

Prints env-steps/s (robots x control steps per second) of each and the ratios; the
target is phonebots >= 0.5 x the C reference. Run: ``python benchmarks/rollout_balancer.py``
(``--batch``, ``--steps``, ``--substeps``, ``--ivp-episodes``).
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from agents import BalancerParams, derive_balancer, lqr
from agents import _compiled
from agents.kernels import compiler
from agents.simulate import rollout
from behaviours import LinearStabilizer, SineWave, SwitchingController

T_MAX, F_HZ, DT = 0.1, 5.0, 0.005
INNER, OUTER = math.radians(12.0), math.radians(40.0)

_REFERENCE_LOOP = """
#include <math.h>
#include "model_planar.c"
#include "integrate.c"
/* The closed loop in C: switching LQR / sine controller, then the model's batched step. */
int ref_rollout(long long n, long long steps, long long substeps, double dt, double* x,
                const double* p, const double* K, double t_max, double f_hz, double inner,
                double outer, double sign, long long guard_state, long long guard_param) {
  long long i, k;
  long long F[PB_F_SIZE] = {0};
  double u[n];
  const double* ins[4];
  long long strides[4] = {4, 1, 0, 0};
  double h = dt / substeps;
  double xn[4 * n];
  F[PB_F_FN] = (long long)(size_t)&pb_step_planar;
  F[PB_F_SZ_ARG] = 4; F[PB_F_SZ_RES] = 1; F[PB_F_NNZ_OUT] = 4;
  F[PB_F_GUARD_STATE] = guard_state; F[PB_F_GUARD_PARAM] = guard_param;
  for (k = 0; k < steps; ++k) {
    double t = k * dt;
    double ud = sign * t_max * sin(2 * M_PI * f_hz * t);
    for (i = 0; i < n; ++i) {
      const double* xi = x + 4 * i;
      double th = fabs(xi[2]);
      double us = -(K[0] * xi[0] + K[1] * xi[1] + K[2] * xi[2] + K[3] * xi[3]);
      double v = th < inner ? us : (th > outer ? ud : 0.0);
      u[i] = v > t_max ? t_max : (v < -t_max ? -t_max : v);
    }
    ins[0] = x; ins[1] = u; ins[2] = p; ins[3] = &h;
    if (pb_step(F, n, substeps, ins, strides, xn)) return 1;
    for (i = 0; i < 4 * n; ++i) x[i] = xn[i];
  }
  return 0;
}
"""


def build_reference(model) -> ctypes.CDLL:
    tmp = Path(tempfile.mkdtemp(prefix="pb_ref_"))
    for name in ("model_planar.c", "model_planar.h", "integrate.c", "integrate.h"):
        shutil.copy(_compiled.KERNELS / name, tmp / name)
    src, lib = tmp / "ref.c", tmp / "ref.so"
    src.write_text(_REFERENCE_LOOP)
    compiler.build(compiler.find_compiler(), src, lib)
    dll = ctypes.CDLL(str(lib))
    dll.ref_rollout.restype = ctypes.c_int
    dll.ref_rollout.argtypes = [
        ctypes.c_longlong,
        ctypes.c_longlong,
        ctypes.c_longlong,
        ctypes.c_double,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_longlong,
        ctypes.c_longlong,
    ]
    return dll


def controller(K):
    return SwitchingController(LinearStabilizer(K), SineWave(T_MAX, F_HZ), T_MAX, INNER, OUTER)


def run_ours(model, K, x0, steps, substeps):
    t = time.perf_counter()
    r = rollout(model, controller(K), x0, DT, steps, substeps, record=False)
    return time.perf_counter() - t, r.x[:, -1]


def run_reference(dll, model, K, x0, steps, substeps):
    x = np.ascontiguousarray(x0.copy())
    p = np.ascontiguousarray(model.param_rows(model.params))
    Kc = np.ascontiguousarray(K, dtype=float)
    t = time.perf_counter()
    rc = dll.ref_rollout(len(x), steps, substeps, DT, x.ctypes.data, p.ctypes.data, Kc.ctypes.data, T_MAX, F_HZ, INNER, OUTER, 1.0,
                         _compiled.GUARD_STATE_INDEX, _compiled.GUARD_PARAM_INDEX)
    elapsed = time.perf_counter() - t
    if rc:
        raise RuntimeError("reference rollout failed")
    return elapsed, x


def run_ivp(model, K, x0, steps):
    ctrl = controller(K)
    t0 = time.perf_counter()
    finals = []
    for x in x0:
        ctrl.reset(1)
        xi = x.copy()
        for k in range(steps):
            u = ctrl(k * DT, xi[None])
            sol = solve_ivp(lambda t, y: model.f(y, u), (0.0, DT), xi, rtol=1e-8, atol=1e-10)
            xi = sol.y[:, -1]
        finals.append(xi)
    return time.perf_counter() - t0, np.array(finals)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=400)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--substeps", type=int, default=10)
    ap.add_argument("--ivp-episodes", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    params = BalancerParams(spring_n_per_m=1000.0)
    model = derive_balancer(params)
    A, B = model.linearize()
    K = lqr(A, B)[0][0]
    rng = np.random.default_rng(0)
    x0 = np.zeros((args.batch, 4))
    x0[:, 2] = np.radians(rng.uniform(-60, 60, args.batch))
    env_steps = args.batch * args.steps

    print(f"batch {args.batch}, {args.steps} control steps of {DT * 1e3:g} ms, {args.substeps} RK4 substeps each")
    dll = build_reference(model)
    ref_t, ref_x = min((run_reference(dll, model, K, x0, args.steps, args.substeps) for _ in range(args.repeat)), key=lambda r: r[0])
    ours_t, ours_x = min((run_ours(model, K, x0, args.steps, args.substeps) for _ in range(args.repeat)), key=lambda r: r[0])
    os.environ["PHONEBOTS_BACKEND"] = "numpy"
    vm_model = derive_balancer(params)
    vm_t, vm_x = run_ours(vm_model, K, x0, args.steps, args.substeps)
    n_ivp = min(args.ivp_episodes, args.batch)
    ivp_t, ivp_x = run_ivp(model, K, x0[:n_ivp], args.steps)

    rows = [
        ("phonebots (compiled backend)", ours_t, env_steps),
        ("phonebots (numpy fallback)", vm_t, env_steps),
        (f"scipy solve_ivp RK45 ({n_ivp} episodes)", ivp_t, n_ivp * args.steps),
        ("compiled C reference", ref_t, env_steps),
    ]
    ref_rate = env_steps / ref_t
    print(f"{'':34s} {'seconds':>9s} {'env-steps/s':>13s} {'vs C ref':>9s}")
    for name, secs, n in rows:
        rate = n / secs
        print(f"{name:34s} {secs:9.3f} {rate:13.0f} {rate / ref_rate:9.3f}")
    print(f"ours / C reference = {env_steps / ours_t / ref_rate:.3f} (target >= 0.5)")
    print(f"ours / solve_ivp   = {(env_steps / ours_t) / (n_ivp * args.steps / ivp_t):.0f}x")
    print(f"max |ours - C reference| final state: {np.abs(ours_x - ref_x).max():.3e}")
    print(f"max |ours - numpy backend| final state: {np.abs(ours_x - vm_x).max():.3e}")
    print(f"max |ours - solve_ivp|   final state: {np.abs(ours_x[:n_ivp] - ivp_x).max():.3e} (different integrator)")


if __name__ == "__main__":
    main()
