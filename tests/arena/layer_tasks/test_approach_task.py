import numpy as np

from arena.layer_tasks import Approach
from arena.scenario import HAND_GENES


def test_approach_task_sees_the_target_only_when_facing_it():
    task = Approach(horizon=600)
    still = np.array(HAND_GENES, dtype=float)
    still[6:12] = 0.0  # balance only: no drive, no steering
    task.forced_starts = [1, 3]  # 1 m facing the partner, 1 m facing away
    out = task.run(np.array([still, still]), [np.random.default_rng(0), np.random.default_rng(1)])
    assert out["returns"][0] > 100 and out["returns"][1] == 0.0
