"""Batch evaluation backends for the casadi-derived model functions.

Two backends evaluate the same casadi expression graphs over a batch of rows:

* ``compiled``: C built with the package (``setup.py``; see ``docs/kernels.md``), loaded
  with ``ctypes`` from the package's own folder. ``agents/kernels/integrate.c`` loops
  over the rows, over RK4 substeps (split at the bumper's switching surface) and over
  the periods of a closed loop. The model's functions run as casadi's code generator
  wrote them ahead (``agents/kernels/model_planar.c``, ``model_yaw.c``, from
  ``python -m agents.kernels.generate``; the parameters are inputs, so the C holds no
  parameter set), and so does the balancer task's controller (``controllers.c``, its
  numbers inputs too); any other casadi function (a controller built at run time with its
  numbers in it, the hardware-in-the-loop step) runs in ``integrate.c``'s interpreter
  of casadi's instruction list, each operation the C expression the code generator
  writes for it. Nothing is compiled at run time. One call advances the whole batch,
  so the Python cost per step is a few microseconds.
* ``numpy``: the same expression graphs replayed instruction by instruction as
  vectorized numpy operations over the batch (:class:`NumpyBackend`); no compiler needed.

:mod:`agents.backend` is the one switch (``PHONEBOTS_BACKEND``, or ``backend.use`` in a
process): ``auto`` (default: compiled when the kernels were built), ``compiled`` (fail
loudly without them) or ``numpy``. The C is compiled without ``-ffast-math`` or
machine-specific flags (``agents/kernels/compiler.py``), so every row's arithmetic is
the same whatever the batch size or its position in the batch.
"""

from __future__ import annotations

import ctypes
import hashlib
import re
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from agents import backend as backend_switch
from agents.kernels.compiler import DIGEST_SUFFIX, LIBRARY_SUFFIX, source_digest
from agents.params import PARAM_NAMES

__all__ = ["backend", "CompiledBackend", "NumpyBackend", "kernel_library", "library_path", "header_signatures",
           "header_enum", "program"]  # fmt: skip

#: where the model's kernels are: integrate.c and the generated model_*.c, controllers.c
KERNELS = Path(__file__).resolve().parent / "kernels"
#: the generated kernels (python -m agents.kernels.generate): the model's, one per
#: variant, and the controllers whose numbers are inputs
GENERATED_KERNELS = ("model_planar", "model_yaw", "controllers")


def header_enum(header: str, prefix: str) -> list[str]:
    """The names (without ``prefix``) of the ``enum`` in a kernel header whose members
    start with ``prefix``, in order (their values 0, 1, ...)."""
    text = re.sub(r"/\*.*?\*/", " ", header, flags=re.S)
    for body in re.findall(r"\benum\s*\w*\s*\{([^}]*)\}", text):
        names = [name.strip() for name in body.split(",") if name.strip()]
        if names and names[0].startswith(prefix):
            if not all(re.fullmatch(re.escape(prefix) + r"\w+", name) for name in names):
                raise ValueError(f"the {prefix}* enum must list plain names, got {body.strip()!r:.80}")
            return [name[len(prefix) :] for name in names]
    raise ValueError(f"no enum of {prefix}* names in the header")


_INTEGRATE_H = (KERNELS / "integrate.h").read_text()
#: integrate.c's descriptor layouts: a function's (F) and a closed loop's (L) fields
_F = {name: k for k, name in enumerate(header_enum(_INTEGRATE_H, "PB_F_"))}
_L = {name: k for k, name in enumerate(header_enum(_INTEGRATE_H, "PB_L_"))}
#: casadi operation -> the interpreter's instruction code
_OP_CODE = {getattr(ca, "OP_" + name): k for k, name in enumerate(header_enum(_INTEGRATE_H, "PB_OP_"))}

#: The bumper's switching surface |x[GUARD_STATE_INDEX]| = p[GUARD_PARAM_INDEX]
#: (|theta| = theta_0): integration steps are split where a trajectory crosses it.
GUARD_STATE_INDEX = 2
GUARD_PARAM_INDEX = PARAM_NAMES.index("bumper_angle_rad")

#: How close to the switching surface (rad) a split step must land (integrate.h's).
SURFACE_TOL = float(re.search(r"#define PB_SURFACE_TOL (\S+)", _INTEGRATE_H).group(1))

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
        """Same algorithm as ``pb_step`` of integrate.c: RK4 substeps split at the bumper surface."""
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
        """Same algorithm as the C closed loop (``pb_loop`` of integrate.c), one period at a time."""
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
        """``pb_advance``'s split (integrate.c), row-wise: the Hermite first guess, Illinois on RK4 to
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


def program(fn: ca.Function) -> tuple[np.ndarray, np.ndarray, str]:
    """``fn``'s instruction list as ``integrate.c`` interprets it: the instructions
    (m, 4) int64 ``{op, o, a, b}`` (integrate.h's ``PB_OP_*`` codes), the constant of
    each (m,), and a sha256 of both and of ``fn``'s work sizes, which the generated
    headers record for the functions they hold."""
    m = fn.n_instructions()
    rows = np.zeros((m, 4), dtype=np.int64)
    constants = np.zeros(m)
    for k in range(m):
        op = fn.instruction_id(k)
        if op not in _OP_CODE:
            raise RuntimeError(f"compiled backend: casadi operation {_OP_NAMES.get(op, op)} is not supported")
        ins, outs = fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_CONST:
            rows[k] = (_OP_CODE[op], outs[0], 0, 0)
            constants[k] = fn.instruction_constant(k)
        elif op == ca.OP_OUTPUT:
            rows[k] = (_OP_CODE[op], outs[0], outs[1], ins[0])
        else:  # an input (input index, nonzero) or an operation on work entries
            rows[k] = (_OP_CODE[op], outs[0], ins[0], ins[1] if len(ins) > 1 else 0)
    sizes = np.array([fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w()], dtype=np.int64)
    digest = hashlib.sha256(rows.tobytes() + constants.tobytes() + sizes.tobytes()).hexdigest()
    return rows, constants, digest


def _interpreted(fn: ca.Function, rows: np.ndarray, constants: np.ndarray) -> dict[str, object]:
    """``fn``'s instruction list (from :func:`program`) as ``integrate.c`` runs it
    (integrate.h): constants and inputs in slots of their own after casadi's work
    vector, read by the instructions that used casadi's slots for them, and every
    other instruction a uint64 of its code, two flags (bit 8, 9: operand a, b is the
    previous instruction's result, which the interpreter keeps in a register) and
    three 16-bit operands."""
    n_const = int(np.count_nonzero(rows[:, 0] == _OP_CODE[ca.OP_CONST]))
    n_input = int(np.count_nonzero(rows[:, 0] == _OP_CODE[ca.OP_INPUT]))
    first_const, first_input = fn.sz_w(), fn.sz_w() + n_const
    size = first_input + n_input
    if size > 0xFFFF or any(fn.nnz_out(k) > 0xFFFF for k in range(fn.n_out())) or fn.n_in() > 0xFFFF:
        raise RuntimeError(f"compiled backend: {fn.name()} is too large for the interpreter ({size} work slots)")
    source = np.arange(size)  # where the value now in casadi's slot s is
    code, consts, gather, last = [], [], [], -1
    for (op, o, a, b), value in zip(rows.tolist(), constants.tolist()):
        if op == _OP_CODE[ca.OP_CONST]:
            source[o] = first_const + len(consts)
            consts.append(value)
        elif op == _OP_CODE[ca.OP_INPUT]:
            source[o] = first_input + len(gather)
            gather.append(int(source[o]) | a << 16 | b << 32)
        elif op == _OP_CODE[ca.OP_OUTPUT]:
            code.append(op | int(source[b] == last) << 9 | o << 16 | a << 32 | int(source[b]) << 48)
        else:  # bits 8 and 9: an operand is the previous instruction's result
            flags = int(source[a] == last) << 8 | int(source[b] == last) << 9
            code.append(op | flags | o << 16 | int(source[a]) << 32 | int(source[b]) << 48)
            source[o] = last = o
    return {"code": np.array(code, dtype=np.uint64), "constants": np.array(consts, dtype=float),
            "gather": np.array(gather, dtype=np.uint64), "first_const": first_const, "size": size}  # fmt: skip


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


def library_path(folder: Path, name: str) -> Path:
    """Where the package build put the library of the kernel ``folder/name.c``: beside
    it, by an absolute path."""
    return Path(folder).resolve() / f"{name}{LIBRARY_SUFFIX}"


_LOADED: dict[Path, object] = {}


class _Stale(RuntimeError):
    """A kernel library older than its sources."""


def _load(folder: Path, name: str):
    """The built library of ``folder/name.c`` with its functions declared from
    ``name.h`` (loaded once per process), or the exception that says why not: not
    built, or built from other sources (the digest the build wrote beside it,
    :func:`agents.kernels.compiler.source_digest`), or not loadable."""
    path = library_path(folder, name)
    if path not in _LOADED:
        try:
            if not path.is_file():
                raise FileNotFoundError(f"not built: no C compiler when phonebots was installed ({path} is missing)")
            built_from = path.with_name(path.name + DIGEST_SUFFIX)
            if not built_from.is_file() or built_from.read_text().strip() != source_digest(path.with_suffix(".c")):
                raise _Stale(f"{path} was built from other sources than {name}.c and {name}.h: rebuild (pip install -e .)")
            lib = ctypes.CDLL(str(path))
            for fname, (restype, argtypes) in header_signatures((path.parent / f"{name}.h").read_text()).items():
                fn = getattr(lib, fname)
                fn.restype, fn.argtypes = restype, argtypes
            _LOADED[path] = lib
        except (OSError, AttributeError, ValueError, _Stale) as exc:
            _LOADED[path] = exc
    return _LOADED[path]


def kernel_library(folder: Path, name: str, what: str):
    """The library the package build made of the kernel ``folder/name.c``, loaded from
    the package's folder (never compiled or looked up elsewhere), its functions declared
    from ``name.h``'s prototypes; None when the numpy path is to run: under
    :func:`agents.backend.use` ``numpy`` (or ``PHONEBOTS_BACKEND=numpy``), or when the
    library was not built (said once, see :func:`agents.backend.unavailable`)."""
    if not backend_switch.compiled_allowed():
        return None
    lib = _load(folder, name)
    if isinstance(lib, Exception):
        _unavailable(what, lib)
        return None
    return lib


def _unavailable(what: str, exc: Exception) -> None:
    # kernels that were not built are said once for all of them
    backend_switch.unavailable("kernels" if isinstance(exc, FileNotFoundError) else what, str(exc))


_GENERATED: dict[str, tuple[str, str]] = {}  # function name: (kernel, sha256 of its instructions)
_SAID: set[str] = set()


def _generated_address(fn: ca.Function, digest: str) -> int:
    """The address of ``fn`` as casadi's code generator wrote it ahead (the model's
    functions in ``agents/kernels/model_*.c``, the controllers in ``controllers.c``), or
    0: then it is interpreted."""
    if not _GENERATED:
        for kernel in GENERATED_KERNELS:
            header = (KERNELS / f"{kernel}.h").read_text()
            for fname, recorded in re.findall(r"\b(pb_\w+):\(.*?instructions sha256 ([0-9a-f]{64})", header):
                _GENERATED[fname] = (kernel, recorded)
    if fn.name() not in _GENERATED:
        return 0
    kernel, recorded = _GENERATED[fn.name()]
    lib = _load(KERNELS, kernel)
    reason = None
    if recorded != digest:
        reason = (f"agents/kernels/{kernel}.c was generated from another {fn.name()} (casadi {ca.__version__} "
                  "derives this one; regenerate with python -m agents.kernels.generate)")  # fmt: skip
    elif isinstance(lib, Exception):
        reason = str(lib)
    if reason is not None:
        if fn.name() not in _SAID:
            _SAID.add(fn.name())
            warnings.warn(f"phonebots: {reason}; {fn.name()} runs in the interpreter", stacklevel=4)
        return 0
    return ctypes.cast(getattr(lib, fn.name()), ctypes.c_void_p).value


class _Function:
    """A casadi function as ``integrate.c`` calls it: its descriptor F (integrate.h's
    ``PB_F_*``) and the arrays F points to. ``interpret``: its instruction list even where
    generated C of it exists (to compare the two)."""

    def __init__(self, fn: ca.Function, interpret: bool = False) -> None:
        rows, constants, digest = program(fn)
        F = np.zeros(len(_F), dtype=np.int64)
        F[_F["FN"]] = 0 if interpret else _generated_address(fn, digest)
        F[_F["SZ_ARG"]], F[_F["SZ_RES"]], F[_F["SZ_IW"]], F[_F["SZ_W"]] = fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w()
        if not F[_F["FN"]]:
            run = self.program = _interpreted(fn, rows, constants)
            F[_F["PROGRAM"]], F[_F["N_INSTRUCTIONS"]] = run["code"].ctypes.data, len(run["code"])
            F[_F["CONSTANTS"]], F[_F["N_CONSTANTS"]] = run["constants"].ctypes.data, len(run["constants"])
            F[_F["GATHER"]], F[_F["N_GATHER"]] = run["gather"].ctypes.data, len(run["gather"])
            F[_F["CONSTANT_SLOT"]], F[_F["SZ_W"]] = run["first_const"], run["size"]
        F[_F["NNZ_OUT"]] = fn.nnz_out(0)
        F[_F["GUARD_STATE"]], F[_F["GUARD_PARAM"]] = GUARD_STATE_INDEX, GUARD_PARAM_INDEX
        self.F = F
        self.address = F.ctypes.data
        self.generated = bool(F[_F["FN"]])


class CompiledBackend:
    """Evaluate through ``agents/kernels/integrate.c`` and the generated C, all built
    with the package."""

    name = "compiled"

    def __init__(self, functions: dict[str, ca.Function], lib, interpret: bool = False) -> None:
        self.functions = functions
        self._lib = lib
        self._fn = {key: _Function(fn, interpret) for key, fn in functions.items()}
        self._n_out = {key: fn.nnz_out(0) for key, fn in functions.items()}
        if "loop" in functions:
            fn = functions["loop"]
            self._L = np.zeros(len(_L), dtype=np.int64)
            self._L[_L["STEP"]], self._L[_L["CONTROLLER"]] = self._fn["step"].address, self._fn["loop"].address
            self._L[_L["N_THETA"]], self._L[_L["N_NOISE"]], self._L[_L["N_MEMORY"]] = fn.nnz_in(3), fn.nnz_in(1), fn.nnz_in(2)

    def _run(self, key: str, n: int, reps: int, inputs: list[np.ndarray]) -> np.ndarray:
        out = np.empty((n, self._n_out[key]))
        ptrs = (ctypes.c_void_p * len(inputs))(*[a.ctypes.data for a in inputs])
        strides = (ctypes.c_longlong * len(inputs))(
            *[0 if a.shape[0] == 1 and n != 1 else (a.shape[1] if a.ndim == 2 else 0) for a in inputs]
        )
        F = self._fn[key].address
        rc = self._lib.pb_step(F, n, reps, ptrs, strides, out.ctypes.data) if key == "step" else (
            self._lib.pb_batch(F, n, ptrs, strides, out.ctypes.data))  # fmt: skip
        if rc:
            raise RuntimeError(f"compiled model function {key!r} failed")
        return out

    def call(self, fname: str, x: np.ndarray, u: np.ndarray | None, p: np.ndarray) -> np.ndarray:
        inputs = [x] + ([u] if u is not None else []) + [p]
        return self._run(fname, len(x), 1, inputs)

    def step(self, x, u, p, h: float, substeps: int) -> np.ndarray:
        h_arr = np.array([h], dtype=float)
        return self._run("step", len(x), substeps, [x, u, p, h_arr])

    def _loop_descriptor(self, theta: np.ndarray) -> np.ndarray:
        L = self._L.copy()
        L[_L["THETA"]] = theta.ctypes.data
        return L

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
        L = self._loop_descriptor(theta)
        args = (
            n,
            T,
            substeps,
            h,
            *[a.ctypes.data for a in (x0, c0, L, noise, p)],
            p_stride,
            *[a.ctypes.data for a in (ret, trace, utrace, cfinal, rejected)],
        )
        fn, keep = self._lib.pb_loop, (x0, c0, theta, L, noise, p, self)
        out = (ret, trace, utrace, cfinal[:, : c0.shape[1]], rejected)

        def run():
            if fn(*args):
                raise RuntimeError("compiled closed loop failed")
            return out

        run.keep = keep  # the buffers live as long as the callable
        # for compiled callers: the loop's address, its integer arguments (n, T, substeps,
        # p_stride), h, and its ten array addresses (x0, c0, the loop descriptor L in
        # theta's place, noise, p, returns, states, inputs, memory, rejected)
        run.c_loop = (
            ctypes.cast(fn, ctypes.c_void_p).value,
            np.array([n, T, substeps, p_stride], dtype=np.int64),
            float(h),
            np.array(list(args[4:9]) + list(args[10:15]), dtype=np.uint64),
        )
        return run

    def closed_loop(self, x0, c0, theta, noise, p, h: float, substeps: int):
        """The whole closed loop in one C call (``pb_loop`` of ``integrate.c``)."""
        n, T = noise.shape[0], noise.shape[1]
        nx, nu = x0.shape[1], self.functions["step"].nnz_in(1)
        x0, c0, theta, noise, p = [np.ascontiguousarray(a, dtype=float) for a in (x0, c0, theta, noise, p)]
        ret, trace, utrace = np.empty(n), np.empty((n, T, nx)), np.empty((n, T, nu))
        cfinal, rejected = np.empty((n, max(c0.shape[1], 1))), np.empty(n)
        p_stride = 0 if p.shape[0] == 1 else p.shape[1]
        L = self._loop_descriptor(theta)
        rc = self._lib.pb_loop(
            n,
            T,
            substeps,
            h,
            *[a.ctypes.data for a in (x0, c0, L, noise, p)],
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
        lib = _load(KERNELS, "integrate")
        if isinstance(lib, Exception):
            if choice == "compiled":
                raise RuntimeError(f"phonebots: compiled model unavailable ({lib})")
            _unavailable("model", lib)
            made = NumpyBackend(functions)
        else:
            made = CompiledBackend(functions, lib)
    _BACKENDS[key] = made
    return made
