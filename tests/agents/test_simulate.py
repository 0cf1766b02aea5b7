import math

import numpy as np
import pytest

from agents import BalancerParams, derive_balancer
from agents.simulate import rollout, settling_time


def test_settling_time_needs_the_band_held_for_the_hold_time():
    t = np.arange(0, 10.001, 0.01)
    theta = np.where(t < 2.0, 0.5, 0.001)[None].repeat(3, axis=0)
    theta[1, 800] = 0.5  # leaves the band once at 8 s, after a 3 s hold from 2 s
    theta[2] = 0.5  # never settles
    ts, ok = settling_time(t, theta, band_rad=0.01, hold_s=3.0)
    assert ts[0] == pytest.approx(2.0) and ok[0]
    assert ts[1] == pytest.approx(2.0) and ok[1]  # [2, 5] s is inside: settled at 2 s
    assert ts[2] == 10.0 and not ok[2]
    late = np.where(t < 7.5, 0.5, 0.001)[None]
    ts, ok = settling_time(t, late, band_rad=0.01, hold_s=3.0)
    assert not ok[0] and ts[0] == 10.0  # 7.5 + 3 > 10
    ts, ok = settling_time(t, theta[:1], failed_at=np.array([500]), band_rad=0.01, hold_s=3.0)
    assert not ok[0] and ts[0] == 10.0


def test_a_diverging_robot_is_flagged_and_no_nan_is_passed_on():
    m = derive_balancer(BalancerParams(spring_n_per_m=4000.0))
    x0 = np.array([[0.0, 0.0, math.radians(70.0), 0.0], [0.0, 0.0, 0.0, 0.0]])
    r = rollout(m, lambda t, x: np.zeros(len(x)), x0, 0.5, 20, 1)  # 0.5 s RK4 steps: unstable
    assert r.failed_at[0] > 0
    assert r.failed_at[1] == -1  # upright at rest is an equilibrium, even with huge steps
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.u))


def test_failure_bound_freezes_the_robot():
    m = derive_balancer(BalancerParams(spring_n_per_m=0.0))
    x0 = np.array([[0.0, 0.0, math.radians(30.0), 0.0]])
    r = rollout(m, lambda t, x: np.zeros(len(x)), x0, 0.01, 200, 10, theta_bounds_rad=math.radians(80.0))
    k = r.failed_at[0]
    assert 0 < k < 200
    assert np.all(r.x[0, k:] == r.x[0, k])
    assert np.all(r.u[0, k:] == 0.0)


def test_observation_noise_needs_an_explicit_generator():
    m = derive_balancer()
    with pytest.raises(ValueError, match="numpy Generator"):
        rollout(m, lambda t, x: np.zeros(len(x)), np.zeros((1, 4)), 0.01, 1, obs_noise_std=0.01)
    seen = []
    r1 = rollout(
        m,
        lambda t, x: seen.append(x.copy()) or np.zeros(len(x)),
        np.zeros((2, 4)),
        0.01,
        3,
        obs_noise_std=0.01,
        rng=np.random.default_rng(4),
    )
    assert np.all(r1.x == 0.0)  # noise is on what the controller sees, not on the state
    assert np.std(np.concatenate(seen)) > 0.005
