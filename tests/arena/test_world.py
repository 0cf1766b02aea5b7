import math

import numpy as np
import pytest

from agents import backend
from arena.world import ARENA_ROBOT, ArenaConfig, World
from arena.world_backend import BodyIO


def _world(n=1, **kw):
    kw.setdefault("start", "upright")
    kw.setdefault("n_chargers", 0)
    w = World(ArenaConfig(n_robots=n, size_m=(4.0, 4.0), **kw), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[:, 6:8] = np.column_stack([np.linspace(1.0, 3.0, n), np.full(n, 2.0)])
    w.sync()
    return w


def test_equal_commands_drive_straight():
    w = _world()
    w.x[0, 4] = 0.7
    for _ in range(200):
        w.step(np.array([[400.0, 400.0]]))
    heading = np.array([math.cos(0.7), math.sin(0.7)])
    d = w.x[0, 6:8] - np.array([1.0, 2.0])
    assert w.x[0, 4] == pytest.approx(0.7, abs=1e-12)
    assert abs(d @ np.array([-heading[1], heading[0]])) < 1e-9  # no sideways drift
    assert d @ heading != 0.0 and abs(d @ heading) > 0.01


def test_opposite_commands_turn_in_place_at_the_model_yaw_rate():
    w = _world()
    c = 600.0
    for _ in range(600):  # 3 s: the wheel speed settles in well under a second
        w.step(np.array([[-c, c]]))
    p, m = ARENA_ROBOT, w.config.motor
    # steady state per wheel: tau_stall (c/1000 - w/w0) = b w  (axle friction on the relative rate)
    omega = m.stall_torque_nm * c / 1000 / (m.stall_torque_nm / m.no_load_speed_rad_s + p.axle_friction_nms)
    yaw_rate = 2 * p.wheel_radius_m * omega / p.wheel_separation_m
    assert w.x[0, 5] == pytest.approx(yaw_rate, rel=1e-3)
    assert np.allclose(w.x[0, 6:8], [1.0, 2.0], atol=1e-9)  # turned in place
    assert w.x[0, 2] == 0.0  # and stayed upright: the torques cancel in pitch


def test_a_robot_on_the_plate_charges_and_one_beside_it_does_not():
    w = _world(2, n_chargers=1, battery_level=0.5)
    w.chargers = np.array([[2.0, 2.0]])
    w.x[0, 6:8] = (2.0 + 0.02, 2.0)  # sheet within the plate's 3.5 cm
    w.x[1, 6:8] = (2.0, 2.0 + 0.2)  # in the green circle, off the plate
    w.sync()
    e0 = w.batteries.energy_j.copy()
    for _ in range(100):
        w.step(np.zeros((2, 2)))
    assert w.charging.tolist() == [True, False]
    bp = w.config.battery
    assert w.batteries.energy_j[0] - e0[0] == pytest.approx(100 * 0.005 * (bp.charge_w - bp.baseline_w))
    assert w.batteries.energy_j[1] - e0[1] == pytest.approx(-100 * 0.005 * bp.baseline_w)
    # lying on its bumper on the plate it does not charge
    w.x[0, 2] = w.config.robot.bumper_angle_rad
    w.step(np.zeros((2, 2)))
    assert not w.charging[0]


def test_the_battery_drains_at_the_modelled_rate_with_the_motors():
    w = _world()
    e0 = w.batteries.energy_j[0]
    expected = 0.0
    for _ in range(400):
        rel = w.relative_wheel_rates()
        watts = w.motor.supply_power(np.array([[700.0, 700.0]]), rel).sum()
        expected += 0.005 * (w.config.battery.baseline_w + watts / w.config.battery.converter_efficiency)
        w.step(np.array([[700.0, 700.0]]))
    assert e0 - w.batteries.energy_j[0] == pytest.approx(expected, rel=1e-9)
    assert expected > 400 * 0.005 * w.config.battery.baseline_w * 1.05  # the motors drew power


def test_walls_stop_a_robot_and_a_dead_robot_stays_put():
    w = _world(1, battery_level=2e-5)  # 1.8 J at 2 W: about 0.9 s
    w.x[0, 6:8] = (3.85, 2.0)
    w.sync()
    for _ in range(120):
        w.step(np.array([[800.0, 800.0]]))
    # the wall (a segment of radius 1 cm) held it; pymunk resolves a pushing contact
    # softly, so the footprint may sink up to about 5 mm into it
    assert w.x[0, 6] <= 4.0 - 0.01 - w.config.footprint_radius_m + 0.01
    steps = 0
    while w.alive[0]:
        w.step(np.array([[800.0, 800.0]]))
        steps += 1
        assert steps < 1000
    where = w.x[0].copy()
    for _ in range(50):
        w.step(np.array([[800.0, 800.0]]))
    assert not w.alive[0] and np.array_equal(w.x[0], where)


def test_bumper_friction_makes_a_lying_robot_crawl():
    """The same command on a robot lying on its bumper: with the floor friction of the
    arena's robot (mu = 0.4) it gets less far than with a frictionless bumper."""
    dist = {}
    for mu in (0.0, 0.4):
        w = _world(start="lying", robot=ARENA_ROBOT.replace(bumper_friction=mu))
        w.x[0, 2] = -w.config.robot.bumper_angle_rad  # leaning back, bumper down
        for _ in range(200):  # 1 s
            w.step(np.array([[-300.0, -300.0]]))
        assert abs(w.x[0, 2]) > w.config.robot.bumper_angle_rad * 0.8  # still lying
        dist[mu] = abs(w.x[0, 6] - 1.0)
    assert dist[0.4] < 0.9 * dist[0.0]  # measured: 0.097 m vs 0.112 m


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="ArenaConfig.start"):
        ArenaConfig(start="sitting")
    with pytest.raises(ValueError, match="ArenaConfig.obstacles"):
        ArenaConfig(obstacles=((0, 0, 9, 1),))
    with pytest.raises(ValueError, match="do not fit"):
        World(ArenaConfig(n_chargers=3, size_m=(1.0, 1.0)), np.random.default_rng(0))


def test_rooms_are_independent_episodes_in_one_batch():
    """A robot in room 1 moves exactly as the same robot alone (to rounding of the
    position offset), and a camera never sees another room."""
    from agents.observation import TARGET_COLOURS
    from arena.sensors.blobs import analytic_features, rendered_features
    from arena.sensors.camera import Camera

    two = World(
        ArenaConfig(n_robots=2, n_rooms=2, n_chargers=1, start="upright", size_m=(3.0, 3.0)), np.random.default_rng(0)
    )
    one = World(ArenaConfig(n_robots=1, n_chargers=1, start="upright", size_m=(3.0, 3.0)), np.random.default_rng(1))
    assert two.room.tolist() == [0, 1] and two.charger_room.tolist() == [0, 1]
    offset = two.room_origin[1]
    assert offset[0] == 3.0 + two.config.room_gap_m
    one.x[0] = two.x[1] - np.r_[0, 0, 0, 0, 0, 0, offset]
    one.chargers = two.chargers[1:] - offset
    one.sync()
    rng = np.random.default_rng(3)
    for _ in range(300):
        cmd = rng.uniform(-600, 600, (1, 2))
        two.step(np.vstack([rng.uniform(-600, 600, (1, 2)), cmd]))
        one.step(cmd)
    assert np.allclose(two.x[1, :6], one.x[0, :6], atol=1e-9)
    assert np.allclose(two.x[1, 6:8] - offset, one.x[0, 6:8], atol=1e-9)
    # robot 0 looks east at its own wall; room 1's charger lies straight ahead beyond it
    two.x[:] = 0.0
    two.x[0, 6:8] = (2.5, 1.5)
    two.x[1, 6:8] = offset + (2.5, 2.5)
    two.chargers = np.array([[0.6, 2.4], offset + (0.6, 1.5)])
    two.sync()
    camera = Camera(two)
    scales = {c: 100.0 for c in TARGET_COLOURS}
    assert analytic_features(camera, scales)[0, 0, 0] == 0
    assert rendered_features(camera, scales)[0, 0, 0] == 0
    two.x[0, 4] = np.pi  # turned west it sees its own charger
    assert analytic_features(camera, scales)[0, 0, 0] == 1


def test_step_rejects_screen_states_out_of_range():
    w = World(ArenaConfig(n_robots=2, n_chargers=0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="screen states must be 0..3"):
        w.step(np.zeros((2, 2)), [0, 4])
    w.step(np.zeros((2, 2)), [3, 1])
    assert w.screens.tolist() == [3, 1]


def test_compiled_and_numpy_world_steps_are_identical():
    """The compiled bookkeeping around pymunk (WorldBackend.advance) and the numpy lines
    of World.advance it replaces give the same states, wheel rates, batteries, deaths,
    contacts and charging, bit for bit."""
    cfg = ArenaConfig(n_robots=12, n_chargers=2, size_m=(2.0, 2.0), start="upright", obstacles=((0.8, 0.8, 1.1, 1.1),))
    a = World(cfg, np.random.default_rng(3))
    with backend.use("numpy"):
        b = World(cfg, np.random.default_rng(3))
    assert a.backend.lib is not None and b.backend.lib is None  # chosen once, when built
    for w in (a, b):
        w.x[:2, 6:8] = w.chargers[:2]
        w.sync()
        w.batteries.energy_j = np.linspace(5.0, 60.0, 12)  # half of them die
    rng = np.random.default_rng(0)
    deaths = contacts = charging = 0
    for _ in range(1500):
        cmd, scr = rng.uniform(-1000, 1000, (12, 2)), rng.integers(0, 4, 12)
        da, db = a.step(cmd, scr), b.step(cmd, scr)
        assert np.array_equal(da, db)
        for name in ("x", "wheel_rates", "motor_w", "contact", "charging", "alive", "diverged"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert np.array_equal(a.batteries.energy_j, b.batteries.energy_j)
        deaths, contacts, charging = deaths + da.sum(), contacts + a.contact.sum(), charging + a.charging.sum()
    assert deaths == 6 and contacts > 10 and charging > 100


def test_direct_and_public_pymunk_body_records_agree():
    """BodyIO's direct calls of pymunk's batch iterators write and read the same records
    as pymunk.batch's public functions."""
    cfg = ArenaConfig(n_robots=6, n_chargers=0, size_m=(1.0, 1.0), start="upright")
    worlds = [World(cfg, np.random.default_rng(2)) for _ in range(2)]
    ios = []
    for w, direct in zip(worlds, (True, False)):
        buf = w.backend.body_records
        io = BodyIO(w.space, buf, np.zeros(buf.size), direct=direct)
        ios.append(io)
    # with the pymunk this project installs, the direct path is the one taken
    assert ios[0].direct, "pymunk's cffi layout changed: the slower public batch path is in use"
    rng = np.random.default_rng(3)
    for _ in range(200):
        records = np.column_stack([rng.uniform(-3, 3, 6), rng.uniform(0.1, 0.9, (6, 2)), rng.normal(size=(6, 3))])
        for w, io in zip(worlds, ios):
            w.backend.body_records[:6] = records
            io.put()
            w.space.step(0.005)
            io.take()
        assert np.array_equal(ios[0].target, ios[1].target)
        assert np.abs(ios[0].target).sum() > 0


def test_a_dropped_space_is_emptied_before_it_is_freed():
    """No pymunk space is left for the garbage collector to free with its bodies and
    shapes in it (Chipmunk crashes on some orders of freeing): sync() empties the space
    it replaces, and a world's end empties its last one."""
    import gc

    w = World(ArenaConfig(n_robots=4, n_chargers=0, size_m=(2.0, 2.0), obstacles=((0.1, 0.1, 0.3, 0.3),)),
              np.random.default_rng(0))  # fmt: skip
    first = w.space
    assert len(first.bodies) == 5 and len(first.shapes) == 9  # 4 robots + static; 4 walls, 1 box, 4 circles
    w.batteries.energy_j[0] = 1e-9  # dies in its first step: its body becomes a tomb
    w.step(np.zeros((4, 2)))
    assert not w.alive[0] and len(first.bodies) == 4 and len(first.shapes) == 9
    w.sync()
    assert len(first.bodies) == 0 and len(first.shapes) == 0
    second = w.space
    assert len(second.bodies) == 4 and len(second.shapes) == 9  # sync rebuilds from x; the dead stay tombs
    w.close()
    assert len(second.bodies) == 0 and len(second.shapes) == 0
    third = World(ArenaConfig(n_robots=2, n_chargers=0), np.random.default_rng(1)).space
    gc.collect()
    assert len(third.bodies) == 0 and len(third.shapes) == 0


_STRESS = r"""
import contextlib, gc, sys
import numpy as np
from agents import backend
from arena.world import ArenaConfig, World
rng = np.random.default_rng(int(sys.argv[1]))
cfg = ArenaConfig(n_robots=4, n_rooms=2, n_chargers=1, size_m=(1.2, 1.2), obstacles=((0.05, 0.05, 0.15, 0.15),))
kept, deaths, rebuilds = [], 0, 0
for i in range(int(sys.argv[2])):
    with backend.use("numpy") if i % 2 else contextlib.nullcontext():  # odd worlds: the numpy bookkeeping
        w = World(cfg, np.random.default_rng(i))
    w.batteries.energy_j = rng.uniform(0.001, 0.2, 4)  # most die within 30 steps
    for _ in range(int(rng.integers(1, 30))):
        w.x[:, 6:8] += rng.normal(0.0, 0.05, (4, 2)) * (rng.random() < 0.2)  # pushed into walls and each other
        deaths += int(w.step(rng.uniform(-1000, 1000, (4, 2))).sum())
        if rng.random() < 0.4:
            w.sync()
            rebuilds += 1
        if rng.random() < 0.02:
            gc.collect()
    if rng.random() < 0.3:
        kept.append(w)  # some worlds outlive later ones
    if len(kept) > 4:
        kept.pop(int(rng.integers(len(kept))))
    if rng.random() < 0.05:
        gc.collect()
print(deaths, rebuilds)
"""


@pytest.mark.parametrize("backend", ["auto", "numpy"])
def test_worlds_and_spaces_rebuilt_thousands_of_times_never_crash(backend):
    """400 worlds and about 2 400 more spaces (sync rebuilds them) with deaths, contacts
    and gc.collect() at random points, in a child process so that a crash is reported as
    a signal, on both backends."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PHONEBOTS_BACKEND=backend)
    done = subprocess.run(
        [sys.executable, "-c", _STRESS, "7", "400"], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, f"signal {-done.returncode}" if done.returncode < 0 else done.stderr[-2000:]
    deaths, rebuilds = map(int, done.stdout.split())
    assert deaths > 600 and rebuilds > 2000, (deaths, rebuilds)


def test_the_backend_gives_the_addresses_of_the_arrays_the_world_holds():
    """The compiled readouts read the world's state through WorldBackend.state_addresses:
    after a compiled step, after the world's arrays were replaced, and after a restore,
    they are the addresses of the arrays the world holds now."""
    w = World(ArenaConfig(n_robots=3, n_chargers=1), np.random.default_rng(0))

    def held():
        return tuple(a.ctypes.data for a in (w.x, w.wheel_rates, w.batteries.energy_j, w.charging, w.alive))

    for _ in range(20):
        w.step(np.full((3, 2), 300.0))
        assert w.backend.state_addresses() == held()
    w.x = w.x.copy()
    w.batteries.energy_j = np.full(3, 50.0)
    assert w.backend.state_addresses() == held()
    w.restore(w.snapshot())
    assert w.backend.state_addresses() == held()


# -- the motors inside the RK4 stages (agents.model's motor step, shared with the HIL) -------


def _yaw_mode(k_phid: float, dt_s: float = 0.005):
    """The yaw mode at rest upright under the per-wheel law c_i = k_phid * w_i (w_i the
    wheel's speed relative to the body, sampled at the tick and held): psi_ddot = a psi_dot
    + b c with the motors' back-EMF and the axle friction in ``a`` (linearized with the
    model's f and the motor's torque). Returns (the exact one-period factor of the held
    command, e^(a dt) + (e^(a dt) - 1) / a * bK; the continuous mode's factor e^((a + bK) dt);
    the explicit-Euler factor of a torque held over the period, 1 + (a + bK) dt)."""
    from agents import derive_balancer
    from agents.motor import DCMotor

    m, motor = derive_balancer(ARENA_ROBOT, yaw=True), DCMotor()
    half, eps = ARENA_ROBOT.wheel_separation_m / (2 * ARENA_ROBOT.wheel_radius_m), 1e-4

    def psi_ddot(x, c):
        w = np.array([x[1] - x[3] - half * x[5], x[1] - x[3] + half * x[5]])
        return m.f(x, motor.torque(c, w))[5]

    x = np.zeros(8)
    x[5] = eps
    a = psi_ddot(x, np.zeros(2)) / eps
    bk = psi_ddot(np.zeros(8), k_phid * np.array([-half * eps, half * eps])) / eps
    held = math.exp(a * dt_s) + (math.exp(a * dt_s) - 1) / a * bk
    return held, math.exp((a + bk) * dt_s), 1 + (a + bk) * dt_s


@pytest.mark.parametrize("name", ["compiled", "numpy"])
def test_the_yaw_mode_under_a_per_wheel_law_grows_and_decays_as_the_held_command_makes_it(name):
    # the probe of issue 14: with the torque held over the period (explicit Euler on the
    # motor loop) the factor was 1 + 315/s * 5 ms = 2.576 at k_phid = 208 and -1.21 at
    # -100 (unstable where the robot is stable); with the motors inside the RK4 stages it is
    # the exact factor of the held command within 0.2 % (RK4's error at 2.5 ms substeps)
    with backend.use(name):
        for k_phid, held_exact, old in ((208.0, 2.0023, 2.576), (-100.0, -0.4100, -1.217)):
            held, continuous, euler = _yaw_mode(k_phid)
            assert held == pytest.approx(held_exact, abs=1e-3) and euler == pytest.approx(old, abs=2e-3)
            w = World(ArenaConfig(n_robots=1, start="upright"), np.random.default_rng(0))
            w.x[0, 5] = 1e-4
            w.sync()
            w.step(k_phid * w.wheel_rates)
            factor = w.x[0, 5] / 1e-4
            assert factor == pytest.approx(held, rel=2e-3)
    # at k_phid = -100 the mode decays (the robot's, |factor| 0.41 < 1); at 208 it grows
    # by 2.0 a period, not by the continuous mode's e^(315/s * 5 ms) = 4.84: the command is
    # the phone's, held for the period (on the robot and in the HIL alike)
    assert abs(_yaw_mode(-100.0)[0]) < 0.5 and _yaw_mode(208.0)[1] == pytest.approx(4.84, abs=0.01)


def test_the_arena_and_the_hil_agree_on_the_same_command_sequence():
    # 2 s of the same commands (a random step per wheel every 50 ms, held per 5 ms tick)
    # from the same state, lying and tilted: the arena (RK4 at 2.5 ms, pymunk, no contact)
    # and the HIL robot (RK4 at <= 1 ms, the same motor step) within 5e-4 rad in the
    # angles, 0.02 rad/s in the rates and 0.1 mm in position over the whole run; a torque
    # held over the period (the old arena) is off by more than 0.1 rad/s in the rates
    from agents import derive_balancer
    from agents.motor import DCMotor
    from hw.hil import SimRobot

    model, motor = derive_balancer(ARENA_ROBOT, yaw=True), DCMotor()
    for seed, start in ((0, "lying"), (1, "lying"), (2, "upright")):
        rng = np.random.default_rng(seed)
        robot = SimRobot(np.random.default_rng(seed), start=start, tilt_rad=0.05 if start == "upright" else 0.0)
        robot.x[6:8] = 3.0
        w = World(ArenaConfig(n_robots=1, start="upright", size_m=(6.0, 6.0)), np.random.default_rng(0))
        w.x[0] = robot.x
        w.sync()
        held_torque = robot.x.copy()
        commands = np.repeat(rng.uniform(-600, 600, (40, 2)), 10, axis=0)
        err, err_held = np.zeros(8), np.zeros(8)
        for k, c in enumerate(commands):
            robot.commands = c.copy()
            robot.advance(0.005 * (k + 1))
            w.step(c.reshape(1, 2))
            rates = w.relative_wheel_rates(held_torque.reshape(1, 8))[0]
            held_torque = model.step(held_torque, motor.torque(c, rates), 0.005, 2)
            err = np.maximum(err, np.abs(w.x[0] - robot.x))
            err_held = np.maximum(err_held, np.abs(held_torque - robot.x))
        assert not w.contact.any()
        assert err[[0, 2, 4]].max() < 5e-4 and err[[1, 3, 5]].max() < 0.02 and err[6:].max() < 1e-4
        assert err_held[[1, 3, 5]].max() > 0.1
