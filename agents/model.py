r"""The spring-bumper wheeled inverted pendulum, derived with casadi by Lagrange's method.

Conventions (SI units, angles in rad)
-------------------------------------
* ``phi``: mean wheel rotation angle, positive when the robot rolls forward
  (axle position ``x = r * phi``, no slip).
* ``theta``: body tilt from the vertical, positive when the body leans forward (its
  centre of mass ahead of the axle). Both angles turn in the same sense, so the motor's
  relative angle (what an encoder on the body measures) is ``phi_i - theta``.
* ``psi`` (yaw model only): heading, positive counter-clockwise seen from above.
* Wheel torque ``T_i`` acts on wheel ``i`` and its reaction ``-T_i`` on the body; a
  positive total torque ``u = T_L + T_R`` accelerates the wheels forward and pitches the
  body backward.

Planar model (state ``x = [phi, phi_dot, theta, theta_dot]``, input ``u = T_L + T_R``)
---------------------------------------------------------------------------------------
Kinetic and potential energy (two wheels, one body)::

    T = 1/2 (2 m_w r^2 + 2 I_w) phi_dot^2
      + 1/2 m_p [ (r phi_dot + l theta_dot cos theta)^2 + (l theta_dot sin theta)^2 ]
      + 1/2 I_p theta_dot^2
    V = m_p g l cos theta + 1/2 k delta^2,     delta = h * max(0, cos theta_0 - cos theta)

``delta`` is the compression of the bumper spring: the point at distance ``h`` along the
body drops by ``h (cos theta_0 - cos theta)`` below where the bumper touches the floor
(``|theta| = theta_0``), so its force is vertical with lever arm ``h sin theta``.

Generalized forces on ``q = [phi, theta]`` (from the virtual work of each force)::

    Q_phi   =  u - 2 b (phi_dot - theta_dot)                    motor + axle friction
    Q_theta = -u + 2 b (phi_dot - theta_dot) - h |sin theta| F_d  reaction + damper
    F_d     = max(c theta_dot sgn theta, -k delta)   while delta > 0, else 0

With ``bumper_friction`` mu > 0 (the arena's robots; 0 in the thesis's model) a touching
bumper also drags on the floor: its contact point moves forward at
``v_f = r phi_dot + h cos(theta) theta_dot`` (and sideways at ``v_s = h sin(theta) psi_dot``
with yaw), and a Coulomb force of size ``mu N``, ``N = k delta + F_d``, opposes that
velocity, regularized as ``-mu N v / sqrt(v_f^2 + v_s^2 + eps^2)`` with eps = 0.01 m/s;
its generalized forces are ``r F_f`` on phi, ``h cos(theta) F_f`` on theta and
``h sin(theta) F_s`` on psi.

The damper force ``c theta_dot`` is the thesis's (Table 3, c = 0.05), signed so that
it always opposes the compression and clipped so that the bumper never pulls the robot
to the floor (a unilateral contact). Euler-Lagrange, ``d/dt dL/dq_dot - dL/dq = Q``
with ``L = T - V``, gives ``M(q) q_ddot = Q + dL/dq - (d^2 L / dq_dot dq) q_dot``; casadi
forms the Hessians and solves the 2x2 (3x3 with yaw) system symbolically:

    M = [[(m_p + 2 m_w) r^2 + 2 I_w,   m_p r l cos theta],
         [m_p r l cos theta,            I_p + m_p l^2   ]]

    M q_ddot = [ Q_phi   + m_p r l theta_dot^2 sin theta                      ]
               [ Q_theta + m_p g l sin theta - k delta h sin theta            ]

Yaw model (state ``[phi, phi_dot, theta, theta_dot, psi, psi_dot, p_x, p_y]``,
input ``[T_L, T_R]``)
-----------------------------------------------------------------------------------
With wheel separation ``d`` each wheel turns ``phi_L,R = phi -+ (d / 2 r) psi``; the
energy adds the wheels' sideways speed ``(d/2) psi_dot``, a wheel's inertia about its
diameter (``I_w / 2``), the body centre's sideways speed ``l sin theta psi_dot`` and the
body's yaw inertia ``I_zz cos^2 theta + (I_p + I_zz) sin^2 theta``. The generalized
forces follow from the relative angles ``phi_i - theta``: ``Q_psi = (d / 2 r)(T_R - T_L)``
minus the axle friction. The position integrates ``p_dot = r phi_dot (cos psi, sin psi)``.
With ``T_L = T_R`` and ``psi_dot = 0`` the yaw model reduces exactly to the planar one.

Motors inside the step (yaw model)
----------------------------------
``functions["motor_step"]`` (``pb_step_motor_yaw``) is one RK4 step whose derivative
holds the wheels' DC motors (:meth:`agents.motor.DCMotor.equations`): its input is the
commands ``c = [c_L, c_R]`` (+-1000, held over the step) and each of the four stages
evaluates ``T_i = tau(c_i, phi_i_dot - theta_dot)`` at that stage's state, so the
back-EMF's damping (the wheel's mechanical time constant is about 6 ms, close to the
5 ms control period) is integrated with the body, not held over the period as a
torque. Its parameter input is the body's row followed by the motor's figures
(:func:`motor_parameter_row`), so its C holds no numbers and is generated ahead with
the model's. The arena (:mod:`arena.world`) and the hardware-in-the-loop robot
(:mod:`hw.hil`) both step with it: one law of body and motors.

Numerics
--------
:func:`derive_balancer` returns a :class:`BalancerModel` whose functions take batches
(``x`` of shape ``(n, nx)``, ``u`` of shape ``(n,)`` or ``(n, 2)``, parameters shared or
one row per robot) and integrate with fixed-step RK4 and substeps. A compiled C path
(casadi's code generator, run ahead by ``python -m agents.kernels.generate`` and built
with the package, see :mod:`agents._compiled`) is used where the package was built with
a C compiler, a numpy replay of casadi's instruction list otherwise; both evaluate the
same expression graph. ``docs/model.md`` compares the result with the printed
equations (2.1)-(2.2).
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace
from typing import NamedTuple

import casadi as ca
import numpy as np

from agents import _compiled, backend
from agents.motor import MOTOR_PARAM_NAMES, DCMotor
from agents.params import PARAM_NAMES, BalancerParams

__all__ = ["BalancerModel", "ClosedLoop", "derive_balancer", "motor_parameter_row", "PLANAR_STATE", "YAW_STATE"]

PLANAR_STATE = ("phi", "phi_dot", "theta", "theta_dot")
#: Speed (m/s) below which the bumper's Coulomb friction is regularized to viscous.
BUMPER_SLIP_EPS_M_S = 0.01

YAW_STATE = ("phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot", "p_x", "p_y")


def _lagrange_rhs(L, q, qd, Q):
    """Accelerations from Euler-Lagrange: M(q) q_ddot = Q + dL/dq - (d2L/dqd dq) qd."""
    grad_qd = ca.gradient(L, qd)
    M = ca.jacobian(grad_qd, qd)
    rhs = Q + ca.gradient(L, q) - ca.jacobian(grad_qd, q) @ qd
    return ca.solve(M, rhs), M


@functools.lru_cache(maxsize=None)
def _symbolic(yaw: bool) -> dict[str, ca.Function]:
    """Derive the model once per variant; parameters stay symbolic inputs."""
    p = ca.SX.sym("p", len(PARAM_NAMES))
    P = dict(zip(PARAM_NAMES, ca.vertsplit(p)))
    m_p, m_w = P["body_mass_kg"], P["wheel_mass_kg"]
    l, r, h = P["com_length_m"], P["wheel_radius_m"], P["bumper_height_m"]
    I_w, I_p, I_zz = P["wheel_inertia_kgm2"], P["body_inertia_kgm2"], P["body_yaw_inertia_kgm2"]
    g, b, k, c = P["gravity_m_s2"], P["axle_friction_nms"], P["spring_n_per_m"], P["damper_ns_per_rad"]
    th0, d = P["bumper_angle_rad"], P["wheel_separation_m"]

    if yaw:
        q = ca.SX.sym("q", 3)
        qd = ca.SX.sym("qd", 3)
        phi, theta, psi = ca.vertsplit(q)
        phid, thetad, psid = ca.vertsplit(qd)
        u = ca.SX.sym("u", 2)
        torques = u  # [T_L, T_R]
    else:
        q = ca.SX.sym("q", 2)
        qd = ca.SX.sym("qd", 2)
        phi, theta = ca.vertsplit(q)
        phid, thetad = ca.vertsplit(qd)
        psi = psid = 0
        u = ca.SX.sym("u", 1)
        torques = ca.vertcat(u / 2, u / 2)  # u = T_L + T_R, split evenly

    # Wheel angles and their rates (left, right).
    half = d / (2 * r)
    wheel_angle = ca.vertcat(phi - half * psi, phi + half * psi)
    wheel_rate = ca.jtimes(wheel_angle, q, qd)

    v = r * phid  # forward speed of the axle centre
    T_wheels = (
        0.5 * m_w * r**2 * ca.sumsqr(wheel_rate)  # translation incl. sideways (d/2) psi_dot
        + 0.5 * I_w * ca.sumsqr(wheel_rate)  # spin
        + 0.5 * (2 * 0.5 * I_w) * psid**2  # each wheel about its diameter: I_w / 2
    )
    T_body = (
        0.5 * m_p * ((v + l * thetad * ca.cos(theta)) ** 2 + (l * thetad * ca.sin(theta)) ** 2)
        + 0.5 * m_p * (l * ca.sin(theta) * psid) ** 2
        + 0.5 * I_p * thetad**2
        + 0.5 * (I_zz * ca.cos(theta) ** 2 + (I_p + I_zz) * ca.sin(theta) ** 2) * psid**2
    )
    delta = h * ca.fmax(0, ca.cos(th0) - ca.cos(theta))  # bumper compression, m
    V = m_p * g * l * ca.cos(theta) + 0.5 * k * delta**2
    L = T_wheels + T_body - V

    # Generalized forces: motor and axle friction act on the relative angles phi_i - theta.
    rel_angle = wheel_angle - theta
    rel_rate = ca.jtimes(rel_angle, q, qd)
    axle = torques - b * rel_rate
    Q = ca.jacobian(rel_angle, q).T @ axle
    # Bumper damper: force c*theta_dot*sgn(theta) along the spring, never pulling.
    f_damp = ca.if_else(delta > 0, ca.fmax(c * thetad * ca.sign(theta), -k * delta), 0)
    # An upward force F at height h cos(theta) does virtual work F * d(h cos theta).
    Q_damp = ca.jacobian(h * ca.cos(theta), q).T * f_damp
    Q = Q + Q_damp
    # Bumper-floor friction: the contact point (h along the body) moves forward at
    # r phi_dot + h cos(theta) theta_dot and sideways at h sin(theta) psi_dot; a
    # regularized Coulomb force mu N v / sqrt(|v|^2 + v_eps^2) opposes that, N the
    # bumper's normal force k delta + F_d. Zero when mu = 0 or the bumper is off the floor.
    mu = P["bumper_friction"]
    normal = ca.if_else(delta > 0, k * delta + f_damp, 0)
    contact_fwd = r * phi + h * ca.sin(theta)  # along the heading, from the start
    v_fwd = ca.jtimes(contact_fwd, q, qd)
    v_side = h * ca.sin(theta) * psid
    scale = -mu * normal / ca.sqrt(v_fwd**2 + v_side**2 + BUMPER_SLIP_EPS_M_S**2)
    Q = Q + ca.jacobian(contact_fwd, q).T * (scale * v_fwd)
    if yaw:
        Q = Q + ca.vertcat(0, 0, h * ca.sin(theta) * scale * v_side)

    qdd, M = _lagrange_rhs(L, q, qd, Q)

    # Express everything in the state vector x (q and qd interleaved as in the state).
    xs = ca.SX.sym("x", 8 if yaw else 4)
    if yaw:
        xdot = ca.vertcat(phid, qdd[0], thetad, qdd[1], psid, qdd[2], v * ca.cos(psi), v * ca.sin(psi))
        subs_from = ca.vertcat(q, qd)
        subs_to = ca.vertcat(xs[0], xs[2], xs[4], xs[1], xs[3], xs[5])
    else:
        xdot = ca.vertcat(phid, qdd[0], thetad, qdd[1])
        subs_from = ca.vertcat(q, qd)
        subs_to = ca.vertcat(xs[0], xs[2], xs[1], xs[3])

    (xdot_x, energy_x) = ca.substitute([xdot, T_wheels + T_body + V], [subs_from], [subs_to])
    tag = "yaw" if yaw else "planar"
    f = ca.Function(f"pb_f_{tag}", [xs, u, p], [xdot_x], ["x", "u", "p"], ["xdot"])
    energy = ca.Function(f"pb_energy_{tag}", [xs, p], [energy_x], ["x", "p"], ["energy"])

    # One RK4 step of length dt (the caller repeats it for substeps).
    dt = ca.SX.sym("dt")
    k1 = f(xs, u, p)
    k2 = f(xs + dt / 2 * k1, u, p)
    k3 = f(xs + dt / 2 * k2, u, p)
    k4 = f(xs + dt * k3, u, p)
    x_next = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function(f"pb_step_{tag}", [xs, u, p, dt], [x_next], ["x", "u", "p", "dt"], ["x_next"])
    out = {"f": f, "energy": energy, "step": step}
    if yaw:
        out["motor_step"] = _motor_step(f, d / (2 * r), p)
    return out


def _motor_step(f: ca.Function, half, p) -> ca.Function:
    """One RK4 step of the body with its motors inside the derivative (module docstring,
    "Motors inside the step"): ``(x, u, p, dt) -> x_next`` (the inputs named as the
    other steps'), ``u = [c_L, c_R]`` the commands (+-1000), ``p`` the body's parameter
    row followed by the motor's figures (:data:`agents.motor.MOTOR_PARAM_NAMES`). ``half`` (``d / 2r``) is an
    expression of ``p``, the body's parameters, which are the first entries of
    ``p_motor``."""
    xs, c, dt = ca.SX.sym("x", 8), ca.SX.sym("c", 2), ca.SX.sym("dt")
    pm = ca.SX.sym("p_motor", len(PARAM_NAMES) + len(MOTOR_PARAM_NAMES))
    body = pm[: len(PARAM_NAMES)]
    figures = SimpleNamespace(**dict(zip(MOTOR_PARAM_NAMES, ca.vertsplit(pm[len(PARAM_NAMES) :]))))
    half = ca.substitute(half, p, body)
    law = DCMotor().equations

    def rhs(s):
        rel = s[1] - s[3]  # the wheels' speed relative to the body: (phi_dot - theta_dot) -+ half psi_dot
        tau_l = law(c[0], rel - half * s[5], ca.fmin, ca.fmax, figures)[0]
        tau_r = law(c[1], rel + half * s[5], ca.fmin, ca.fmax, figures)[0]
        return f(s, ca.vertcat(tau_l, tau_r), body)

    k1 = rhs(xs)
    k2 = rhs(xs + dt / 2 * k1)
    k3 = rhs(xs + dt / 2 * k2)
    k4 = rhs(xs + dt * k3)
    x_next = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("pb_step_motor_yaw", [xs, c, pm, dt], [x_next], ["x", "u", "p", "dt"], ["x_next"])


def motor_parameter_row(params: BalancerParams, motor) -> np.ndarray:
    """The ``p_motor`` row (1, n) of the motor step: ``params``'s vector, then ``motor``'s
    (:class:`agents.motor.MotorParams`) figures."""
    return np.asarray([list(params.vector()) + motor.vector()], dtype=float)


class ClosedLoop(NamedTuple):
    """What :meth:`BalancerModel.closed_loop` returns."""

    returns: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    memory: np.ndarray
    rejected: np.ndarray


class BalancerModel:
    """A derived balancer model bound to default parameters.

    Methods take batches: ``x`` of shape ``(n, nx)`` (or ``(nx,)`` for one robot),
    ``u`` of shape ``(n,)`` (planar) or ``(n, 2)`` (yaw: ``[T_L, T_R]``) in N m, and
    optionally ``p``, parameter rows of shape ``(n, len(PARAM_NAMES))`` (default: this
    model's ``params``, shared by the batch). Results are numpy arrays.
    """

    def __init__(self, params: BalancerParams, yaw: bool = False) -> None:
        self.params = params
        self.yaw = bool(yaw)
        self.functions = _symbolic(self.yaw)
        self.nx = 8 if self.yaw else 4
        self.nu = 2 if self.yaw else 1
        self.state_names = YAW_STATE if self.yaw else PLANAR_STATE
        self._p = np.asarray(params.vector(), dtype=float)
        self._backend = _compiled.backend(self.functions)
        self._loops: dict[int, tuple] = {}

    def __reduce__(self):
        # Rebuilt in the receiving process with the same backend (the library is loaded
        # there, not copied).
        return (_rebuild, (self.params, self.yaw, self._backend.name))

    @property
    def backend_name(self) -> str:
        """``"compiled"`` (the C built with the package) or ``"numpy"`` (not built)."""
        return self._backend.name

    def param_rows(self, params: list[BalancerParams] | BalancerParams) -> np.ndarray:
        """Parameter rows for a batch of robots with different parameters."""
        if isinstance(params, BalancerParams):
            params = [params]
        return np.array([pp.vector() for pp in params], dtype=float)

    # -- argument handling -------------------------------------------------
    def _x(self, x) -> tuple[np.ndarray, bool]:
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.shape[1] != self.nx:
            raise ValueError(f"x must have shape (n, {self.nx}), got {x.shape}")
        return np.ascontiguousarray(x), single

    def _u(self, u, n: int) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if self.nu == 1:
            u = u.reshape(-1, 1) if u.ndim <= 1 else u
        u = np.ascontiguousarray(np.broadcast_to(u, (n, self.nu)))
        return u

    def _pp(self, p, n: int) -> np.ndarray:
        if p is None:
            return self._p.reshape(1, -1)
        p = np.atleast_2d(np.asarray(p, dtype=float))
        if p.shape[1] != len(PARAM_NAMES) or p.shape[0] not in (1, n):
            raise ValueError(f"p must have shape (1 or {n}, {len(PARAM_NAMES)}), got {p.shape}")
        return np.ascontiguousarray(p)

    # -- numerical functions ------------------------------------------------
    def f(self, x, u, p=None) -> np.ndarray:
        """State derivative x_dot = f(x, u) for a batch."""
        x, single = self._x(x)
        out = self._backend.call("f", x, self._u(u, len(x)), self._pp(p, len(x)))
        return out[0] if single else out

    def energy(self, x, p=None) -> np.ndarray:
        """Mechanical energy T + V in J (gravity from the axle height, spring potential)."""
        x, single = self._x(x)
        out = self._backend.call("energy", x, None, self._pp(p, len(x)))[:, 0]
        return out[0] if single else out

    def step(self, x, u, dt_s: float, substeps: int = 1, p=None) -> np.ndarray:
        """Advance the batch by ``dt_s`` seconds with ``substeps`` RK4 steps, u held."""
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        x, single = self._x(x)
        out = self._backend.step(x, self._u(u, len(x)), self._pp(p, len(x)), dt_s / substeps, int(substeps))
        return out[0] if single else out

    def closed_loop(self, controller: ca.Function, x0, c0, theta, noise, dt_s: float, substeps: int = 1, p=None):
        """Run a whole closed loop in one backend call (compiled C, or numpy replay).

        ``controller`` is a casadi ``Function`` ``(x, noise, c, theta) -> (u, c_next, r)``:
        each control period it sees the true state ``x`` and that period's row of
        ``noise`` (its own observation model), its memory ``c`` and its parameters
        ``theta``, and returns the held input ``u``, the next memory and a reward ``r``.
        Shapes: ``x0`` (n, nx), ``c0`` (n, nc), ``theta`` (n, nth), ``noise`` (n, T, nn).
        Returns a :class:`ClosedLoop`: ``returns`` (n,), ``states`` (n, T, nx) after each
        period, ``inputs`` (n, T, nu), the final ``memory`` (n, nc) and ``rejected`` (n,),
        how many periods a row kept its state because the step was not finite (a state
        that turns non-finite is not taken: the robot keeps its last finite state).
        The model's step runs as generated C, the controller too when it is one of
        ``agents/kernels/controllers.c`` (the balancer task's), else in the compiled
        interpreter of its instruction list (:mod:`agents._compiled`), all in one call.
        """
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        sizes = [controller.nnz_in(k) for k in range(controller.n_in())]
        if len(sizes) != 4 or controller.n_out() != 3 or sizes[0] != self.nx or controller.nnz_out(0) != self.nu:
            raise ValueError(f"controller must map (x[{self.nx}], noise, c, theta) to (u[{self.nu}], c_next, r)")
        x0 = np.ascontiguousarray(np.atleast_2d(np.asarray(x0, dtype=float)))
        n = len(x0)
        noise = np.asarray(noise, dtype=float)
        c0 = np.asarray(c0, dtype=float).reshape(n, sizes[2])
        theta = np.asarray(theta, dtype=float).reshape(n, sizes[3])
        if x0.shape[1] != self.nx or noise.ndim != 3 or noise.shape[0] != n or noise.shape[2] != sizes[1]:
            raise ValueError(f"x0 must be (n, {self.nx}) and noise (n, T, {sizes[1]}); got {x0.shape}, {noise.shape}")
        be = self.loop_backend(controller)
        return ClosedLoop(*be.closed_loop(x0, c0, theta, noise, self._pp(p, n), dt_s / substeps, int(substeps)))

    def loop_backend(self, controller: ca.Function, step: str = "step"):
        """The backend that runs ``controller``'s closed loop (built once per controller).
        Its ``closed_loop(x0, c0, theta, noise, p, h, substeps)`` takes contiguous float
        arrays as :meth:`closed_loop` documents, without checks: for callers in a hot loop
        that validated their arrays once. ``step``: the step between the controller's
        calls, ``"step"`` (torques held over the period) or, for the yaw model,
        ``"motor_step"`` (the controller gives the motor commands, the motors are
        evaluated inside the RK4 stages; ``p`` is then :func:`motor_parameter_row`'s)."""
        key = (id(controller), step)
        if key not in self._loops:
            fns = {**self.functions, "step": self.functions[step], "loop": controller}
            self._loops[key] = (controller, fns, _compiled.backend(fns, self._backend.name))
        return self._loops[key][2]

    def linearize(self, x0=None, u0=None, p=None) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians (A, B) of f at (x0, u0), default the upright equilibrium, u = 0."""
        fn = self.functions["f"]
        xs, us, ps = fn.sx_in()
        jac = ca.Function(
            "pb_linearize", [xs, us, ps], [ca.jacobian(fn(xs, us, ps), xs), ca.jacobian(fn(xs, us, ps), us)]
        )
        x0 = np.zeros(self.nx) if x0 is None else np.asarray(x0, dtype=float)
        u0 = np.zeros(self.nu) if u0 is None else np.asarray(u0, dtype=float).reshape(self.nu)
        p0 = self._p if p is None else np.asarray(p, dtype=float)
        A, B = jac(x0, u0, p0)
        return np.array(A), np.array(B)


def custom_step_backend(step: ca.Function):
    """A batched backend (compiled: the interpreter of its instruction list in
    ``agents/kernels/integrate.c``; or numpy replay) for a step function with the
    model's signature ``(x, u, p, h) -> x_next`` (one RK4 step of the yaw or planar
    state), with the same bumper-crossing split as the model's own step: for callers
    that put more physics inside the derivative (the HIL robot's motors,
    :mod:`hw.hil`). ``backend.step(x, u, p, h, substeps)`` on ``(n, .)`` arrays."""
    key = ("custom", step.name(), str(step))
    if key not in _CUSTOM:
        functions = {"step": step}
        _CUSTOM[key] = (functions, _compiled.backend(functions))
    return _CUSTOM[key][1]


_CUSTOM: dict = {}


def _rebuild(params: BalancerParams, yaw: bool, backend_name: str) -> BalancerModel:
    with backend.use(backend_name):
        return BalancerModel(params, yaw)


def derive_balancer(params: BalancerParams | None = None, yaw: bool = False) -> BalancerModel:
    """Derive the balancer's equations of motion with casadi and bind ``params``.

    ``yaw=False`` gives the planar model of the thesis (state ``[phi, phi_dot, theta,
    theta_dot]``, input ``u = T_L + T_R``); ``yaw=True`` the two-wheel model with
    heading and position used by the arena (inputs ``[T_L, T_R]``). The backend is
    :mod:`agents.backend`'s choice when the model is built.
    """
    return BalancerModel(params if params is not None else BalancerParams(), yaw=yaw)
