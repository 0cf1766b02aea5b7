import math

import numpy as np
import pytest

from agents import backend
from agents.observation import TARGET_COLOURS
from arena.sensors.blobs import analytic_features, distance_scale, rendered_features
from arena.sensors.camera import Camera, CameraParams, camera_poses
from arena.world import ArenaConfig, World

CAM = CameraParams()
SCALES = {c: distance_scale(CAM, c) for c in TARGET_COLOURS}
GREEN, RED, BLUE = 0, 1, 2


def _world(n=2, chargers=((2.0, 2.0),)):
    w = World(
        ArenaConfig(n_robots=n, n_chargers=len(chargers), start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0)
    )
    w.x[:] = 0.0
    w.x[:, 6:8] = 0.1  # parked in a corner, out of view
    w.chargers = np.array(chargers, dtype=float).reshape(-1, 2)
    return Camera(w, CAM)


def _both(camera, robots=(0,)):
    return analytic_features(camera, SCALES, robots=list(robots)), rendered_features(camera, SCALES, robots=list(robots))


def test_distance_scale_makes_D_the_distance_in_dm():
    camera = _world()
    w = camera.world
    w.x[0, 6:8] = (1.0, 2.0)  # camera about 1 m before the circle's centre
    a, r = _both(camera)
    c0, _ = camera_poses(w.x[:1], camera.body, CAM)
    assert a[0, GREEN, 4] == pytest.approx(10.0 * (2.0 - c0[0, 0]), rel=0.01)
    assert r[0, GREEN, 4] == pytest.approx(a[0, GREEN, 4], rel=0.05)


@pytest.mark.parametrize("mode", ["analytic", "rendered"])
def test_cx_follows_the_bearing_and_D_grows_with_distance(mode):
    camera = _world()
    w = camera.world
    pick = 0 if mode == "analytic" else 1
    cx = []
    for dy in (0.4, 0.0, -0.4):  # charger to the left, ahead, to the right
        w.x[0, 6:8] = (0.8, 2.0 - dy)
        cx.append(_both(camera)[pick][0, GREEN, 1])
    assert cx[0] < -0.02 and abs(cx[1]) < 0.01 and cx[2] > 0.02
    D = []
    for x in (1.3, 1.0, 0.6, 0.2):  # from 0.7 m to 1.8 m before the centre
        w.x[0, 6:8] = (x, 2.0)
        D.append(_both(camera)[pick][0, GREEN, 4])
    assert all(a < b for a, b in zip(D, D[1:])), D
    # a screen figure: the heart of a facing robot, nearer means smaller D
    camera = _world(chargers=())
    w = camera.world
    w.screens[1] = 1
    w.x[0, 6:8] = (1.0, 2.0)
    D = []
    for d in (0.4, 0.7, 1.0):
        w.x[1, 6:8], w.x[1, 4] = (1.2 + d, 2.0), math.pi
        D.append(_both(camera)[pick][0, RED, 4])
    assert D[0] < D[1] < D[2]
    w.x[1, 4] = 0.0  # turned away: its screen is not seen
    assert _both(camera)[pick][0, RED, 0] == 0.0


def test_analytic_and_rendered_features_agree_over_random_poses():
    """Stated tolerances (no occluders): c_x and c_y within 0.01, the charger's delta
    within 0.025 (a small heart's extreme points are a pixel's luck, so not checked), D
    within 10 % for blobs of at least 400 px and 20 % from 40 px (the rasterizer fills
    boundary pixels, so rendered blobs are larger by about half their perimeter)."""
    rng = np.random.default_rng(5)
    checked = 0
    for case in ("charger", "screen"):
        camera = _world(chargers=((2.0, 2.0),) if case == "charger" else ())
        w = camera.world
        for _ in range(150):
            w.x[:] = 0.0
            w.x[:, 6:8] = 0.1
            w.x[0, 6:8] = rng.uniform(0.3, 3.7, 2)
            w.x[0, 4] = rng.uniform(-np.pi, np.pi)
            w.x[0, 2] = rng.uniform(-0.4, 0.4)
            if case == "screen":
                ahead = np.array([math.cos(w.x[0, 4]), math.sin(w.x[0, 4])])
                w.x[1, 6:8] = w.x[0, 6:8] + rng.uniform(0.3, 1.0) * ahead + rng.uniform(-0.15, 0.15, 2)
                w.x[1, 4] = w.x[0, 4] + np.pi + rng.uniform(-0.8, 0.8)
                w.x[1, 2] = rng.uniform(-0.3, 0.3)
                w.screens[1] = rng.integers(1, 3)
            a, r = _both(camera)
            for k in range(3):
                area = a[0, k, 3]
                if area == 0 or area >= 10:
                    assert a[0, k, 0] == r[0, k, 0], (case, k, area, r[0, k, 3])
                if area >= 40:
                    checked += 1
                    assert abs(a[0, k, 1] - r[0, k, 1]) <= 0.01
                    assert abs(a[0, k, 2] - r[0, k, 2]) <= 0.01
                    if k == GREEN:  # delta is the charger's steering cue
                        assert abs(a[0, k, 5] - r[0, k, 5]) <= 0.025
                    assert abs(a[0, k, 4] - r[0, k, 4]) <= (0.10 if area >= 400 else 0.20) * a[0, k, 4]
    assert checked > 100


def test_compiled_and_numpy_analytic_features_agree_over_random_runs():
    import arena

    seen = 0
    for n, seed in ((10, 0), (30, 1)):
        env = arena.parallel_env(n_robots=n, n_chargers=2, vision="analytic", size_m=(4.0, 4.0), max_cycles=10**9)
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        camera = env.observer.camera
        for step in range(300):
            env.step({a: {"motors": rng.uniform(-1000, 1000, 2), "screen": int(rng.integers(4))} for a in env.agents})
            if step % 6:
                continue
            a = analytic_features(camera, env.observer.scales)
            with backend.use("numpy"):
                b = analytic_features(camera, env.observer.scales)
            assert np.array_equal(a[..., 0], b[..., 0])
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
            seen += int(a[..., 0].sum())
    assert seen > 100  # targets were in view
