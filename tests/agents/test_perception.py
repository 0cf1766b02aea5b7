import json

import cv2
import numpy as np
import pytest

from agents.perception import COLOURS, blob_features, blob_features_all, decode_qr, qr_modules


def _frame(w=160, h=120):
    img = np.full((h, w, 3), 120, dtype=np.uint8)
    return img


def test_blob_features_on_a_drawn_rectangle():
    img = _frame()
    cv2.rectangle(img, (100, 40), (119, 59), COLOURS["green"].rgb, -1)  # 20 x 20 px
    b = blob_features(img, COLOURS["green"], distance_scale=100.0)
    assert b.visible and b.area == 400
    assert b.c_x == pytest.approx(0.6 * (110 / 160 - 0.5))  # centre x = 110 (pixel centres)
    assert b.c_y == pytest.approx(0.6 * (50 / 120 - 0.5))
    assert b.D == pytest.approx(100.0 / 20.0)
    assert b.delta == 0.0  # a square's leftmost and rightmost tops are level
    assert not blob_features(img, COLOURS["blue"], 100.0).visible
    # a tilted blob: its left end higher in the image than its right end gives delta < 0
    img2 = _frame()
    cv2.fillPoly(img2, [np.array([[20, 30], [140, 70], [140, 90], [20, 50]])], COLOURS["green"].rgb)
    assert blob_features(img2, COLOURS["green"], 100.0).delta == pytest.approx(0.3 * (30 - 70) / 120)
    with pytest.raises(ValueError, match="uint8 RGB"):
        blob_features(np.zeros((4, 4)), COLOURS["green"], 1.0)


def test_red_wraps_around_hue_zero():
    img = _frame()
    cv2.rectangle(img, (10, 10), (19, 19), (220, 20, 30), -1)
    cv2.rectangle(img, (40, 10), (49, 19), (220, 20, 60), -1)  # hue just below 180
    assert blob_features(img, COLOURS["red"], 1.0).area == 100


def test_qr_round_trip_and_rejection():
    text = json.dumps({"id": "robot_1", "theta": [1.5, -2.0]})
    mod = qr_modules(text)
    img = np.where(np.kron(mod, np.ones((4, 4))), 0, 255).astype(np.uint8)
    assert decode_qr(img) == text
    assert decode_qr(np.full((50, 50), 255, np.uint8)) is None
    with pytest.raises(ValueError, match="non-empty string"):
        qr_modules("")


def test_blob_features_all_equals_each_colour_on_the_whole_frame():
    """blob_features_all thresholds only a window of the frame; the blobs must be those of
    each colour's full-frame mask (random frames of palette rectangles and noise)."""
    from agents.perception import ColourTarget

    rng = np.random.default_rng(3)
    grey = ColourTarget("grey", (((0, 0, 100), (180, 40, 200)),), (150, 150, 150))  # a box from S = 0
    for colours in (list(COLOURS.values()), [*COLOURS.values(), grey]):
        _check_window_equals_whole_frame(rng, colours)


def _check_window_equals_whole_frame(rng, colours):
    for _ in range(60):
        img = rng.integers(0, 256, (48, 64, 3)).astype(np.uint8) // 4  # dark noise, mostly outside the boxes
        for _ in range(rng.integers(0, 4)):
            c = colours[rng.integers(len(colours))]
            x, y = rng.integers(0, 60), rng.integers(0, 44)
            img[y : y + rng.integers(1, 20), x : x + rng.integers(1, 20)] = c.rgb
        got = blob_features_all(img, colours, [7.0] * len(colours))
        want = [blob_features(img, c, 7.0) for c in colours]
        assert [b.as_array().tolist() for b in got] == [b.as_array().tolist() for b in want]
