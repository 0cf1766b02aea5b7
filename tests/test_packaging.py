"""The package list of pyproject.toml is complete: a wheel (CI installs one) holds every
subpackage of the source tree, so nothing runs in a checkout that is missing from an
install."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_in_the_wheel():
    declared = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tops = {p.split(".")[0] for p in declared}
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in tops
        for init in (ROOT / top).rglob("__init__.py")
        if "__pycache__" not in init.parts
    }
    assert found - declared == set(), f"subpackages missing from pyproject.toml's packages: {sorted(found - declared)}"
    assert declared - found == set(), f"packages in pyproject.toml that are not in the tree: {sorted(declared - found)}"
