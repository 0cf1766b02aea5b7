import numpy as np
import pytest

from agents import backend
from arena.sensors import _geometry
from arena.sensors.camera import CameraParams, frustum


def test_compiled_and_numpy_polygon_kernels_agree():
    rng = np.random.default_rng(2)
    n, k = 300, 12
    centre = rng.normal(scale=1.0, size=(n, 1, 3)) + [0.0, 0.0, 1.0]
    verts = centre + 0.6 * rng.normal(size=(n, k, 3))  # many straddle the frustum
    C = rng.normal(scale=0.1, size=(4, 3))
    R = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4)])
    cam_of = rng.integers(0, 4, n)
    cam = CameraParams()
    F = cam.focal_px()
    planes = frustum(cam)
    a = _geometry.polygons(verts, cam_of, C, R, planes, F, 160, 120)
    with backend.use("numpy"):
        b = _geometry.polygons(verts, cam_of, C, R, planes, F, 160, 120)
    assert np.array_equal(a[1], b[1])
    seen = a[1] >= 3
    assert 50 < seen.sum() < n  # some clipped away, some kept
    assert np.allclose(a[2][seen], b[2][seen], rtol=1e-9, atol=1e-9)
    # fillPoly points: equal, and some polygons shown, some not, some clamped
    near = _geometry.polygons(verts, cam_of, C, R, planes[:1], F, 160, 120)
    pa, sa = _geometry.points(near[0], near[1], 160, 120)
    with backend.use("numpy"):
        pb, sb = _geometry.points(near[0], near[1], 160, 120)
    assert np.array_equal(sa, sb) and 0 < sa.sum() < n
    for j in range(n):
        assert np.array_equal(pa[j, : near[1][j]], pb[j, : near[1][j]])
    assert (np.abs(pa) == 16 * 9 * 160).any() or (pa == -16 * 8 * 160).any()
    # a square fully in view: area and centroid by hand
    sq = np.array([[[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]]])
    _, cnt, st = _geometry.polygons(sq, [0], np.zeros((1, 3)), np.eye(3)[None], planes, F, 160, 120)
    assert cnt[0] == 4 and st[0, 0] == pytest.approx((0.2 * F) ** 2) and st[0, 1] == pytest.approx(80.0)
