"""Fixtures of the scenario tests."""

import json
from pathlib import Path

import pytest


def _output_files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, ``summary.json`` without its
    ``versions`` (the one field that may differ between machines)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.name == "summary.json":
                summary = json.loads(data)
                summary.pop("versions")
                data = json.dumps(summary).encode()
            out[str(p.relative_to(folder))] = data
    return out


@pytest.fixture
def output_files():
    """A run's output files for byte comparison: :func:`_output_files`."""
    return _output_files
