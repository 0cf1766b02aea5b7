"""One reader for untrusted structured input: JSON text (bundles, genomes, telemetry,
strategy files, bridge messages) and already-parsed trees (scenario TOML values).

Pure Python with no dependencies, so every package imports it, the phone runtime too.

What it guarantees of a tree it returns, or else raises :class:`UntrustedError` naming
the path of the first bad field (``$.layers[0].params[2]``):

* the text is at most ``max_bytes`` bytes of UTF-8 and nests at most ``max_depth``
  arrays and objects (checked before the parser runs, so a deep text never reaches
  Python's recursion limit);
* every float is finite (``NaN``, ``Infinity`` and overflowing literals such as
  ``1e400`` are refused), and every integer lies within ``±max_int`` (default ``2**53``:
  exactly representable as a float, so ``float(v)`` never overflows or rounds);
* no object repeats a key;
* bools stay bools: :func:`number` refuses them where a number is asked for.

Only :mod:`json` parses (never eval, exec or pickle).
"""

from __future__ import annotations

import json
import math
import re

__all__ = ["UntrustedError", "loads", "check_tree", "number", "short", "MAX_INT"]

#: the largest integer magnitude accepted by default: every integer up to it is a float
MAX_INT = 2**53
MAX_DEPTH = 32
MAX_BYTES = 1 << 20

#: a string, or an unterminated one to the end of the text: possessive, so each quote is
#: scanned once (an unterminated string must not make every later quote rescan the rest)
_STRING = re.compile(r'"(?:[^"\\]++|\\.)*+(?:"|\\?\Z)', re.S)
_BRACKET = re.compile(r"[\[\]{}]")


class UntrustedError(ValueError):
    """Bad untrusted input; ``path`` is the JSON path of the bad field ('$' for the
    whole text) and ``reason`` says what is wrong with it."""

    def __init__(self, what: str, path: str, reason: str) -> None:
        self.what, self.path, self.reason = what, path, reason
        super().__init__(f"{what}: {path}: {reason}" if path != "$" else f"{what}: {reason}")


class _NonFinite:
    def __init__(self, name: str) -> None:
        self.name = name


class _Duplicate:
    def __init__(self, key: str) -> None:
        self.key = key


def _pairs(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            return _Duplicate(k)
        out[k] = v
    return out


def _depth(text: str) -> int:
    """The deepest nesting of arrays and objects in JSON ``text`` (strings skipped)."""
    depth = deepest = 0
    for m in _BRACKET.finditer(_STRING.sub('""', text)):
        if m.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth -= 1
    return deepest


def loads(
    text, what: str = "input", *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH, max_int: int = MAX_INT
):
    """Parse untrusted JSON ``text`` (str or bytes) and check it (see the module
    docstring); ``what`` names the input in messages ("bundle x.json")."""
    if isinstance(text, (bytes, bytearray)):
        if len(text) > max_bytes:
            raise UntrustedError(what, "$", f"{len(text)} bytes, more than the limit of {max_bytes}")
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise UntrustedError(what, "$", f"not UTF-8 ({exc.reason} at byte {exc.start})") from None
    elif not isinstance(text, str):
        raise UntrustedError(what, "$", f"must be text, got {type(text).__name__}")
    elif len(text) > max_bytes or len(text.encode("utf-8", "surrogatepass")) > max_bytes:
        raise UntrustedError(what, "$", f"more than the limit of {max_bytes} bytes")
    deepest = _depth(text)
    if deepest > max_depth:
        raise UntrustedError(what, "$", f"nested {deepest} deep, more than the limit of {max_depth}")
    try:
        # integers are parsed by digit count first: int() of thousands of digits is slow
        data = json.loads(
            text,
            parse_constant=_NonFinite,
            object_pairs_hook=_pairs,
            parse_int=lambda s: int(s) if len(s) <= 40 else _NonFinite(f"integer of {len(s)} digits"),
        )
    except RecursionError:  # the depth pre-check makes this unreachable for valid JSON
        raise UntrustedError(what, "$", "nested too deep") from None
    except ValueError as exc:
        raise UntrustedError(what, "$", f"not JSON ({exc})") from None
    check_tree(data, what, max_depth=max_depth, max_int=max_int)
    return data


def check_tree(data, what: str = "input", *, max_depth: int = MAX_DEPTH, max_int: int = MAX_INT, path: str = "$"):
    """Check an already-parsed tree (dicts, lists, str, bool, int, float, None; TOML's
    dates pass as leaves) as :func:`loads` does; returns ``data``."""
    stack = [(data, path, 0)]
    while stack:
        v, p, d = stack.pop()
        if d > max_depth:
            raise UntrustedError(what, p, f"nested more than the limit of {max_depth}")
        if isinstance(v, bool) or v is None or isinstance(v, str):
            continue
        if isinstance(v, int):
            if abs(v) > max_int:
                raise UntrustedError(what, p, f"integer {_size(v)} is beyond ±{max_int}")
        elif isinstance(v, float):
            if not math.isfinite(v):
                raise UntrustedError(what, p, f"non-finite number {v!r}")
        elif isinstance(v, _NonFinite):
            raise UntrustedError(what, p, f"non-finite number {v.name}" if not v.name.startswith("integer") else
                                 f"{v.name} is beyond ±{max_int}")  # fmt: skip
        elif isinstance(v, _Duplicate):
            raise UntrustedError(what, p, f"repeats the key {v.key!r}")
        elif isinstance(v, dict):
            for k, x in v.items():
                stack.append((x, f"{p}.{k}" if _plain(k) else f"{p}[{json.dumps(str(k))}]", d + 1))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                stack.append((x, f"{p}[{i}]", d + 1))
    return data


def number(value, what: str, path: str, *, minimum=None, maximum=None, integer: bool = False):
    """``value`` as a checked number: not a bool, finite, an integer if asked, within
    ``[minimum, maximum]``; else :class:`UntrustedError` naming ``path``."""
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UntrustedError(what, path, f"must be {kind}, got {short(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise UntrustedError(what, path, f"must be a finite number, got {value!r}")
    if integer and not isinstance(value, int):
        if not float(value).is_integer():
            raise UntrustedError(what, path, f"must be an integer, got {value!r}")
        value = int(value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        lo = "-inf" if minimum is None else minimum
        hi = "inf" if maximum is None else maximum
        raise UntrustedError(what, path, f"must lie in [{lo}, {hi}], got {short(value)}")
    return value


def _plain(key) -> bool:
    return isinstance(key, str) and key.isidentifier()


def short(v) -> str:
    """``v`` as it is quoted in an error message: its repr cut to 60 characters, and an
    integer of more than 15 digits by its size (its digits may be too many to print)."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**15:
        return f"an integer {_size(v)}"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _size(v: int) -> str:
    """An integer by its value, or by its size past 15 digits."""
    return str(v) if abs(v) <= 10**15 else f"of about {int(v.bit_length() * 0.30103) + 1} digits"
