import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from agents import derive_balancer, lqr
from agents.simulate import rollout, settling_time
from behaviours import (
    CPGOscillator,
    EnergyPumping,
    LinearStabilizer,
    SineWave,
    SquareWave,
    SwitchingController,
    saturate,
)


def _state(theta, theta_dot=0.0, n=None):
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    x = np.zeros((len(theta), 4))
    x[:, 2] = theta
    x[:, 3] = theta_dot
    return x


def test_stabilizer_saturation_and_per_robot_gains():
    x = np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 1.0, 0.0]])
    assert np.allclose(LinearStabilizer([1, 1, 1, 1])(0.0, x), [-10.0, -1.0])
    per = LinearStabilizer([[1, 0, 0, 0], [0, 0, 2, 0]])
    assert np.allclose(per(0.0, x), [-1.0, -2.0])
    assert np.allclose(saturate([-3.0, 0.05, 3.0], 0.1), [-0.1, 0.05, 0.1])
    assert np.allclose(saturate([1.0, 1.0], [0.2, 0.5]), [0.2, 0.5])
    with pytest.raises(ValueError, match="t_max_nm must be finite and >= 0"):
        saturate([1.0], -0.1)


def test_destabilizer_signs():
    x = _state([1.2, 1.2], [2.0, -2.0])
    assert np.allclose(EnergyPumping(0.1)(0.0, x), [-0.1, 0.1])  # thesis's +sgn in our axis
    t = 0.25 / 7.0  # quarter period at 7 Hz: sin = 1
    assert np.allclose(SineWave(0.1, 7.0)(t, x), [0.1, 0.1])
    assert np.allclose(SineWave(0.1, 7.0, sign=-1)(t, x), [-0.1, -0.1])
    assert np.allclose(SquareWave(0.1, 7.0)(t + 1 / 7.0 * 0.5, x), [-0.1, -0.1])
    with pytest.raises(ValueError, match="sign must be -1 or \\+1"):
        SineWave(0.1, 7.0, sign=2)


def test_switching_regions():
    stab = LinearStabilizer([0, 0, 1, 0])  # u_S = -theta
    ctrl = SwitchingController(stab, EnergyPumping(0.05), t_max_nm=0.08)
    th = np.radians([5.0, 20.0, 50.0, -50.0])
    u = ctrl(0.0, _state(th, [0.0, 0.0, 1.0, 1.0]))
    assert u[0] == pytest.approx(-0.08)  # -theta = -0.087 saturated at 0.08
    assert u[1] == 0.0  # dead band between 12 and 40 deg
    assert np.allclose(u[2:], [-0.05, -0.05])
    with pytest.raises(ValueError, match="must not exceed"):
        SwitchingController(stab, None, 0.1, inner_rad=1.0, outer_rad=0.5)


def test_cpg_step_is_the_exact_zero_order_hold_solution():
    omega, beta, dt = 11.7, 18.8, 0.02
    cpg = CPGOscillator(omega, beta, dt)
    cpg.reset(1)
    rng = np.random.default_rng(0)
    rates = rng.normal(size=30)
    state = np.zeros(2)
    for k, rate in enumerate(rates):
        y = cpg(k * dt, _state([0.0], [rate]))
        sol = solve_ivp(
            lambda t, z: [omega * z[1] + beta * rate, -omega * z[0]], (0, dt), state, rtol=1e-12, atol=1e-12
        )
        state = sol.y[:, -1]
        assert y[0] == pytest.approx(state[1], abs=1e-8)
    # omega -> 0 is finite: x_c integrates beta * theta_dot, y_c stays 0 to first order
    still = CPGOscillator(0.0, 2.0, 0.1)
    still.reset(1)
    assert still(0.0, _state([0.0], [1.0]))[0] == 0.0
    assert still.state[0, 0] == pytest.approx(0.2)


def _standup(destabilizer, t_max=0.1, k=1000.0, seconds=20.0):
    from agents import BalancerParams

    model = derive_balancer(BalancerParams(spring_n_per_m=k))
    A, B = model.linearize()
    K = lqr(A, B)[0][0]
    ctrl = SwitchingController(LinearStabilizer(K), destabilizer, t_max)
    x0 = _state([math.radians(60.0)])
    r = rollout(model, ctrl, x0, 0.01, int(seconds / 0.01), 100, theta_bounds_rad=math.radians(80.0))
    return r


def test_sine_destabilizer_stands_the_robot_up_from_60_deg_and_holds_it():
    # k = 1000 N/m, T_max = 0.1 Nm, the thesis's negative sign, f = 5 Hz (inside the
    # thesis's working band 4-10 Hz; 9 Hz fails in our model, see docs/reproduction.md).
    r = _standup(SineWave(0.1, 5.0))
    assert not r.failed[0]
    ts, ok = settling_time(r.t_s[:1001], r.x[:, :1001, 2], r.failed_at)
    assert ok[0] and ts[0] < 7.0
    last10 = r.x[0, 1000:, 2]
    assert np.abs(np.degrees(last10)).max() < 1.2  # still up after 20 s
    assert np.abs(np.diff(np.sign(r.u[0, :100]))).sum() > 0  # it did pump first


def test_without_a_destabilizer_the_robot_stays_on_its_bumper():
    r = _standup(None)
    assert not r.failed[0]
    assert np.degrees(r.x[0, -1, 2]) > 55.0


def test_symbolic_switching_policy_equals_the_controller_classes():
    """cpg_switching_sx computes SwitchingController(LinearStabilizer(-k), CPG(omega, -beta)),
    and its CPG (casadi's coefficients for omega -> 0) is the pure-Python one of
    behaviours.contract, the phone's."""
    import casadi as ca

    from behaviours import cpg_switching_sx
    from behaviours.contract import CPG

    dt, t_max = 0.02, 1.0
    o, c, th = ca.SX.sym("o", 4), ca.SX.sym("c", 2), ca.SX.sym("th", 7)
    fn = ca.Function("policy", [o, c, th], list(cpg_switching_sx(o, c, th, dt, t_max)))
    rng = np.random.default_rng(3)
    n = 64
    thetas = np.column_stack(
        [rng.uniform(0, 2, (n, 4)), rng.uniform(10, 40, n), rng.uniform(0, 50, n), rng.uniform(0, 20, n)]
    )
    thetas[0, 5] = 0.0  # omega = 0: the oscillator's limit is finite
    cpg = CPGOscillator(thetas[:, 5], -thetas[:, 6], dt)
    ctrl = SwitchingController(
        LinearStabilizer(-thetas[:, :4]), cpg, t_max, np.radians(thetas[:, 4]), np.radians(thetas[:, 4])
    )
    ctrl.reset(n)
    ones = [CPG(float(th[5]), float(th[6]), dt) for th in thetas]
    state = np.zeros((n, 2))
    seen = []
    for step in range(30):
        obs = rng.normal(scale=[1.0, 5.0, 0.6, 3.0], size=(n, 4))
        u_ref = ctrl(step * dt, obs)
        seen.append(u_ref)
        out = [fn(obs[i], state[i], thetas[i]) for i in range(n)]
        u = np.array([float(a) for a, _ in out])
        state = np.array([np.array(b).ravel() for _, b in out])
        assert np.allclose(u, u_ref, rtol=0, atol=1e-12)
        # the CPG's sign convention: our y_c is the negation of the thesis's
        assert np.allclose(state, -cpg.state, rtol=0, atol=1e-12)
        for one, rate in zip(ones, obs[:, 3]):
            one.step(float(rate))
        assert np.allclose(state, [(one.xc, one.yc) for one in ones], rtol=0, atol=1e-12)
    seen = np.abs(np.concatenate(seen))
    assert np.any(seen == t_max) and np.any((seen > 0) & (seen < t_max))  # both regimes met
