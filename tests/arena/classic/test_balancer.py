import math

import gymnasium as gym
import numpy as np
import pytest

import arena  # noqa: F401  (registers the envs)
from arena.classic import BalancerStandUp

THESIS_BALANCER = np.array([0.0021, 0.00982, 0.2953, 0.0651, 47.0, 11.7169, 18.7890])  # thesis §3.3.2.3


@pytest.fixture(scope="module")
def balancer():
    return BalancerStandUp()


def test_the_thesis_learned_balancer_policy_stands_up_in_our_model(balancer):
    assert balancer.success(THESIS_BALANCER)
    assert not balancer.success(np.zeros(7))  # no torque: it stays on its bumper
    r = balancer.evaluate(np.vstack([THESIS_BALANCER, np.zeros(7)]), np.random.default_rng(0))
    assert r[0] > 900 and r[1] < 400


def test_env_matches_the_batched_task(balancer):
    """The env's dynamics and reward are the task's: a constant torque gives the same return."""
    env = gym.make("phonebots/BalancerStandUp-v0").unwrapped
    env.reset(seed=0)
    total = sum(env.step(np.array([0.05]))[1] for _ in range(200))
    x = np.array([[0.0, 0.0, math.radians(60.0), 0.0]])
    ret = 0.0
    for _ in range(200):
        ret += balancer.reward(x, np.array([0.05]))[0]
        x = balancer.step(x, np.array([0.05]))
    assert total == pytest.approx(ret, rel=1e-12)


def _with_numbers(task):
    """The task's controller with its settings as numbers: its own expressions called on
    the settings, so casadi folds them in as it did when the controller was built with
    them (1 * a, c1 * (c2 * a) -> (c1 c2) * a, -(c) a constant)."""
    import casadi as ca

    fn = task.controller()
    x, noise, c, th = ca.SX.sym("x", 4), ca.SX.sym("noise", 4), ca.SX.sym("c", 2), ca.SX.sym("th", 7)
    return ca.Function("pb_ctrl_with_numbers", [x, noise, c, th], fn(x, noise, c, ca.vertcat(th, task.settings())))


def _policies(task, n, rng):
    th = task.initial_mean + task.initial_sigma * rng.normal(size=(n, 7))
    # |omega dt| < 1e-8: the CPG's small-angle branch (where dt (omega dt) and (dt dt) omega
    # differ in the last bit for about a third of the omegas)
    th[:6, 5] = [0.0, -0.0, 1e-12, -3e-7, 4.9e-7, -4.9e-7]
    th[6 : n // 3, 5] = rng.uniform(-4.9e-7, 4.9e-7, n // 3 - 6)
    th[n // 3] = THESIS_BALANCER
    return th


@pytest.mark.parametrize("name", ["numpy", "compiled"])
def test_the_controller_with_its_settings_as_inputs_computes_what_it_did_with_them_as_numbers(balancer, name):
    """Bit for bit, for this task's settings (none of them 0: a 0 folded in drops a term whose
    sign of zero or overflow an input keeps), over whole closed loops and over single calls
    that reach every branch: the small-angle CPG, the threshold, the torque limit."""
    from agents import _compiled, backend

    assert name == "numpy" or balancer.model.backend_name == "compiled"
    numbers = _with_numbers(balancer)
    assert numbers.n_instructions() < balancer.controller().n_instructions()  # casadi did fold some in
    rng = np.random.default_rng(12)
    n, T = 40, 300
    th = _policies(balancer, n, rng)
    rows = np.hstack([th, np.tile(balancer.settings(), (n, 1))])
    x0 = np.zeros((n, 4))
    x0[:, 2] = np.radians(rng.uniform(-60, 60, n))
    noise = rng.normal(size=(n, T, 4))
    with backend.use(name), np.errstate(all="ignore"):
        model = BalancerStandUp().model if name != balancer.model.backend_name else balancer.model
        ours = model.closed_loop(balancer.controller(), x0, np.zeros((n, 2)), rows, noise, 0.02, 2)
        theirs = model.closed_loop(numbers, x0, np.zeros((n, 2)), th, noise, 0.02, 2)
        for a, b in zip(ours, theirs):
            assert a.tobytes() == b.tobytes()
        # single calls: observations on the threshold, saturated torques, signed zeros
        m = 600
        x = rng.normal(size=(m, 4)) * [5.0, 20.0, 1.0, 10.0]
        x[:50] = 0.0
        x[50:60] *= -0.0
        pol = _policies(balancer, m, rng)
        x[60:120, 2] = np.radians(pol[60:120, 4])  # |theta| == th_thre with no noise below
        eps = rng.normal(size=(m, 4))
        eps[60:120] = 0.0
        c = rng.normal(size=(m, 2)) * 0.5
        full = np.hstack([pol, np.tile(balancer.settings(), (m, 1))])
        fns = {"ours": balancer.controller(), "theirs": numbers}
        if name == "numpy":
            with np.errstate(all="ignore"):  # 0 / omega at omega = 0, the branch not taken
                    outs = {k: _compiled.NumpyBackend({"f": f})._prog["f"].outputs([x, eps, c, full if k == "ours" else pol], m)
                        for k, f in fns.items()}  # fmt: skip
        else:
            outs = {}
            for k, f in fns.items():
                be = _compiled.backend({"f": f}, "compiled")
                outs[k] = [be._run("f", m, 1, [x, eps, c, full if k == "ours" else pol])]  # output 0: u
        for a, b in zip(outs["ours"], outs["theirs"]):
            assert a.tobytes() == b.tobytes()
    assert (np.abs(ours.inputs) == balancer.t_max_nm).any() and (np.abs(ours.inputs) < balancer.t_max_nm).any()


def test_the_controller_runs_as_generated_c_and_agrees_with_its_interpretation(balancer):
    from agents import _compiled

    assert balancer.model.backend_name == "compiled"
    fn = balancer.controller()
    generated = balancer.model.loop_backend(fn)
    assert generated._fn["loop"].generated  # agents/kernels/controllers.c, not the interpreter
    interpreted = _compiled.CompiledBackend(generated.functions, generated._lib, interpret=True)
    assert not interpreted._fn["loop"].generated
    rng = np.random.default_rng(13)
    n, T = 30, 400
    rows = np.hstack([_policies(balancer, n, rng), np.tile(balancer.settings(), (n, 1))])
    x0 = np.zeros((n, 4))
    x0[:, 2] = math.radians(60.0)
    noise = rng.normal(size=(n, T, 4))
    p = balancer.model.param_rows(balancer.model.params)
    a = generated.closed_loop(x0, np.zeros((n, 2)), rows, noise, p, 0.01, 2)
    b = interpreted.closed_loop(x0, np.zeros((n, 2)), rows, noise, p, 0.01, 2)
    for u, v in zip(a, b):
        assert u.tobytes() == v.tobytes()


def test_other_settings_need_no_other_controller():
    """The settings are data: a task with other numbers runs the same function, and its
    numbers take effect (a lower torque limit bounds the inputs)."""

    class Weak(BalancerStandUp):
        t_max_nm = 0.05
        obs_noise = 0.0

    weak, strong = Weak(), BalancerStandUp()
    assert weak.controller() is strong.controller()
    assert weak.settings()[:3].tolist() == [0.02, 0.05, 0.0]
    out = weak.run(np.tile(THESIS_BALANCER, (2, 1)), [np.random.default_rng(0), np.random.default_rng(1)])
    assert out["returns"][0] == out["returns"][1]  # no observation noise: the noise rows do not matter
    x0 = np.zeros((1, 4))
    x0[:, 2] = math.radians(60.0)
    rows = np.hstack([THESIS_BALANCER[None], weak.settings()[None]])
    loop = weak.model.closed_loop(weak.controller(), x0, np.zeros((1, 2)), rows, np.zeros((1, 200, 4)), 0.02, 2)
    assert np.abs(loop.inputs).max() == 0.05


def test_the_robots_initialization_is_the_written_rule():
    """initialization = "robot" (docs/scales.md, "Chapter 3's balancer task"): the gains'
    scales are chapter 2's LQR of the task's own model (torque input), the threshold's the
    tilt where that law saturates, omega's and beta's the bumper bounce's; eta0 and sigma0
    the rules (1, 0.25) / (0, 1) of them, the uniform box eta0 +- sqrt(3) sigma0."""
    from agents import lqr
    from behaviours.scales import bounce

    task = BalancerStandUp()
    A, B = task.model.linearize()
    k = -lqr(A, B, 0.01 * np.eye(4), np.array([[500.0]]))[0][0]
    b = bounce(task.params, None, task.t_max_nm)
    assert np.all(k > 0) and b["omega_sign"] == -1
    theta_sat_deg = math.degrees(task.t_max_nm / k[2])
    scale = np.array([*k, theta_sat_deg, b["bounce_rad_s"], b["beta"]])
    np.testing.assert_allclose(task.reference_scale, scale, rtol=1e-12)
    np.testing.assert_allclose(task.initial_mean, [*k, theta_sat_deg, -b["bounce_rad_s"], 0.0], rtol=1e-12)
    np.testing.assert_allclose(task.initial_sigma, [*(0.25 * scale[:6]), scale[6]], rtol=1e-12)
    np.testing.assert_allclose(task.initial_low, task.initial_mean - math.sqrt(3) * task.initial_sigma, rtol=1e-12)
    np.testing.assert_allclose(task.initial_high, task.initial_mean + math.sqrt(3) * task.initial_sigma, rtol=1e-12)
    # the numbers docs/scales.md prints
    np.testing.assert_allclose(task.initial_mean, [0.004472, 0.006107, 0.4168, 0.04982, 13.75, -51.03, 0.0], rtol=5e-4)
    np.testing.assert_allclose(task.initial_sigma[6], 0.1383, rtol=5e-4)
    # the earlier box is still there, as it was
    old = BalancerStandUp(initialization="box")
    np.testing.assert_allclose(old.initial_high, [*(2 * k), 40.0, 50.0, 20.0], rtol=1e-12)
    assert old.initial_mean[4:].tolist() == [25.0, 30.0, 10.0]
    with pytest.raises(ValueError, match="initialization must be 'robot' or 'box'"):
        BalancerStandUp(initialization="thesis")


def test_the_robots_initial_mean_lies_still_and_fails():
    """From the linear model: the mean's beta is 0, so its CPG (started at rest) gets no
    input and gives no torque on the bumper, where every mode of the lying body decays;
    its linear law is the LQR (stable upright), but it never gets there. In the episode it
    rests on its bumper, earns the lying reward (about 0.32 a step, below any upright
    success) and fails; the earlier box's mean stood up (return 957)."""
    task = BalancerStandUp()
    mean = task.initial_mean
    assert mean[6] == 0.0
    assert max(e.real for e in task.figures["lying_eigenvalues"]) < 0.0
    A, B = task.model.linearize()
    upright = np.linalg.eigvals(A + B @ mean[None, :4])
    assert upright.real.max() < 0.0  # the mean's linear law does balance ...
    out = task.run(mean[None], [np.random.default_rng(0)])
    tilt = np.degrees(out["theta"][:, 0])
    assert tilt.min() > 59.0  # ... but it never leaves the bumper
    assert out["returns"][0] < 0.33 * task.horizon
    assert not task.success(mean)
    old = BalancerStandUp(initialization="box")
    assert old.success(old.initial_mean)
