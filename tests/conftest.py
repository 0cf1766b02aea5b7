"""The test session's one precondition: a C compiler, and every kernel built from the
sources there are now.

phonebots itself runs without a compiler (the package build leaves the kernels out and
the numpy specifications run, said once: tested in tests/agents/test_kernels.py with a
folder that has no library). Its tests compare every compiled kernel with its numpy
specification, so they need both: no test skips for want of a kernel; a machine without
a compiler, or a kernel library that is missing (or older than its sources, or not
loadable), stops the session here with the way to mend it.
"""

import sys
from pathlib import Path

import pytest

# pytest put this folder on sys.path to import this file; its subfolders are named like
# the packages (tests/agents, tests/arena, ...) and would shadow, as namespace packages,
# the packages of an editable install: take it off again.
_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]


def kernel_sources() -> list[Path]:
    """Every kernel source of the imported packages (``*/kernels/*.c``)."""
    import agents
    import arena
    from agents.kernels.compiler import KERNEL_FOLDERS

    roots = {"agents": Path(agents.__file__).parent, "arena": Path(arena.__file__).parent}
    return sorted(
        path for folder in KERNEL_FOLDERS for path in (roots[folder.split("/")[0]] / folder.split("/", 1)[1]).glob("*.c")
    )


def pytest_sessionstart(session) -> None:
    from agents import _compiled
    from agents.kernels.compiler import find_compiler

    failed = [(src, _compiled._load(src.parent, src.stem)) for src in kernel_sources()]
    failed = [f"{src.name}: {lib}" for src, lib in failed if isinstance(lib, Exception)]
    if find_compiler() is None:
        pytest.exit(
            "the tests compare the compiled kernels with their numpy specifications and need a C compiler "
            "(Debian: apt-get install gcc; or set $CC), then 'pip install .' again to build the kernels",
            returncode=1,
        )
    if failed:
        pytest.exit(
            f"these kernels are not usable: {'; '.join(failed)}. Build them with "
            "'pip install -e .' (or 'pip install .'); the package build says why one failed.",
            returncode=1,
        )
