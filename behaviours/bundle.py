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
runtime's safety thresholds. Layers are listed bottom (survival) to top; ``params`` follow the layer's
:class:`behaviours.layers.ParamSpec` order. A bundle is untrusted input: it is parsed
with ``json`` only (never eval, exec or pickle), and every layer type, parameter count,
number and option is checked, and the content hash must match (a changed or truncated
bundle is refused); a problem raises :class:`BundleError` naming it.
"""

from __future__ import annotations

import json
from pathlib import Path

from behaviours.bundle_format import DEFAULT_CALIBRATION, FORMAT, MAX_BYTES, VERSION, BundleError, content_hash
from behaviours.bundle_format import check_bundle as _check
from behaviours.layers import Approach, Balance, Forage, Mate, Stack

__all__ = ["BundleError", "LAYER_TYPES", "bundle_dict", "write_bundle", "read_bundle", "stack_from_bundle"]

LAYER_TYPES = {"balance": Balance, "approach": Approach, "forage": Forage, "mate": Mate}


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
        "layers": [{"type": t, "params": [float(v) for v in p], "options": dict(o)} for t, p, o in layers],
        "calibration": cal,
        "source": dict(source or {}),
    }
    _check(data)  # before hashing: a non-finite number gets its message, not json's
    data["hash"] = content_hash(data)
    return data


def write_bundle(path, data: dict) -> Path:
    _check(data)
    path = Path(path)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def _reject(name):
    raise BundleError(f"non-finite number {name}")


def read_bundle(path) -> dict:
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise BundleError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_BYTES:
        raise BundleError(f"{path}: larger than {MAX_BYTES} bytes")
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_reject)
    except BundleError as exc:
        raise BundleError(f"{path}: {exc}") from None
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise BundleError(f"{path}: not JSON ({exc})") from None
    try:
        _check(data)
    except BundleError as exc:
        raise BundleError(f"{path}: {exc}") from None
    return data


def stack_from_bundle(data: dict) -> Stack:
    """The stack a bundle describes (validated first)."""
    _check(data)
    try:
        return Stack(
            [LAYER_TYPES[layer["type"]](layer["params"], **layer.get("options", {})) for layer in data["layers"]]
        )
    except (TypeError, ValueError) as exc:
        raise BundleError(f"cannot build the stack: {exc}") from None
