r"""Telemetry: what the phone logs each tick, as NDJSON, and a strict reader for it.

One JSON object per line (pure Python, written by :class:`hw.phone.PhoneLoop`):

==============  ================================================================
``t``           the tick's time on the loop clock (s)
``stamp``       the IMU sample's timestamp (s; ``null`` when there was none)
``theta``       tilt (rad), ``theta_dot`` (rad/s): the IMU's reading
``phi_dot_L``,  encoder wheel speeds relative to the body (rad/s)
``phi_dot_R``
``u_L``,        the motor commands sent (±1000, after the safety limits)
``u_R``
``stopped``     the safety reason the motors were off ('' when running)
==============  ================================================================

:func:`read_log` reads a log back for :func:`hw.identify.identify_log` and is meant
for files from elsewhere: each line is parsed by :func:`untrusted.loads` (at most
:data:`MAX_LINE_BYTES`, nested at most :data:`MAX_DEPTH` deep, every float finite,
every integer within ±2**53, no repeated key), and a line that is not a JSON object with
real numbers in these fields (a bool is not one), or a file beyond ``max_bytes``, is
refused with a :class:`LogError` naming the file, the line and the field's JSON path
(``log.ndjson:4: $.theta: ...``).
"""

from __future__ import annotations

import json
import math

from untrusted import UntrustedError, loads

__all__ = ["Telemetry", "read_log", "FIELDS", "LogError"]

FIELDS = ("t", "stamp", "theta", "theta_dot", "phi_dot_L", "phi_dot_R", "u_L", "u_R", "stopped")
_NUMBERS = ("t", "theta", "theta_dot", "phi_dot_L", "phi_dot_R", "u_L", "u_R")
MAX_LOG_BYTES = 256 * 1024 * 1024
#: one record's line: the phone writes about 200 bytes
MAX_LINE_BYTES = 4096
#: a record is a flat object (one level more is allowed for a list-valued field)
MAX_DEPTH = 2


class LogError(ValueError):
    """A telemetry log that cannot be trusted."""


class Telemetry:
    """Collects tick records; ``stream`` (a text file or socket writer with ``write``)
    receives each as an NDJSON line as it happens; ``keep`` holds them in ``records``."""

    def __init__(self, stream=None, keep: bool = True) -> None:
        self.stream, self.keep = stream, keep
        self.records: list[dict] = []

    def record(self, now_s: float, stamp_s: float, obs: list, tick) -> None:
        from agents.observation import INDEX

        rec = {
            "t": now_s,
            "stamp": stamp_s if math.isfinite(stamp_s) else None,
            "theta": obs[INDEX["theta"]],
            "theta_dot": obs[INDEX["theta_dot"]],
            "phi_dot_L": obs[INDEX["phi_dot_L"]],
            "phi_dot_R": obs[INDEX["phi_dot_R"]],
            "u_L": tick.motors[0],
            "u_R": tick.motors[1],
            "stopped": tick.stopped,
        }
        if self.keep:
            self.records.append(rec)
        if self.stream is not None:
            self.stream.write(json.dumps(rec, separators=(",", ":")) + "\n")


def _finite(v) -> bool:
    """A real number, finite (ints are within ±2**53 after :func:`untrusted.loads`)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and (isinstance(v, int) or math.isfinite(v))


def _short(v) -> str:
    text = json.dumps(v) if isinstance(v, (str, list, dict)) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def read_log(source, max_bytes: int = MAX_LOG_BYTES) -> list[dict]:
    """Records of an NDJSON telemetry log: a path, or an iterable of lines."""
    name = "telemetry"
    if isinstance(source, str) or hasattr(source, "__fspath__"):
        import os

        name = str(source)
        try:
            size = os.path.getsize(source)
        except OSError as exc:
            raise LogError(f"{name}: cannot read: {exc.strerror or exc}") from None
        if size > max_bytes:
            raise LogError(f"{name}: {size} bytes is over the limit of {max_bytes}")
        with open(source, encoding="utf-8", errors="strict") as fh:
            try:
                lines = fh.read().splitlines()
            except UnicodeDecodeError as exc:
                raise LogError(f"{name}: not UTF-8 text ({exc.reason})") from None
    else:
        lines = list(source)
    out, total = [], 0
    for k, line in enumerate(lines, 1):
        total += len(line)
        if total > max_bytes:
            raise LogError(f"{name}: over the limit of {max_bytes} bytes")
        if not line.strip():
            continue
        where = f"{name}:{k}"
        try:
            rec = loads(line, where, max_bytes=MAX_LINE_BYTES, max_depth=MAX_DEPTH)
        except UntrustedError as exc:
            raise LogError(str(exc)) from None
        if not isinstance(rec, dict):
            raise LogError(f"{where}: a record must be a JSON object")
        for key in _NUMBERS:
            if not _finite(rec.get(key)):
                raise LogError(f"{where}: $.{key}: must be a finite number, got {_short(rec.get(key))}")
        if not (rec.get("stamp") is None or _finite(rec["stamp"])):
            raise LogError(f"{where}: $.stamp: must be a finite number or null, got {_short(rec['stamp'])}")
        if not isinstance(rec.get("stopped", ""), str):
            raise LogError(f"{where}: $.stopped: must be a string, got {_short(rec['stopped'])}")
        if out and rec["t"] <= out[-1]["t"]:
            raise LogError(f"{where}: $.t: times must increase ({rec['t']} after {out[-1]['t']})")
        out.append(rec)
    if not out:
        raise LogError(f"{name}: no records")
    return out
