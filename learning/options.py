"""Typed hyperparameters: each strategy declares its options once, as a frozen pydantic model.

A strategy class names its model (``Strategy.Options``); each field is one
hyperparameter with its type, default and bounds, and the line under it (an attribute
docstring, ``Options.model_fields[name].description``) says what it means, in which
unit, and where the thesis sets it. The constructor takes its keyword options from the
model (the defaults live only there), a saved file's ``hyper`` is checked against the
same model, scenario files build their per-strategy ``[[method]]`` tables from it
(:mod:`scenarios.schema`), and the tables of ``docs/learning.md`` are
:func:`options_table` (tested).

Types: :data:`Int` (an integer, not a bool), :data:`Real` (a finite number), :data:`Flag`
(true or false), a ``Literal`` choice, and :class:`PerCoordinate` (one number for every
coordinate, or a list of one number per coordinate, broadcast by the strategy to the
``d`` entries it keeps). numpy scalars and arrays are taken as the numbers they hold.

A check that spans fields (``k`` at most ``popsize``) raises :class:`OptionError` naming
the field; :func:`problems` turns a ``ValidationError`` into ``(path, reason)`` pairs
that name the field (``k``, ``perturbation[2]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Union

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainValidator, Strict, ValidationError

from untrusted import short

__all__ = [
    "Options",
    "SigmaTolOptions",
    "GaussianOptions",
    "OptionError",
    "PerCoordinate",
    "PerCoordinateReal",
    "PerCoordinatePositive",
    "Int",
    "Real",
    "Flag",
    "problems",
    "options_table",
    "MAX_COUNT",
    "LIMIT",
]

#: the largest magnitude of a mean, sigma or covariance entry (ask's samples stay finite)
LIMIT = 1e300
#: the largest count (iterations, k, reuse)
MAX_COUNT = 2**53


def _plain(v):
    """A numpy scalar as the Python number it holds (a numpy bool stays a bool)."""
    return v.item() if isinstance(v, np.generic) else v


#: an integer (a bool is not one, nor is 2.0)
Int = Annotated[int, BeforeValidator(_plain), Strict()]
#: a finite number (ints become floats; a bool is not a number)
Real = Annotated[float, BeforeValidator(_plain), Strict()]
#: true or false
Flag = Annotated[bool, BeforeValidator(_plain), Strict()]


class OptionError(ValueError):
    """A bad option found by a check of the whole model or of a list: ``field`` is the
    path below where pydantic reports the error (``k``, or ``[2]`` for a list entry)."""

    def __init__(self, field: str, reason: str) -> None:
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


@dataclass(frozen=True)
class PerCoordinate:
    """The validator of an option given as one number for every coordinate or one
    number per coordinate (a non-empty list): finite, and > ``above`` when given."""

    above: float | None = None

    def __call__(self, value: Any) -> float | tuple[float, ...]:
        value = value.tolist() if isinstance(value, np.ndarray) else _plain(value)
        one = not isinstance(value, (list, tuple))
        items = [_plain(x) for x in ([value] if one else value)]
        if not items or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in items):
            raise ValueError(f"must be a number or a non-empty list of numbers, got {short(value)}")
        for i, x in enumerate(items):
            where = "" if one else f"[{i}]"
            if not math.isfinite(x):
                raise OptionError(where, f"must be finite, got {x!r}")
            if self.above is not None and not x > self.above:
                raise OptionError(where, f"must be > {self.above:g}, got {x!r}")
            if abs(x) > LIMIT:
                raise OptionError(where, f"must lie in [-{LIMIT:g}, {LIMIT:g}], got {x!r}")
        return float(items[0]) if one else tuple(float(x) for x in items)

    @staticmethod
    def of(above: float | None = None):
        """The annotation of such an option: its value is a float or a tuple of floats
        (typed Any for pydantic, which then dumps either as it is)."""
        return Annotated[Any, PlainValidator(PerCoordinate(above))]


#: a per-coordinate number (learning rates)
PerCoordinateReal = PerCoordinate.of()
#: a per-coordinate number > 0 (spreads)
PerCoordinatePositive = PerCoordinate.of(above=0.0)


class Options(BaseModel):
    """The options every strategy has. Subclasses add theirs; a field is a
    hyperparameter, the line under it its meaning."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, use_attribute_docstrings=True)

    #: options whose None default stands for popsize // 2 (resolved by :meth:`resolved`)
    half_popsize: ClassVar[tuple[str, ...]] = ()

    popsize: Int = Field(20, ge=2)
    """N, parameter vectors per iteration (thesis ch. 3: N = 20; FD evaluates its centre too)."""
    max_iterations: Int | None = Field(None, ge=0, le=MAX_COUNT)
    """stop() gives max_iterations after this many updates (None: never)."""

    @classmethod
    def per_coordinate(cls) -> tuple[str, ...]:
        """The options given per coordinate (:class:`PerCoordinate`)."""
        return tuple(
            name for name, f in cls.model_fields.items() if any(isinstance(getattr(m, "func", None), PerCoordinate) for m in f.metadata)
        )

    def resolved(self) -> dict:
        """The values as the strategy keeps them: None defaults standing for N/2 set."""
        out = dict(self)
        for name in self.half_popsize:
            if out[name] is None:
                out[name] = self.popsize // 2
        return out

    def _at_most_popsize(self, name: str) -> None:
        value = getattr(self, name)
        if value is not None and value > self.popsize:
            raise OptionError(name, f"must lie in [1, popsize = {self.popsize}], got {value}")


class SigmaTolOptions(Options):
    sigma_tol: Real | None = Field(None, ge=0.0, le=LIMIT)
    """stop() gives sigma_tol once every sigma is at most this (None: never)."""


class GaussianOptions(SigmaTolOptions):
    sigma_floor: Real = Field(1e-10, gt=0.0, le=math.sqrt(LIMIT))
    """the smallest sigma an update may leave, per coordinate (keeps the Gaussian proper; FEM squares it)."""


_REASONS = {
    "greater_than": lambda c: f"must be > {_num(c['gt'])}",
    "greater_than_equal": lambda c: f"must be >= {_num(c['ge'])}",
    "less_than": lambda c: f"must be < {_num(c['lt'])}",
    "less_than_equal": lambda c: f"must be <= {_num(c['le'])}",
    "int_type": lambda c: "must be an integer",
    "int_from_float": lambda c: "must be an integer",
    "float_type": lambda c: "must be a number",
    "bool_type": lambda c: "must be true or false",
    "finite_number": lambda c: "must be finite",
    "literal_error": lambda c: f"must be one of {c['expected']}",
    "missing": lambda c: "missing",
    "extra_forbidden": lambda c: "unknown option",
}


def _num(x) -> str:
    if isinstance(x, int) and x == MAX_COUNT:
        return "2^53"
    return f"{x:g}" if isinstance(x, float) else str(x)


def problems(err: ValidationError) -> list[tuple[str, str]]:
    """``(path, reason)`` for each error of an options model: path ``k``,
    ``perturbation[2]`` (empty: the whole model), reason ``must be > 0, got 0.0``."""
    out = []
    for e in err.errors():
        path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in e["loc"]).removeprefix(".")
        exc = (e.get("ctx") or {}).get("error")
        if isinstance(exc, OptionError):
            sep = "" if not path or exc.field.startswith("[") or not exc.field else "."
            out.append((path + sep + exc.field, exc.reason))
            continue
        if e["type"] == "value_error":
            out.append((path, e["msg"].removeprefix("Value error, ")))
            continue
        reason = _REASONS[e["type"]](e.get("ctx") or {}) if e["type"] in _REASONS else e["msg"]
        if e["type"] not in ("missing", "extra_forbidden"):
            reason += f", got {short(e['input'])}"
        out.append((path, reason))
    return out


def _type(f) -> str:
    ann = f.annotation
    if any(isinstance(getattr(m, "func", None), PerCoordinate) for m in f.metadata):
        return "number or list of d numbers"
    args = getattr(ann, "__args__", ())
    if getattr(ann, "__origin__", None) is Union:
        inner = [a for a in args if a is not type(None)]
        return _type_name(inner[0]) + " or None"
    return _type_name(ann)


def _type_name(ann) -> str:
    if getattr(ann, "__origin__", None) is not None and str(getattr(ann, "__origin__")) == "typing.Literal":
        return " / ".join(f"`{a}`" for a in ann.__args__)
    return {int: "integer", float: "number", bool: "true / false"}.get(getattr(ann, "__origin__", ann), str(ann))


def _bounds(f) -> str:
    parts = []
    for m in f.metadata:
        for attr, sign in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            if getattr(m, attr, None) is not None:
                parts.append(f"{sign} {_num(getattr(m, attr))}")
        pc = getattr(m, "func", None)
        if isinstance(pc, PerCoordinate) and pc.above is not None:
            parts.append(f"> {_num(pc.above)} each")
    return ", ".join(parts)


def options_table(options: type[Options], own: bool = False) -> str:
    """A markdown table of a model's options (``own``: only those beyond the common
    ones of :class:`GaussianOptions`): name, type, default, bounds and meaning."""
    names = [n for n in options.model_fields if not (own and n in GaussianOptions.model_fields)]
    lines = ["| option | type | default | bounds | meaning |", "|---|---|---|---|---|"]
    for name in names:
        f = options.model_fields[name]
        if f.is_required():
            default = "required"
        else:
            default = "None" if f.default is None else (f"`{f.default}`" if isinstance(f.default, str) else _num(f.default))
        lines.append(f"| `{name}` | {_type(f)} | {default} | {_bounds(f)} | {f.description or ''} |")
    return "\n".join(lines)
