import math

import numpy as np

from agents.observation import TARGET_COLOURS
from arena.sensors import scene
from arena.sensors.blobs import analytic_features, distance_scale, rendered_features
from arena.sensors.camera import Camera, CameraParams
from arena.sensors.render import render, render_many
from arena.world import ArenaConfig, World

CAM = CameraParams()
GREEN, RED, BLUE = 0, 1, 2


def test_rendered_frame_shows_what_is_there():
    w = World(ArenaConfig(n_robots=2, n_chargers=1, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    w.x[:] = 0.0
    w.chargers = np.array([[2.0, 2.0]])
    w.x[0, 6:8] = (1.0, 2.0)
    w.x[1, 6:8], w.x[1, 4] = (1.6, 2.0), math.pi
    w.screens[1] = 2
    camera = Camera(w, CAM)
    img = render(camera, 0)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    scales = {c: distance_scale(CAM, c) for c in TARGET_COLOURS}
    r = rendered_features(camera, scales)
    assert r[0, GREEN, 0] == 1 and r[0, BLUE, 0] == 1 and r[0, RED, 0] == 0
    # the robot in front hides part of the circle: the occluded blob is smaller
    a = analytic_features(camera, scales)
    assert r[0, GREEN, 3] < a[0, GREEN, 3]


def test_obstacles_are_painted_between_robots_by_distance():
    """An obstacle face between the camera and a robot hides the robot; with the robot
    in front of the obstacle, the robot's dark body shows."""

    def frame(robot_x):
        w = World(
            ArenaConfig(
                n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0), obstacles=((2.0, 1.7, 2.2, 2.3),)
            ),
            np.random.default_rng(0),
        )
        w.x[:] = 0.0
        w.x[0, 6:8] = (1.0, 2.0)
        w.x[1, 6:8] = (robot_x, 2.0)
        w.x[1, 4] = math.pi
        w.sync()
        return render(Camera(w, CAM), 0)

    centre = (CAM.height_px // 2 + 10, CAM.width_px // 2)
    hidden, shown = frame(2.8), frame(1.6)
    assert tuple(hidden[centre]) == scene.OBSTACLE_RGB
    assert tuple(shown[centre]) in (scene.SCREEN_OFF_RGB, scene.BODY_RGB)


def test_frames_painted_in_hsv_equal_the_converted_rgb_frames():
    """rendered_features paints in HSV; that must be exactly what the perception
    pipeline's cvtColor makes of the RGB frame (flat palette colours, no blending)."""
    import cv2

    w = World(
        ArenaConfig(n_robots=6, n_chargers=1, size_m=(2.0, 2.0), obstacles=((0.5, 0.5, 0.8, 0.9),)),
        np.random.default_rng(4),
    )
    rng = np.random.default_rng(4)
    w.x[:, 2] = rng.uniform(-0.5, 0.5, 6)
    w.screens[:] = rng.integers(0, 4, 6)
    w.sync()
    camera = Camera(w, CAM)
    rgb = render_many(camera, np.arange(6))
    hsv = render_many(camera, np.arange(6), hsv=True)
    for i in range(6):
        assert np.array_equal(cv2.cvtColor(rgb[i], cv2.COLOR_RGB2HSV), hsv[i])
