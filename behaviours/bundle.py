"""Behaviour bundles: a learned stack as a JSON file, written by a learning run and read
by the simulator or, later, the phone runtime.

Format (UTF-8 JSON, at most 1 MB)::

    {"format": "phonebots-bundle", "version": 1,
     "layers": [{"type": "balance", "params": [...], "options": {...}},
                {"type": "forage", "params": [...], "options": {"low_leds": 1}}],
     "source": {"scenario": "forage", "method": "EPHE-AB-mean", "run": 2, "return": 7445.9}}

Layers are listed bottom (survival) to top; ``params`` follow the layer's
:class:`behaviours.layers.ParamSpec` order. A bundle is untrusted input: it is parsed
with ``json`` only (never eval, exec or pickle), and every layer type, parameter count,
number and option is checked; a problem raises :class:`BundleError` naming it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from behaviours.layers import Approach, Balance, Forage, Mate, Stack

__all__ = ["BundleError", "LAYER_TYPES", "bundle_dict", "write_bundle", "read_bundle", "stack_from_bundle"]

FORMAT, VERSION = "phonebots-bundle", 1
MAX_BYTES = 1_000_000
LAYER_TYPES = {"balance": Balance, "approach": Approach, "forage": Forage, "mate": Mate}
#: options each layer type accepts from a bundle, with their types
_OPTIONS = {
    "balance": {"angle_unit": str},
    "approach": {"angle_unit": str, "colour": str, "d_target": float},
    "forage": {"angle_unit": str, "low_leds": int},
    "mate": {"angle_unit": str, "d_thre": float, "qr_timeout_s": float, "retries": int},
}


class BundleError(ValueError):
    """A bundle file or dict that is not a valid behaviour bundle."""


def bundle_dict(layers: list[tuple[str, list, dict]], source: dict | None = None) -> dict:
    """A bundle from ``(type, params, options)`` triples, validated."""
    data = {
        "format": FORMAT,
        "version": VERSION,
        "layers": [{"type": t, "params": [float(v) for v in p], "options": dict(o)} for t, p, o in layers],
        "source": dict(source or {}),
    }
    _check(data)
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


def _check(data) -> None:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise BundleError(f"format must be {FORMAT!r}")
    if data.get("version") != VERSION:
        raise BundleError(f"unsupported version {data.get('version')!r} (this phonebots reads {VERSION})")
    extra = set(data) - {"format", "version", "layers", "source"}
    if extra:
        raise BundleError(f"unknown keys {sorted(extra)}")
    layers = data.get("layers")
    if not isinstance(layers, list) or not 1 <= len(layers) <= 16:
        raise BundleError("layers must be a list of 1 to 16 layers")
    for k, layer in enumerate(layers):
        where = f"layers.{k}"
        if not isinstance(layer, dict) or set(layer) - {"type", "params", "options"} or "type" not in layer:
            raise BundleError(f"{where}: a layer is {{type, params, options}}")
        t = layer["type"]
        if t not in LAYER_TYPES:
            raise BundleError(f"{where}.type: {t!r} is not a layer (allowed: {', '.join(LAYER_TYPES)})")
        params = layer.get("params")
        dim = LAYER_TYPES[t].spec.dim
        if not isinstance(params, list) or len(params) != dim:
            raise BundleError(f"{where}.params: {t} takes {dim} numbers")
        for j, v in enumerate(params):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 1e9:
                raise BundleError(f"{where}.params.{j}: must be a finite number of size at most 1e9, got {v!r}")
        options = layer.get("options", {})
        if not isinstance(options, dict):
            raise BundleError(f"{where}.options: must be a table")
        for key, value in options.items():
            kind = _OPTIONS[t].get(key)
            if kind is None:
                raise BundleError(f"{where}.options.{key}: unknown (allowed: {', '.join(_OPTIONS[t])})")
            ok = isinstance(value, kind) and not isinstance(value, bool) or (kind is float and isinstance(value, int) and not isinstance(value, bool))
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise BundleError(f"{where}.options.{key}: must be {kind.__name__}, got {value!r}")
    if not isinstance(data.get("source", {}), dict):
        raise BundleError("source must be a table")


def stack_from_bundle(data: dict) -> Stack:
    """The stack a bundle describes (validated first)."""
    _check(data)
    try:
        return Stack([LAYER_TYPES[layer["type"]](layer["params"], **layer.get("options", {})) for layer in data["layers"]])
    except (TypeError, ValueError) as exc:
        raise BundleError(f"cannot build the stack: {exc}") from None
