"""How a C kernel is compiled: the compiler, the command and its flags, in one place.

The package build (``setup.py``, which loads this file by its path: the package's
dependencies are not installed while it builds) compiles every kernel source
``agents/kernels/*.c``, ``arena/kernels/*.c`` and ``arena/sensors/kernels/*.c`` into a shared library beside it
(``name.c`` -> ``name.so``); ``agents._compiled.kernel_library`` loads it from there.
The tests compile each source with these flags and ``-Werror`` to show that the build is
warning-free. Nothing compiles at run time.

Flags: ``-O3 -fno-fast-math -ffp-contract=off`` (IEEE double arithmetic in the order the
C is written: no reassociation, no fused multiply-add), ``-fPIC -shared``,
``-Wall -Wextra``, and no machine-specific flag (no ``-march``), so a row's numbers do
not depend on the batch around it, nor on the machine that built the library beyond its
C library's ``sin``, ``cos``, ``exp``.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["NUMERIC_FLAGS", "WARNING_FLAGS", "LIBRARY_SUFFIX", "DIGEST_SUFFIX", "KERNEL_FOLDERS", "CompileError",
           "find_compiler", "command", "source_digest", "build"]  # fmt: skip

NUMERIC_FLAGS = ("-O3", "-fno-fast-math", "-ffp-contract=off")
WARNING_FLAGS = ("-Wall", "-Wextra")
_LIBRARY_FLAGS = ("-fPIC", "-shared")

#: how a kernel library's file name ends (``name.c`` builds ``name`` + this)
LIBRARY_SUFFIX = ".so"
#: beside a library, the :func:`source_digest` of what it was built from (``name.so`` + this)
DIGEST_SUFFIX = ".sha256"

#: the folders (from the project root) whose ``*.c`` files are kernels
KERNEL_FOLDERS = ("agents/kernels", "arena/kernels", "arena/sensors/kernels")


class CompileError(RuntimeError):
    """The compiler failed; the message is its first error line."""


def find_compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` (which may carry arguments), else ``cc``, ``gcc``
    or ``clang`` on the ``PATH``; None when there is none."""
    env = shlex.split(os.environ.get("CC", ""))
    for cand in ([env] if env else []) + [["cc"], ["gcc"], ["clang"]]:
        path = shutil.which(cand[0])
        if path:
            return [path, *cand[1:]]
    return None


def command(cc: list[str], source: Path, output: Path, strict: bool = False) -> list[str]:
    """The command that compiles ``source`` into the shared library ``output``
    (``strict``: warnings are errors)."""
    werror = ["-Werror"] if strict else []
    return [*cc, *NUMERIC_FLAGS, *_LIBRARY_FLAGS, *WARNING_FLAGS, *werror, "-o", str(output), str(source), "-lm"]


def source_digest(source: Path) -> str:
    """The sha256 of what a kernel library is built from: ``name.c``, ``name.h`` and the
    flags. The loader compares it with the one the build wrote beside the library, so a
    library older than its sources is not used."""
    source = Path(source)
    h = hashlib.sha256()
    for path in (source, source.with_suffix(".h")):
        h.update(path.read_bytes() if path.is_file() else b"")
    h.update(" ".join(NUMERIC_FLAGS + _LIBRARY_FLAGS).encode())
    return h.hexdigest()


def _replace(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def build(cc: list[str], source: Path, output: Path, strict: bool = False) -> str:
    """Compile ``source`` into ``output`` (written whole, then renamed into place, so a
    process that has the old library loaded keeps it intact) and write its
    :func:`source_digest` beside it; returns what the compiler said (its warnings,
    empty when none). Raises :class:`CompileError`."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{output.stem}-", suffix=LIBRARY_SUFFIX, dir=output.parent)
    os.close(fd)
    try:
        try:
            proc = subprocess.run(command(cc, Path(source), Path(tmp), strict), capture_output=True, text=True)
        except OSError as exc:
            raise CompileError(f"{cc[0]} could not run: {exc}") from None
        if proc.returncode != 0:
            lines = [line for line in proc.stderr.splitlines() if "error" in line] or proc.stderr.splitlines() or ["?"]
            raise CompileError(lines[0].strip()[:300])
        os.replace(tmp, output)
        _replace(output.with_name(output.name + DIGEST_SUFFIX), source_digest(Path(source)).encode())
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return proc.stderr.strip()
