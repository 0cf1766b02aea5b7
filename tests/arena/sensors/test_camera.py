import math

import numpy as np
import pytest

from agents import backend
from agents.observation import TARGET_COLOURS
from arena.sensors import qr
from arena.sensors.blobs import analytic_features, rendered_features
from arena.sensors.camera import Camera, camera_poses
from arena.sensors.observer import Observer
from arena.sensors.render import render
from arena.world import ArenaConfig, World

SCALES = {c: 100.0 for c in TARGET_COLOURS}


def test_the_camera_sits_on_the_front_face_and_looks_along_the_front_normal():
    w = World(ArenaConfig(n_robots=1, n_chargers=0, start="upright"), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[0, 6:8] = (1.0, 2.0)
    camera = Camera(w)
    body, cam = camera.body, camera.params
    C, R = camera_poses(w.x, body, cam)
    assert C[0] == pytest.approx([1.0 + body.phone_thickness_m / 2 + body.camera_gap_m, 2.0, 0.03 + 0.125])
    assert R[0] == pytest.approx(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]))
    w.x[0, 2], w.x[0, 4] = 0.3, math.pi / 2  # leaning forward, facing +y: the view tilts down
    C, R = camera_poses(w.x, body, cam)
    assert R[0, 2] == pytest.approx([0.0, math.cos(0.3), -math.sin(0.3)])
    assert C[0, 2] == pytest.approx(0.03 + 0.125 * math.cos(0.3) - body.camera_offset_m * math.sin(0.3))
    assert camera.focal_px == pytest.approx(80.0 / math.tan(math.radians(30.0)))


def _charger_world(seed=0):
    w = World(ArenaConfig(n_robots=3, n_chargers=1, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(seed))
    w.x[:] = 0.0
    w.x[:, 6:8] = ((1.0, 2.0), (3.0, 2.0), (2.0, 3.5))
    w.x[1, 4] = math.pi
    w.chargers = np.array([[2.0, 2.0]])
    w.sync()
    return w


@pytest.mark.parametrize("choice", ["auto", "numpy"])
def test_the_scene_follows_the_chargers_and_stays_off_the_world(choice):
    """Features after the chargers move (a new array and sync, or an edit in place)
    equal a new camera's; two worlds' cameras keep their own scenes; nothing is set on
    the world."""
    with backend.use(choice):
        one, two = _charger_world(), _charger_world()
        before = set(vars(one))
        a, b = Camera(one), Camera(two)
        first = analytic_features(a, SCALES)
        assert first[0, 0, 0] == 1 and first[1, 0, 0] == 1  # both see the charger between them
        two.chargers = np.array([[2.0, 3.0]])  # behind robot 1's view, off robot 0's axis
        two.sync()
        moved = analytic_features(b, SCALES)
        assert np.array_equal(moved, analytic_features(Camera(two), SCALES))
        assert not np.array_equal(moved, first)
        assert np.array_equal(analytic_features(a, SCALES), first)  # the other world's camera
        one.chargers[0] = (2.0, 3.0)  # in place, no sync
        assert np.array_equal(analytic_features(a, SCALES), moved)
        assert np.array_equal(rendered_features(a, SCALES), rendered_features(Camera(one), SCALES))
        assert np.array_equal(render(a, 0), render(Camera(one), 0))
        a.invalidate()
        assert np.array_equal(analytic_features(a, SCALES), moved)
        assert set(vars(one)) == before


def test_an_observer_restored_from_snapshots_sees_what_a_new_one_sees():
    """After the world and the observer are restored, the next frame's features and QR
    reads equal those of an observer built on the restored world (the camera's caches
    are checked against the world, not trusted)."""
    w = World(ArenaConfig(n_robots=6, n_chargers=1, start="upright", size_m=(1.5, 1.5)), np.random.default_rng(3))
    obs = Observer(w, vision="analytic", read_qr="geometry")
    rng = np.random.default_rng(3)
    w.screens[:] = 3
    saved = w.snapshot()
    for step in range(60):
        for i in range(w.n):
            w.payloads[i] = f'{{"id": "robot_{i}", "step": {step}}}'
        w.step(rng.uniform(-300, 300, (w.n, 2)), rng.choice([1, 2, 3], w.n))
        obs.after_step()
    w.restore(saved)
    obs.refresh()
    fresh = Observer(w, vision="analytic", read_qr="geometry", scales=obs.scales)
    assert np.array_equal(obs.features, fresh.features) and obs.qr == fresh.qr
    assert any(q is not None for q in obs.qr)  # robots read each other's (restored) codes
    assert {q[1] for q in obs.qr if q is not None} <= set(w.payloads)
    assert np.array_equal(qr.code_modules(obs.camera), qr.code_modules(fresh.camera))
