import math

import numpy as np
import pytest

from agents.body import BodyGeometry, axes
from agents.params import ARENA_ROBOT, BalancerParams


def test_defaults_are_a_nexus_4_on_the_model_s_wheels():
    body = BodyGeometry()
    assert (body.phone_width_m, body.phone_length_m, body.phone_thickness_m) == (0.069, 0.134, 0.009)
    assert (body.screen_width_m, body.screen_length_m) == (0.061, 0.102)
    p = BalancerParams()
    assert (body.wheel_radius_m, body.wheel_separation_m) == (p.wheel_radius_m, p.wheel_separation_m)
    wide = BalancerParams(wheel_radius_m=0.04, wheel_separation_m=0.2)
    assert BodyGeometry.of(wide) == BodyGeometry(wheel_radius_m=0.04, wheel_separation_m=0.2)
    assert BodyGeometry.of(ARENA_ROBOT) == body
    assert body.screen_offset_m == 0.009 / 2 + 5e-4 and body.camera_offset_m == 0.009 / 2 + 1e-3
    assert body.rim_offset_m == 0.05 + 0.008 and body.screen_centre_m == 0.067


def test_lengths_are_validated():
    with pytest.raises(ValueError, match=r"BodyGeometry.screen_gap_m must be a finite number > 0, got -0.001"):
        BodyGeometry(screen_gap_m=-1e-3)
    with pytest.raises(ValueError, match="BodyGeometry.phone_length_m"):
        BodyGeometry(phone_length_m=float("nan"))


def test_the_screen_faces_forward_at_the_slab_s_middle():
    body = BodyGeometry()
    x = np.zeros((2, 8))
    x[:, 6:8] = (1.0, 2.0)
    x[1, 2], x[1, 4] = math.pi / 2, math.pi / 2  # lying on its face, heading +y
    sc, lat, b, f = body.screen_frames(x)
    assert sc[0] == pytest.approx([1.0 + body.screen_offset_m, 2.0, 0.03 + 0.067])
    assert (lat[0], b[0], f[0]) == (pytest.approx([0, 1, 0]), pytest.approx([0, 0, 1]), pytest.approx([1, 0, 0]))
    assert sc[1] == pytest.approx([1.0, 2.0 + 0.067, 0.03 - body.screen_offset_m])
    assert f[1] == pytest.approx([0, 0, -1])  # the screen faces the floor
    h, lat, b, f = axes(x)
    assert np.allclose(np.cross(h, lat), [0, 0, 1]) and np.allclose((b * f).sum(axis=1), 0.0)
