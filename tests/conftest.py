"""The test session's one precondition: where a C compiler exists, the kernels are built.

The tests that compare a compiled kernel with its numpy specification skip only when the
kernel is missing; a kernel is missing legitimately only where no C compiler exists (the
package build then leaves it out and phonebots runs numpy). So, with a compiler on the
machine, a missing kernel library fails the session here, with the way to build it,
instead of letting those tests skip.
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
    from agents._compiled import library_path
    from agents.kernels.compiler import find_compiler

    missing = [src for src in kernel_sources() if not library_path(src.parent, src.stem).is_file()]
    if missing and find_compiler() is not None:
        names = ", ".join(str(library_path(src.parent, src.stem)) for src in missing)
        pytest.exit(
            f"a C compiler exists but these kernels are not built: {names}. Build them with "
            "'pip install -e .' (or 'pip install .'); the package build says why one failed.",
            returncode=1,
        )
