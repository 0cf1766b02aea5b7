import numpy as np

from arena.layer_tasks import StandUp
from arena.scenario import FROZEN_BALANCE


def test_standup_scores_a_working_and_a_null_policy():
    standup = StandUp(horizon=4000)  # 20 s: the hand-tuned layer is up after about 12 s
    r = standup.evaluate(np.array([FROZEN_BALANCE, np.zeros(5)]), np.random.default_rng(0))
    assert r[0] > 500 and r[1] == 0.0  # the hand-tuned layer stands up; zero gains stay lying
    # episodes do not depend on the batch they run in (one room each)
    alone = standup.episodes(np.array([FROZEN_BALANCE]), [np.random.default_rng(4).spawn(3)[1]])
    batch = standup.episodes(np.array([np.zeros(5), FROZEN_BALANCE, np.zeros(5)]), np.random.default_rng(4).spawn(3))
    assert batch[1] == alone[0]  # bit for bit: rooms in the "exact" layout
