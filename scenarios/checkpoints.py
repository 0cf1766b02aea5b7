"""A run's checkpoint: one JSON file in the run's partial folder, replaced atomically
(a temporary file, then ``os.replace``: a kill mid-write leaves the previous one), and
read back as untrusted input (:mod:`untrusted`; any problem is a :class:`ScenarioError`
naming the file and the field). Generator states hold 128-bit integers, so integers up
to 2**128 pass."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from scenarios.errors import ScenarioError
from untrusted import UntrustedError, loads

__all__ = ["write_checkpoint", "read_checkpoint"]

MAX_BYTES = 1 << 30


_NONFINITE = "__nonfinite__"  # a NaN or an infinity (JSON has none): {"__nonfinite__": "nan"}


def _encode(v):
    if isinstance(v, float) and not math.isfinite(v):
        return {_NONFINITE: repr(v)}
    if isinstance(v, dict):
        return {k: _encode(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_encode(x) for x in v]
    return v


def _decode(v):
    if isinstance(v, dict):
        if set(v) == {_NONFINITE} and v[_NONFINITE] in ("nan", "inf", "-inf"):
            return float(v[_NONFINITE])
        return {k: _decode(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x) for x in v]
    return v


def write_checkpoint(path: Path, state) -> None:
    """``state`` (JSON data whose floats may be NaN or infinite: an episode that blew up
    is a record like any other) to ``path``, atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_encode(state), allow_nan=False), encoding="utf-8")
    os.replace(tmp, path)


def read_checkpoint(path: Path, max_depth: int = 16):
    """The checkpoint at ``path``, or None when there is none."""
    if not path.is_file():
        return None
    try:
        data = loads(path.read_bytes(), str(path), max_bytes=MAX_BYTES, max_depth=max_depth + 1, max_int=2**128)
    except UntrustedError as exc:
        raise ScenarioError(f"--resume: {exc}") from None
    return _decode(data)
