"""The genome a robot shows as a QR code when it mates (thesis §4.3): its policy
hyperparameters, an id and a checksum, as canonical JSON.

Payload (UTF-8 JSON, at most :data:`MAX_PAYLOAD_CHARS` characters)::

    {"v": 1, "id": "robot_3", "layer": "approach", "theta": [290.0, ...], "crc": 123456789}

``crc`` is the CRC-32 of the canonical JSON of the other four fields (sorted keys, no
spaces). A received payload is untrusted: :func:`decode` parses it with the standard
JSON parser only (never eval, exec or pickle) and rejects, with a :class:`GenomeError`
naming the problem, anything that is too long, not JSON, not exactly these keys, of
the wrong type, with a non-finite or out-of-range number (JSON's NaN and Infinity
tokens included), or with a checksum that does not match.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from dataclasses import dataclass

__all__ = ["Genome", "GenomeError", "encode", "decode", "MAX_PAYLOAD_CHARS", "MAX_GENES"]

MAX_PAYLOAD_CHARS = 1200
MAX_GENES = 64
MAX_ABS_GENE = 1e9
_ID = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
_KEYS = {"v", "id", "layer", "theta", "crc"}


class GenomeError(ValueError):
    """A payload that is not a valid genome."""


@dataclass(frozen=True)
class Genome:
    id: str
    layer: str
    theta: tuple

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not _ID.match(self.id):
            raise GenomeError(f"id must be 1-32 letters, digits or _.-, got {self.id!r}")
        if not isinstance(self.layer, str) or not _ID.match(self.layer):
            raise GenomeError(f"layer must be 1-32 letters, digits or _.-, got {self.layer!r}")
        if not isinstance(self.theta, tuple) or not 1 <= len(self.theta) <= MAX_GENES:
            raise GenomeError(f"theta must hold 1 to {MAX_GENES} numbers")
        for k, g in enumerate(self.theta):
            if isinstance(g, bool) or not isinstance(g, (int, float)):
                raise GenomeError(f"theta[{k}] must be a number, got {g!r}")
            if not math.isfinite(g) or abs(g) > MAX_ABS_GENE:
                raise GenomeError(f"theta[{k}] must be finite and at most {MAX_ABS_GENE:g} in size, got {g!r}")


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


def _reject_constant(name: str):
    raise GenomeError(f"non-finite number {name} in the payload")


def decode(text) -> Genome:
    """Validate and parse a received payload; :class:`GenomeError` on any problem."""
    if not isinstance(text, str):
        raise GenomeError(f"a payload must be text, got {type(text).__name__}")
    if len(text) > MAX_PAYLOAD_CHARS:
        raise GenomeError(f"the payload has {len(text)} characters, more than {MAX_PAYLOAD_CHARS}")
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except GenomeError:
        raise
    except (ValueError, RecursionError) as exc:
        raise GenomeError(f"the payload is not JSON ({exc})") from None
    if not isinstance(data, dict) or set(data) != _KEYS:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise GenomeError(f"the payload must have exactly the keys {sorted(_KEYS)}, got {got}")
    if data["v"] != 1 or isinstance(data["v"], bool):
        raise GenomeError(f"unknown payload version {data['v']!r}")
    if not isinstance(data["theta"], list):
        raise GenomeError("theta must be a list of numbers")
    if not isinstance(data["crc"], int) or isinstance(data["crc"], bool):
        raise GenomeError("crc must be an integer")
    genome = Genome(data["id"], data["layer"], tuple(data["theta"]))
    body = {k: data[k] for k in ("v", "id", "layer", "theta")}
    if zlib.crc32(_canonical(body).encode()) != data["crc"]:
        raise GenomeError("the checksum does not match: the payload is corrupted")
    return genome
