import json
import math

import numpy as np
import pytest

from agents import backend
from arena.sensors import qr
from arena.sensors.camera import Camera, CameraParams, camera_poses
from arena.world import ArenaConfig, World
from benchmarks.qr_range import GENOME_PAYLOAD

CAM = CameraParams()


def _qr_pair(distance, angle_deg, cam=CAM):
    w = World(ArenaConfig(n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[:, 6:8] = 0.1
    camera = Camera(w, cam)
    w.payloads[1] = GENOME_PAYLOAD
    w.screens[1] = 3
    w.x[0, 6:8] = (1.0, 2.0)
    c0, _ = camera_poses(w.x[:1], camera.body, cam)
    w.x[1, 6:8] = (c0[0, 0] + distance, 2.0)
    w.x[1, 4] = math.pi + math.radians(angle_deg)
    return camera


@pytest.mark.parametrize("reader", ["decode", "geometry"])
def test_qr_decodes_near_and_facing_and_fails_far_or_edge_on(reader):
    got = qr.read_qr(_qr_pair(0.3, 0.0), 0, reader)
    assert got is not None and got[0] == 1 and json.loads(got[1]) == json.loads(GENOME_PAYLOAD)
    assert qr.read_qr(_qr_pair(0.55, 0.0), 0, reader) is None  # far: modules about 2 px, blurred
    assert qr.qr_candidates(_qr_pair(0.55, 0.0)) == [(0, 1)]  # (it was tried)
    assert qr.read_qr(_qr_pair(0.3, 80.0), 0, reader) is None  # edge-on
    assert qr.read_qr(_qr_pair(0.3, 180.0), 0, reader) is None  # facing away
    assert qr.read_qr(_qr_pair(0.15, 0.0), 0, reader) is None  # so near the code leaves the frame


def test_an_unknown_reader_is_an_error():
    with pytest.raises(ValueError, match="reader"):
        qr.read_all_qr(_qr_pair(0.3, 0.0), reader="ocr")


def test_qr_decode_is_not_attempted_beyond_the_angle_limit():
    """Screens turned further than qr_max_angle_deg from the line of sight are not
    candidates; the screen centre is slightly off the receiver's axis, so the limit
    applies to the angle between the normal and the line of sight."""
    near_limit, beyond = _qr_pair(0.3, 60.0), _qr_pair(0.3, 75.0)
    assert qr.qr_candidates(near_limit) == [(0, 1)]
    assert qr.qr_candidates(beyond) == []
    wide = Camera(beyond.world, CameraParams(qr_max_angle_deg=90.0))
    assert qr.qr_candidates(wide) == [(0, 1)] and qr.read_qr(wide, 0) is None
    with pytest.raises(ValueError, match="qr_max_angle_deg"):
        CameraParams(qr_max_angle_deg=0.0)


def test_compiled_and_numpy_qr_geometry_agree_over_random_runs():
    import arena

    pairs = reads = 0
    env = arena.parallel_env(
        n_robots=12, n_chargers=0, vision="analytic", size_m=(1.2, 1.2), start="upright", max_cycles=10**9
    )
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    camera = env.observer.camera
    for step in range(400):
        env.step({a: {"motors": rng.uniform(-300, 300, 2), "screen": int(rng.choice([0, 3, 3]))} for a in env.agents})
        if step % 6:
            continue
        a = qr._qr_pairs(camera)
        with backend.use("numpy"):
            b = qr._qr_pairs(camera)
            numpy_candidates = qr.qr_candidates(camera)
        for k in (0, 1, 2, 4, 7):  # receivers, senders, ok, inside, best: equal
            assert np.array_equal(a[k], b[k])
        for k in (3, 5, 6):  # dist, pitch, angle
            np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-9)
        assert qr.qr_candidates(camera) == numpy_candidates
        pairs += int(a[2].sum())
        reads += len(qr.read_all_qr(camera, reader="geometry"))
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
        sizes = {}
        qr._qr_size(t[::-1] if not t.isdigit() else t, sizes)  # cache the class from another text
        assert qr._qr_size(t, sizes) == qr_modules(t).shape[0], t


def test_qr_reads_stay_valid_when_the_living_shrink():
    """The compiled QR table's reused buffer is longer after a death: ``best`` is cut to
    the receivers (it once ran on into stale cells and returned garbage sender indices)."""
    w = World(ArenaConfig(n_robots=6, n_chargers=0, start="upright", size_m=(2.0, 2.0)), np.random.default_rng(4))
    w.screens[:] = 3
    camera = Camera(w)
    for alive in (6, 5, 3, 2):
        w.batteries.alive[alive:] = False
        w._n_alive = alive
        receivers, senders, best = qr._qr_pairs(camera, best_only=True)
        assert len(best) == len(receivers) == alive and ((best >= -1) & (best < len(senders))).all()
        assert set(qr.read_all_qr(camera, reader="geometry")) <= set(range(alive))


def test_module_counts_follow_the_payloads():
    """The camera keeps each robot's module count while the payloads stay the same, and
    counts again when one changes (in place, as the mating layer does, or by restore)."""
    camera = _qr_pair(0.3, 0.0)
    w = camera.world
    long_code = qr.code_modules(camera)[1]
    assert long_code == qr._qr_size(GENOME_PAYLOAD, {}) and qr.read_qr(camera, 0, "geometry") is not None
    w.payloads[1] = "hi"
    assert qr.code_modules(camera)[1] == qr._qr_size("hi", {}) < long_code
    assert qr.read_qr(camera, 0, "decode") == (1, "hi")
    saved = w.snapshot()
    w.payloads[1] = GENOME_PAYLOAD
    assert qr.code_modules(camera)[1] == long_code
    w.restore(saved)
    assert qr.code_modules(camera)[1] < long_code and qr.read_qr(camera, 0, "decode") == (1, "hi")
