import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import arena  # noqa: F401  (registers the envs)
from arena.tasks import BalancerStandUp, CartPole, PendulumSwingUp

THESIS_BALANCER = np.array([0.0021, 0.00982, 0.2953, 0.0651, 47.0, 11.7169, 18.7890])  # thesis §3.3.2.3


@pytest.fixture(scope="module")
def balancer():
    return BalancerStandUp()


def test_pendulum_features_and_a_passive_pendulum():
    p = PendulumSwingUp()
    F = p.features(np.array([0.0, 3.0, -3.1]), np.array([0.0, 10.0, -12.0]))
    assert F.shape == (3, 256) and np.allclose(F.sum(axis=1), 1.0)
    assert F[0].argmax() in {i for i in range(256) if abs(p.centers[i, 0]) < 0.2 and abs(p.centers[i, 1]) < 0.9}
    out = p.run(np.zeros((1, 256)), [np.random.default_rng(0)], phi0=math.pi)
    assert out["returns"][0] == pytest.approx(1000 * math.exp(-(math.pi**2)), rel=1e-9)  # hangs still
    assert not p.success(np.zeros(256))


def test_cartpole_success_and_failure():
    c = CartPole()
    assert c.success(np.array([1.0, 2.0, 30.0, 5.0]))  # a hand-made stabilizing gain
    assert not c.success(np.zeros(4))
    r = c.evaluate(np.array([[1.0, 2.0, 30.0, 5.0], [0.0, 0.0, 0.0, 0.0]]), np.random.default_rng(1))
    assert r[0] > 500 > r[1]


def test_the_thesis_learned_balancer_policy_stands_up_in_our_model(balancer):
    assert balancer.success(THESIS_BALANCER)
    assert not balancer.success(np.zeros(7))  # no torque: it stays on its bumper
    r = balancer.evaluate(np.vstack([THESIS_BALANCER, np.zeros(7)]), np.random.default_rng(0))
    assert r[0] > 900 and r[1] < 400


def test_evaluation_does_not_depend_on_batch_split(balancer):
    rng = np.random.default_rng(5)
    thetas = balancer.initial_mean + balancer.initial_sigma * rng.standard_normal((6, 7))
    whole = balancer.evaluate(thetas, np.random.default_rng(9))
    kids = np.random.default_rng(9).spawn(6)
    parts = np.concatenate([balancer.episodes(thetas[:2], kids[:2]), balancer.episodes(thetas[2:], kids[2:])])
    assert np.array_equal(whole, parts)


def test_multi_start_evaluation_averages_the_starts():
    c = CartPole()
    theta = np.array([[1.0, 2.0, 30.0, 5.0]])
    avg = c.evaluate(theta, np.random.default_rng(3), n_starts=4)
    kids = np.random.default_rng(3).spawn(4)
    each = c.episodes(np.repeat(theta, 4, axis=0), kids)
    assert avg[0] == pytest.approx(each.mean())
    assert np.ptp(each) > 0  # the starts differ


@pytest.mark.parametrize(
    "env_id", ["phonebots/PendulumSwingUp-v0", "phonebots/CartPole-v0", "phonebots/BalancerStandUp-v0"]
)
def test_gymnasium_envs_pass_the_checker(env_id):
    env = gym.make(env_id)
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


def test_arena_layer_tasks_score_a_working_and_a_null_policy():
    from arena.tasks import FROZEN_BALANCE, Forage, StandUp

    standup = StandUp(horizon=4000)  # 20 s: the hand-tuned layer is up after about 12 s
    r = standup.evaluate(np.array([FROZEN_BALANCE, np.zeros(5)]), np.random.default_rng(0))
    assert r[0] > 500 and r[1] == 0.0  # the hand-tuned layer stands up; zero gains stay lying
    # episodes do not depend on the batch they run in (one room each)
    alone = standup.episodes(np.array([FROZEN_BALANCE]), [np.random.default_rng(4).spawn(3)[1]])
    batch = standup.episodes(np.array([np.zeros(5), FROZEN_BALANCE, np.zeros(5)]), np.random.default_rng(4).spawn(3))
    assert batch[1] == alone[0]  # bit for bit: rooms in the "exact" layout
    forage = Forage(horizon=4000)
    hand = (7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000)
    r = forage.evaluate(np.array([hand, forage.initial_mean]), np.random.default_rng(0), n_starts=4)
    assert r[0] > forage.horizon / 3 > r[1]  # the charging bonus is earned by the hand-written layer only


HAND_APPROACH = (7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000)


def test_mate_task_hand_written_sender_completes_the_handshake():
    from arena.tasks import Mate

    task = Mate()
    ok = task.successes(np.array([HAND_APPROACH, task.initial_mean]))
    assert ok.tolist() == [True, False]
    r = task.evaluate(np.array([HAND_APPROACH]), np.random.default_rng(0), n_starts=2)
    assert r[0] > 2 * task.horizon / 3  # the mating bonus


def test_approach_task_sees_the_target_only_when_facing_it():
    from arena.tasks import Approach

    task = Approach(horizon=600)
    still = np.array(HAND_APPROACH, dtype=float)
    still[6:12] = 0.0  # balance only: no drive, no steering
    task.forced_starts = [1, 3]  # 1 m facing the partner, 1 m facing away
    out = task.run(np.array([still, still]), [np.random.default_rng(0), np.random.default_rng(1)])
    assert out["returns"][0] > 100 and out["returns"][1] == 0.0
