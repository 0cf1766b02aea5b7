import numpy as np

from arena.layer_tasks import Forage
from arena.scenario import HAND_FORAGE


def test_forage_charging_bonus_is_earned_by_the_hand_written_layer_only():
    """The hand-written layer charges from every start within the task's 60 s (it starts
    lying and stands up first) and earns the bonus (T/3 plus the periods left); the
    robot's initial mean (no steering: it drives straight at its heading) charges from
    none of the 4 fixed starts, so it fails the task."""
    forage = Forage()
    assert forage.successes(np.array([HAND_FORAGE, forage.initial_mean])).tolist() == [True, False]
    rngs = [np.random.default_rng(s) for s in range(4)]
    out = forage.run(np.array([HAND_FORAGE] * 4), rngs)
    assert out["done"].all() and (out["returns"] > forage.horizon / 3).all()
    out = forage.run(np.array([forage.initial_mean] * 4), [np.random.default_rng(s) for s in range(4)])
    assert not out["done"].any() and (out["returns"] < forage.horizon).all()
