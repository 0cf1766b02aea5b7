"""The phone IMU model (agents.imu): its statistics as the arena's observer gives them,
the same samples in the arena and the HIL for the same generator, snapshots."""

import math

import numpy as np
import pytest

from agents.imu import ImuParams, PhoneImu
from arena.scenario import FROZEN_BALANCE
from arena.sensors.observer import Observer
from arena.world import ArenaConfig, World
from hw.hil import SimRobot


def _upright_world(n_rooms: int, seed: int = 0) -> World:
    # exactly upright and at rest with the motors off: an equilibrium, theta = theta_dot = 0
    # for ever, so every sample is bias + noise
    rngs = np.random.default_rng(seed).spawn(n_rooms)
    return World(ArenaConfig(n_robots=n_rooms, n_rooms=n_rooms, start="upright", size_m=(1.0, 1.0)), rngs[0],
                 room_rngs=rngs), rngs  # fmt: skip


def test_the_observers_imu_has_the_bias_noise_and_sample_age_of_the_model():
    world, rngs = _upright_world(40)
    obs = Observer(world, vision="none", read_qr=False, imu=ImuParams(), imu_rngs=rngs)
    rows, ages, stamps = [], [], []
    for _ in range(400):
        world.step(np.zeros((world.n, 2)))
        obs.after_step()
        rows.append(obs.observe()[:, :2].astype(float))
        ages.append(obs.imu.age_s(world.time_s))
        stamps.append(obs.imu.stamp_s.copy())
    assert np.all(world.x[:, 2:4] == 0.0)  # the truth stayed exactly 0
    z, age = np.array(rows), np.array(ages)
    # a sample is held until the next: keep each one once (its stamp changed)
    fresh = np.diff(np.array(stamps), axis=0) != 0
    theta, rate = z[1:, :, 0][fresh], z[1:, :, 1][fresh]
    m = len(theta)  # about 40 * 400 * 5 / 5.5 samples
    assert m > 13000
    # bias 3 mrad and 0.01 rad/s, noise 2 mrad and 0.02 rad/s: means within 4 standard errors
    assert abs(theta.mean() - 0.003) < 4 * 0.002 / math.sqrt(m)
    assert abs(rate.mean() - 0.01) < 4 * 0.02 / math.sqrt(m)
    assert theta.std() == pytest.approx(0.002, rel=0.03)
    assert rate.std() == pytest.approx(0.02, rel=0.03)
    # the age of the sample the stack reads at a tick: within [0, 6 ms], spread over it
    assert age.min() >= 0.0 and age.max() <= 0.006 + 1e-12
    assert age.mean() == pytest.approx(0.0055 / 2 + 0.0005 / 2, abs=0.0006)
    # intervals between samples: 5-6 ms
    gaps = np.diff(np.array(stamps), axis=0)[fresh]
    assert gaps.min() >= 0.005 - 1e-12 and gaps.max() <= 0.006 + 1e-12


def test_drawn_biases_differ_per_robot_with_the_stated_spread():
    world, rngs = _upright_world(400)
    imu = Observer(world, vision="none", read_qr=False, imu=ImuParams(bias="drawn"), imu_rngs=rngs).imu
    assert imu.bias[:, 0].std() == pytest.approx(0.003, rel=0.1)
    assert imu.bias[:, 1].std() == pytest.approx(0.01, rel=0.1)
    assert abs(imu.bias[:, 0].mean()) < 4 * 0.003 / 20


def test_an_imu_sample_reads_the_state_interpolated_to_its_time():
    imu = PhoneImu(ImuParams(tilt_noise_rad=0.0, gyro_noise_rad_s=0.0, tilt_bias_rad=0.0, gyro_bias_rad_s=0.0),
                   np.random.default_rng(1).spawn(3), np.zeros((3, 2)), 0.0)  # fmt: skip
    s = imu.next_s.copy()
    truth1 = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    imu.sample(0.0, np.zeros((3, 2)), 0.01, truth1)  # 10 ms: at least one sample each
    assert np.all(imu.stamp_s > s - 1e-15) and np.all(imu.stamp_s <= 0.01)
    np.testing.assert_allclose(imu.value, truth1 * (imu.stamp_s / 0.01)[:, None], rtol=1e-12)


def test_the_hil_and_the_arena_give_the_same_samples_for_the_same_generator():
    # the HIL robot's IMU generator is spawned from its run's generator; the arena's from
    # its room's: the same generator gives the same samples (both bodies exactly upright)
    robot = SimRobot(np.random.default_rng(11), start="upright")
    for k in range(1, 101):
        robot.advance(0.005 * k)
    world = World(ArenaConfig(n_robots=1, start="upright", size_m=(1.0, 1.0)), np.random.default_rng(0))
    obs = Observer(world, vision="none", read_qr=False, imu=ImuParams(), imu_rngs=[np.random.default_rng(11)])
    arena = [(float(obs.imu.value[0, 0]), float(obs.imu.value[0, 1]), float(obs.imu.stamp_s[0]))]
    for _ in range(100):
        world.step(np.zeros((1, 2)))
        obs.after_step()
        got = (float(obs.imu.value[0, 0]), float(obs.imu.value[0, 1]), float(obs.imu.stamp_s[0]))
        if got != arena[-1]:
            arena.append(got)
    hil = [(s.theta, s.theta_dot, s.stamp_s) for s in robot.imu_samples]
    assert len(hil) == len(arena) > 80
    for (a0, a1, a2), (h0, h1, h2) in zip(arena, hil):
        assert (a0, a1) == (h0, h1)  # the same draws, bit for bit
        assert a2 == pytest.approx(h2, abs=1e-9)  # the HIL cuts its physics step at the sample (1e-9 s)


def test_imu_snapshot_restores_the_same_future_samples():
    world, rngs = _upright_world(3, seed=4)
    obs = Observer(world, vision="none", read_qr=False, imu=ImuParams(bias="drawn"), imu_rngs=rngs)
    for _ in range(150):  # past a block of 128 samples
        world.step(np.zeros((3, 2)))
        obs.after_step()
    snap_w, snap_o = world.snapshot(), obs.snapshot()
    ahead = []
    for _ in range(200):
        world.step(np.zeros((3, 2)))
        obs.after_step()
        ahead.append(obs.observe()[:, :2].copy())
    world.restore(snap_w)
    obs.restore(snap_o)
    for k in range(200):
        world.step(np.zeros((3, 2)))
        obs.after_step()
        np.testing.assert_array_equal(obs.observe()[:, :2], ahead[k])
    with pytest.raises(ValueError, match="of an observer with an IMU"):
        Observer(world, vision="none", read_qr=False).restore(snap_o)


def test_imu_params_are_checked():
    with pytest.raises(ValueError, match="period_max_s"):
        ImuParams(period_min_s=0.006, period_max_s=0.005)
    with pytest.raises(ValueError, match="bias"):
        ImuParams(bias="random")
    with pytest.raises(ValueError, match="tilt_noise_rad"):
        ImuParams(tilt_noise_rad=-1.0)
    world, rngs = _upright_world(2)
    with pytest.raises(ValueError, match="one generator per room"):
        Observer(world, vision="none", read_qr=False, imu=ImuParams(), imu_rngs=rngs[:1])


def test_the_imu_is_on_in_the_layer_tasks_and_the_population_and_can_be_turned_off():
    from arena import TASKS
    from scenarios.population import Population

    task = TASKS["standup"](horizon=300)
    assert task.imu == ImuParams() and Population.imu == ImuParams()
    rngs = np.random.default_rng(0).spawn(2)
    world, observer, _ = task.start(np.array([FROZEN_BALANCE] * 2), rngs)
    assert observer.imu is not None
    first = observer.observe()[:, :2]
    assert np.all(first != world.x[:, 2:4].astype(np.float32))  # noisy, biased
    task.imu = None
    world, observer, _ = task.start(np.array([FROZEN_BALANCE] * 2), np.random.default_rng(0).spawn(2))
    assert observer.imu is None
    np.testing.assert_array_equal(observer.observe()[:, :2], world.x[:, 2:4].astype(np.float32))
    # an episode's IMU comes from its own generator: alone or in a batch, the same samples
    task.imu = ImuParams()
    seeds = np.random.SeedSequence(9).spawn(3)
    alone = task.run(np.array([FROZEN_BALANCE]), [np.random.default_rng(seeds[1])])
    batch = task.run(np.array([np.zeros(5), FROZEN_BALANCE, np.zeros(5)]), [np.random.default_rng(s) for s in seeds])
    np.testing.assert_array_equal(alone["theta"][:, 0], batch["theta"][:, 1])
