import numpy as np

from arena.classic import CartPole


def test_cartpole_success_and_failure():
    c = CartPole()
    assert c.success(np.array([1.0, 2.0, 30.0, 5.0]))  # a hand-made stabilizing gain
    assert not c.success(np.zeros(4))
    r = c.evaluate(np.array([[1.0, 2.0, 30.0, 5.0], [0.0, 0.0, 0.0, 0.0]]), np.random.default_rng(1))
    assert r[0] > 500 > r[1]
