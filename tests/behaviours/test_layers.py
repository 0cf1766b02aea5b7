import math

import numpy as np
import pytest

from agents.observation import INDEX, OBSERVATION_NAMES
from arena.sensors.observer import Observer
from arena.scenario import FROZEN_BALANCE, HAND_FORAGE
from arena.world import ArenaConfig, World
from behaviours.stack import LAYER_CLASSES, Command, Stack

Balance, Forage = LAYER_CLASSES["balance"], LAYER_CLASSES["forage"]

def _obs(n=3, **cols):
    o = np.zeros((n, len(OBSERVATION_NAMES)), dtype=np.float32)
    for k, v in cols.items():
        o[:, INDEX[k]] = v
    return o


def test_balance_law_signs_and_saturation():
    b = Balance([1000.0, 100.0, 10.0, 20.0, 50.0])
    b.reset(3)
    o = _obs(theta=[0.01, -0.01, 0.5], theta_dot=[0.0, 0.0, 1.0], phi_dot_L=1.0, phi_dot_R=1.0)
    cmd = b.act(o, Command.idle(3))
    # thesis u_th = -(k_th th + k_thd thd + k_phid phid), our command c = -u_th
    assert cmd.motors[0, 0] == pytest.approx(1000 * 0.01 + 10 * 1.0, rel=1e-6) and cmd.motors[0, 0] == cmd.motors[0, 1]
    assert cmd.motors[1, 0] == pytest.approx(-1000 * 0.01 + 10 * 1.0, abs=1e-4)
    # fallen (|theta| >= 20 deg): the CPG's output instead, which starts small
    assert abs(cmd.motors[2, 0]) < 1.0 and cmd.active.all()
    big = Balance([1e6, 0, 0, 20.0, 50.0])
    big.reset(1)
    assert big.act(_obs(1, theta=0.1), Command.idle(1)).motors[0, 0] == 1000.0
    with pytest.raises(ValueError, match="Balance takes 5 parameters"):
        Balance([1.0, 2.0])
    with pytest.raises(ValueError, match="must be finite"):
        Balance([1.0, np.nan, 0, 0, 0])


def test_arbitration_fallen_hungry_and_fed():
    stack = Stack([Balance(FROZEN_BALANCE), Forage(HAND_FORAGE)])
    stack.reset(4)
    o = _obs(4, theta=[0.0, 0.0, math.radians(25.0), 0.0], battery_leds=[0.25, 1.0, 0.25, 0.25], charging=[0, 0, 0, 1])
    stack.act(o)
    # hungry and upright: forage drives; fed: balance; fallen: only balance (survival);
    # on the plate (charging): forage passes, balance holds it still
    assert stack.driver.tolist() == [1, 0, 0, 0]
    # hunger holds until the battery is full again
    o2 = _obs(4, battery_leds=[0.5, 0.5, 0.5, 1.0])
    stack.act(o2)
    assert stack.layers[1].hungry.tolist() == [True, False, True, False]


def test_hand_written_stack_completes_the_forage_task():
    """Balance + forage from random poses on the circle's edge (each robot in its own
    room): the charging plate is reached within 30 s in at least 14 of 16 rooms."""
    n = 16
    cfg = ArenaConfig(n_robots=n, n_rooms=n, n_chargers=1, size_m=(3.0, 3.0), start="upright", battery_level=0.2)
    w = World(cfg, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    for i in range(n):
        a = rng.uniform(-np.pi, np.pi)
        w.x[i, 6:8] = w.chargers[i] + 0.44 * np.array([math.cos(a), math.sin(a)])
        w.x[i, 4] = rng.uniform(-np.pi, np.pi)
    w.sync()
    obs = Observer(w, vision="analytic", read_qr=False)
    stack = Stack([Balance(FROZEN_BALANCE), Forage(HAND_FORAGE)])
    stack.reset(n)
    charging_steps = np.zeros(n)
    for _ in range(6000):
        w.step(stack.act(obs.observe()).motors)
        obs.after_step()
        charging_steps += w.charging
    charged = charging_steps > 0
    assert charged.sum() >= 14, charging_steps
    # it stops on the plate (the forage layer passes to balance while charging); a robot
    # that rolls off comes back, so most of the rest of the time is spent charging
    assert np.median(charging_steps[charged]) >= 1000


def test_the_forage_distance_regression_is_the_cameras_fit_and_grows_with_the_distance():
    """The forage layer's default b0-b3 are charger_distance_fit's for the default camera
    (thesis §4.2.2), and the layer's D read facing the plate grows from the plate to 1 m."""
    from arena.sensors.blobs import charger_distance_fit
    from arena.sensors.camera import CameraParams
    from behaviours.layers.forage import DISTANCE_FIT

    b, rms = charger_distance_fit(CameraParams())
    assert np.allclose(b, DISTANCE_FIT, atol=1e-4), b
    assert rms < 1.1
    n = 6
    cfg = ArenaConfig(n_robots=n, n_rooms=n, n_chargers=1, size_m=(3.0, 3.0), start="upright", battery_level=0.2)
    w = World(cfg, np.random.default_rng(0))
    r = np.array([0.0, 0.1, 0.2, 0.44, 0.7, 1.0])
    w.x[:, 6:8] = w.chargers - np.c_[r, np.zeros(n)]
    w.x[:, 4] = 0.0
    w.sync()
    ob = Observer(w, vision="analytic", read_qr=False)
    ob.refresh()
    layer = Forage(HAND_FORAGE)
    layer.reset(n)
    d = layer.distance(ob.observe())
    assert np.all(np.diff(d) > 0), d
    assert abs(d[0]) < 0.5 and abs(d[-1] - 10.0) < 1.5, d
