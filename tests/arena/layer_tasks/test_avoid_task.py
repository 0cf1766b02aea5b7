import numpy as np

from arena import TASKS
from arena.layer_tasks import Avoid
from arena.scenario import FROZEN_BALANCE, HAND_GENES
from arena.sensors.range import touching
from behaviours.stack import LAYER_CLASSES, Stack

Balance, Forage = LAYER_CLASSES["balance"], LAYER_CLASSES["forage"]


def test_the_task_is_registered_and_puts_dead_robots_between_the_robot_and_the_plate():
    task = Avoid()
    assert TASKS["avoid"] is Avoid and task.dim == 7 and task.robots_per_room == 6
    rngs = [np.random.default_rng(s) for s in range(6)]
    w = task.world(rngs)
    task.place(w, rngs)
    w.sync()
    w.step(np.zeros((w.n, 2)))
    k = task.robots_per_room
    learners = np.arange(6) * k
    assert w.alive[learners].all() and not w.alive[np.setdiff1d(np.arange(w.n), learners)].any()
    for i in range(6):
        p, plate = w.x[i * k, 6:8], w.chargers[i]
        assert np.allclose(plate, w.room_origin[i] + 1.5)
        assert abs(np.hypot(*(p - plate)) - 1.2) < 1e-3
        # the straight line to the plate passes through a tomb (within two footprints of its centre)
        seg = plate - p
        tombs = w.x[i * k + 1 : (i + 1) * k, 6:8]
        s = np.clip(((tombs - p) @ seg) / (seg @ seg), 0, 1)
        gap = np.hypot(*(tombs - (p + s[:, None] * seg)).T)
        assert gap.min() < 2 * w.config.footprint_radius_m
    assert not touching(w)[learners].any()
    assert task.ranging is not None


def test_forage_alone_hits_the_tombs_and_the_initial_avoid_layer_goes_around():
    task = Avoid()
    rngs = lambda: [np.random.default_rng(s) for s in (1, 2, 3)]  # noqa: E731
    mean = np.tile(task.initial_mean, (3, 1))
    out = task.run(mean, rngs())
    assert out["done"].all() and not out["touched"].any()
    assert (out["returns"] > task.horizon / 3).all()  # the bonus, paid without contact
    task.stack = lambda n, params=None: Stack([Balance(FROZEN_BALANCE), Forage(HAND_GENES)])
    alone = task.run(mean, rngs())
    assert alone["touched"].all()
    assert (alone["returns"] < task.horizon / 3).all()  # no bonus after a contact, -1 per period in it
