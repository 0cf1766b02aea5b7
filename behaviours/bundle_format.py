"""The behaviour-bundle format, in pure Python (no numpy): the layer types and their
parameter names, the options each accepts, and the validation of an untrusted bundle.
:mod:`behaviours.bundle` (simulator side) and :mod:`hw.runtime` (phone side) share it.
See :mod:`behaviours.bundle` for the format.
"""

from __future__ import annotations

import hashlib
import json
import math

from agents.observation import INDEX as OBS_INDEX
from agents.observation import TARGET_COLOURS

__all__ = [
    "FORMAT",
    "VERSION",
    "MAX_BYTES",
    "LAYER_PARAMS",
    "MATE_DEFAULTS",
    "OPTIONS",
    "BundleError",
    "CALIBRATION",
    "DEFAULT_CALIBRATION",
    "calibration",
    "check_bundle",
    "content_hash",
    "OBS_INDEX",
]

FORMAT, VERSION = "phonebots-bundle", 1
MAX_BYTES = 1_000_000

_APPROACH = (
    "k_th_L",
    "k_thd_L",
    "k_phid_L",
    "k_th_R",
    "k_thd_R",
    "k_phid_R",
    "ref_L",
    "ref_R",
    "k_c_L",
    "k_d_L",
    "k_c_R",
    "k_d_R",
    "omega",
    "beta",
)
#: each layer type's parameters, in order (behaviours.layers' ParamSpec names)
LAYER_PARAMS = {
    "balance": ("k_th", "k_thd", "k_phid", "omega", "beta"),
    "approach": _APPROACH,
    "forage": _APPROACH[:8] + ("k_delta_L", "k_d_L", "k_delta_R", "k_d_R", "omega", "beta"),
    "mate": _APPROACH,
}
#: the mate handshake's timings and thresholds (thesis Table 6), shared by the simulator's
#: layer and the phone runtime: D at which the sender shows its code (dm), how long it
#: waits for blue and backs off (s), its retries, and how long the receiver shows blue
MATE_DEFAULTS = {"d_thre": 3.0, "qr_timeout_s": 8.0, "backoff_s": 1.0, "retries": 3, "blue_s": 2.0}

_UNIT = (str, ("rad", "deg"))
#: options each layer type accepts from a bundle: key -> (int or float, min, max) or
#: (str, allowed values); distances in dm, times in s (the layers hold the defaults)
OPTIONS = {
    "balance": {"angle_unit": _UNIT},
    "approach": {"angle_unit": _UNIT, "colour": (str, TARGET_COLOURS), "d_target": (float, 0.0, 15.0)},
    "forage": {"angle_unit": _UNIT, "low_leds": (int, 0, 4)},
    "mate": {
        "angle_unit": _UNIT,
        "d_thre": (float, 0.1, 15.0),
        "qr_timeout_s": (float, 0.1, 600.0),
        "retries": (int, 0, 100),
    },
}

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
        "max_command": (float, 1.0, 1000.0, 1000.0),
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


def _check_table(where: str, table, spec: dict) -> None:
    """Every key of ``table`` known to ``spec`` and its value of the kind and in the
    range or set the spec gives; a :class:`BundleError` naming the first that is not."""
    if not isinstance(table, dict):
        raise BundleError(f"{where}: must be a table")
    for key, value in table.items():
        entry = spec.get(key)
        if entry is None:
            raise BundleError(f"{where}.{key}: unknown (allowed: {', '.join(spec)})")
        kind = entry[0]
        if kind is str:
            if value not in entry[1]:
                raise BundleError(f"{where}.{key}: must be one of {', '.join(entry[1])}, got {value!r}")
            continue
        lo, hi = entry[1], entry[2]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BundleError(f"{where}.{key}: must be a number in [{lo}, {hi}], got {value!r}")
        if kind is int and not isinstance(value, int):
            raise BundleError(f"{where}.{key}: must be an integer, got {value!r}")
        if not math.isfinite(value) or not lo <= value <= hi:
            raise BundleError(f"{where}.{key}: must be a number in [{lo}, {hi}], got {value!r}")
        if key.startswith("encoder_sign") and value not in (-1, 1):
            raise BundleError(f"{where}.{key}: must be -1 or 1, got {value!r}")


def _check_calibration(cal) -> None:
    if not isinstance(cal, dict):
        raise BundleError("calibration must be a table")
    for sec, keys in cal.items():
        if sec not in CALIBRATION:
            raise BundleError(f"calibration.{sec}: unknown (allowed: {', '.join(CALIBRATION)})")
        _check_table(f"calibration.{sec}", keys, CALIBRATION[sec])


class BundleError(ValueError):
    """A bundle file or dict that is not a valid behaviour bundle."""


def content_hash(data: dict) -> str:
    """SHA-256 of the canonical JSON of everything but the hash field."""
    body = {k: data[k] for k in ("format", "version", "layers", "calibration", "source") if k in data}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()).hexdigest()


def check_bundle(data) -> None:
    """Raise :class:`BundleError` naming the first problem of an untrusted bundle."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise BundleError(f"format must be {FORMAT!r}")
    if data.get("version") != VERSION:
        raise BundleError(f"unsupported version {data.get('version')!r} (this phonebots reads {VERSION})")
    extra = set(data) - {"format", "version", "layers", "calibration", "source", "hash"}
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
        if not isinstance(t, str) or t not in LAYER_PARAMS:
            raise BundleError(f"{where}.type: {t!r} is not a layer (allowed: {', '.join(LAYER_PARAMS)})")
        params = layer.get("params")
        dim = len(LAYER_PARAMS[t])
        if not isinstance(params, list) or len(params) != dim:
            raise BundleError(f"{where}.params: {t} takes {dim} numbers")
        for j, v in enumerate(params):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 1e9:
                raise BundleError(f"{where}.params.{j}: must be a finite number of size at most 1e9, got {v!r}")
        _check_table(f"{where}.options", layer.get("options", {}), OPTIONS[t])
    _check_calibration(data.get("calibration", {}))
    if not isinstance(data.get("source", {}), dict):
        raise BundleError("source must be a table")
    if "hash" in data and data["hash"] != content_hash(data):
        raise BundleError("hash does not match the content: the bundle was changed or truncated")
