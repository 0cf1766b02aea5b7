"""The package build's one addition to pyproject.toml: the C kernels.

Every kernel source (``*/kernels/*.c``: ``agents``, ``arena``, ``arena/sensors``) is compiled into a
plain shared library beside it (``name.c`` -> ``name.so``, loaded with ctypes by
``agents._compiled.kernel_library``), by the command and flags of
``agents/kernels/compiler.py``. The libraries go into the wheel (so it is a platform
wheel) and into the source tree (as an editable install puts them, gitignored), so that
the tests can run from a checkout after ``pip install .`` as after ``pip install -e .``.

Without a working C compiler the install still succeeds: one line says which kernels
were not built, and phonebots runs their numpy specifications (``agents.backend`` says
so once at run time). See ``docs/kernels.md``.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent


def _compiler_module():
    # by its path: importing the package would need its dependencies, absent at build time
    spec = importlib.util.spec_from_file_location("_phonebots_compiler", HERE / "agents" / "kernels" / "compiler.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


compiler = _compiler_module()


class Kernel(Extension):
    """A C kernel, built as a plain shared library (no Python module in it)."""

    def __init__(self, source: str) -> None:
        super().__init__(source[: -len(".c")].replace("/", "."), [source], optional=True)


class build_kernels(build_ext):
    """build_ext for :class:`Kernel`: the compiler command of ``compiler.py``; a kernel
    that does not build is reported in one line and left out."""

    def get_ext_filename(self, fullname: str) -> str:
        return os.path.join(*fullname.split(".")) + compiler.LIBRARY_SUFFIX

    def run(self) -> None:
        self._cc = compiler.find_compiler()
        self._failed: list[str] = []
        if self._cc is None:
            print("phonebots: no C compiler ($CC, cc, gcc, clang): the kernels are not built; phonebots will run numpy")
            return
        super().run()
        if self._failed:
            print(f"phonebots: kernels not built ({'; '.join(self._failed)}); phonebots will run numpy for them")
        if not self.inplace:  # also beside the sources, as an editable install has them
            try:
                self.copy_extensions_to_source()
            except OSError as exc:
                print(f"phonebots: the kernels were not copied into the source tree ({exc})")

    def copy_extensions_to_source(self) -> None:
        # renamed into place: a process that has the old library loaded keeps it intact
        for ext in self.extensions:
            built = Path(self.build_lib) / self.get_ext_filename(ext.name)
            if built.is_file():
                target = HERE / Path(ext.sources[0]).with_suffix(compiler.LIBRARY_SUFFIX)
                sidecar = compiler.DIGEST_SUFFIX  # the library's source digest beside it
                pairs = [(built, target), (built.with_name(built.name + sidecar), target.with_name(target.name + sidecar))]
                for src, dst in pairs:
                    tmp = dst.with_name(f".{dst.name}.tmp")
                    shutil.copyfile(src, tmp)
                    os.replace(tmp, dst)

    def build_extension(self, ext: Extension) -> None:
        output = Path(self.get_ext_fullpath(ext.name))
        try:
            compiler.build(self._cc, Path(ext.sources[0]), output)
        except compiler.CompileError as exc:
            self._failed.append(f"{ext.sources[0]}: {exc}")
            for stale in (output, output.with_name(output.name + compiler.DIGEST_SUFFIX)):  # of an earlier build
                stale.unlink(missing_ok=True)


KERNELS = sorted(
    path.relative_to(HERE).as_posix() for folder in compiler.KERNEL_FOLDERS for path in (HERE / folder).glob("*.c")
)

setup(ext_modules=[Kernel(source) for source in KERNELS], cmdclass={"build_ext": build_kernels})
