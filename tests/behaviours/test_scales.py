"""The reference scales from the robot (behaviours.scales) on three robots: the arena
robot, the thesis's Table-3 robot, and the arena robot with a 2x heavier body and a 30 %
weaker motor. For each, the numbers the rules give, and the "working" criteria of
docs/scales.md in the arena world (yaw model, motor, pymunk, dt 5 ms, exact
observations), with the balance layer at the signed scales:

1. balance: upright, tilted +-5 deg, 3 s: |theta| < 20 deg throughout, < 1 deg over the
   last second, the wheels at rest at the end;
2. pumping: the linear loop lying body + CPG grows with the scales' omega sign and not
   with the other one; in the world the CPG at the scales keeps the bounce far above
   the one with beta = 0 (which dies out);
3. the proposed initial mean (the gains and omega at the signed scales, beta = 0) earns
   nothing in the stand-up task: it lies still.
"""

import dataclasses
import math

import numpy as np
import pytest

from agents.motor import MotorParams
from agents.params import ARENA_ROBOT, BalancerParams
from arena.layer_tasks.standup import StandUp
from arena.scenario import FROZEN_BALANCE, run_stack
from arena.sensors.observer import Observer
from arena.world import ArenaConfig, World
from behaviours.layers import LAYERS
from behaviours.stack import Stack, layer
from behaviours.scales import scales

HEAVY = ARENA_ROBOT.replace(body_mass_kg=2 * ARENA_ROBOT.body_mass_kg)
WEAK = MotorParams(stall_torque_nm=0.7 * 0.15, torque_limit_nm=0.7 * 0.15)


def _episode(robot, motor, params, start: str, steps: int, tilt_rad=None) -> np.ndarray:
    """The states (steps, n, 8) of one robot per row of ``params`` (balance layer), each
    in its own room; lying rows alternate forward and back on the bumper."""
    params = np.atleast_2d(np.asarray(params, dtype=float))
    n = len(params)
    cfg = ArenaConfig(n_robots=n, n_rooms=n, n_chargers=0, size_m=(3.0, 3.0), start=start, robot=robot, motor=motor, room_layout="exact")
    world = World(cfg, np.random.default_rng(0))
    if start == "lying":
        world.x[:, 2] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * robot.bumper_angle_rad
    if tilt_rad is not None:
        world.x[:, 2] = tilt_rad
    world.sync()
    stack = Stack([layer("balance", params)])
    stack.reset(n)
    states = np.zeros((steps, n, 8))

    def record(t, obs, cmd, died):
        states[t] = world.x

    run_stack(world, Observer(world, vision="none", read_qr=False), stack, steps, on_step=record)
    return states


def _balances(robot, motor, p) -> None:
    x = _episode(robot, motor, [p, p], "upright", 600, tilt_rad=np.radians([5.0, -5.0]))
    th = np.abs(x[:, :, 2])
    assert th.max() < math.radians(20.0)
    assert th[-200:].max() < math.radians(1.0)
    assert np.abs(x[-1, :, 1]).max() < 1.0


def _pumping(robot, motor, p, extra=(), steps=2000):
    """Lying, steps periods (10 s): rows = the scale point forward/back, beta = 0 forward/back, extra."""
    off = np.array(p)
    off[4] = 0.0
    x = _episode(robot, motor, [p, p, off, off, *extra], "lying", steps)
    rate = np.abs(x[:, :, 3])
    late = rate[200:400].max(axis=0)  # peak |theta_dot| over 1-2 s
    assert late[2:4].max() < 0.1  # without the CPG the bounce dies out
    assert late[:2].min() > 10 * late[2:4].max()  # the CPG keeps it going
    return np.degrees(np.abs(x[:, :, 2]))


def _proposed_mean_lies_still(robot, motor, p) -> None:
    class Task(StandUp):
        def config(self, n_rooms):
            return dataclasses.replace(super().config(n_rooms), robot=robot, motor=motor)

    task = Task(horizon=2000)
    mean = np.array(p)
    mean[4] = 0.0
    out = task.run(np.array([mean, mean]), [np.random.default_rng(1), np.random.default_rng(2)])
    assert out["returns"].tolist() == [0.0, 0.0]
    assert np.abs(out["theta"][-1]).min() > math.radians(20.0)


def _common(s) -> None:
    for name, spec in LAYERS.items():
        assert len(s.scale[name]) == len(s.sign[name]) == len(s.positive[name]) == spec.dim
        assert all(v > 0 and math.isfinite(v) for v in s.scale[name])
    b = dict(zip(LAYERS["balance"].names, s.sign["balance"]))
    assert (b["k_th"], b["k_thd"], b["k_phid"], b["omega"], b["beta"]) == (1, 1, 1, -1, 1)
    g = s.figures["growth_per_s"]
    assert g["-omega"] > 0 > g["+omega"] or g["-omega"] > g["+omega"] > 0
    # the per-wheel and avoid balance gains are the balance layer's; the avoid rules hold
    ap, av = dict(zip(LAYERS["approach"].names, s.scale["approach"])), dict(zip(LAYERS["avoid"].names, s.scale["avoid"]))
    assert ap["k_th_L"] == ap["k_th_R"] == av["k_th"] == s.scale["balance"][0]
    assert av["k_brake"] * (s.figures["d_act_m"] - 0.10) == pytest.approx(av["ref"])
    assert av["ref"] / av["k_phid"] == pytest.approx(0.1 * 12.6)  # the goal speed: w_0 / 10


def test_arena_robot():
    s = scales(ARENA_ROBOT, MotorParams())
    _common(s)
    # the LQR rule is how FROZEN_BALANCE was found: it gives its gains
    assert [round(v) for v in s.scale["balance"][:3]] == list(FROZEN_BALANCE[:3])
    assert s.scale["balance"][3:] == pytest.approx((20.448, 1472.1), rel=1e-4)
    assert math.degrees(s.figures["resting_angle_rad"]) == pytest.approx(28.256, abs=1e-3)
    assert s.figures["growth_per_s"]["-omega"] == pytest.approx(3.476, abs=1e-3)
    assert s.scale["avoid"][3:] == pytest.approx((262.22, 1311.1, 174.53, 174.53), rel=1e-4)
    p = s.signed("balance")
    _balances(ARENA_ROBOT, MotorParams(), p)
    th = _pumping(ARENA_ROBOT, MotorParams(), p)
    assert th[-400:, :2].max() < 5.0  # the scale point stands it up (measured: about 4.5 s)
    _proposed_mean_lies_still(ARENA_ROBOT, MotorParams(), p)


def test_table3_robot():
    robot = BalancerParams()
    s = scales(robot, MotorParams())
    _common(s)
    # upright it is the arena robot (the spring, the bumper and its friction are off there)
    assert s.scale["balance"][:3] == pytest.approx(scales(ARENA_ROBOT).scale["balance"][:3], rel=1e-12)
    assert s.scale["balance"][3:] == pytest.approx((44.200, 4294.1), rel=1e-4)
    assert math.degrees(s.figures["resting_angle_rad"]) == pytest.approx(61.483, abs=1e-3)
    p = s.signed("balance")
    _balances(robot, MotorParams(), p)
    triple = np.array(p)
    triple[4] *= 3.0
    th = _pumping(robot, MotorParams(), p, extra=[triple])
    # at the scales the bounce saturates between about 47 and 66 deg and never reaches
    # the switching threshold; three times beta stands it up
    assert th[:, :2].min() > 40.0
    assert th[-400:, 4].max() < 5.0
    _proposed_mean_lies_still(robot, MotorParams(), p)


def test_heavy_body_weak_motor_robot():
    s = scales(HEAVY, WEAK)
    _common(s)
    assert s.scale["balance"] == pytest.approx((8599.3, 1012.0, 208.58, 16.628, 2142.3), rel=1e-4)
    assert math.degrees(s.figures["resting_angle_rad"]) == pytest.approx(31.199, abs=1e-3)
    p = s.signed("balance")
    _balances(HEAVY, WEAK, p)
    th = _pumping(HEAVY, WEAK, p, steps=4000)
    assert th[-400:, :2].max() < 5.0  # the scale point stands it up within 20 s
    _proposed_mean_lies_still(HEAVY, WEAK, p)


def test_a_robot_that_cannot_rest_on_its_bumper_is_refused():
    with pytest.raises(ValueError, match="bumper does not hold the robot"):
        scales(ARENA_ROBOT.replace(spring_n_per_m=10.0))


def test_a_rule_that_sets_a_mean_where_the_robot_leaves_the_sign_free_is_refused(monkeypatch):
    import behaviours.scales as sc
    from behaviours.contract import Param

    forage = LAYERS["forage"]
    j = forage.names.index("k_c_L")
    params = list(forage.params)
    params[j] = Param("k_c_L", "cmd", 0.0, 100.0, robot_mean=1.0, robot_sigma=1.0)
    monkeypatch.setattr(sc, "LAYERS", {**LAYERS, "forage": dataclasses.replace(forage, params=tuple(params))})
    with pytest.raises(ValueError, match="the forage layer's k_c_L: its robot rule sets a mean, and the robot leaves its sign free"):
        sc.initialization("forage")
    eta0, sigma0 = sc.initialization("balance")
    assert eta0[4] == 0.0 and sigma0[4] == scales().scale["balance"][4]  # beta: mean 0, one scale


def test_a_goal_layer_starts_with_the_balance_genes_of_the_layer_below():
    """With the robot's initialization above a balance layer, a goal task's initial mean
    takes that layer's five genes in its balance places (per wheel), the rest the robot's
    rule; a balance layer of another angle unit, or another parameter set, is not copied."""
    from arena.layer_tasks import Mate
    from arena.scenario import FROZEN_BALANCE, PARAMETER_SETS

    robot = PARAMETER_SETS["robot"]["mate"]
    k_th, k_thd, k_phid, omega, beta = FROZEN_BALANCE
    expected = [k_th, k_thd, k_phid] * 2 + list(robot[6:12]) + [omega, beta]
    assert Mate().initial_mean.tolist() == expected
    layers = [{"name": "balance", "params": "hand", "options": {"angle_unit": "deg"}}, {"name": "mate", "params": "robot"}]
    assert Mate(stack={"layers": layers, "learned": "mate"}).initial_mean.tolist() == list(robot)
    layers = [{"name": "balance", "params": "hand"}, {"name": "mate", "params": "eta0"}]
    assert Mate(stack={"layers": layers, "learned": "mate"}).initial_mean.tolist() == list(PARAMETER_SETS["eta0"]["mate"])
