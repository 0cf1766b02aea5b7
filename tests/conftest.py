"""The test session's one precondition: where a C compiler exists, the kernels are built
(from the sources there are now).

The tests that compare a compiled kernel with its numpy specification skip only when the
kernel is missing; a kernel is missing legitimately only where no C compiler exists (the
package build then leaves it out and phonebots runs numpy). So, with a compiler on the
machine, a kernel library that is missing (or older than its sources, or not loadable)
fails the session here, with the way to build it, instead of letting those tests skip.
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
    if failed and find_compiler() is not None:
        pytest.exit(
            f"a C compiler exists but these kernels are not usable: {'; '.join(failed)}. Build them with "
            "'pip install -e .' (or 'pip install .'); the package build says why one failed.",
            returncode=1,
        )
