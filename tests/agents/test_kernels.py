import ctypes
from pathlib import Path

import pytest

from agents import _compiled

_ROOT = Path(__file__).resolve().parents[2]
KERNELS = {"world_step": _ROOT / "arena" / "kernels", "geometry": _ROOT / "arena" / "sensors" / "kernels"}


@pytest.mark.skipif(_compiled._compiler() is None, reason="no C compiler: the kernels are not built")
@pytest.mark.parametrize("name", ["world_step", "geometry"])
def test_every_kernel_builds_with_warnings_on_and_none_appear(name):
    header = (KERNELS[name] / f"{name}.h").read_text()
    source = (KERNELS[name] / f"{name}.c").read_text()
    assert f'#include "{name}.h"' in source  # the prototypes are the definitions' own
    _compiled.compile_source(source.replace(f'#include "{name}.h"', header), f"pb_{name}", warn=True)
    assert _compiled.KERNEL_WARNINGS[f"pb_{name}"] == ""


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


def test_the_shipped_headers_declare_every_kernel_the_code_calls():
    world = _compiled.header_signatures((KERNELS["world_step"] / "world_step.h").read_text())
    geometry = _compiled.header_signatures((KERNELS["geometry"] / "geometry.h").read_text())
    assert set(world) == {"pb_world_before", "pb_world_after", "pb_observe", "pb_all_finite", "pb_block"}
    assert set(geometry) == {"pb_polygons", "pb_points", "pb_analytic", "pb_qr"}
    assert len(geometry["pb_analytic"][1]) == 28
