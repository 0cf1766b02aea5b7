import subprocess
import sys

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import arena  # noqa: F401  (registers the envs)
from arena.classic import ENVS


@pytest.mark.parametrize(
    "env_id", ["phonebots/PendulumSwingUp-v0", "phonebots/CartPole-v0", "phonebots/BalancerStandUp-v0"]
)
def test_gymnasium_envs_pass_the_checker(env_id):
    env = gym.make(env_id)
    assert type(env.unwrapped) is ENVS[env_id]
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) or env_id.endswith("BalancerStandUp-v0")
    total, steps = 0.0, 0
    while True:
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        total += r
        steps += 1
        if term or trunc:
            break
    assert 0 < steps <= 1000 and 0 <= total <= steps


def test_the_classic_benchmarks_load_without_pymunk_the_world_or_the_cameras():
    code = (
        "import sys, gymnasium as gym, arena.classic\n"
        "for env_id in arena.classic.ENVS:\n"
        "    env = gym.make(env_id); env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('arena', 'pymunk'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert "arena.classic.balancer" in out and "pymunk" not in out
    assert [m for m in out if m not in ("arena", "arena.task") and not m.startswith("arena.classic")] == []
