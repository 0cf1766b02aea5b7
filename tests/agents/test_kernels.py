"""The C kernels: built warning-free, loaded from the package's folder only, the
generated model sources reproducible, and the interpreter of run-time casadi functions
equal bit for bit to casadi's generated C."""

import ctypes
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from agents import _compiled, backend, derive_balancer
from agents.kernels import compiler, generate
from agents.model import motor_parameter_row
from agents.motor import MotorParams

ROOT = Path(__file__).resolve().parents[2]
KERNELS = {"world_step": ROOT / "arena" / "kernels", "geometry": ROOT / "arena" / "sensors" / "kernels"}
SOURCES = sorted(path for folder in compiler.KERNEL_FOLDERS for path in (ROOT / folder).glob("*.c"))
CC = compiler.find_compiler()


def test_every_kernel_source_is_found():
    names = {path.name for path in SOURCES}
    assert {"integrate.c", "model_planar.c", "model_yaw.c", "controllers.c", "world_step.c", "geometry.c"} <= names


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.name)
def test_every_kernel_builds_with_warnings_on_and_none_appear(source, tmp_path):
    assert f'#include "{source.stem}.h"' in source.read_text()  # the prototypes are the definitions' own
    # the package build's command with -Werror: a warning fails the compile
    said = compiler.build(CC, source, tmp_path / f"{source.stem}.so", strict=True)
    assert said == ""
    assert "-Werror" in compiler.command(CC, source, tmp_path / "x.so", strict=True)
    flags = compiler.command(CC, source, tmp_path / "x.so")
    assert {"-O3", "-fno-fast-math", "-ffp-contract=off", "-Wall", "-Wextra"} <= set(flags)
    assert not any(f.startswith(("-march", "-mtune", "-ffast-math", "-Ofast")) for f in flags)


def test_a_warning_fails_the_strict_build(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int pb_bad(int unused) { return 0; }\n")
    with pytest.raises(compiler.CompileError, match="unused"):
        compiler.build(CC, bad, tmp_path / "bad.so", strict=True)
    assert "unused" in compiler.build(CC, bad, tmp_path / "bad.so")  # said, not fatal, in the package build


def _sample_inputs(fn: ca.Function, rng, n: int) -> list[np.ndarray]:
    """Rows of inputs of a generated function on which it is meant to be called."""
    from arena.classic.balancer import BalancerStandUp

    if fn.name().startswith(("pb_f_", "pb_energy_", "pb_step_")):
        model = derive_balancer(yaw=fn.name().endswith("_yaw"))
        motor = fn.name() == "pb_step_motor_yaw"  # commands (+-1000) in, the motor's figures after the body's
        rows = motor_parameter_row(model.params, MotorParams()) if motor else model.param_rows(model.params)
        p = rows * rng.uniform(0.9, 1.1, (n, fn.nnz_in("p")))
        scales = {"x": 1.5, "u": 600.0 if motor else 0.1, "dt": 0.0}
        out = [rng.normal(size=(n, fn.nnz_in(k))) * scales[k] for k in fn.name_in() if k != "p"]
        out.insert(fn.name_in().index("p"), p)
        if "dt" in fn.name_in():
            out[fn.name_in().index("dt")] = rng.uniform(1e-3, 2e-2, (n, 1))
        return out
    if fn.name() == "pb_ctrl_balancer_standup":
        task = BalancerStandUp()
        th = task.initial_mean + task.initial_sigma * rng.normal(size=(n, 7))
        th[: n // 4, 5] = rng.uniform(-4.9e-7, 4.9e-7, n // 4)  # the CPG's small-angle branch
        theta = np.hstack([th, np.tile(task.settings(), (n, 1)) * rng.uniform(0.5, 2.0, (n, 8))])
        x = rng.normal(size=(n, 4)) * [5.0, 20.0, 1.0, 10.0]
        return [x, rng.normal(size=(n, 4)), rng.normal(size=(n, 2)) * 0.5, theta]
    raise AssertionError(f"{fn.name()}: say in _sample_inputs on which inputs it is called")


def _call_rows(address: int, fn: ca.Function, inputs: list[np.ndarray]) -> list[np.ndarray]:
    """Every output of the C function at ``address`` (casadi's calling convention) for
    each row of ``inputs``."""
    call = ctypes.CFUNCTYPE(ctypes.c_int, *[ctypes.c_void_p] * 4, ctypes.c_int)(address)
    n = len(inputs[0])
    inputs = [np.ascontiguousarray(a, dtype=float) for a in inputs]
    outs = [np.zeros((n, fn.nnz_out(k))) for k in range(fn.n_out())]
    iw, w = np.zeros(fn.sz_iw() + 1, dtype=np.int64), np.zeros(fn.sz_w() + 1)
    for i in range(n):
        arg = (ctypes.c_void_p * (fn.sz_arg() + 1))(*[a[i].ctypes.data for a in inputs])
        res = (ctypes.c_void_p * (fn.sz_res() + 1))(*[o[i].ctypes.data for o in outs])
        assert call(arg, res, iw.ctypes.data, w.ctypes.data, 0) == 0
    return outs


#: how far the committed C may be from what a newer casadi derives when that casadi
#: writes another instruction list for a function (same sha256: bit for bit)
REGENERATED_RTOL, REGENERATED_ATOL = 1e-10, 1e-13


def _assert_committed_kernel_computes_what_casadi_derives(stem: str, fresh_folder: Path) -> None:
    """The committed library of ``stem`` against casadi's C of the installed casadi's own
    derivation (written into ``fresh_folder`` by the generator, compiled here), function
    by function on random inputs: bit for bit where the instruction lists are the same,
    else within REGENERATED_RTOL (relative) + REGENERATED_ATOL."""
    committed = _compiled._load(_compiled.KERNELS, stem)
    assert not isinstance(committed, Exception), committed
    compiler.build(CC, fresh_folder / f"{stem}.c", fresh_folder / f"{stem}.so")  # a test's own build
    fresh = ctypes.CDLL(str(fresh_folder / f"{stem}.so"))
    header = (_compiled.KERNELS / f"{stem}.h").read_text()
    recorded = dict(re.findall(r"\b(pb_\w+):\(.*?instructions sha256 ([0-9a-f]{64})", header))
    functions = generate.functions(stem)
    assert sorted(fn.name() for fn in functions.values()) == sorted(recorded)
    rng = np.random.default_rng(21)
    for fn in functions.values():
        inputs = _sample_inputs(fn, rng, 400)
        ours = _call_rows(ctypes.cast(getattr(committed, fn.name()), ctypes.c_void_p).value, fn, inputs)
        theirs = _call_rows(ctypes.cast(getattr(fresh, fn.name()), ctypes.c_void_p).value, fn, inputs)
        for a, b in zip(ours, theirs):
            assert np.isfinite(b).all()
            if recorded[fn.name()] == _compiled.program(fn)[2]:
                assert a.tobytes() == b.tobytes(), f"{fn.name()}: the same instruction list, other bits"
            else:
                assert np.allclose(a, b, rtol=REGENERATED_RTOL, atol=REGENERATED_ATOL), (
                    f"{fn.name()}: casadi {ca.__version__} derives another function than the committed C computes"
                )


def test_regenerating_the_kernels_gives_the_committed_bytes_or_the_same_numbers(tmp_path):
    """With the casadi that wrote a kernel (its header records the version): the same
    bytes. With another casadi, whose code generator may write other bytes: the committed
    C computes what that casadi derives."""
    written = generate.write(tmp_path)
    stems = _compiled.GENERATED_KERNELS
    assert sorted(p.name for p in written) == sorted(f"{s}.{e}" for s in stems for e in "ch")
    for stem in stems:
        recorded = generate.recorded_casadi_version((_compiled.KERNELS / f"{stem}.h").read_text())
        if recorded == ca.__version__:
            for name in (f"{stem}.c", f"{stem}.h"):
                committed = ROOT / "agents" / "kernels" / name
                assert committed.read_bytes() == (tmp_path / name).read_bytes(), (
                    f"{committed} differs from what casadi {ca.__version__} generates now: "
                    "regenerate with python -m agents.kernels.generate and commit"
                )
        else:
            _assert_committed_kernel_computes_what_casadi_derives(stem, tmp_path)


def test_the_recorded_casadi_version_is_read_from_the_header():
    header = (_compiled.KERNELS / "controllers.h").read_text()
    assert generate.recorded_casadi_version(header) == re.search(r"by casadi (\S+)'s code generator", header).group(1)
    with pytest.raises(ValueError, match="no PB_<STEM>_CASADI_VERSION line"):
        generate.recorded_casadi_version("/* a header */\n#define PB_X_H\n")


@pytest.mark.parametrize("stem", _compiled.GENERATED_KERNELS)
def test_the_committed_kernels_compute_what_the_installed_casadi_derives(stem, tmp_path):
    """The check the regeneration test makes under another casadi, made under this one too
    (bit for bit here when the instruction lists are the recorded ones), so that it runs."""
    generate.write(tmp_path)
    _assert_committed_kernel_computes_what_casadi_derives(stem, tmp_path)


def test_the_comparison_of_committed_and_derived_kernels_can_fail(tmp_path, monkeypatch):
    """A derivation that computes otherwise (casadi's C with one sine made a cosine, and
    recorded as another instruction list) fails the comparison, tolerance or not."""
    generate.write(tmp_path)
    source = tmp_path / "model_planar.c"
    text = source.read_text()
    assert "sin(" in text
    source.write_text(text.replace("sin(", "cos(", 1))
    monkeypatch.setattr(_compiled, "program", lambda fn: (None, None, "another instruction list"))
    with pytest.raises(AssertionError, match="derives another function than the committed C computes"):
        _assert_committed_kernel_computes_what_casadi_derives("model_planar", tmp_path)


def test_the_generated_c_holds_no_parameter_set():
    """Changing a parameter changes no byte of the C: the parameters are an input."""
    text = (ROOT / "agents" / "kernels" / "model_planar.c").read_text()
    assert "arg[2]" in text  # p, the third input of f and step
    header = (ROOT / "agents" / "kernels" / "model_yaw.h").read_text()
    assert "p[15]" in header


def test_signatures_come_from_the_header():
    sig = _compiled.header_signatures(
        "/* doc */\n#ifndef X\nint pb_a(long n, const double* x,\n    unsigned char* out, double s);\n"
        "void pb_b(void);\nlong long pb_c(long long k);\n#endif\n"
    )
    P = ctypes.c_void_p
    assert sig == {
        "pb_a": (ctypes.c_int, [ctypes.c_long, P, P, ctypes.c_double]),
        "pb_b": (None, []),
        "pb_c": (ctypes.c_longlong, [ctypes.c_longlong]),
    }
    with pytest.raises(ValueError, match="pb_d: unsupported argument type 'float'"):
        _compiled.header_signatures("int pb_d(float f);")
    with pytest.raises(ValueError, match="unsupported prototypes in the header: pb_e"):
        _compiled.header_signatures("double* pb_e(long n);")


def test_enums_come_from_the_header():
    assert _compiled.header_enum("/* x */ enum { PB_Q_A, PB_Q_B,\n PB_Q_C };", "PB_Q_") == ["A", "B", "C"]
    with pytest.raises(ValueError, match="plain names"):
        _compiled.header_enum("enum { PB_Q_A = 3, PB_Q_B };", "PB_Q_")
    with pytest.raises(ValueError, match="no enum of PB_Z_"):
        _compiled.header_enum("enum { PB_Q_A };", "PB_Z_")


def test_the_shipped_headers_declare_every_kernel_the_code_calls():
    world = _compiled.header_signatures((KERNELS["world_step"] / "world_step.h").read_text())
    geometry = _compiled.header_signatures((KERNELS["geometry"] / "geometry.h").read_text())
    assert set(world) == {"pb_world_before", "pb_world_after", "pb_observe", "pb_all_finite", "pb_block"}
    assert set(geometry) == {"pb_polygons", "pb_points", "pb_analytic", "pb_qr"}
    assert len(geometry["pb_analytic"][1]) == 28
    integrate = _compiled.header_signatures((_compiled.KERNELS / "integrate.h").read_text())
    assert set(integrate) == {"pb_batch", "pb_step", "pb_loop"}
    assert len(integrate["pb_loop"][1]) == 15  # world_step.c's pb_loop_t
    yaw = _compiled.header_signatures((_compiled.KERNELS / "model_yaw.h").read_text())
    assert set(yaw) == {"pb_f_yaw", "pb_energy_yaw", "pb_step_yaw", "pb_step_motor_yaw"}
    controllers = _compiled.header_signatures((_compiled.KERNELS / "controllers.h").read_text())
    assert set(controllers) == {"pb_ctrl_balancer_standup"}


def test_libraries_load_from_the_package_folder_only(tmp_path, monkeypatch):
    path = _compiled.library_path(Path("agents") / "kernels", "integrate")
    assert path.is_absolute() and path == _compiled.KERNELS / "integrate.so"
    # a folder without a built library: the numpy path, said once (an error under compiled)
    (tmp_path / "lonely.h").write_text("int pb_lonely(long n);\n")
    monkeypatch.setenv("PHONEBOTS_BACKEND", "auto")
    monkeypatch.setattr(backend, "_SAID", set())
    with pytest.warns(UserWarning, match=r"compiled kernels unavailable \(not built: no C compiler when phonebots "
                      r"was installed \(.*lonely\.so is missing\)\); using numpy"):
        assert _compiled.kernel_library(tmp_path, "lonely", "lonely kernel") is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once for every kernel that was not built
        assert _compiled.kernel_library(tmp_path / "elsewhere", "lonely", "another kernel") is None
    with backend.use("compiled"), pytest.raises(RuntimeError, match="lonely.so is missing"):
        _compiled.kernel_library(tmp_path, "lonely", "lonely kernel")
    with backend.use("numpy"):
        assert _compiled.kernel_library(KERNELS["world_step"], "world_step", "world step") is None


def test_a_library_older_than_its_sources_is_not_loaded(tmp_path):
    import shutil

    def kernel(folder: Path, body: str) -> None:
        folder.mkdir()
        (folder / "tiny.h").write_text("int pb_tiny(long n);\n")
        (folder / "tiny.c").write_text(f'#include "tiny.h"\nint pb_tiny(long n) {{ {body} }}\n')

    kernel(tmp_path / "a", "return (int)n + 1;")
    compiler.build(CC, tmp_path / "a" / "tiny.c", tmp_path / "a" / "tiny.so")
    assert _compiled._load(tmp_path / "a", "tiny").pb_tiny(41) == 42
    kernel(tmp_path / "b", "return (int)n + 2;")  # the sources changed, the library did not
    for name in ("tiny.so", "tiny.so.sha256"):
        shutil.copy(tmp_path / "a" / name, tmp_path / "b" / name)
    stale = _compiled._load(tmp_path / "b", "tiny")
    assert isinstance(stale, Exception) and "built from other sources than tiny.c and tiny.h" in str(stale)
    kernel(tmp_path / "c", "return (int)n + 1;")
    shutil.copy(tmp_path / "a" / "tiny.so", tmp_path / "c" / "tiny.so")  # no digest beside it
    assert isinstance(_compiled._load(tmp_path / "c", "tiny"), Exception)


def test_no_compiler_is_needed_at_run_time():
    """With no compiler reachable (an empty PATH, CC naming nothing), a fresh process
    still runs the compiled model and closed loop, and loads every kernel."""
    code = (
        "import warnings; warnings.simplefilter('error')\n"
        "from pathlib import Path\n"
        "import numpy as np, casadi as ca\n"
        "import agents\n"
        "from agents import _compiled, derive_balancer\n"
        "from agents.kernels.compiler import KERNEL_FOLDERS, find_compiler\n"
        "assert find_compiler() is None\n"
        "m = derive_balancer()\n"
        "x, n, c, th = ca.SX.sym('x', 4), ca.SX.sym('n', 1), ca.SX.sym('c', 1), ca.SX.sym('th', 1)\n"
        "ctrl = ca.Function('pb_ctrl_t', [x, n, c, th], [-th * x[2], c, x[2] ** 2])\n"
        "out = m.closed_loop(ctrl, np.zeros((2, 4)), np.zeros((2, 1)), np.ones((2, 1)), np.zeros((2, 5, 1)), 0.01)\n"
        "root = Path(agents.__file__).parent.parent\n"
        "loaded = [_compiled.kernel_library(src.parent, src.stem, src.stem) is not None\n"
        "          for folder in KERNEL_FOLDERS for src in (root / folder).glob('*.c')]\n"
        "print(m.backend_name, len(loaded), all(loaded), out.returns.shape)\n"
    )
    env = {**os.environ, "PATH": "/nonexistent", "CC": "/nonexistent/cc", "PHONEBOTS_BACKEND": "compiled"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["compiled", str(len(SOURCES)), "True", "(2,)"]


# -- the interpreter -------------------------------------------------------------------


def _interpreted(fn: ca.Function, inputs: list[np.ndarray]) -> np.ndarray:
    """fn's first output over rows of inputs, by integrate.c's interpreter."""
    with backend.use("compiled"):
        be = _compiled.backend({"f": fn})
    assert not be._fn["f"].generated
    n = len(inputs[0])
    return be._run("f", n, 1, [np.ascontiguousarray(a) for a in inputs])


def _all_ops():
    """One casadi function with every operation of the interpreter's instruction set."""
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    outs = [
        a + b, a - b, a * b, a / b, ca.fmax(a, b), ca.fmin(a, b), ca.fabs(a) ** b[0], ca.atan2(a, b),
        a < b, a <= b, a == b, a != b, ca.if_else(a > 0, b, 0), -a, a * a, a + a, ca.sin(a), ca.cos(b),
        ca.tan(a), ca.exp(a), ca.log(ca.fabs(b)), ca.sqrt(ca.fabs(a)), ca.fabs(b), ca.sign(a), 1 / b,
        ca.logic_not(a < 0.1), 2.5 * a,
    ]  # fmt: skip
    fn = ca.Function("pb_all_ops", [a, b], [ca.vertcat(*outs)])
    used = {_compiled._OP_NAMES[fn.instruction_id(k)] for k in range(fn.n_instructions())}
    return fn, used


def test_the_instruction_set_is_the_numpy_replays():
    numpy_ops = set(_compiled._BINARY) | set(_compiled._UNARY) | {"OP_CONST", "OP_INPUT", "OP_OUTPUT"}
    interpreter_ops = {"OP_" + name for name in _compiled.header_enum(_compiled._INTEGRATE_H, "PB_OP_")}
    assert interpreter_ops == numpy_ops
    _, used = _all_ops()
    assert used == interpreter_ops - {"OP_ASSIGN"}  # casadi writes no assignment in a function it builds
    x = ca.SX.sym("x")
    with pytest.raises(RuntimeError, match="casadi operation OP_FLOOR is not supported"):
        _compiled.program(ca.Function("pb_floor", [x], [ca.floor(x)]))


def test_the_interpreter_equals_casadis_generated_c_bit_for_bit(tmp_path):
    """Every operation, on values that reach its special cases (signs, zeros, ties)."""
    fn, _ = _all_ops()
    cg = ca.CodeGenerator("ops.c", {"with_header": False})
    cg.add(fn)
    cg.generate(str(tmp_path) + "/")
    compiler.build(CC, tmp_path / "ops.c", tmp_path / "ops.so")  # a test's own build, not a run-time path
    lib = ctypes.CDLL(str(tmp_path / "ops.so"))
    rng = np.random.default_rng(4)
    rows = np.concatenate([rng.normal(size=(200, 6)) * 3, rng.choice([-1.0, -0.0, 0.0, 0.5, 1.0], (50, 6))])
    a, b = np.ascontiguousarray(rows[:, :3]), np.ascontiguousarray(rows[:, 3:])
    ours = _interpreted(fn, [a, b])
    theirs = np.empty_like(ours)
    call = lib.pb_all_ops
    for i in range(len(rows)):
        arg = (ctypes.c_void_p * 2)(a[i].ctypes.data, b[i].ctypes.data)
        res = (ctypes.c_void_p * 1)(theirs[i].ctypes.data)
        w = np.zeros(fn.sz_w() + 1)
        assert call(arg, res, None, w.ctypes.data, 0) == 0
    same_bits = ours.view(np.int64) == theirs.view(np.int64)  # signed zeros included
    assert (same_bits | (np.isnan(ours) & np.isnan(theirs))).all()
    with np.errstate(all="ignore"):
        replay = _compiled.NumpyBackend({"f": fn}).call("f", a, None, b)
    assert np.allclose(ours, replay, rtol=1e-14, atol=0, equal_nan=True)


@pytest.mark.parametrize("yaw", [False, True])
def test_the_generated_model_and_its_interpretation_agree_bit_for_bit(yaw):
    model = derive_balancer(yaw=yaw)
    assert model.backend_name == "compiled"
    rng = np.random.default_rng(7)
    n = 300
    x = rng.normal(size=(n, model.nx)) * 1.5
    u = rng.normal(size=(n, model.nu)) * 0.1
    p = np.ascontiguousarray(np.tile(model.param_rows(model.params), (n, 1)))
    generated = model._backend
    assert all(f.generated for f in generated._fn.values())
    interpreted = _compiled.CompiledBackend(model.functions, generated._lib, interpret=True)
    assert not any(f.generated for f in interpreted._fn.values())
    assert np.array_equal(generated.call("f", x, u, p), interpreted.call("f", x, u, p))
    assert np.array_equal(generated.call("energy", x, None, p), interpreted.call("energy", x, None, p))
    # 20 substeps of 5 ms: most rows cross the bumper surface, so the split runs too
    assert np.array_equal(generated.step(x, u, p, 0.005, 20), interpreted.step(x, u, p, 0.005, 20))
