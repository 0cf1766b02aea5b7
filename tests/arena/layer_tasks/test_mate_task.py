import numpy as np

from arena.layer_tasks import Mate
from arena.scenario import HAND_GENES


def test_mate_task_hand_written_sender_completes_the_handshake():
    task = Mate()
    ok = task.successes(np.array([HAND_GENES, task.initial_mean]))
    assert ok.tolist() == [True, False]
    r = task.evaluate(np.array([HAND_GENES]), np.random.default_rng(0), n_starts=2)
    assert r[0] > 2 * task.horizon / 3  # the mating bonus
