"""The infrared range sensor: hand-built geometries with known distances, the noise and
the hold, the observer's fields (off: unchanged), snapshots, sync, contact, cost."""

import json
import math
import time

import numpy as np
import pytest

from agents.observation import CORE_NAMES, INDEX, RANGE_NAMES
from arena.sensors.observer import Observer
from agents.ranger import RangeParams
from arena.sensors.range import WALL_RADIUS_M, RangeSensor, clearance, touching, true_ranges
from arena.world import ArenaConfig, World

R = 0.07  # the footprint radius
C40 = math.cos(math.radians(40.0))


def _world(poses, obstacles=(), n_rooms=1, n_chargers=0, size=(3.0, 3.0)):
    """Robots at ``poses`` ((x, y, heading) in their room's frame, split evenly over the
    rooms), upright and still."""
    cfg = ArenaConfig(
        n_robots=len(poses), n_rooms=n_rooms, n_chargers=n_chargers, size_m=size, obstacles=obstacles, start="upright"
    )
    w = World(cfg, np.random.default_rng(0))
    w.x[:] = 0.0
    for i, (x, y, h) in enumerate(poses):
        w.x[i, 6:8] = w.robot_origin[i] + (x, y)
        w.x[i, 4] = h
    w.sync()
    return w


def test_a_robot_facing_a_wall_reads_its_distance_less_the_footprint():
    wall = 3.0 - WALL_RADIUS_M  # the east wall's surface
    w = _world([(wall - 0.5, 1.5, 0.0)])
    left, front, right = true_ranges(w)[0]
    assert front == pytest.approx(0.5 - R, abs=1e-12)
    assert left == pytest.approx(0.5 / C40 - R, abs=1e-12) and right == pytest.approx(left, abs=1e-12)


def test_walls_boxes_and_robots_in_front_beside_behind_and_in_another_room():
    # a box 0.3 m ahead of robot 0 (its west face at x = 1.3), robot 1 beside robot 0
    # (90 deg to its left: on no ray), robot 2 0.5 m behind it
    box = (1.3, 1.3, 1.6, 2.0)
    w = _world([(1.0, 1.5, 0.0), (1.0, 1.9, 0.0), (0.5, 1.5, 0.0)], obstacles=(box,))
    t = true_ranges(w)
    assert t[0, 1] == pytest.approx(0.3 - R, abs=1e-12)  # the box's face
    # the left ray meets the west face at y = 1.75, within the box's y span
    ox, oy = 1.0 + R * C40, 1.5 + R * math.sin(math.radians(40))
    t_west = (1.3 - ox) / C40
    assert t[0, 0] == pytest.approx(t_west, abs=1e-12)
    # the same box raised to y >= 1.8: the left ray passes below its west face's corner
    # (y = 1.75 at x = 1.3) and meets its south face at y = 1.8 instead
    raised = _world([(1.0, 1.5, 0.0)], obstacles=((1.3, 1.8, 1.6, 2.0),))
    assert true_ranges(raised)[0, 0] == pytest.approx((1.8 - oy) / math.sin(math.radians(40)), abs=1e-12)
    # the right ray passes under the box (y = 1.25 at x = 1.3) to the south wall
    oy_r = 1.5 - R * math.sin(math.radians(40))
    assert t[0, 2] == pytest.approx((oy_r - WALL_RADIUS_M) / math.sin(math.radians(40)), abs=1e-12)
    # robot 2 (behind robot 0, 0.5 m): its front ray hits robot 0's circle at 0.5 - 2 R
    assert t[2, 1] == pytest.approx(0.5 - 2 * R, abs=1e-12)
    # robot 0's rays never see robot 2 (behind), robot 1 is beside it: the walls' distance
    w2 = _world([(1.0, 1.5, math.pi), (1.0, 1.9, 0.0)])  # robot 0 faces west, the wall 1 m away
    assert true_ranges(w2)[0, 1] == pytest.approx(1.0 - WALL_RADIUS_M - R, abs=1e-12)
    # another room: robot 1 sits just beyond robot 0's east wall, in the next room
    w3 = _world([(2.5, 1.5, 0.0), (0.3, 1.5, 0.0)], n_rooms=2)
    assert w3.room.tolist() == [0, 1]
    assert true_ranges(w3)[0, 1] == pytest.approx(3.0 - WALL_RADIUS_M - 2.5 - R, abs=1e-12)


def test_a_dead_robot_blocks_where_it_died_and_a_charger_does_not():
    w = _world([(1.0, 1.5, 0.0), (1.6, 1.5, 0.0)], n_chargers=1)
    w.chargers[0] = w.room_origin[0] + (1.3, 1.5)  # flat, between them
    w.sync()
    w.batteries.energy_j[1] = 0.0
    died = w.step(np.zeros((2, 2)))
    assert died.tolist() == [False, True] and not w.alive[1]
    front = true_ranges(w)[0, 1]
    gap = np.hypot(*(w.x[1, 6:8] - w.x[0, 6:8])) - 2 * R
    assert front == pytest.approx(gap, abs=1e-9) and 0.45 < front < 0.47


def test_the_reading_is_clipped_and_r_max_when_nothing_is_in_range():
    w = _world([(1.5, 1.5, 0.0), (1.5 + 2 * R + 0.03, 0.6, 0.0)])  # robot 1 far off any ray
    sensor = RangeSensor(w, RangeParams(seed=1))
    assert sensor.reading[0].tolist() == [0.8, 0.8, 0.8]  # walls >= 1.4 m away: exactly r_max
    w.x[1, 6:8] = w.x[0, 6:8] + (2 * R + 0.03, 0.0)  # 3 cm ahead: below r_min
    w.sync()
    sensor.refresh()
    assert sensor.reading[0, 1] == 0.1


def test_the_noise_has_the_documented_mean_and_spread():
    """sigma = s0 + s1 d = 0.002 + 0.03 * 0.4 = 0.014 m at 0.4 m; 4000 readings."""
    wall = 3.0 - WALL_RADIUS_M
    w = _world([(wall - 0.4 - R, 1.5, 0.0)])
    sensor = RangeSensor(w, RangeParams(seed=7))
    got = []
    for _ in range(4000):
        sensor.refresh()
        got.append(sensor.reading[0, 1])
    got = np.array(got)
    assert abs(got.mean() - 0.4) < 3 * 0.014 / math.sqrt(4000)
    assert got.std() == pytest.approx(0.014, rel=0.05)
    again = RangeSensor(w, RangeParams(seed=7))
    assert again.reading[0, 1] == RangeSensor(w, RangeParams(seed=7)).reading[0, 1]  # seeded
    assert RangeSensor(w, RangeParams(seed=8)).reading[0, 1] != again.reading[0, 1]


def test_readings_are_held_over_the_measuring_period():
    w = _world([(1.5, 1.5, 0.0), (2.0, 1.5, 0.0)])
    obs_ = Observer(w, vision="none", read_qr=False, ranging=RangeParams(seed=3))
    col = INDEX["range_front_m"]
    changes, last = [], obs_.observe()[0, col]
    for k in range(1, 401):  # 2 s
        w.step(np.zeros((2, 2)))
        obs_.after_step()
        now = obs_.observe()[0, col]
        if now != last:
            changes.append(k)
        last = now
    due = [k for k in range(1, 401) if math.floor(k * 0.005 / 0.0383 + 1e-9) > math.floor((k - 1) * 0.005 / 0.0383 + 1e-9)]
    assert set(changes) <= set(due) and len(due) == 52 and len(changes) >= 50  # a new noisy value each time


def test_off_the_observation_is_unchanged_and_on_it_gains_the_range_fields():
    rng_poses = [(1.0, 1.0, 0.3), (1.4, 1.2, 2.0), (2.0, 2.2, -1.0), (0.5, 2.5, 1.0)]
    a, b = _world(rng_poses, n_chargers=1), _world(rng_poses, n_chargers=1)
    off = Observer(a, vision="analytic", read_qr=False)
    on = Observer(b, vision="analytic", read_qr=False, ranging=RangeParams())
    assert off.names == CORE_NAMES and on.names == CORE_NAMES + RANGE_NAMES and on.sensors == ("range",)
    cmd = np.random.default_rng(0).uniform(-300, 300, (4, 2))
    for _ in range(30):
        o_off, o_on = off.observe(), on.observe()
        assert o_off.shape == (4, 21) and o_on.shape == (4, 24)
        assert np.array_equal(o_off, o_on[:, :21])
        assert np.all((o_on[:, 21:] >= 0.1) & (o_on[:, 21:] <= 0.8))
        for w, o in ((a, off), (b, on)):
            w.step(cmd)
            o.after_step()
    assert np.array_equal(a.x, b.x)


def test_the_range_sensor_survives_a_snapshot_and_a_sync():
    w = _world([(1.0, 1.5, 0.0), (1.5, 1.5, 0.0)])
    obs_ = Observer(w, vision="none", read_qr=False, ranging=RangeParams(seed=5))
    for _ in range(11):
        w.step(np.zeros((2, 2)))
        obs_.after_step()
    world_snap, snap = json.loads(json.dumps(w.snapshot())), json.loads(json.dumps(obs_.snapshot()))

    def go():
        out = []
        for _ in range(40):
            w.step(np.zeros((2, 2)))
            obs_.after_step()
            out.append(obs_.observe()[:, 21:].copy())
        return np.array(out)

    first = go()
    w.restore(world_snap)  # the world's restore calls sync
    obs_.restore(snap)
    assert np.array_equal(go(), first)
    with pytest.raises(ValueError, match="snapshot is of an observer with a range sensor"):
        Observer(w, vision="none", read_qr=False).restore(snap)
    # sync after moving a robot by hand: the next reading sees the new geometry
    w.x[1, 6:8] = w.x[0, 6:8] + (0.3, 0.0)
    w.sync()
    obs_.range.refresh()
    assert obs_.range.reading[0, 1] == pytest.approx(0.3 - 2 * R, abs=5 * (0.002 + 0.03 * 0.16))


def test_the_contact_test_is_the_footprint_plus_a_millimetre():
    wall = 3.0 - WALL_RADIUS_M
    box = (1.0, 1.0, 1.2, 1.2)
    w = _world([(wall - R, 1.5, 0.0), (wall - R - 0.002, 2.5, 0.0), (1.1, 1.2 + R + 0.0005, 0.0),
                (0.5, 0.5, 0.0), (0.5 + 2 * R, 0.5, 1.0)], obstacles=(box,))  # fmt: skip
    assert clearance(w)[:3] == pytest.approx([R, R + 0.002, R + 0.0005], abs=1e-12)
    assert touching(w).tolist() == [True, False, True, True, True]


def test_one_reading_for_100_robots_is_cheap():
    rng = np.random.default_rng(0)
    boxes = ((0.5, 0.5, 0.8, 0.9), (2.0, 1.0, 2.4, 1.3))
    for rooms in (1, 25):
        w = World(ArenaConfig(n_robots=100, n_rooms=rooms, obstacles=boxes, size_m=(3.0, 3.0)), rng)
        sensor = RangeSensor(w)
        t0 = time.perf_counter()
        for _ in range(20):
            sensor.refresh()
        per = (time.perf_counter() - t0) / 20
        print(f"one reading, 100 robots in {rooms} room(s): {per * 1e3:.2f} ms")
        assert per < 0.01
