"""Exact snapshots of runtime state as JSON-able data, for runs that resume.

``pack`` turns numpy arrays, lists, tuples, dicts and scalars into JSON data; ``unpack``
is its inverse, bit for bit: every float is written with :meth:`float.hex` (exact, and
NaN and the infinities pass, which JSON numbers cannot carry). ``save_attrs`` and
``load_attrs`` do it for named attributes of an object (a class's ``_STATE``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["pack", "unpack", "save_attrs", "load_attrs"]

_DTYPES = ("float64", "float32", "int64", "int32", "bool")


def pack(value):
    if isinstance(value, np.ndarray):
        if value.dtype.name not in _DTYPES:
            raise TypeError(f"cannot snapshot an array of {value.dtype}")
        flat = value.ravel().tolist()
        if value.dtype.kind == "f":
            flat = [float(v).hex() for v in flat]
        return {"array": value.dtype.name, "shape": list(value.shape), "data": flat}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return {"float": float(value).hex()}
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return {"list" if isinstance(value, list) else "tuple": [pack(v) for v in value]}
    raise TypeError(f"cannot snapshot a {type(value).__name__}")


def unpack(data):
    """The value :func:`pack` saved; ValueError on data it did not write."""
    if data is None or isinstance(data, (bool, int, str)):
        return data
    if isinstance(data, dict) and len(data) == 1:
        (kind, v), = data.items()
        if kind == "float" and isinstance(v, str):
            return float.fromhex(v)
        if kind in ("list", "tuple") and isinstance(v, list):
            items = [unpack(x) for x in v]
            return items if kind == "list" else tuple(items)
    if isinstance(data, dict) and set(data) == {"array", "shape", "data"} and data["array"] in _DTYPES:
        dtype, shape, flat = np.dtype(data["array"]), data["shape"], data["data"]
        if not (isinstance(shape, list) and all(isinstance(s, int) and s >= 0 for s in shape)):
            raise ValueError(f"a snapshot array's shape must be non-negative integers, got {shape!r}")
        if dtype.kind == "f":
            flat = [float.fromhex(v) for v in flat]
        arr = np.array(flat, dtype=dtype)
        if arr.size != int(np.prod(shape)):
            raise ValueError(f"a snapshot array of shape {shape} holds {arr.size} values")
        return arr.reshape(shape)
    raise ValueError(f"not snapshot data: {str(data)[:80]}")


def save_attrs(obj, names) -> dict:
    return {name: pack(getattr(obj, name)) for name in names}


def load_attrs(obj, names, data: dict) -> None:
    missing = [n for n in names if n not in data]
    if missing:
        raise ValueError(f"the snapshot of a {type(obj).__name__} lacks {', '.join(missing)}")
    for name in names:
        setattr(obj, name, unpack(data[name]))
