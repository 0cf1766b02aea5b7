import numpy as np

from arena.layer_tasks import Mate
from arena.scenario import HAND_GENES


def test_mate_task_hand_written_sender_completes_the_handshake():
    """The task is solvable by the hand-written law, and its initial mean does not solve
    it. Both start lying; the hand-written sender stands up, turns to the receiver when it
    starts facing away (the unseen cue c_x = +-0.4 turns it) and completes from 3 of the 4
    starts, and from a seeded start earns the mating bonus; the initial mean (no steering)
    completes from at most the start facing the receiver."""
    task = Mate()
    task.forced_starts = [0, 1, 2, 3] * 2
    out = task.run(np.repeat(np.array([HAND_GENES, task.initial_mean]), 4, axis=0), [np.random.default_rng(j) for _ in range(2) for j in range(4)])
    hand, initial = out["done"].reshape(2, 4).sum(axis=1).tolist()
    assert hand == 3 and initial <= 1  # the initial mean drives straight on: at most from facing it
    assert out["done"][3]  # from facing away
    task.forced_starts = None
    assert task.successes(np.array([HAND_GENES, task.initial_mean])).tolist() == [True, False]
    r = task.evaluate(np.array([HAND_GENES]), np.random.default_rng(0), n_starts=2)
    assert r[0] > 2 * task.horizon / 3  # the mating bonus
