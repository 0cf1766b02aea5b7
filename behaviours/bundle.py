"""Behaviour bundles: a learned stack as a JSON file, written by a learning run and read
by the simulator or, later, the phone runtime.

Format (UTF-8 JSON, at most 1 MB)::

    {"format": "phonebots-bundle", "version": 1,
     "layers": [{"type": "balance", "params": [...], "options": {...}},
                {"type": "forage", "params": [...], "options": {"low_leds": 1}}],
     "calibration": {"motor": {"counts_per_rev": 1920, ...}, "imu": {...},
                     "camera": {...}, "thresholds": {"stale_s": 0.012, ...}},
     "source": {"scenario": "forage", "method": "EPHE-AB-mean", "run": 2, "return": 7445.9},
     "hash": "<sha256 of the canonical JSON of everything else>"}

``calibration`` (optional; every key has a default,
:data:`behaviours.bundle_format.CALIBRATION` lists them with their ranges) is the
robot's: encoder counts and signs, PWM frequency, IMU offsets, camera frame, and the
runtime's safety thresholds. Layers are listed bottom (survival) to top; ``type`` is a
layer of :data:`behaviours.layers.LAYERS`, ``params`` follow its spec's order and
``options`` are the ones its spec lets a bundle set; the simulator builds each layer
with its numpy class (:data:`behaviours.stack.LAYER_CLASSES`).

A bundle is untrusted input: it is parsed by :func:`untrusted.loads` only (never eval,
exec or pickle: at most 1 MB, nested at most 16 deep, finite numbers, integers within
±2**53, no repeated key), and every layer type, parameter count, number and option is
checked, ``version`` must be the integer 1, and the content hash must be there and
match (a changed or truncated bundle is refused); a problem raises :class:`BundleError`
naming the field's JSON path (:func:`behaviours.bundle_format.check_bundle` lists the
checks).
"""

from __future__ import annotations

import json
import numbers
from pathlib import Path

from numpy import bool_ as np_bool

from behaviours.bundle_format import (
    DEFAULT_CALIBRATION,
    FORMAT,
    MAX_BYTES,
    VERSION,
    BundleError,
    check_body,
    content_hash,
    parse_bundle,
)
from behaviours.bundle_format import check_bundle as _check
from behaviours.stack import Stack, layer

__all__ = ["BundleError", "bundle_dict", "write_bundle", "read_bundle", "stack_from_bundle"]


def _floats(params, k: int) -> list[float]:
    out = []
    for j, v in enumerate(params):
        if isinstance(v, (bool, np_bool)) or not isinstance(v, numbers.Real):
            raise BundleError(f"must be a number, got {v!r:.60}", f"$.layers[{k}].params[{j}]")
        try:
            out.append(float(v))
        except OverflowError:  # an int beyond any float
            raise BundleError("must be a finite number of size at most 1e9, got an integer beyond any float",
                              f"$.layers[{k}].params[{j}]") from None
    return out


def bundle_dict(
    layers: list[tuple[str, list, dict]], source: dict | None = None, calibration: dict | None = None
) -> dict:
    """A bundle from ``(type, params, options)`` triples, validated; ``calibration``
    overrides the defaults section by section."""
    cal = {sec: dict(vals) for sec, vals in DEFAULT_CALIBRATION.items()}
    for sec, vals in (calibration or {}).items():
        cal[sec] = {**cal.get(sec, {}), **vals} if isinstance(vals, dict) else vals
    data = {
        "format": FORMAT,
        "version": VERSION,
        "layers": [{"type": t, "params": _floats(p, k), "options": dict(o)} for k, (t, p, o) in enumerate(layers)],
        "calibration": cal,
        "source": dict(source or {}),
    }
    check_body(data)  # before hashing: a non-finite number gets its message, not json's
    data["hash"] = content_hash(data)
    return data


def write_bundle(path, data: dict) -> Path:
    _check(data)
    path = Path(path)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def read_bundle(path) -> dict:
    """The checked bundle in the file ``path`` (:func:`behaviours.bundle_format.parse_bundle`);
    a :class:`BundleError` naming the file and the bad field."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_BYTES + 1)  # a larger file is refused without reading it all
    except OSError as exc:
        raise BundleError(f"cannot read: {exc.strerror or exc}", what=str(path)) from None
    if len(raw) > MAX_BYTES:
        raise BundleError(f"larger than the limit of {MAX_BYTES} bytes", what=str(path))
    return parse_bundle(raw, str(path))


def stack_from_bundle(data: dict) -> Stack:
    """The stack a bundle describes (validated first)."""
    _check(data)
    try:
        return Stack(
            [layer(d["type"], d["params"], **d.get("options", {})) for d in data["layers"]]
        )
    except (TypeError, ValueError) as exc:
        raise BundleError(f"cannot build the stack: {exc}") from None
