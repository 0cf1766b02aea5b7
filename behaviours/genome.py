"""The genome a robot shows as a QR code when it mates (thesis §4.3): its policy
hyperparameters, an id and a checksum, as canonical JSON.

Payload (UTF-8 JSON, at most :data:`MAX_PAYLOAD_CHARS` characters)::

    {"v": 1, "id": "robot_3", "layer": "approach", "theta": [290.0, ...], "crc": 123456789}

``crc`` is the CRC-32 of the canonical JSON of the other four fields (sorted keys, no
spaces). A received payload is untrusted: :func:`decode` parses it with
:func:`untrusted.loads` only (never eval, exec or pickle; at most
:data:`MAX_PAYLOAD_CHARS` bytes, nested at most 2 deep, every float finite, every
integer within ±2**53, no repeated key) and rejects, with a :class:`GenomeError`
naming the problem and the field's JSON path (``$.theta[3]``), anything that is too
long, not JSON, not exactly these keys, of the wrong type (a bool is not a number,
``v`` is the integer 1), with a non-finite or out-of-range number (JSON's NaN and
Infinity tokens, ``1e400`` and integers beyond any float included), or with a checksum
that does not match.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from dataclasses import dataclass

from untrusted import UntrustedError, loads

__all__ = ["Genome", "GenomeError", "encode", "decode", "MAX_PAYLOAD_CHARS", "MAX_GENES"]

MAX_PAYLOAD_CHARS = 1200
MAX_GENES = 64
MAX_ABS_GENE = 1e9
#: the payload's nesting: the object and its theta list
MAX_DEPTH = 2
_ID = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
_KEYS = {"v", "id", "layer", "theta", "crc"}


class GenomeError(ValueError):
    """A payload that is not a valid genome; ``path`` is the JSON path of the bad field
    ('$' for the whole payload)."""

    def __init__(self, message: str, path: str = "$") -> None:
        super().__init__(message)
        self.path = path


@dataclass(frozen=True)
class Genome:
    id: str
    layer: str
    theta: tuple

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not _ID.match(self.id):
            raise GenomeError(f"id must be 1-32 letters, digits or _.-, got {self.id!r:.60}", "$.id")
        if not isinstance(self.layer, str) or not _ID.match(self.layer):
            raise GenomeError(f"layer must be 1-32 letters, digits or _.-, got {self.layer!r:.60}", "$.layer")
        if not isinstance(self.theta, tuple) or not 1 <= len(self.theta) <= MAX_GENES:
            raise GenomeError(f"theta must hold 1 to {MAX_GENES} numbers", "$.theta")
        for k, g in enumerate(self.theta):
            if isinstance(g, bool) or not isinstance(g, (int, float)):
                raise GenomeError(f"theta[{k}] must be a number, got {g!r:.60}", f"$.theta[{k}]")
            # the size first: an int is compared exactly (math.isfinite would overflow on 10**400)
            if abs(g) > MAX_ABS_GENE or not math.isfinite(g):
                raise GenomeError(
                    f"theta[{k}] must be finite and at most {MAX_ABS_GENE:g} in size, got {_size(g)}", f"$.theta[{k}]"
                )


def _size(g) -> str:
    if isinstance(g, int) and abs(g) > 10**15:
        return f"an integer of about {int(g.bit_length() * 0.30103) + 1} digits"
    return repr(g)


def _canonical(fields: dict) -> str:
    return json.dumps(fields, sort_keys=True, separators=(",", ":"), allow_nan=False)


def encode(genome: Genome) -> str:
    """The payload text of a genome."""
    body = {"v": 1, "id": genome.id, "layer": genome.layer, "theta": [float(g) for g in genome.theta]}
    crc = zlib.crc32(_canonical(body).encode())
    text = _canonical({**body, "crc": crc})
    if len(text) > MAX_PAYLOAD_CHARS:
        raise GenomeError(f"the payload has {len(text)} characters, more than {MAX_PAYLOAD_CHARS}")
    return text


def decode(text) -> Genome:
    """Validate and parse a received payload; :class:`GenomeError` on any problem."""
    if not isinstance(text, str):
        raise GenomeError(f"a payload must be text, got {type(text).__name__}")
    if len(text) > MAX_PAYLOAD_CHARS:
        raise GenomeError(f"the payload has {len(text)} characters, more than {MAX_PAYLOAD_CHARS}")
    try:
        data = loads(text, "the payload", max_bytes=MAX_PAYLOAD_CHARS, max_depth=MAX_DEPTH)
    except UntrustedError as exc:
        raise GenomeError(str(exc), exc.path) from None
    if not isinstance(data, dict) or set(data) != _KEYS:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise GenomeError(f"the payload must have exactly the keys {sorted(_KEYS)}, got {got}")
    if type(data["v"]) is not int or data["v"] != 1:  # not a bool, not 1.0
        raise GenomeError(f"the payload: $.v: unknown payload version {data['v']!r} (this reads 1)", "$.v")
    if not isinstance(data["theta"], list):
        raise GenomeError("the payload: $.theta: must be a list of numbers", "$.theta")
    if type(data["crc"]) is not int or not 0 <= data["crc"] < 2**32:
        raise GenomeError(f"the payload: $.crc: must be a CRC-32, in [0, 2**32), got {data['crc']!r}", "$.crc")
    genome = Genome(data["id"], data["layer"], tuple(data["theta"]))
    body = {k: data[k] for k in ("v", "id", "layer", "theta")}
    if zlib.crc32(_canonical(body).encode()) != data["crc"]:
        raise GenomeError("the checksum does not match: the payload is corrupted")
    return genome
