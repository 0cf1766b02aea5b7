import numpy as np

from arena import TASKS
from arena.layer_tasks import Avoid
from arena.scenario import FROZEN_BALANCE, HAND_FORAGE
from arena.sensors.range import touching
from behaviours.stack import LAYER_CLASSES, Stack

Balance, Forage = LAYER_CLASSES["balance"], LAYER_CLASSES["forage"]


def test_the_task_is_registered_and_puts_a_barrier_with_one_gap_between_the_robot_and_the_plate():
    task = Avoid()
    assert TASKS["avoid"] is Avoid and task.dim == 7 and task.robots_per_room == 9
    rngs = [np.random.default_rng(s) for s in range(6)]
    w = task.world(rngs)
    task.place(w, rngs)
    w.sync()
    w.step(np.zeros((w.n, 2)))
    k, r = task.robots_per_room, w.config.footprint_radius_m
    learners = np.arange(6) * k
    assert w.alive[learners].all() and not w.alive[np.setdiff1d(np.arange(w.n), learners)].any()
    shifts = []
    for i in range(6):
        p, plate = w.x[i * k, 6:8], w.chargers[i]
        assert np.allclose(plate, w.room_origin[i] + 1.5)
        assert abs(np.hypot(*(p - plate)) - 1.2) < 1e-3
        out = (p - plate) / 1.2
        side = np.array([-out[1], out[0]])
        tombs = w.x[i * k + 1 : (i + 1) * k, 6:8] - plate
        along, across = tombs @ out, np.sort(tombs @ side)
        # one straight row across the line, 0.55-0.75 m from the plate
        assert np.ptp(along) < 1e-9 and 0.55 <= along[0] <= 0.75
        # free space between neighbours: 1 cm everywhere but one gap of 0.30 m
        free = np.diff(across) - 2 * r
        assert np.allclose(np.sort(free), [0.01] * 6 + [0.30])
        g = int(np.argmax(free))
        shifts.append(0.5 * (across[g] + across[g + 1]))
    assert max(abs(s) for s in shifts) <= 0.25 and np.ptp(shifts) > 0.1  # drawn per episode
    assert not touching(w)[learners].any()
    assert task.ranging is not None


def test_forage_alone_hits_the_barrier_eta0_scrapes_the_gap_and_a_sharper_turn_passes():
    # the task's design (its docstring): eta0's turn, derived from a wall's face, is too
    # slow to centre the robot in the gap; +1 sigma0 of k_turn passes. Measured: eta0 4-5
    # of the 20 starts before the motors moved inside the RK4 stages and the forage layer
    # steered on c_x with the thesis's distance regression, 12 of 20 since (below the 18
    # that success takes); k_turn 300: 18 and 18
    task = Avoid()
    assert task.initial_mean[5] == 200.0 and task.initial_sigma[5] == 100.0
    sharper = task.initial_mean.copy()
    sharper[5] = 300.0
    rate = task.success_rate(np.vstack([task.initial_mean, sharper]))
    assert rate[0] <= 0.6 and rate[1] >= 0.9
    assert task.successes(sharper)[0] and not task.successes(task.initial_mean)[0]
    rngs = lambda: [np.random.default_rng(s) for s in (1, 2, 3)]  # noqa: E731
    mean = np.tile(sharper, (3, 1))
    out = task.run(mean, rngs())
    assert out["done"].all() and out["touched"].sum() <= 1  # 90 % of starts pass
    clean = ~out["touched"]
    assert (out["returns"][clean] > task.horizon / 3).all()  # the bonus, paid without contact
    task.stack = lambda n, params=None: Stack([Balance(FROZEN_BALANCE), Forage(HAND_FORAGE)])
    alone = task.run(mean, rngs())
    assert alone["touched"].sum() >= 2  # forage alone passes the gap only where it lies on its line
    touched = alone["touched"]
    assert (alone["returns"][touched] < task.horizon / 3).all()  # no bonus after a contact, -1 per period in it
    assert task.success_rate(np.atleast_2d(mean[0]))[0] <= 0.2  # measured 0.2 of the 20 fixed starts
