import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import arena
from agents.observation import CORE_NAMES
from agents import backend


@pytest.mark.parametrize("vision", ["analytic", "camera"])
def test_pettingzoo_parallel_api(vision):
    parallel_api_test(arena.parallel_env(n_robots=3, vision=vision, max_cycles=100), num_cycles=100)


def test_the_readme_example_runs_to_truncation():
    env = arena.parallel_env(n_robots=4, n_chargers=1, vision="camera", render_mode="rgb_array", max_cycles=2000)
    obs, infos = env.reset(seed=1)
    env.action_space("robot_0").seed(1)
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
    frame = env.render()
    assert steps == 2000 and all(trunc.values()) and frame.shape == (450, 450, 3)
    assert env.observation_space("robot_0") is env.observation_space("robot_0")
    assert set(obs["robot_0"].shape) == {len(CORE_NAMES)}
    frames = env.camera_frames()
    assert set(frames) == set(env.possible_agents) and frames["robot_0"].shape == (120, 160, 3)


def _rollout(seed, steps, vision):
    env = arena.parallel_env(n_robots=5, n_chargers=2, vision=vision, max_cycles=steps, size_m=(2.5, 2.5))
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    record = [(obs, infos)]
    while env.agents:
        acts = {
            a: {"motors": rng.uniform(-1000, 1000, 2).astype(np.float32), "screen": int(rng.integers(4))}
            for a in env.agents
        }
        record.append(env.step(acts))
    return record


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_same_seed_gives_identical_runs_for_2000_steps():
    one, two = _rollout(7, 2000, "analytic"), _rollout(7, 2000, "analytic")
    assert len(one) == len(two) == 2001
    for k, (a, b) in enumerate(zip(one, two)):
        assert _same(a, b), f"step {k} differs"
    other = _rollout(8, 20, "analytic")
    assert not _same(one[:21], other)
    # the rendered cameras are just as deterministic
    assert all(_same(a, b) for a, b in zip(_rollout(3, 200, "camera"), _rollout(3, 200, "camera")))


def test_a_robot_with_an_empty_battery_is_removed_and_stays_removed():
    env = arena.parallel_env(n_robots=2, max_cycles=400, battery_level=1e-5, vision="none")
    env.reset(seed=0)
    env.unwrapped.world.batteries.energy_j[1] = env.unwrapped.world.batteries.params.capacity_j  # robot_1 full
    seen_dead = False
    for _ in range(400):
        if not env.agents:
            break
        obs, rew, term, trunc, infos = env.step({a: {"motors": np.zeros(2), "screen": 0} for a in env.agents})
        if "robot_0" in term and term["robot_0"]:
            seen_dead = True
            assert infos["robot_0"]["battery_level"] == 0.0
        if seen_dead:
            assert "robot_0" not in env.agents
    assert seen_dead and env.agents == [] and trunc["robot_1"]
    with pytest.raises(ValueError, match="not a living agent"):
        env.step({"robot_0": {"motors": np.zeros(2), "screen": 0}})


def test_bad_actions_get_clear_errors():
    env = arena.parallel_env(n_robots=1, vision="none")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        env.step({"robot_0": {"motors": np.array([np.nan, 0.0]), "screen": 0}})
    with pytest.raises(ValueError, match="screen of 'robot_0' must be 0..3"):
        env.step({"robot_0": {"motors": np.zeros(2), "screen": 7}})
    with pytest.raises(ValueError, match="action of 'robot_0' must be"):
        env.step({"robot_0": [1, 2]})
    with pytest.raises(ValueError, match="vision must be"):
        arena.parallel_env(vision="sonar")
    three = arena.parallel_env(n_robots=3, vision="analytic")
    three.reset(seed=0)
    good = {a: {"motors": [0.0, 0.0], "screen": 0} for a in three.agents}
    with pytest.raises(ValueError, match="motor commands of 'robot_2' must be finite"):
        three.step({**good, "robot_2": {"motors": [0.0, -np.inf], "screen": 0}})
    with pytest.raises(ValueError, match="action of 'robot_1' must be"):  # not an integer screen state
        three.step({**good, "robot_1": {"motors": [0.0, 0.0], "screen": 2.5}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # huge finite commands saturate, without floating-point warnings
        three.step({**good, "robot_0": {"motors": [1e300, -1e300], "screen": 1}})
    assert three.world.screens.tolist() == [1, 0, 0]


def test_invisible_targets_read_the_thesis_substitutes_and_a_qr_reaches_infos():
    env = arena.parallel_env(n_robots=2, n_chargers=0, vision="analytic", start="upright")
    env.reset(seed=0)
    w = env.unwrapped.world
    w.x[:] = 0.0
    w.x[0, 6:8] = (1.0, 1.5)
    w.sync()
    obs, *_, infos = env.step({a: {"motors": np.zeros(2), "screen": 0} for a in env.agents})
    o = dict(zip(CORE_NAMES, obs["robot_0"]))
    assert o["green_visible"] == 0 and o["green_D"] == 15.0 and abs(o["green_c_x"]) == pytest.approx(0.4)
    env.set_payload("robot_1", json.dumps({"id": "robot_1", "genome": [1.0, 2.0]}))
    w.x[1, 6:8] = (1.0 + 0.45, 1.5)  # screen about 0.3 m ahead of robot_0's camera
    w.x[1, 4] = math.pi
    w.sync()
    got = None
    for _ in range(8):  # one camera frame is 6 control periods
        obs, rew, term, trunc, infos = env.step(
            {"robot_0": {"motors": np.zeros(2), "screen": 0}, "robot_1": {"motors": np.zeros(2), "screen": 3}}
        )
        got = got or infos["robot_0"]["qr"]
    assert got == {"from": "robot_1", "text": json.dumps({"id": "robot_1", "genome": [1.0, 2.0]})}


def test_single_robot_gymnasium_env_passes_the_checker():
    env = gym.make("phonebots/Arena-v0", max_cycles=50)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (len(CORE_NAMES),)


def test_compiled_and_numpy_step_readouts_are_identical():
    """The compiled world bookkeeping, vision block and observation readout give the same
    observations, rewards, terminations and infos, bit for bit, as their numpy lines."""
    envs = [arena.parallel_env(n_robots=8, n_chargers=1, vision="analytic", size_m=(2.0, 2.0)) for _ in range(2)]
    envs[0].reset(seed=11)
    with backend.use("numpy"):
        envs[1].reset(seed=11)  # its world and the observer's readouts step with numpy
    assert envs[0].world.backend.lib is not None and envs[1].world.backend.lib is None
    rng = np.random.default_rng(11)
    seen = 0
    for _ in range(600):
        acts = {a: {"motors": rng.uniform(-1000, 1000, 2), "screen": int(rng.integers(4))} for a in envs[0].agents}
        (o0, r0, t0, u0, i0), (o1, r1, t1, u1, i1) = (env.step(acts) for env in envs)
        assert list(o0) == list(o1)
        for a in o0:
            assert np.array_equal(o0[a], o1[a])
        assert (r0, t0, u0, i0) == (r1, t1, u1, i1)
        seen += sum(float(o[6]) for o in o0.values())
    assert seen > 100  # the charger was in view
