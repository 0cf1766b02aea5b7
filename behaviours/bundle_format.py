"""The behaviour-bundle format, in pure Python (no numpy): the calibration a bundle
carries and the validation of an untrusted bundle. The layer types, their parameter
counts and the options each accepts come from the layer contract
(:data:`behaviours.layers.LAYERS`). :mod:`behaviours.bundle` (simulator side),
:mod:`hw.runtime` and :mod:`hw.bridge` (phone side) share it. See :mod:`behaviours.bundle`
for the format.

One way in for untrusted bytes, one validator:

* :func:`parse_bundle` parses bytes or text with :func:`untrusted.loads` (at most
  :data:`MAX_BYTES`, nested at most :data:`MAX_DEPTH` deep, so nothing downstream can
  recurse deeply; every float finite, every integer within ±2**53, no repeated key)
  and then checks the result with :func:`check_bundle`;
* :func:`check_bundle` is the validator (read_bundle, the bridge, the runtime and
  :mod:`hw.identify` call it): it checks the tree the same way first (a dict made by a
  plain ``json.loads`` or in code gets the same limits, except repeated keys, which only
  the text shows), then the schema: ``format``; ``version`` an integer (not a bool)
  equal to :data:`VERSION`; 1 to 16 known layers with their parameter counts; every
  parameter, option and calibration number a real number (bools are not numbers) in
  its range; ``source`` a table; and ``hash`` present and equal to
  :func:`content_hash`.

A problem raises :class:`BundleError`, a :class:`ValueError` (an
:class:`untrusted.UntrustedError`) whose ``path`` is the JSON path of the bad field
(``$.layers[0].params[2]``; ``$`` for the whole bundle) and whose message is one line.
"""

from __future__ import annotations

import hashlib
import json
import math

from agents.command import MAX_COMMAND
from behaviours.layers import LAYERS
from untrusted import UntrustedError, check_tree, loads, short

__all__ = [
    "FORMAT",
    "VERSION",
    "MAX_BYTES",
    "BundleError",
    "CALIBRATION",
    "DEFAULT_CALIBRATION",
    "calibration",
    "check_bundle",
    "check_body",
    "parse_bundle",
    "content_hash",
    "MAX_DEPTH",
]

FORMAT, VERSION = "phonebots-bundle", 1
MAX_BYTES = 1_000_000
#: the deepest nesting of arrays and objects a bundle may have: a layer's option is at
#: depth 4, a calibration value at 3; ``source`` may nest up to here
MAX_DEPTH = 16
#: the largest size of a layer parameter
MAX_ABS_PARAM = 1e9

#: the robot's calibration a bundle carries: section -> key -> (type, min, max, default).
#: ``motor``: encoder counts per wheel turn, the PWM frequency, the encoder signs that
#: make forward count up, the command limit; ``imu``: offsets subtracted from the tilt
#: and the gyro rate (read them with the robot held upright and still); ``camera``:
#: the frame the perception runs on; ``thresholds``: the runtime's safety limits
#: (:class:`hw.runtime.Safety`).
CALIBRATION = {
    "motor": {
        "counts_per_rev": (int, 1, 1_000_000, 1920),
        "pwm_freq_hz": (float, 10.0, 100_000.0, 1000.0),
        "encoder_sign_L": (int, -1, 1, 1),
        "encoder_sign_R": (int, -1, 1, 1),
        "max_command": (float, 1.0, MAX_COMMAND, MAX_COMMAND),
    },
    "imu": {
        "tilt_offset_rad": (float, -0.5, 0.5, 0.0),
        "gyro_offset_rad_s": (float, -1.0, 1.0, 0.0),
    },
    "camera": {
        "width_px": (int, 16, 4096, 160),
        "height_px": (int, 16, 4096, 120),
        "fov_deg": (float, 10.0, 170.0, 60.0),
        "frame_period_s": (float, 0.001, 1.0, 0.03),
    },
    "thresholds": {
        "fall_cutoff_deg": (float, 30.0, 90.0, 80.0),
        "forced_stop_dm": (float, 0.0, 15.0, 1.0),
        "stale_s": (float, 0.001, 0.5, 0.012),
        "stall_s": (float, 0.001, 0.5, 0.02),
        "watchdog_s": (float, 0.001, 0.5, 0.015),
        "max_slew": (float, 1.0, 2000.0, 200.0),
    },
}
DEFAULT_CALIBRATION = {sec: {k: spec[3] for k, spec in keys.items()} for sec, keys in CALIBRATION.items()}


def calibration(data: dict) -> dict:
    """A (checked) bundle's calibration with every key filled in from the defaults."""
    given = data.get("calibration", {})
    return {sec: {**DEFAULT_CALIBRATION[sec], **given.get(sec, {})} for sec in CALIBRATION}


class BundleError(UntrustedError):
    """A bundle file or dict that is not a valid behaviour bundle: ``path`` is the JSON
    path of the bad field ('$' for the whole bundle), ``reason`` what is wrong with it,
    ``what`` names the bundle (a file name; '' for none). The message is
    ``"[what: ][path: ]reason"``, one line."""

    def __init__(self, reason: str, path: str = "$", what: str = "") -> None:
        self.what, self.path, self.reason = what, path, reason
        where = f"{path}: " if path != "$" else ""
        ValueError.__init__(self, f"{what}: {where}{reason}" if what else f"{where}{reason}")

    def named(self, what: str) -> BundleError:
        """The same error naming the bundle ``what`` (a file name)."""
        return BundleError(self.reason, self.path, what)


def _key(path: str, key) -> str:
    return f"{path}.{key}" if isinstance(key, str) and key.isidentifier() else f"{path}[{json.dumps(str(key))}]"




def _number(value, path: str, lo: float, hi: float, integer: bool = False) -> None:
    """A real number (an int if ``integer``; never a bool) in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BundleError(f"must be a number in [{lo}, {hi}], got {short(value)}", path)
    if integer and not isinstance(value, int):
        raise BundleError(f"must be an integer, got {short(value)}", path)
    # an int is compared exactly (no float conversion, so no overflow); a float is finite first
    if (isinstance(value, float) and not math.isfinite(value)) or not lo <= value <= hi:
        raise BundleError(f"must be a number in [{lo}, {hi}], got {short(value)}", path)


def _check_table(where: str, table, spec: dict) -> None:
    """Every key of ``table`` known to ``spec`` and its value of the kind and in the
    range or set the spec gives; a :class:`BundleError` naming the first that is not."""
    if not isinstance(table, dict):
        raise BundleError("must be a table", where)
    for key, value in table.items():
        entry = spec.get(key)
        path = _key(where, key)
        if entry is None:
            raise BundleError(f"unknown (allowed: {', '.join(spec)})", path)
        kind = entry[0]
        if kind is str:
            if not isinstance(value, str) or value not in entry[1]:
                raise BundleError(f"must be one of {', '.join(entry[1])}, got {short(value)}", path)
            continue
        _number(value, path, entry[1], entry[2], integer=kind is int)
        if key.startswith("encoder_sign") and value not in (-1, 1):
            raise BundleError(f"must be -1 or 1, got {value!r}", path)


def _check_calibration(cal) -> None:
    if not isinstance(cal, dict):
        raise BundleError("must be a table", "$.calibration")
    for sec, keys in cal.items():
        if sec not in CALIBRATION:
            raise BundleError(f"unknown (allowed: {', '.join(CALIBRATION)})", _key("$.calibration", sec))
        _check_table(_key("$.calibration", sec), keys, CALIBRATION[sec])


def content_hash(data: dict) -> str:
    """SHA-256 of the canonical JSON of everything but the hash field."""
    body = {k: data[k] for k in ("format", "version", "layers", "calibration", "source") if k in data}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()).hexdigest()


def _tree(data) -> None:
    """The limits :func:`untrusted.loads` puts on a text, on a tree made elsewhere."""
    try:
        check_tree(data, "bundle", max_depth=MAX_DEPTH)
    except UntrustedError as exc:
        raise BundleError(exc.reason, exc.path) from None


def check_body(data) -> None:
    """Everything :func:`check_bundle` checks but the hash (for a bundle being made)."""
    _tree(data)
    if not isinstance(data, dict):
        raise BundleError(f"a bundle is a JSON object, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise BundleError(f"must be {FORMAT!r}, got {short(data.get('format'))}", "$.format")
    if "version" not in data:
        raise BundleError(f"missing (this phonebots reads version {VERSION})", "$.version")
    version = data["version"]
    if type(version) is not int:  # not a bool, not 1.0
        raise BundleError(f"must be an integer, got {short(version)}", "$.version")
    if version != VERSION:
        raise BundleError(f"unsupported version {version!r} (this phonebots reads {VERSION})", "$.version")
    extra = set(data) - {"format", "version", "layers", "calibration", "source", "hash"}
    if extra:
        raise BundleError(f"unknown keys {sorted(extra)}")
    layers = data.get("layers")
    if not isinstance(layers, list) or not 1 <= len(layers) <= 16:
        raise BundleError("must be a list of 1 to 16 layers", "$.layers")
    for k, layer in enumerate(layers):
        where = f"$.layers[{k}]"
        if not isinstance(layer, dict) or set(layer) - {"type", "params", "options"} or "type" not in layer:
            raise BundleError("a layer is {type, params, options}", where)
        t = layer["type"]
        if not isinstance(t, str) or t not in LAYERS:
            raise BundleError(f"{short(t)} is not a layer (allowed: {', '.join(LAYERS)})", f"{where}.type")
        params = layer.get("params")
        dim = LAYERS[t].dim
        if not isinstance(params, list) or len(params) != dim:
            raise BundleError(f"{t} takes {dim} numbers", f"{where}.params")
        for j, v in enumerate(params):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise BundleError(f"must be a number, got {short(v)}", f"{where}.params[{j}]")
            if (isinstance(v, float) and not math.isfinite(v)) or abs(v) > MAX_ABS_PARAM:
                reason = f"must be a finite number of size at most {MAX_ABS_PARAM:g}, got {short(v)}"
                raise BundleError(reason, f"{where}.params[{j}]")
        _check_table(f"{where}.options", layer.get("options", {}), LAYERS[t].bundle_options)
    _check_calibration(data.get("calibration", {}))
    if not isinstance(data.get("source", {}), dict):
        raise BundleError("must be a table", "$.source")


def check_bundle(data) -> None:
    """Raise :class:`BundleError` naming the first problem of an untrusted bundle (a
    parsed dict; the module docstring lists the checks). The hash is required."""
    check_body(data)
    if "hash" not in data:
        raise BundleError(
            "missing: a bundle carries the content hash of the rest (behaviours.bundle.bundle_dict writes it)",
            "$.hash",
        )
    if not isinstance(data["hash"], str):
        raise BundleError(f"must be a string, got {short(data['hash'])}", "$.hash")
    if data["hash"] != content_hash(data):
        raise BundleError("hash does not match the content: the bundle was changed or truncated")


def parse_bundle(raw, what: str = "") -> dict:
    """The checked bundle in ``raw`` (bytes or str of UTF-8 JSON, untrusted: a file's
    or a pushed body's); :class:`BundleError` naming ``what`` (if given) and the field."""
    try:
        data = loads(raw, "bundle", max_bytes=MAX_BYTES, max_depth=MAX_DEPTH)
    except UntrustedError as exc:
        raise BundleError(exc.reason, exc.path, what) from None
    try:
        check_bundle(data)
    except BundleError as exc:
        raise exc.named(what) from None
    return data
