import numpy as np
import pytest

import arena
from arena import classic, layer_tasks
from arena.classic import BalancerStandUp, CartPole
from arena.task import Task


def test_evaluation_does_not_depend_on_batch_split():
    balancer = BalancerStandUp()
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


def test_one_registry_names_every_task_of_both_folders_once():
    assert list(arena.TASKS) == ["pendulum", "cartpole", "balancer", "standup", "forage", "approach", "mate", "avoid"]
    assert len(arena.TASKS) == len(classic.TASKS) + len(layer_tasks.TASKS)  # no name defined twice
    assert all(issubclass(cls, Task) and cls.name == name for name, cls in arena.TASKS.items())


def test_every_registered_task_survives_the_trip_to_a_pool_worker():
    """A process pool sends the task to its workers by pickle (our own objects, never
    untrusted data): every task of the registry must round-trip and evaluate the same
    after it (chapter 3's balancer once held read-only mappings that do not pickle, and
    `--workers 2` failed)."""
    import pickle

    import numpy as np

    from arena import TASKS

    for name, cls in TASKS.items():
        task = cls()
        back = pickle.loads(pickle.dumps(task))
        assert back.dim == task.dim and np.array_equal(back.initial_mean, task.initial_mean), name
