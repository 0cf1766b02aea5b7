r"""The chapter-3 benchmark tasks as batched episodic problems (thesis §3.3.2, Appendix).

Each task maps policy parameter vectors to episode returns, stepping all episodes of a
batch as arrays:

* ``evaluate(thetas, rng, n_starts=1) -> returns`` (shape ``(N,)``): every row of
  ``thetas`` is run from ``n_starts`` start conditions and its returns averaged
  (multi-start evaluation, §3.4.4). Randomness: ``rng`` spawns one child generator per
  episode, and an episode draws its start and its whole noise sequence from its own
  child, so results do not depend on how a batch is split across workers
  (``episodes(thetas, rngs)`` is what an executor runs on a chunk).
* ``initial_mean``, ``initial_sigma``: the thesis's initialization for EM methods;
  ``initial_low``, ``initial_high``: the box a per-run uniform initialization draws
  from (a point for the tasks the thesis starts at 0).
* ``success(theta) -> bool``: the task's success criterion for one parameter vector.

Reward (3.13) for every task: ``r_t = exp(-x_t' Q x_t - u_t' R u_t)``, summed over the
episode (at most T); after a terminal state the remaining steps earn 0.

Pendulum swing-up with limited torque
    ``m l^2 phi'' = -mu phi' + m g l sin phi + u`` (phi = 0 upright), m = l = 1,
    mu = 0.01, g = 9.81; ``u = 5 tanh(theta' Phi(x))`` with ``Phi`` 16 x 16 normalized
    Gaussian RBFs over (phi in [-pi, pi), phi' in [-4 pi, 4 pi]) (256 parameters);
    start (phi0 ~ U[-pi, pi], 0); terminal when |phi'| >= 4 pi; dt 0.02 s (RK4),
    T = 1000; Q = I2, R = 1. Success: from hanging down (phi0 = pi) the mean policy is
    within 0.2 rad of upright for the last 5 s.
Cart-pole
    The standard model (Barto et al. 1983; the thesis's printed equations have typos):
    ``theta'' = (g sin th (m_c + m_p) - (F + m_p l th'^2 sin th) cos th) /
    ((4/3) l (m_c + m_p) - m_p l cos^2 th)``,
    ``x'' = (F - m_p l (th'' cos th - th'^2 sin th)) / (m_c + m_p)``, m_c = 1, m_p = 0.1,
    l = 0.5, g = 9.81, |F| <= 10; linear policy ``F = theta' [x, x', th, th']``; Gaussian
    dynamics noise std 0.01 m/s on x' and 0.001 rad/s on th' each step; start
    x ~ U[-0.5, 0.5] m, th ~ U[-0.2, 0.2] rad; terminal at |x| >= 2.4 or |th| >= 0.7;
    dt 0.02 s (Euler), T = 1000; Q = I4, R = 1. Success: the mean policy balances all
    1000 steps from 10 fixed random starts.
Balancer stand-up
    The foundation's derived model (:mod:`agents.model`, Table 3, k = 1000 N/m), start
    at rest on the bumper from theta = 60 deg. Policy (thesis §3.3.2.3, Fig. 19), in the
    thesis's torque convention ``u_th = -u`` (:mod:`behaviours.standup`):
    ``theta = [k_phi, k_phi_dot, k_th, k_th_dot, th_thre_deg, omega, beta]``;
    ``u_th = -(k . x)`` if |th| < th_thre else the CPG output (3.14); |u| <= T_max.
    Observation noise std 0.01 on every state component; dt 0.02 s (2 RK4 substeps),
    T = 1000. Choices the thesis leaves open: T_max = 0.1 Nm (the chapter-2 torque
    budget), Q = diag(1e-4, 1e-3, 1, 1e-2) over [phi, phi_dot, th, th_dot] (lying at
    60 deg earns 0.33 a step, upright 1), R = 1; the initialization below.
    Success: up and within +-5 deg for the last 5 s (observation noise seeded 0).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from agents import BalancerParams, derive_balancer, lqr
from agents.observation import INDEX
from arena.sensors.observer import Observer
from arena.world import ArenaConfig, World, standing
from behaviours.genome import Genome, encode
from behaviours.layers import Approach as ApproachLayer
from behaviours.layers import Balance, Masked, Stack
from behaviours.layers import Forage as ForageLayer
from behaviours.layers import Mate as MateLayer
from behaviours.standup import cpg_switching_sx

__all__ = ["Task", "PendulumSwingUp", "CartPole", "BalancerStandUp", "ArenaLayerTask", "StandUp", "Forage", "TASKS"]


class Task:
    """Base class: subclasses define ``dim``, ``initial_mean``, ``initial_sigma``, ``run``."""

    name = "task"
    dt_s = 0.02
    horizon = 1000

    def evaluate(self, thetas, rng: np.random.Generator, n_starts: int = 1) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        if thetas.shape[1] != self.dim:
            raise ValueError(f"{self.name}: thetas must have {self.dim} columns, got {thetas.shape}")
        if int(n_starts) != n_starts or n_starts < 1:
            raise ValueError(f"n_starts must be a positive integer, got {n_starts!r}")
        rep = np.repeat(thetas, n_starts, axis=0)
        returns = self.episodes(rep, rng.spawn(len(rep)))
        return returns.reshape(len(thetas), n_starts).mean(axis=1)

    def episodes(self, thetas, rngs: list[np.random.Generator]) -> np.ndarray:
        """Returns of one episode per row of ``thetas``, each with its own generator."""
        return self.run(np.asarray(thetas, dtype=float), rngs)["returns"]

    def run(self, thetas: np.ndarray, rngs) -> dict:
        raise NotImplementedError

    def successes(self, thetas) -> np.ndarray:
        """The success criterion for each row (deterministic: fixed seeds)."""
        raise NotImplementedError

    def success(self, theta) -> bool:
        return bool(self.successes(np.atleast_2d(theta))[0])


# ----------------------------------------------------------------------------- pendulum
class PendulumSwingUp(Task):
    name = "pendulum"
    dim = 256
    mass_kg, length_m, friction, gravity = 1.0, 1.0, 0.01, 9.81
    u_max = 5.0
    max_rate = 4 * math.pi

    def __init__(self) -> None:
        self.initial_mean = np.zeros(self.dim)
        self.initial_sigma = np.ones(self.dim)
        self.initial_low = self.initial_high = self.initial_mean
        phi_c = np.linspace(-math.pi, math.pi, 16, endpoint=False) + math.pi / 16
        rate_c = np.linspace(-self.max_rate, self.max_rate, 16)
        self.centers = np.array([(a, b) for a in phi_c for b in rate_c])  # (256, 2)
        self.widths = np.array([2 * math.pi / 16, 2 * self.max_rate / 15])

    def features(self, phi: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Normalized Gaussian RBFs, shape (n, 256); phi is wrapped to [-pi, pi)."""
        phi = (phi + math.pi) % (2 * math.pi) - math.pi
        d_phi = (phi[:, None] - self.centers[None, :, 0] + math.pi) % (2 * math.pi) - math.pi
        d_rate = rate[:, None] - self.centers[None, :, 1]
        g = np.exp(-0.5 * ((d_phi / self.widths[0]) ** 2 + (d_rate / self.widths[1]) ** 2))
        return g / g.sum(axis=1, keepdims=True)

    def _accel(self, phi, rate, u):
        ml2 = self.mass_kg * self.length_m**2
        return (-self.friction * rate + self.mass_kg * self.gravity * self.length_m * np.sin(phi) + u) / ml2

    @staticmethod
    def wrap(phi):
        return (phi + math.pi) % (2 * math.pi) - math.pi

    def reward(self, phi, rate, u):
        return np.exp(-(self.wrap(phi) ** 2 + rate**2) - u**2)  # (3.13), Q = I2, R = 1

    def step(self, phi, rate, u):
        """One RK4 step of dt with the torque u held."""
        dt = self.dt_s
        k1p, k1r = rate, self._accel(phi, rate, u)
        k2p, k2r = rate + dt / 2 * k1r, self._accel(phi + dt / 2 * k1p, rate + dt / 2 * k1r, u)
        k3p, k3r = rate + dt / 2 * k2r, self._accel(phi + dt / 2 * k2p, rate + dt / 2 * k2r, u)
        k4p, k4r = rate + dt * k3r, self._accel(phi + dt * k3p, rate + dt * k3r, u)
        return phi + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), rate + dt / 6 * (k1r + 2 * k2r + 2 * k3r + k4r)

    def run(self, thetas, rngs, phi0=None) -> dict:
        n = len(thetas)
        phi = np.array([r.uniform(-math.pi, math.pi) for r in rngs]) if phi0 is None else np.full(n, float(phi0))
        rate = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        ret = np.zeros(n)
        trace = np.zeros((self.horizon, n))
        for t in range(self.horizon):
            u = self.u_max * np.tanh(np.einsum("nk,nk->n", thetas, self.features(phi, rate)))
            ret += np.where(alive, self.reward(phi, rate, u), 0.0)
            phi_n, rate_n = self.step(phi, rate, u)
            phi, rate = np.where(alive, phi_n, phi), np.where(alive, rate_n, rate)
            alive &= np.abs(rate) < self.max_rate
            trace[t] = self.wrap(phi)
        return {"returns": ret, "phi": trace, "alive": alive}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        out = self.run(thetas, [np.random.default_rng(0) for _ in thetas], phi0=math.pi)
        last = out["phi"][-int(5.0 / self.dt_s) :]
        return out["alive"] & np.all(np.abs(last) < 0.2, axis=0)


# ----------------------------------------------------------------------------- cart-pole
class CartPole(Task):
    name = "cartpole"
    dim = 4
    m_cart, m_pole, half_length, gravity = 1.0, 0.1, 0.5, 9.81
    f_max = 10.0
    noise_x_dot, noise_th_dot = 0.01, 0.001

    def __init__(self) -> None:
        self.initial_mean = np.zeros(self.dim)
        self.initial_sigma = np.full(self.dim, 35.0)
        self.initial_low = self.initial_high = self.initial_mean

    @staticmethod
    def reward(s, F):
        return np.exp(-np.sum(s * s, axis=1) - F**2)  # (3.13), Q = I4, R = 1

    def step(self, s, F, noise):
        """One Euler step of dt with force F; ``noise`` (n, 2) standard normal draws."""
        mt, mp, l, g = self.m_cart + self.m_pole, self.m_pole, self.half_length, self.gravity
        x, xd, th, thd = s.T
        sin, cos = np.sin(th), np.cos(th)
        thdd = (g * sin * mt - (F + mp * l * thd**2 * sin) * cos) / ((4.0 / 3.0) * l * mt - mp * l * cos**2)
        xdd = (F - mp * l * (thdd * cos - thd**2 * sin)) / mt
        return np.stack(
            [
                x + self.dt_s * xd,
                xd + self.dt_s * xdd + self.noise_x_dot * noise[:, 0],
                th + self.dt_s * thd,
                thd + self.dt_s * thdd + self.noise_th_dot * noise[:, 1],
            ],
            axis=1,
        )

    @staticmethod
    def failed(s):
        return (np.abs(s[:, 0]) >= 2.4) | (np.abs(s[:, 2]) >= 0.7)

    def run(self, thetas, rngs, starts=None) -> dict:
        n = len(thetas)
        if starts is None:
            starts = np.array([[r.uniform(-0.5, 0.5), 0.0, r.uniform(-0.2, 0.2), 0.0] for r in rngs])
        noise = np.stack([r.normal(size=(self.horizon, 2)) for r in rngs], axis=1)  # (T, n, 2)
        s = np.array(starts, dtype=float)
        alive = np.ones(n, dtype=bool)
        ret = np.zeros(n)
        for t in range(self.horizon):
            F = np.clip(np.einsum("nk,nk->n", thetas, s), -self.f_max, self.f_max)
            ret += np.where(alive, self.reward(s, F), 0.0)
            s = np.where(alive[:, None], self.step(s, F, noise[t]), s)
            alive &= ~self.failed(s)
        return {"returns": ret, "alive": alive}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        starts = np.random.default_rng(0).spawn(10)
        rngs = [np.random.Generator(type(g.bit_generator)(g.bit_generator.seed_seq)) for _ in thetas for g in starts]
        out = self.run(np.repeat(thetas, 10, axis=0), rngs)
        return out["alive"].reshape(len(thetas), 10).all(axis=1)


# ----------------------------------------------------------------------------- balancer
class BalancerStandUp(Task):
    name = "balancer"
    dim = 7
    substeps = 2
    t_max_nm = 0.1
    obs_noise = 0.01
    start_deg = 60.0
    Q = np.array([1e-4, 1e-3, 1.0, 1e-2])
    R = 1.0

    def __init__(self, params: BalancerParams | None = None) -> None:
        self.params = params or BalancerParams(spring_n_per_m=1000.0)
        self.model = derive_balancer(self.params)
        A, B = self.model.linearize()
        K = lqr(A, B)[0][0]
        # The thesis draws eta0 uniformly and fixes sigma0 "from prior knowledge"
        # (§3.3.2.3) without the numbers. Our box: each gain in [0, 2|K_LQR|] (the
        # chapter-2 LQR, thesis torque convention), th_thre in [10, 40] deg, omega in
        # [10, 50] rad/s (1.6-8 Hz, chapter 2's working band), beta in [0, 20];
        # initial_mean is the box's centre, sigma0 a quarter of its width.
        low = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 10.0, 0.0])
        high = np.array([*(2 * np.abs(K)), 40.0, 50.0, 20.0])
        self.initial_low, self.initial_high = low, high
        self.initial_mean = (low + high) / 2
        self.initial_sigma = (high - low) / 4

    def reward(self, x, u):
        q = self.Q  # (3.13) with Q = diag(q), R
        return np.exp(
            -(q[0] * x[:, 0] ** 2 + q[1] * x[:, 1] ** 2 + q[2] * x[:, 2] ** 2 + q[3] * x[:, 3] ** 2) - self.R * u**2
        )

    def step(self, x, u):
        """One control period (RK4 substeps); a diverged robot keeps its last finite state."""
        with np.errstate(all="ignore"):
            x_next = self.model.step(x, u, self.dt_s, self.substeps)
        return np.where(np.all(np.isfinite(x_next), axis=1)[:, None], x_next, x)

    def controller(self) -> ca.Function:
        """The policy, observation noise and reward of one control period as a casadi
        function ``(x, noise, c, theta) -> (u, c_next, r)`` for ``model.closed_loop``."""
        return _balancer_controller(self.dt_s, self.t_max_nm, self.obs_noise, tuple(self.Q), self.R)

    def run(self, thetas, rngs) -> dict:
        n = len(thetas)
        noise = np.stack([r.normal(size=(self.horizon, 4)) for r in rngs], axis=0)
        x0 = np.zeros((n, 4))
        x0[:, 2] = math.radians(self.start_deg)
        out = self.model.closed_loop(self.controller(), x0, np.zeros((n, 2)), thetas, noise, self.dt_s, self.substeps)
        return {"returns": out.returns, "theta": out.states[:, :, 2].T}

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        out = self.run(thetas, [np.random.default_rng(0) for _ in thetas])
        last = out["theta"][-int(5.0 / self.dt_s) :]
        return np.all(np.abs(np.degrees(last)) < 5.0, axis=0)


@functools.lru_cache(maxsize=None)
def _balancer_controller(dt_s: float, t_max_nm: float, obs_noise: float, q: tuple, r: float) -> ca.Function:
    x, noise = ca.SX.sym("x", 4), ca.SX.sym("noise", 4)
    c, theta = ca.SX.sym("c", 2), ca.SX.sym("theta", 7)
    u, c_next = cpg_switching_sx(x + obs_noise * noise, c, theta, dt_s, t_max_nm)
    reward = ca.exp(-(q[0] * x[0] ** 2 + q[1] * x[1] ** 2 + q[2] * x[2] ** 2 + q[3] * x[3] ** 2) - r * u**2)
    return ca.Function("pb_ctrl_balancer_standup", [x, noise, c, theta], [u, c_next, reward])


# ----------------------------------------------------------------------------- arena robot tasks
#: The hand-tuned balance layer the upper layers' tasks keep frozen below them: the
#: LQR gains of the arena robot with the motor model (docs/behaviours.md) and a CPG
#: that stands it up from its bumper.
FROZEN_BALANCE = (7694.0, 924.0, 208.0, 27.0, 10000.0)
#: The hand-written 14 genes of the approach-shaped layers (forage, approach, mate): the
#: balance gains per wheel, a forward offset, steering on the cue (docs/behaviours.md).
HAND_GENES = (7694.0, 924.0, 208.0, 7694.0, 924.0, 208.0, -300.0, -300.0, 600.0, 0.0, -600.0, 0.0, 27.0, 10000.0)


def _approach_reward(obs, colour: str, d_target: float, z_d: float, cue: str = "c_x") -> np.ndarray:
    """The thesis's approach reward (§6) while the target is seen, 0 otherwise:
    ``exp(-1.2 (theta_dot / Z_thd)^2 - 1.2 (c / Z_c)^2 - 0.6 ((D - d) / Z_D)^2)`` with
    Z_thd = 173 deg/s, the steering cue c (c_x, or delta for foraging) over Z_c = 0.3
    (its range) and Z_D the distance cue's span."""
    seen = obs[:, INDEX[f"{colour}_visible"]] > 0
    r = np.exp(
        -1.2 * (obs[:, INDEX["theta_dot"]] / math.radians(173.0)) ** 2
        - 1.2 * (obs[:, INDEX[f"{colour}_{cue}"]] / 0.3) ** 2
        - 0.6 * ((obs[:, INDEX[f"{colour}_D"]] - d_target) / z_d) ** 2
    )
    return np.where(seen, r, 0.0)


class ArenaLayerTask(Task):
    """Learn one behaviour layer of a stack in the arena (thesis §3.4.3, §4).

    Every episode of a batch is one robot in its own room of one :class:`World` (rooms
    never interact), stepped together at dt = 5 ms; each episode's room is laid out from
    its own generator. Subclasses give the layer, the layers frozen below it, the start,
    the reward and the success criterion.
    """

    dt_s = 0.005
    vision = "none"
    size_m = (3.0, 3.0)
    n_chargers = 0
    battery_level = 1.0
    success_starts = 4

    def __init__(self, horizon: int | None = None, angle_unit: str = "rad") -> None:
        if angle_unit not in ("rad", "deg"):
            raise ValueError(f"angle_unit must be 'rad' or 'deg', got {angle_unit!r}")
        self.angle_unit = angle_unit
        if horizon is not None:
            if int(horizon) != horizon or horizon < 1:
                raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
            self.horizon = int(horizon)
        spec = self.layer_class.spec
        self.dim = spec.dim
        self.initial_mean = np.asarray(spec.eta0, dtype=float)
        self.initial_sigma = np.asarray(spec.sigma0, dtype=float)
        self.initial_low = self.initial_high = self.initial_mean

    robots_per_room = 1  # the learner is each room's first robot; the others are partners
    read_qr = False

    def world(self, rngs) -> World:
        k = self.robots_per_room
        cfg = ArenaConfig(
            n_robots=len(rngs) * k,
            n_rooms=len(rngs),
            n_chargers=self.n_chargers,
            size_m=self.size_m,
            start="lying",
            battery_level=self.battery_level,
            dt_s=self.dt_s,
            room_layout="exact",
        )
        return World(cfg, np.random.default_rng(0), room_rngs=rngs)

    def stack(self, thetas):
        raise NotImplementedError

    def record(self, theta, path, seed: int = 0, fps: float = 5.0, scale_px_per_m: float = 150.0):
        """Write a GIF of one episode of ``theta``: the room from above with the
        learner's camera frame as an inset."""
        from arena.sensors.camera import Camera, CameraParams
        from arena.sensors.render import render
        from arena.topdown import top_down, with_inset, write_gif

        frames = []
        every = max(1, int(round(1.0 / (fps * self.dt_s))))
        cam = CameraParams()

        def grab(t, world):
            if t % every == 0:
                frames.append(
                    with_inset(top_down(world, scale_px_per_m, rooms=[0]), render(Camera(world, cam), 0), scale=1)
                )

        self.run(np.atleast_2d(np.asarray(theta, dtype=float)), [np.random.default_rng(seed)], on_step=grab)
        return write_gif(frames, path, fps)

    def run(self, thetas, rngs, on_step=None) -> dict:
        n, k = len(thetas), self.robots_per_room
        w = self.world(rngs)
        self.place(w, rngs)
        w.sync()
        obs_ = Observer(w, vision=self.vision, read_qr=self.read_qr)
        stack = self.stack(thetas)
        stack.reset(n * k)
        self.learners = np.arange(n) * k
        ret = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        trace = np.zeros((self.horizon, n))
        window = min(self.horizon, int(round(5.0 / self.dt_s)))
        final = np.zeros(n)
        obs = obs_.observe()
        for t in range(self.horizon):
            messages = [None if q is None else q[1] for q in obs_.qr] if self.read_qr else None
            cmd = stack.act(obs, messages)
            for i, text in enumerate(cmd.payloads or ()):
                if text is not None:
                    w.payloads[i] = text
            w.step(cmd.motors, self.screens(cmd.screen))
            obs_.after_step()
            obs = obs_.observe()  # also the next period's observation
            seen = obs[self.learners]
            r, end = self.reward(w, seen, stack)
            ret += np.where(done, 0.0, r)
            done |= end
            trace[t] = w.x[self.learners, 2]
            if t >= self.horizon - window:
                final += self.final_ok(seen)
            if on_step is not None:
                on_step(t, w)
        return {"returns": ret, "theta": trace, "done": done, "final_fraction": final / window}

    def final_ok(self, obs) -> np.ndarray:
        """Whether each learner is where the task wants it, counted over the last 5 s."""
        return np.zeros(len(obs), dtype=bool)

    def screens(self, screen: np.ndarray) -> np.ndarray:
        """The screens to show this period (default: the stack's)."""
        return screen

    def place(self, world, rngs) -> None:
        """Adjust the start poses after the world laid out its rooms (default: as laid out)."""

    def _fixed_rngs(self, n_rows: int) -> list:
        seeds = np.random.SeedSequence(12345).spawn(self.success_starts)
        return [np.random.default_rng(seeds[k]) for _ in range(n_rows) for k in range(self.success_starts)]


class StandUp(ArenaLayerTask):
    """Stand up from the bumper and balance (thesis §3.4.3.1): the balance layer alone.

    Reward +1 per period with ``|theta| < 5 deg`` and ``|theta_dot| < 173 deg/s``; 12 000
    periods (60 s). Start: lying on the bumper (forward or back, from the episode's
    generator), heading random. Thesis initialization eta0 = 0,
    sigma0 = [100, 200, 20, 20, 20]. Success: from 4 fixed starts the robot is within
    +-5 deg for the last 10 s of every episode."""

    name = "standup"
    horizon = 12_000

    @property
    def layer_class(self):
        return Balance

    def stack(self, thetas):
        return Stack([Balance(thetas, angle_unit=self.angle_unit)])

    def bundle_layers(self, theta):
        """The learned stack as bundle layers (:mod:`behaviours.bundle`)."""
        return [("balance", list(theta), {"angle_unit": self.angle_unit})]

    def reward(self, world, obs, stack):
        up = standing(world.x[self.learners])
        return up.astype(float), np.zeros(len(up), dtype=bool)

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = self.success_starts
        out = self.run(np.repeat(thetas, k, axis=0), self._fixed_rngs(len(thetas)))
        last = out["theta"][-int(10.0 / self.dt_s) :]
        ok = np.all(np.abs(last) < math.radians(5.0), axis=0)
        return ok.reshape(len(thetas), k).all(axis=1)


class Forage(ArenaLayerTask):
    """Find the charger and start charging (thesis §4.2): the forage layer above a frozen
    balance layer (:data:`FROZEN_BALANCE`), analytic vision.

    Start: upright on the green circle's edge (0.44 m from the plate), heading random, the
    battery at one LED (hungry). Reward per period while the circle is seen:
    ``exp(-1.2 (theta_dot / Z_thd)^2 - 1.2 (delta / Z_delta)^2 - 0.6 (D / Z_D)^2)`` with
    Z_thd = 173 deg/s (the balance limit), Z_delta = 0.3 and Z_D = 10 dm (the ranges of
    the cues, so each term spans [-1, 1] before squaring); 0 while it is not; plus
    r_b = T/3 = 4000 when charging starts, which ends the episode. 12 000 periods. Thesis
    stage-one initialization. Success: from 4 fixed starts, charging starts in at least 3."""

    name = "forage"
    horizon = 12_000
    vision = "analytic"
    n_chargers = 1
    battery_level = 0.2
    start_distance_m = 0.44

    @property
    def layer_class(self):
        return ForageLayer

    def stack(self, thetas):
        return Stack([Balance(FROZEN_BALANCE), ForageLayer(thetas, angle_unit=self.angle_unit)])

    def bundle_layers(self, theta):
        return [("balance", list(FROZEN_BALANCE), {}), ("forage", list(theta), {"angle_unit": self.angle_unit})]

    def place(self, world, rngs) -> None:
        for i, g in enumerate(rngs):
            a = g.uniform(-np.pi, np.pi)
            world.x[i, 6:8] = world.chargers[i] + self.start_distance_m * np.array([np.cos(a), np.sin(a)])
            world.x[i, 2] = world.x[i, 3] = 0.0

    def reward(self, world, obs, stack):
        charging = world.charging[self.learners]
        r = _approach_reward(obs, "green", 0.0, 10.0, cue="delta")
        return r + np.where(charging, self.horizon / 3, 0.0), charging

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = self.success_starts
        out = self.run(np.repeat(thetas, k, axis=0), self._fixed_rngs(len(thetas)))
        return out["done"].reshape(len(thetas), k).sum(axis=1) >= 3


class _PairTask(ArenaLayerTask):
    """A learner and a fixed partner per room; the partner stands at the room's centre
    facing the learner's start. Start poses (distance from the partner's screen in m,
    the learner's heading off the line to the partner in degrees) are drawn per episode
    from its generator (the thesis cycled them every 5 episodes)."""

    robots_per_room = 2
    vision = "analytic"
    starts = ((1.0, 0.0),)

    def __init__(self, horizon: int | None = None, angle_unit: str = "rad") -> None:
        super().__init__(horizon, angle_unit)
        self.forced_starts = None

    def place(self, world, rngs) -> None:
        for i, g in enumerate(rngs):
            k = self.forced_starts[i] if self.forced_starts is not None else int(g.integers(len(self.starts)))
            dist, off = self.starts[k]
            a = g.uniform(-np.pi, np.pi)
            target, learner = 2 * i + 1, 2 * i
            centre = world.room_origin[i] + np.array(self.size_m) / 2
            facing = np.array([math.cos(a), math.sin(a)])
            world.x[target, :] = 0.0
            world.x[target, 6:8], world.x[target, 4] = centre, a
            world.x[learner, :] = 0.0
            world.x[learner, 6:8] = centre + (dist + 0.17) * facing  # axle behind the camera and screen
            world.x[learner, 4] = a + math.pi + math.radians(off)

    def successes(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = len(self.starts)
        self.forced_starts = [j for _ in range(len(thetas)) for j in range(k)]
        try:
            out = self.run(
                np.repeat(thetas, k, axis=0), [np.random.default_rng(j) for _ in range(len(thetas)) for j in range(k)]
            )
        finally:
            self.forced_starts = None
        ok = self.succeeded(out)
        return ok.reshape(len(thetas), k).sum(axis=1) >= k - 1


class Approach(_PairTask):
    """Approach a visual target (thesis §3.4.3.2): the 14-parameter approach layer on a
    partner robot's blue figure, to D = 5 dm, above a frozen balance layer.

    Starts X1..X4: 0.2 m facing it, 1 m facing it, 1 m turned 30 deg away, 1 m facing
    away. Reward: :func:`_approach_reward` (Z_D = 5 dm); a forced stop at D <= 1 ends the
    episode. 12 000 periods. Thesis initialization. Success: from each start the mean
    policy ends (last 5 s) seeing the target at |D - 5| <= 1.5 with |c_x| <= 0.1, in at
    least 3 of the 4 starts."""

    name = "approach"
    horizon = 12_000
    starts = ((0.2, 0.0), (1.0, 0.0), (1.0, 30.0), (1.0, 180.0))

    @property
    def layer_class(self):
        return ApproachLayer

    def stack(self, thetas):
        n = len(thetas)
        params = np.repeat(thetas, 2, axis=0)
        learner = np.tile([True, False], n)
        layer = ApproachLayer(params, colour="blue", d_target=5.0, angle_unit=self.angle_unit)
        return Stack([Balance(FROZEN_BALANCE), Masked(layer, learner)])

    def bundle_layers(self, theta):
        options = {"angle_unit": self.angle_unit, "colour": "blue", "d_target": 5.0}
        return [("balance", list(FROZEN_BALANCE), {}), ("approach", list(theta), options)]

    def screens(self, screen):
        screen = screen.copy()
        screen[1::2] = 2  # the partner shows the blue figure
        return screen

    def reward(self, world, obs, stack):
        stop = (obs[:, INDEX["blue_visible"]] > 0) & (obs[:, INDEX["blue_D"]] <= 1.0)
        return _approach_reward(obs, "blue", 5.0, 5.0), stop

    def final_ok(self, obs) -> np.ndarray:
        seen = obs[:, INDEX["blue_visible"]] > 0
        return seen & (np.abs(obs[:, INDEX["blue_D"]] - 5.0) <= 1.5) & (np.abs(obs[:, INDEX["blue_c_x"]]) <= 0.1)

    def succeeded(self, out) -> np.ndarray:
        return out["final_fraction"] >= 0.8


class Mate(_PairTask):
    """Mate with a fixed receiver (thesis §4.3): the sender's mate layer (the approach law
    to D = 3 dm on the receiver's heart, then the QR handshake) above a frozen balance
    layer; the receiver runs the mate layer's receiver role.

    Start: 1 m from the receiver, facing it (or turned 10 or 20 deg). Reward: the approach
    reward toward D = 3 (Z_D = 10, the thesis's invisible D) plus r_m = 2T/3 when the
    mating completes, which ends the episode. T = 3000 (15 s). Thesis initialization
    (as foraging stage one). Success: the mean policy completes from at least 3 of 4
    starts."""

    name = "mate"
    horizon = 3000
    read_qr = True
    starts = ((1.0, 0.0), (1.0, 10.0), (1.0, -20.0), (0.8, 20.0))

    @property
    def layer_class(self):
        return MateLayer

    def stack(self, thetas):
        n = len(thetas)
        params = np.repeat(thetas, 2, axis=0)
        roles = np.tile([MateLayer.SENDER, MateLayer.RECEIVER], n)
        payloads = [encode(Genome(f"robot_{j}", "mate", tuple(float(v) for v in thetas[j // 2]))) for j in range(2 * n)]
        self._mate = MateLayer(params, roles=roles, payload=payloads, angle_unit=self.angle_unit)
        return Stack([Balance(FROZEN_BALANCE), self._mate])

    def bundle_layers(self, theta):
        return [("balance", list(FROZEN_BALANCE), {}), ("mate", list(theta), {"angle_unit": self.angle_unit})]

    def reward(self, world, obs, stack):
        done = self._mate.completed[self.learners]
        return _approach_reward(obs, "red", 3.0, 10.0) + np.where(done, 2 * self.horizon / 3, 0.0), done

    def succeeded(self, out) -> np.ndarray:
        return out["done"]


TASKS = {
    "pendulum": PendulumSwingUp,
    "cartpole": CartPole,
    "balancer": BalancerStandUp,
    "standup": StandUp,
    "forage": Forage,
    "approach": Approach,
    "mate": Mate,
}
