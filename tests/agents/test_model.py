import math

import numpy as np
import pytest

from agents import BalancerParams, backend, derive_balancer
from agents import _compiled
from agents.printed import printed_linear

CONSERVATIVE = BalancerParams(axle_friction_nms=0.0, damper_ns_per_rad=0.0)


def _start(nx):
    x = np.zeros((3, nx))
    x[:, 1] = [0.0, 2.0, -1.0]
    x[:, 2] = [0.3, 1.2, -0.9]  # falls onto the front bumper, starts on it, on the rear
    x[:, 3] = [0.0, -1.0, 3.0]
    if nx == 8:
        x[:, 5] = [0.5, -1.0, 2.0]
    return x


@pytest.mark.parametrize("choice", ["compiled", "numpy"])
@pytest.mark.parametrize("yaw", [False, True])
def test_energy_is_conserved_without_friction_damping_or_input(yaw, choice):
    with backend.use(choice):
        m = derive_balancer(CONSERVATIVE, yaw=yaw)
    assert m.backend_name == choice
    x = _start(m.nx)
    e0 = m.energy(x)
    u = np.zeros((3, m.nu))
    worst = 0.0
    bounced = np.zeros(3, dtype=bool)
    for _ in range(100):  # 10 s in 0.1 s chunks of 1 ms RK4 steps
        x = m.step(x, u, 0.1, 100)
        worst = max(worst, float(np.max(np.abs(m.energy(x) - e0) / np.abs(e0))))
        bounced |= np.abs(x[:, 2]) > CONSERVATIVE.bumper_angle_rad
    assert bounced.all()  # every start compresses a bumper at some point
    assert worst < 1e-6


def test_upright_is_an_equilibrium_and_rest_on_the_bumper_matches_statics():
    m = derive_balancer()
    assert np.allclose(m.f(np.zeros((1, 4)), [0.0]), 0.0, atol=1e-14)
    p = m.params
    # Static balance on the bumper: k h^2 (cos th0 - cos th) sin th = m_p g l sin th.
    cos_rest = math.cos(p.bumper_angle_rad) - p.body_mass_kg * p.gravity_m_s2 * p.com_length_m / (
        p.spring_n_per_m * p.bumper_height_m**2
    )
    rest = math.acos(cos_rest)
    xdot = m.f(np.array([[0.0, 0.0, rest, 0.0], [0.0, 0.0, -rest, 0.0]]), [0.0, 0.0])
    assert np.abs(xdot).max() < 1e-10
    assert math.degrees(rest) == pytest.approx(61.49, abs=0.01)


@pytest.mark.parametrize("yaw", [False, True])
def test_linearization_equals_central_differences(yaw):
    m = derive_balancer(yaw=yaw)
    A, B = m.linearize()
    h = 1e-6
    x0, u0 = np.zeros(m.nx), np.zeros(m.nu)
    A_fd = np.column_stack(
        [
            (m.f(x0 + h * e, u0[None] if yaw else u0) - m.f(x0 - h * e, u0[None] if yaw else u0)) / (2 * h)
            for e in np.eye(m.nx)
        ]
    )
    B_fd = np.column_stack(
        [
            (m.f(x0, (u0 + h * e)[None] if yaw else u0 + h * e) - m.f(x0, (u0 - h * e)[None] if yaw else u0 - h * e))
            / (2 * h)
            for e in np.eye(m.nu)
        ]
    )
    assert np.abs(A - A_fd).max() <= 1e-6 * np.abs(A).max()
    assert np.abs(B - B_fd).max() <= 1e-6 * np.abs(B).max()


def test_batch_shapes_and_per_row_parameters(monkeypatch):
    m = derive_balancer()
    x = np.tile([0.0, 0.0, math.radians(65), 0.0], (3, 1))
    P = m.param_rows([BalancerParams(spring_n_per_m=k) for k in (500.0, 1000.0, 4000.0)])
    th_dd = m.f(x, np.zeros(3), P)[:, 3]
    assert th_dd.shape == (3,)
    assert th_dd[0] > th_dd[1] > th_dd[2]  # stiffer bumper pushes back harder
    assert m.f(x[0], 0.0).shape == (4,)
    with pytest.raises(ValueError, match=r"x must have shape \(n, 4\)"):
        m.f(np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="substeps must be a positive integer"):
        m.step(x, np.zeros(3), 0.01, 0)
    monkeypatch.setenv("PHONEBOTS_BACKEND", "fortran")  # the switch is read when a model is built
    with pytest.raises(ValueError, match="PHONEBOTS_BACKEND must be one of auto, compiled, numpy, got .fortran."):
        derive_balancer()


def test_a_row_does_not_depend_on_its_batch():
    m = derive_balancer()
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 4)) * [1, 3, 0.8, 3]
    u = rng.normal(size=50) * 0.1
    full = m.step(x, u, 0.01, 20)
    alone = np.vstack([m.step(x[i : i + 1], u[i : i + 1], 0.01, 20) for i in (0, 17, 49)])
    assert np.array_equal(full[[0, 17, 49]], alone)


def test_compiled_and_numpy_backends_agree():
    m = derive_balancer()
    vm = _compiled.NumpyBackend(m.functions)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 4)) * [1, 3, 1.2, 3]
    u = rng.normal(size=(40, 1)) * 0.1
    p = m.param_rows(m.params)
    assert m.backend_name == "compiled"
    assert np.allclose(m.f(x, u[:, 0]), vm.call("f", x, u, p), rtol=1e-13, atol=1e-12)
    assert np.allclose(m.step(x, u[:, 0], 0.05, 50), vm.step(x, u, p, 0.001, 50), rtol=1e-11, atol=1e-11)


def test_yaw_model_reduces_to_the_planar_one_and_turns():
    planar, yaw = derive_balancer(), derive_balancer(yaw=True)
    rng = np.random.default_rng(1)
    x4 = rng.normal(size=(20, 4))
    u = rng.normal(size=20) * 0.1
    x8 = np.zeros((20, 8))
    x8[:, :4] = x4
    f8 = yaw.f(x8, np.column_stack([u / 2, u / 2]))
    assert np.allclose(f8[:, :4], planar.f(x4, u), rtol=1e-12, atol=1e-12)
    assert np.allclose(f8[:, 5], 0.0)
    turn = yaw.f(np.zeros((1, 8)), [[-0.02, 0.02]])[0]
    assert turn[5] > 0  # right wheel forward, left back: counter-clockwise yaw
    assert abs(turn[1]) < 1e-12  # no net forward drive
    # driving straight forward moves p along the heading
    x = np.zeros((1, 8))
    x[0, 1], x[0, 4] = 10.0, math.pi / 2
    xd = yaw.f(x, [[0.0, 0.0]])[0]
    assert xd[6] == pytest.approx(0.0, abs=1e-12) and xd[7] == pytest.approx(10.0 * 0.03)


def test_printed_beta_is_negative_with_table3():
    A_printed, B_printed = printed_linear(BalancerParams())
    p = BalancerParams()
    beta = 2 * p.I_w - p.body_mass_kg * p.wheel_radius_m**2 - 2 * p.wheel_mass_kg * p.wheel_radius_m**2
    assert beta < 0
    A, B = derive_balancer().linearize()
    # Same instability sign and the same order of magnitude: the printed model is the
    # derived one with the wheel inertia's sign flipped (docs/model.md).
    assert A[3, 2] > 0 and A_printed[3, 2] > 0
    assert 0.8 < A_printed[3, 2] / A[3, 2] < 1.2


def test_printed_equations_with_corrected_beta_equal_the_derivation():
    """Without friction and damping, (2.1)-(2.2) with beta = -2 I_w - m_p r^2 - 2 m_w r^2
    and the torque sign flipped are the derived model, bumper included."""
    from agents.printed import printed_f_ours

    p = BalancerParams(axle_friction_nms=0.0, damper_ns_per_rad=0.0, spring_n_per_m=2500.0)
    m = derive_balancer(p)
    rng = np.random.default_rng(5)
    x = rng.uniform([-3, -20, -1.4, -10], [3, 20, 1.4, 10], size=(200, 4))
    u = rng.uniform(-0.2, 0.2, size=200)
    ours = m.f(x, u)
    assert np.allclose(printed_f_ours(x, u, p, corrected_beta=True), ours, rtol=1e-10, atol=1e-9)
    as_printed = printed_f_ours(x, u, p)
    assert not np.allclose(as_printed, ours, rtol=1e-3)  # the misprint matters


def test_a_model_can_be_sent_to_a_worker_process():
    import pickle  # only to emulate multiprocessing's transport of our own objects

    m = derive_balancer(BalancerParams(spring_n_per_m=2000.0), yaw=True)
    m2 = pickle.loads(pickle.dumps(m))
    assert m2.params == m.params and m2.yaw and m2.backend_name == m.backend_name
    x = np.zeros((2, 8))
    x[:, 2] = 1.2
    assert np.array_equal(m2.f(x, np.zeros((2, 2))), m.f(x, np.zeros((2, 2))))
    with backend.use("numpy"):
        m3 = derive_balancer()
    assert pickle.loads(pickle.dumps(m3)).backend_name == "numpy"  # it keeps the backend it was built with


def _loop_inputs(n=5, T=120, seed=2):
    import casadi as ca

    x, noise, c, th = ca.SX.sym("x", 4), ca.SX.sym("noise", 4), ca.SX.sym("c", 1), ca.SX.sym("th", 4)
    obs = x + 0.01 * noise
    u = ca.fmin(ca.fmax(ca.dot(th, obs) + 0.1 * ca.sin(c[0]), -0.2), 0.2)
    ctrl = ca.Function("pb_ctrl_test", [x, noise, c, th], [u, c + 0.3, ca.exp(-(x[2] ** 2) - u**2)])
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 4))
    x0[:, 2] = rng.uniform(-1.0, 1.0, n)
    return ctrl, x0, np.zeros((n, 1)), rng.uniform(0, 3, (n, 4)), rng.normal(size=(n, T, 4))


def test_closed_loop_equals_the_step_by_step_loop_on_both_backends():
    ctrl, x0, c0, th, noise = _loop_inputs()
    model = derive_balancer(BalancerParams())
    ret, states, inputs, memory, rejected = model.closed_loop(ctrl, x0, c0, th, noise, 0.02, 3)
    assert np.allclose(memory, 0.3 * noise.shape[1]) and not rejected.any()
    # the same loop written out in Python with model.step and the controller
    x, c, total = x0.copy(), c0.copy(), np.zeros(len(x0))
    for t in range(noise.shape[1]):
        out = [ctrl(x[i], noise[i, t], c[i], th[i]) for i in range(len(x))]
        u = np.array([float(o[0]) for o in out])
        total += [float(o[2]) for o in out]
        c = np.array([np.array(o[1]).ravel() for o in out])
        x = model.step(x, u, 0.02, 3)
        assert np.allclose(states[:, t], x, rtol=0, atol=1e-9) and np.allclose(inputs[:, t, 0], u, rtol=0, atol=1e-9)
    assert np.allclose(ret, total, rtol=1e-12)
    assert len(set(np.round(ret, 6))) == len(ret)  # the rows really differ
    with backend.use("numpy"):
        numpy_model = derive_balancer(BalancerParams())
    ret_np, states_np, _, memory_np, _ = numpy_model.closed_loop(ctrl, x0, c0, th, noise, 0.02, 3)
    assert np.array_equal(ret_np, ret) and np.array_equal(states_np, states) and np.array_equal(memory_np, memory)


def test_closed_loop_checks_its_controller_and_shapes():
    import casadi as ca

    ctrl, x0, c0, th, noise = _loop_inputs()
    model = derive_balancer(BalancerParams())
    a = ca.SX.sym("a", 4)
    with pytest.raises(ValueError, match="controller must map"):
        model.closed_loop(ca.Function("bad", [a], [a[0]]), x0, c0, th, noise, 0.02)
    with pytest.raises(ValueError, match="noise"):
        model.closed_loop(ctrl, x0, c0, th, noise[:2], 0.02)
    with pytest.raises(ValueError, match="substeps"):
        model.closed_loop(ctrl, x0, c0, th, noise, 0.02, 0)
