import math

import numpy as np
import pytest

from arena.classic import PendulumSwingUp


def test_pendulum_features_and_a_passive_pendulum():
    p = PendulumSwingUp()
    F = p.features(np.array([0.0, 3.0, -3.1]), np.array([0.0, 10.0, -12.0]))
    assert F.shape == (3, 256) and np.allclose(F.sum(axis=1), 1.0)
    assert F[0].argmax() in {i for i in range(256) if abs(p.centers[i, 0]) < 0.2 and abs(p.centers[i, 1]) < 0.9}
    out = p.run(np.zeros((1, 256)), [np.random.default_rng(0)], phi0=math.pi)
    assert out["returns"][0] == pytest.approx(1000 * math.exp(-(math.pi**2)), rel=1e-9)  # hangs still
    assert not p.success(np.zeros(256))
