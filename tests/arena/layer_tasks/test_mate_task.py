import numpy as np

from arena.layer_tasks import Mate
from arena.scenario import HAND_GENES


def test_mate_task_hand_written_sender_completes_the_handshake():
    """The task is solvable by the hand-written law, and its initial mean does not solve
    it. The hand genes' offset -300 is too slow for the 15 s (the robot starts lying,
    stands, then covers 0.7 m at about 6.6 cm/s: it reaches D = 3 dm after 13 s or more
    and completes from fewer than 3 of the 4 starts); the same law 4/3 as fast (-400)
    completes from all four, and from a seeded start earns the mating bonus."""
    task = Mate()
    faster = np.array(HAND_GENES)
    faster[6:8] = -400.0
    ok = task.successes(np.array([faster, HAND_GENES, task.initial_mean]))
    assert ok.tolist() == [True, False, False]
    r = task.evaluate(np.array([faster]), np.random.default_rng(0), n_starts=2)
    assert r[0] > 2 * task.horizon / 3  # the mating bonus
