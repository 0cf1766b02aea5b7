import json
import math

import numpy as np
import pytest

from arena import camera as C
from arena.qr_range import GENOME_PAYLOAD
from arena.world import ArenaConfig, World

CAM = C.CameraParams()
SCALES = {c: C.distance_scale(CAM, c) for c in C.TARGET_COLOURS}
GREEN, RED, BLUE = 0, 1, 2


def _world(n=2, chargers=((2.0, 2.0),)):
    w = World(
        ArenaConfig(n_robots=n, n_chargers=len(chargers), start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0)
    )
    w.x[:] = 0.0
    w.x[:, 6:8] = 0.1  # parked in a corner, out of view
    w.chargers = np.array(chargers, dtype=float).reshape(-1, 2)
    return w


def _both(w, robots=(0,)):
    return C.analytic_features(w, CAM, SCALES, robots=list(robots)), C.rendered_features(
        w, CAM, SCALES, robots=list(robots)
    )


def test_distance_scale_makes_D_the_distance_in_dm():
    w = _world()
    w.x[0, 6:8] = (1.0, 2.0)  # camera about 1 m before the circle's centre
    a, r = _both(w)
    c0, _ = C.camera_poses(w.x[:1], w.config.robot.wheel_radius_m, CAM)
    assert a[0, GREEN, 4] == pytest.approx(10.0 * (2.0 - c0[0, 0]), rel=0.01)
    assert r[0, GREEN, 4] == pytest.approx(a[0, GREEN, 4], rel=0.05)


@pytest.mark.parametrize("mode", ["analytic", "rendered"])
def test_cx_follows_the_bearing_and_D_grows_with_distance(mode):
    w = _world()
    pick = 0 if mode == "analytic" else 1
    cx = []
    for dy in (0.4, 0.0, -0.4):  # charger to the left, ahead, to the right
        w.x[0, 6:8] = (0.8, 2.0 - dy)
        cx.append(_both(w)[pick][0, GREEN, 1])
    assert cx[0] < -0.02 and abs(cx[1]) < 0.01 and cx[2] > 0.02
    D = []
    for x in (1.3, 1.0, 0.6, 0.2):  # from 0.7 m to 1.8 m before the centre
        w.x[0, 6:8] = (x, 2.0)
        D.append(_both(w)[pick][0, GREEN, 4])
    assert all(a < b for a, b in zip(D, D[1:])), D
    # a screen figure: the heart of a facing robot, nearer means smaller D
    w = _world(chargers=())
    w.screens[1] = 1
    w.x[0, 6:8] = (1.0, 2.0)
    D = []
    for d in (0.4, 0.7, 1.0):
        w.x[1, 6:8], w.x[1, 4] = (1.2 + d, 2.0), math.pi
        D.append(_both(w)[pick][0, RED, 4])
    assert D[0] < D[1] < D[2]
    w.x[1, 4] = 0.0  # turned away: its screen is not seen
    assert _both(w)[pick][0, RED, 0] == 0.0


def test_analytic_and_rendered_features_agree_over_random_poses():
    """Stated tolerances (no occluders): c_x and c_y within 0.01, the charger's delta
    within 0.025 (a small heart's extreme points are a pixel's luck, so not checked), D
    within 10 % for blobs of at least 400 px and 20 % from 40 px (the rasterizer fills
    boundary pixels, so rendered blobs are larger by about half their perimeter)."""
    rng = np.random.default_rng(5)
    checked = 0
    for case in ("charger", "screen"):
        w = _world(chargers=((2.0, 2.0),) if case == "charger" else ())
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
            a, r = _both(w)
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


def test_rendered_frame_shows_what_is_there():
    w = _world()
    w.x[0, 6:8] = (1.0, 2.0)
    w.x[1, 6:8], w.x[1, 4] = (1.6, 2.0), math.pi
    w.screens[1] = 2
    img = C.render(w, 0, CAM)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    r = C.rendered_features(w, CAM, SCALES)
    assert r[0, GREEN, 0] == 1 and r[0, BLUE, 0] == 1 and r[0, RED, 0] == 0
    # the robot in front hides part of the circle: the occluded blob is smaller
    a = C.analytic_features(w, CAM, SCALES)
    assert r[0, GREEN, 3] < a[0, GREEN, 3]


def _qr_pair(distance, angle_deg):
    w = _world(chargers=())
    w.payloads[1] = GENOME_PAYLOAD
    w.screens[1] = 3
    w.x[0, 6:8] = (1.0, 2.0)
    c0, _ = C.camera_poses(w.x[:1], w.config.robot.wheel_radius_m, CAM)
    w.x[1, 6:8] = (c0[0, 0] + distance, 2.0)
    w.x[1, 4] = math.pi + math.radians(angle_deg)
    return w


@pytest.mark.parametrize("reader", ["decode", "geometry"])
def test_qr_decodes_near_and_facing_and_fails_far_or_edge_on(reader):
    w = _qr_pair(0.3, 0.0)
    got = C.read_qr(w, 0, CAM, reader)
    assert got is not None and got[0] == 1 and json.loads(got[1]) == json.loads(GENOME_PAYLOAD)
    assert C.read_qr(_qr_pair(0.55, 0.0), 0, CAM, reader) is None  # far: modules about 2 px, blurred
    assert C.qr_candidates(_qr_pair(0.55, 0.0), CAM) == [(0, 1)]  # (it was tried)
    assert C.read_qr(_qr_pair(0.3, 80.0), 0, CAM, reader) is None  # edge-on
    assert C.read_qr(_qr_pair(0.3, 180.0), 0, CAM, reader) is None  # facing away
    assert C.read_qr(_qr_pair(0.15, 0.0), 0, CAM, reader) is None  # so near the code leaves the frame


def test_geometry_qr_reader_agrees_with_the_decoder_on_random_views():
    """The fitted envelope agrees with cv2.QRCodeDetector on 93.8 % of 400 held-out views
    (docs/arena.md); on 80 others it must agree on at least 85 %, with both outcomes
    present."""
    from arena.qr_range import agreement

    frac, n, decoded = agreement(80, seed=5)
    assert n == 80 and 15 <= decoded <= 65
    assert frac >= 0.85
    with pytest.raises(ValueError, match="reader"):
        C.read_all_qr(_qr_pair(0.3, 0.0), CAM, reader="ocr")


def test_the_observer_reads_qr_the_way_its_vision_matches():
    from arena.observer import qr_reader

    assert qr_reader(True, "camera") == "decode" and qr_reader(True, "analytic") == "geometry"
    assert qr_reader("decode", "analytic") == "decode" and qr_reader(False, "camera") is None
    with pytest.raises(ValueError, match="read_qr"):
        qr_reader("yes", "analytic")


def test_compiled_and_numpy_analytic_features_agree_over_random_runs():
    import arena

    seen = 0
    for n, seed in ((10, 0), (30, 1)):
        env = arena.parallel_env(n_robots=n, n_chargers=2, vision="analytic", size_m=(4.0, 4.0), max_cycles=10**9)
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for step in range(300):
            env.step({a: {"motors": rng.uniform(-1000, 1000, 2), "screen": int(rng.integers(4))} for a in env.agents})
            if step % 6:
                continue
            a = C.analytic_features(env.world, env.camera, env.observer.scales)
            b = C.analytic_features(env.world, env.camera, env.observer.scales, force_numpy=True)
            assert np.array_equal(a[..., 0], b[..., 0])
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
            seen += int(a[..., 0].sum())
    assert seen > 100  # targets were in view


def test_qr_decode_is_not_attempted_beyond_the_angle_limit():
    """Screens turned further than qr_max_angle_deg from the line of sight are not
    candidates; the screen centre is slightly off the receiver's axis, so the limit
    applies to the angle between the normal and the line of sight."""
    near_limit, beyond = _qr_pair(0.3, 60.0), _qr_pair(0.3, 75.0)
    assert C.qr_candidates(near_limit, CAM) == [(0, 1)]
    assert C.qr_candidates(beyond, CAM) == []
    wide = C.CameraParams(qr_max_angle_deg=90.0)
    assert C.qr_candidates(beyond, wide) == [(0, 1)] and C.read_qr(beyond, 0, wide) is None
    with pytest.raises(ValueError, match="qr_max_angle_deg"):
        C.CameraParams(qr_max_angle_deg=0.0)


def test_compiled_and_numpy_polygon_kernels_agree():
    from arena import _geometry

    rng = np.random.default_rng(2)
    n, k = 300, 12
    centre = rng.normal(scale=1.0, size=(n, 1, 3)) + [0.0, 0.0, 1.0]
    verts = centre + 0.6 * rng.normal(size=(n, k, 3))  # many straddle the frustum
    C = rng.normal(scale=0.1, size=(4, 3))
    R = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4)])
    cam_of = rng.integers(0, 4, n)
    F = CAM.focal_px()
    tx, ty = 80 / F, 60 / F
    planes = [
        (np.array([0.0, 0.0, 1.0]), 0.01),
        (np.array([1.0, 0.0, tx]), 0.0),
        (np.array([-1.0, 0.0, tx]), 0.0),
        (np.array([0.0, 1.0, ty]), 0.0),
        (np.array([0.0, -1.0, ty]), 0.0),
    ]
    a = _geometry.polygons(verts, cam_of, C, R, planes, F, 160, 120)
    b = _geometry.polygons(verts, cam_of, C, R, planes, F, 160, 120, force_numpy=True)
    assert np.array_equal(a[1], b[1])
    seen = a[1] >= 3
    assert 50 < seen.sum() < n  # some clipped away, some kept
    assert np.allclose(a[2][seen], b[2][seen], rtol=1e-9, atol=1e-9)
    # fillPoly points: equal, and some polygons shown, some not, some clamped
    near = _geometry.polygons(verts, cam_of, C, R, planes[:1], F, 160, 120)
    pa, sa = _geometry.points(near[0], near[1], 160, 120)
    pb, sb = _geometry.points(near[0], near[1], 160, 120, force_numpy=True)
    assert np.array_equal(sa, sb) and 0 < sa.sum() < n
    for j in range(n):
        assert np.array_equal(pa[j, : near[1][j]], pb[j, : near[1][j]])
    assert (np.abs(pa) == 16 * 9 * 160).any() or (pa == -16 * 8 * 160).any()
    # a square fully in view: area and centroid by hand
    sq = np.array([[[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]]])
    _, cnt, st = _geometry.polygons(sq, [0], np.zeros((1, 3)), np.eye(3)[None], planes, F, 160, 120)
    assert cnt[0] == 4 and st[0, 0] == pytest.approx((0.2 * F) ** 2) and st[0, 1] == pytest.approx(80.0)


def test_obstacles_are_painted_between_robots_by_distance():
    """An obstacle face between the camera and a robot hides the robot; with the robot
    in front of the obstacle, the robot's dark body shows."""
    from arena.world import ArenaConfig, World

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
        return C.render(w, 0, CAM)

    centre = (CAM.height_px // 2 + 10, CAM.width_px // 2)
    hidden, shown = frame(2.8), frame(1.6)
    assert tuple(hidden[centre]) == C.OBSTACLE_RGB
    assert tuple(shown[centre]) in (C.SCREEN_OFF_RGB, C.BODY_RGB)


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
    rgb = C._render_many(w, np.arange(6), CAM)
    hsv = C._render_many(w, np.arange(6), CAM, hsv=True)
    for i in range(6):
        assert np.array_equal(cv2.cvtColor(rgb[i], cv2.COLOR_RGB2HSV), hsv[i])


def test_compiled_and_numpy_qr_geometry_agree_over_random_runs():
    import arena

    pairs = reads = 0
    env = arena.parallel_env(
        n_robots=12, n_chargers=0, vision="analytic", size_m=(1.2, 1.2), start="upright", max_cycles=10**9
    )
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    for step in range(400):
        env.step({a: {"motors": rng.uniform(-300, 300, 2), "screen": int(rng.choice([0, 3, 3]))} for a in env.agents})
        if step % 6:
            continue
        w = env.world
        a, b = C._qr_pairs(w, env.camera), C._qr_pairs(w, env.camera, force_numpy=True)
        for k in (0, 1, 2, 4, 7):  # receivers, senders, ok, inside, best: equal
            assert np.array_equal(a[k], b[k])
        for k in (3, 5, 6):  # dist, pitch, angle
            np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-9)
        assert C.qr_candidates(w, env.camera) == C.qr_candidates(w, env.camera, force_numpy=True)
        pairs += int(a[2].sum())
        reads += len(C.read_all_qr(w, env.camera, reader="geometry"))
    assert pairs > 20 and reads > 5


def test_qr_code_size_depends_only_on_the_mode_and_byte_length():
    """The geometric reader's module count comes from one encoding per (mode, byte
    length); it must equal the encoder's own size for any text of that class."""
    from agents.perception import qr_modules

    texts = ["hello", "HELLO", "12345", "robot_1234567890123", "robot_abcdefghijklm", "a" + "1" * 50, "A" + "1" * 50]
    texts += ["é" * 10, "e" * 20, "0" * 151, "Z" * 90, '{"id": "robot_7"}', GENOME_PAYLOAD, GENOME_PAYLOAD.upper()]
    rng = np.random.default_rng(0)
    pool = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 $%*+-./:{}_,\"'éü€"
    texts += ["".join(rng.choice(list(pool), size=k)) for k in (3, 29, 64, 120, 180)]
    for t in texts:
        C._QR_SIZE.clear()
        C._qr_size(t[::-1] if not t.isdigit() else t)  # cache the class from another text
        assert C._qr_size(t) == qr_modules(t).shape[0], t


def test_qr_reads_stay_valid_when_the_living_shrink():
    """The compiled QR table's reused buffer is longer after a death: ``best`` is cut to
    the receivers (it once ran on into stale cells and returned garbage sender indices)."""
    from arena.camera import _qr_pairs
    from arena.world import ArenaConfig, World

    w = World(ArenaConfig(n_robots=6, n_chargers=0, start="upright", size_m=(2.0, 2.0)), np.random.default_rng(4))
    w.screens[:] = 3
    cam = C.CameraParams()
    for alive in (6, 5, 3, 2):
        w.batteries.alive[alive:] = False
        w._n_alive = alive
        receivers, senders, best = _qr_pairs(w, cam, best_only=True)
        assert len(best) == len(receivers) == alive and ((best >= -1) & (best < len(senders))).all()
        assert set(C.read_all_qr(w, cam, reader="geometry")) <= set(range(alive))
