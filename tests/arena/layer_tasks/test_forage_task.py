import numpy as np

from arena.layer_tasks import Forage
from arena.scenario import HAND_FORAGE


def test_forage_charging_bonus_is_earned_by_the_hand_written_layer_only():
    forage = Forage(horizon=4000)
    r = forage.evaluate(np.array([HAND_FORAGE, forage.initial_mean]), np.random.default_rng(0), n_starts=4)
    assert r[0] > forage.horizon / 3 > r[1]
