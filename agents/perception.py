r"""Perception on the phone: colour blobs and QR codes from camera frames (OpenCV).

The same functions run on the simulator's rendered frames (:mod:`arena.sensors.blobs`) and on
real phone frames (RGB ``uint8`` arrays of shape ``(H, W, 3)``).

Colour blobs (thesis §3.4.3.2, §4.2)
------------------------------------
A target colour is an HSV box (OpenCV's H in [0, 180), S and V in [0, 255]; red wraps
around H = 0, so a colour may have several boxes). :func:`blob_features` thresholds the
frame (``cv2.inRange``), takes the largest external contour (``cv2.findContours``) and
its moments (``cv2.moments``) and returns, with ``W x H`` the frame size:

* ``visible``: a blob of at least ``min_area_px`` pixels was found;
* ``c_x = 0.6 (x_c / W - 1/2)`` and ``c_y = 0.6 (y_c / H - 1/2)``, the centroid
  ``(x_c, y_c) = (m10 / m00, m01 / m00)`` scaled to [-0.3, 0.3] as in the thesis
  (positive to the right and downwards);
* ``area``: ``m00`` in pixels;
* ``D = a / sqrt(area)``: the distance cue in dm; ``a`` (``distance_scale``) is a
  calibration per target and camera, set so that ``D`` is the distance in dm for the
  target's reference geometry (:func:`arena.sensors.blobs.distance_scale` computes it for the
  simulator's targets);
* ``delta = 0.3 (y_L - y_R) / H``: the steering cue of the foraging task, the difference
  in image height between the blob's leftmost and rightmost extreme points (the topmost
  one where several share the extreme column), in [-0.3, 0.3] as the thesis normalizes it.

An invisible target is reported as ``visible = False`` with the other fields 0; the
thesis's substitutes (``c_x = +-0.4`` with the sign of the last ``c_x``, ``D = 15``) are
applied by the observer that remembers the last sign (:class:`arena.BalancerArena`).

QR codes
--------
:func:`qr_modules` encodes a text payload with ``cv2.QRCodeEncoder`` (a boolean module
matrix with a 4-module quiet zone, True = dark), :func:`decode_qr` decodes a frame with
``cv2.QRCodeDetector`` and returns the text or ``None``. Payloads are untrusted: they
are returned as text, never evaluated; the mating layer validates them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "ColourTarget",
    "Blob",
    "blob_features",
    "blob_features_all",
    "blob_features_hsv",
    "qr_modules",
    "decode_qr",
    "COLOURS",
    "NO_BLOB",
]


@dataclass(frozen=True)
class ColourTarget:
    """A named colour: one or more HSV boxes ``((h0, s0, v0), (h1, s1, v1))``."""

    name: str
    hsv_boxes: tuple
    rgb: tuple  # the colour the simulator paints it with

    def mask(self, image_rgb: np.ndarray, hsv: np.ndarray | None = None) -> np.ndarray:
        """The colour's binary mask (255 inside); pass ``hsv`` to reuse a conversion."""
        hsv = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV) if hsv is None else hsv
        out = None
        for lo, hi in self.hsv_boxes:
            m = cv2.inRange(hsv, np.array(lo, dtype=np.uint8), np.array(hi, dtype=np.uint8))
            out = m if out is None else cv2.bitwise_or(out, m)
        return out


#: The simulator's palette and the thresholds that find it. On real frames, calibrate
#: the boxes to the room's light.
COLOURS = {
    "green": ColourTarget("green", (((45, 120, 60), (80, 255, 255)),), (20, 170, 40)),
    "red": ColourTarget("red", (((0, 130, 70), (8, 255, 255)), ((172, 130, 70), (180, 255, 255))), (220, 20, 30)),
    "blue": ColourTarget("blue", (((105, 130, 70), (130, 255, 255)),), (20, 60, 230)),
}


@dataclass(frozen=True)
class Blob:
    visible: bool
    c_x: float
    c_y: float
    area: float
    D: float
    delta: float

    def as_array(self) -> np.ndarray:
        return np.array([float(self.visible), self.c_x, self.c_y, self.area, self.D, self.delta])


NO_BLOB = Blob(False, 0.0, 0.0, 0.0, 0.0, 0.0)


def _check(image_rgb) -> np.ndarray:
    image_rgb = np.ascontiguousarray(image_rgb)
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 RGB array, got {image_rgb.shape} {image_rgb.dtype}")
    return image_rgb


def blob_features(
    image_rgb: np.ndarray, colour: ColourTarget, distance_scale: float, min_area_px: float = 2.0, hsv=None
) -> Blob:
    """The largest blob of ``colour`` in an RGB frame; see the module docstring."""
    image_rgb = _check(image_rgb)
    return _largest_blob(colour.mask(image_rgb, hsv), distance_scale, min_area_px)


def _largest_blob(mask: np.ndarray, distance_scale: float, min_area_px: float, frame=None, origin=(0, 0)) -> Blob:
    """The features of the largest external contour of a binary mask; ``mask`` may be
    the window at ``origin`` (x, y) of a frame of shape ``frame`` that holds every pixel
    of the colour."""
    h, w = (frame or mask.shape)[:2]
    x0, y0 = origin
    if not cv2.countNonZero(mask):
        return NO_BLOB
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0, y0))
    best, best_area = None, 0.0
    for c in contours:
        m = cv2.moments(c)
        # a contour's polygon area misses half a pixel along the border; the mask's
        # pixel count inside it is what the phone's blob detectors report
        if m["m00"] > best_area or best is None:
            best, best_area = (c, m), m["m00"]
    if best is None:
        return NO_BLOB
    c, _ = best
    if len(contours) == 1:
        region = mask  # the only blob: its pixels are the mask's
    else:
        region = np.zeros_like(mask)
        cv2.drawContours(region, [c], -1, 255, thickness=-1, offset=(-x0, -y0))
        region = cv2.bitwise_and(region, mask)
    m = cv2.moments(region, binaryImage=True)
    area = m["m00"]
    if area < min_area_px:
        return NO_BLOB
    # pixel centres; the moments are sums of integers, so shifting them is exact
    xc, yc = (m["m10"] + x0 * area) / area + 0.5, (m["m01"] + y0 * area) / area + 0.5
    pts = c[:, 0, :]
    x_min, x_max = pts[:, 0].min(), pts[:, 0].max()
    y_left = pts[pts[:, 0] == x_min, 1].min()
    y_right = pts[pts[:, 0] == x_max, 1].min()
    return Blob(
        True,
        0.6 * (xc / w - 0.5),
        0.6 * (yc / h - 0.5),
        float(area),
        distance_scale / math.sqrt(area),
        0.3 * float(y_left - y_right) / h,
    )


@functools.lru_cache(maxsize=32)
def _spanning_box(colours: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The HSV box spanning all the colours' boxes (lower, upper corners)."""
    boxes = [box for c in colours for box in c.hsv_boxes]
    lo = np.array([min(b[0][ch] for b in boxes) for ch in range(3)], dtype=np.uint8)
    hi = np.array([max(b[1][ch] for b in boxes) for ch in range(3)], dtype=np.uint8)
    return lo, hi


def blob_features_all(image_rgb: np.ndarray, colours, distance_scales, min_area_px: float = 2.0) -> list[Blob]:
    """:func:`blob_features` for several colours of one frame (one HSV conversion)."""
    image_rgb = _check(image_rgb)
    return blob_features_hsv(cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV), colours, distance_scales, min_area_px)


def blob_features_hsv(hsv: np.ndarray, colours, distance_scales, min_area_px: float = 2.0) -> list[Blob]:
    """:func:`blob_features_all` on a frame already in OpenCV's HSV (``uint8``).

    Each colour is thresholded only inside the bounding rectangle of the pixels whose
    saturation reaches the lowest of the boxes' lower saturation bounds (or, when some
    box starts at 0, of the pixels in the box spanning all the boxes); no pixel outside
    it can be in any box, so the masks are the same as on the whole frame."""
    hsv = _check(hsv)
    colours = tuple(colours)
    if not any(c.hsv_boxes for c in colours):
        return [NO_BLOB] * len(colours)
    lo, hi = _spanning_box(colours)
    if lo[1] > 0:  # one channel is cheaper than three
        candidates = cv2.compare(cv2.extractChannel(hsv, 1), int(lo[1]), cv2.CMP_GE)
    else:
        candidates = cv2.inRange(hsv, lo, hi)
    x, y, w, h = cv2.boundingRect(candidates)
    if w == 0 or h == 0:
        return [NO_BLOB] * len(colours)
    roi = hsv[y : y + h, x : x + w]
    return [
        _largest_blob(c.mask(None, roi), a, min_area_px, hsv.shape, (x, y)) for c, a in zip(colours, distance_scales)
    ]


def qr_modules(text: str, quiet_zone: int = 4) -> np.ndarray:
    """The QR code of ``text`` as a boolean module matrix (True = dark) with a quiet zone."""
    if not isinstance(text, str) or not text:
        raise ValueError("a QR payload must be a non-empty string")
    code = cv2.QRCodeEncoder.create().encode(text)
    if code is None or code.size == 0:
        raise ValueError(f"the payload of {len(text)} characters does not fit a QR code")
    dark = code < 128
    return np.pad(dark, quiet_zone, constant_values=False)


_DETECTOR = None


def decode_qr(image: np.ndarray) -> str | None:
    """The text of a QR code in ``image`` (grey or RGB uint8), or ``None``."""
    global _DETECTOR
    if _DETECTOR is None:
        _DETECTOR = cv2.QRCodeDetector()
    image = np.ascontiguousarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    try:
        text, points, _ = _DETECTOR.detectAndDecode(image)
    except cv2.error:
        return None
    return text or None
