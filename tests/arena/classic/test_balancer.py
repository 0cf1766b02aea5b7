import math

import gymnasium as gym
import numpy as np
import pytest

import arena  # noqa: F401  (registers the envs)
from arena.classic import BalancerStandUp

THESIS_BALANCER = np.array([0.0021, 0.00982, 0.2953, 0.0651, 47.0, 11.7169, 18.7890])  # thesis §3.3.2.3


@pytest.fixture(scope="module")
def balancer():
    return BalancerStandUp()


def test_the_thesis_learned_balancer_policy_stands_up_in_our_model(balancer):
    assert balancer.success(THESIS_BALANCER)
    assert not balancer.success(np.zeros(7))  # no torque: it stays on its bumper
    r = balancer.evaluate(np.vstack([THESIS_BALANCER, np.zeros(7)]), np.random.default_rng(0))
    assert r[0] > 900 and r[1] < 400


def test_env_matches_the_batched_task(balancer):
    """The env's dynamics and reward are the task's: a constant torque gives the same return."""
    env = gym.make("phonebots/BalancerStandUp-v0").unwrapped
    env.reset(seed=0)
    total = sum(env.step(np.array([0.05]))[1] for _ in range(200))
    x = np.array([[0.0, 0.0, math.radians(60.0), 0.0]])
    ret = 0.0
    for _ in range(200):
        ret += balancer.reward(x, np.array([0.05]))[0]
        x = balancer.step(x, np.array([0.05]))
    assert total == pytest.approx(ret, rel=1e-12)
