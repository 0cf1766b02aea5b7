r"""Reference scales of every layer parameter, computed from a robot and its motor.

:func:`scales` takes a :class:`agents.params.BalancerParams` and an
:class:`agents.motor.MotorParams` and returns, for every layer of
:data:`behaviours.layers.LAYERS` and in the order of its ``names``, each parameter's
**scale** (a positive size: what a working value of it is in magnitude), its **sign**
(+1 or -1 where the robot fixes it, 0 where the task or the learning does) and whether
it is **positive by nature** once its sign is applied (a log-scale candidate). No
learning result enters; the rules are written here and in docs/scales.md. Units are the
contract's (``angle_unit = "rad"``): commands (cmd, +-MAX_COMMAND), rad, rad/s, dm, m.

Notation: ``r`` the wheel radius, ``d`` the wheel separation, ``tau_s`` the stall
torque and ``w_0`` the no-load speed of one wheel, ``C = MAX_COMMAND = 1000``. Both
wheels get the same command ``c``; below the torque limit the motor gives the planar
model's input ``u = T_L + T_R = 2 tau_s (c / C - (phi_dot - theta_dot) / w_0)``
(:mod:`agents.motor`). Linearized (:meth:`agents.model.BalancerModel.linearize`,
``x' = A x + B u``) with the motor folded in::

    x' = F x + G c,    F = A - B (2 tau_s / w_0) [0, 1, 0, -1],    G = B 2 tau_s / C

and reduced to ``[phi_dot, theta, theta_dot]`` (no column of ``A`` depends on ``phi``).

1. **Balance gains** ``k_th, k_thd, k_phid`` (balance; per wheel ``_L``, ``_R`` in
   approach, forage and mate; avoid's balance part): the continuous LQR of ``(F, G)``
   linearized upright, ``Q = diag(0.1, 1, 0.1)`` on ``[phi_dot, theta, theta_dot]`` and
   ``R = 1e-5`` on the command, ``c = -K x`` (:func:`agents.control.lqr`). The layers'
   law is ``c = k_th theta + k_thd theta_dot + k_phid phi_dot``, so ``k = -K``: scale
   ``|k|``, sign ``sgn k``, positive by nature. This is how
   :data:`arena.scenario.FROZEN_BALANCE` was found (docs/behaviours.md): on the arena
   robot it gives 7694.3, 924.4, 208.1. (The LQR's ``phi_dot`` is the model's wheel
   speed; the layers feed back the encoders' ``phi_dot - theta_dot``, so on the robot
   the law acts as the LQR with ``k_thd - k_phid``; kept, as FROZEN_BALANCE has it.)
2. **CPG frequency** ``omega``: the bumper bounce. The resting contact ``theta_r`` is
   where the model at rest with ``c = 0`` has ``theta_ddot = 0`` on the bumper
   (``theta_0 < theta_r < pi / 2``); the model is linearized there with the bumper's
   floor friction taken as sliding (``bumper_friction = 0`` in the linearization:
   linearized at zero slip speed its regularization is a viscous damper of
   ``mu N / eps`` that hides the bounce; a Coulomb force of constant size adds no
   stiffness or inertia). The bounce is the complex pair ``lambda_b`` of that ``F_b``;
   scale ``omega_b = |lambda_b|`` (its natural frequency), positive by nature.
3. **CPG gain** ``beta``: with ``H(s) = e_theta_dot' (s I - F_b)^{-1} G_b`` the lying
   body's rate per command, a full command at the bounce frequency makes the body rate
   ``theta_dot_full = C |H(j omega_b)|`` on the bumper; ``beta`` is the gain at which
   that body rate drives the CPG state ``x_c' = omega y_c + beta theta_dot`` as fast as a
   full command oscillating at ``omega_b`` moves (``beta theta_dot_full = C omega_b``)::

       beta_s = C omega_b / theta_dot_full = omega_b / |H(j omega_b)|

   (the CPG's integrator gain ``beta / omega`` times the body's gain is 1 at the bounce
   frequency). Sign +1, positive by nature. The CPG's output depends on the sign of
   ``omega beta`` only (``(omega, beta) -> (-omega, -beta)`` gives the same ``y_c``), so
   ``beta > 0`` and **omega carries the sign**: the one for which the linear loop of the
   lying body and the CPG at ``(+-omega_b, beta_s)`` (``c = -y_c``, the layers' motor
   convention) grows faster; its growth rates are returned (``growth_per_s``).
4. **The goal layers' offset and cue gains** (approach, forage, mate, avoid's ``ref``).
   The balance loop reads a constant command offset as a wheel-speed setpoint
   ``phi_dot* = -ref / k_phid``; the goal speed is a tenth of the no-load speed
   (``phi_dot* = w_0 / 10``: the balance keeps nine tenths of the motor's speed range).
   The command scale of the goal terms is then ``c_g = k_phid w_0 / 10``:

   * ``ref``: scale ``c_g``, sign -1 (a negative offset drives forward);
   * ``k_c`` on the steering cue (``c_x``, or forage's ``delta``; both in [-0.3, 0.3],
     :mod:`agents.perception`): scale ``c_g / 0.3``, so a target at the edge of the
     view steers by the forward offset (the inner wheel stops); sign 0 (the pair steers
     with opposite signs; which is the task's geometry);
   * ``k_d`` on ``D - d_target``: scale ``c_g / 10 dm`` (the distance cue's visible span,
     0-10 dm: thesis §3.4.3.2, §4.2), so the far edge asks for the forward offset;
     sign -1: a target farther than ``d_target`` drives the robot forward (the law is
     ``u = -(... + k_d (D - d_target))`` and a positive command is forward).
5. **Avoid** (the rules of behaviours/layers/avoid.py, computed): ``ref`` as in 4 (the
   approach speed ``v = |ref| / k_phid r``), the activation distance ``d_act`` the
   contract's option default, ``k_brake = |ref| / (d_act - r_min)`` (the brake cancels
   the offset when the front reads ``r_min``); the turn: covering ``d_act`` at ``v``
   takes ``T = d_act / v``, turning ``pi / 2`` in ``T`` takes ``psi_dot = pi / (2 T)``, a
   wheel-speed difference ``psi_dot d / r``, a command difference
   ``Delta c = psi_dot d / r C / w_0`` (unloaded), ``+-Delta c / 2`` per wheel at a range
   difference ``d_act / 2``: ``k_turn = Delta c / d_act``; ``k_spin = k_turn``. Signs +1,
   positive by nature.

The figures behind the numbers (resting angle, bounce eigenvalue, ``theta_dot_full``,
loop growth rates, ``c_g``) are in :attr:`Scales.figures`.

The laws are also functions, for chapter 3's simulated balancer
(:mod:`arena.classic.balancer`, torque input): :func:`feedback_gains` (rule 1's
``k = -K``), :func:`bounce` (rules 2 and 3 with a motor, or with the model's own torque
input), :func:`from_rules` (``eta0 = a sign scale``, ``sigma0 = b scale``), and
:func:`gradient_rate` for the gradient methods' learning rates through the same scales:
in ``z = theta / sigma0`` with returns per return scale ``R_s`` a step is
``rate dR/dz``, so ``alpha = rate sigma0^2 / R_s`` (:data:`PGPE_RATES`, :data:`FD_RATE`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import scipy.optimize

from agents.command import MAX_COMMAND
from agents.control import lqr
from agents.model import derive_balancer
from agents.motor import MotorParams
from agents.observation import RANGE_MIN_M
from agents.params import ARENA_ROBOT, BalancerParams
from behaviours.layers import LAYERS

__all__ = ["scales", "Scales", "initialization", "with_balance_below", "from_rules", "bounce", "feedback_gains", "gradient_rate", "PGPE_RATES", "FD_RATE"]

#: the LQR weights on [phi_dot, theta, theta_dot] and on the command (FROZEN_BALANCE's)
LQR_Q = (0.1, 1.0, 0.1)
LQR_R = 1e-5
#: the goal speed as a fraction of the wheel's no-load speed
GOAL_SPEED_FRACTION = 0.1
#: the steering cues' half range: c_x and delta lie in [-0.3, 0.3] (agents.perception)
CUE_RANGE = 0.3
#: the distance cue's visible span, dm (thesis §3.4.3.2: 1..10 dm; §4.2: 0..10 dm)
D_SPAN_DM = 10.0

_REDUCED = [1, 2, 3]  # phi_dot, theta, theta_dot of the planar state


@dataclass(frozen=True)
class Scales:
    """What :func:`scales` returns: per layer name, tuples in the order of the
    contract's ``LAYERS[name].names``: ``scale`` (floats > 0), ``sign`` (+1, -1, or 0
    where the robot does not fix it), ``positive`` (positive by nature once the sign is
    applied: log-scale candidates); ``figures``, the robot's numbers behind them."""

    scale: MappingProxyType
    sign: MappingProxyType
    positive: MappingProxyType
    figures: MappingProxyType

    def signed(self, name: str) -> tuple:
        """``sign * scale`` of layer ``name`` (0 where the sign is free)."""
        return tuple(s * v for s, v in zip(self.sign[name], self.scale[name]))


def _folded(model, x0, motor: MotorParams | None) -> tuple[np.ndarray, np.ndarray]:
    """``(F, G)`` on ``[phi_dot, theta, theta_dot]``: the planar model linearized at
    ``x0`` with the motor folded in, input the command of both wheels; with ``motor``
    None the model's own input, the total wheel torque in N m (``F = A``, ``G = B``)."""
    A, B = model.linearize(x0, [0.0])
    if np.any(A[:, 0] != 0.0):
        raise ValueError("the linearized model depends on phi: it cannot be reduced to [phi_dot, theta, theta_dot]")
    if motor is None:
        return A[np.ix_(_REDUCED, _REDUCED)], B[_REDUCED, 0]
    F = A - B @ ((2.0 * motor.stall_torque_nm / motor.no_load_speed_rad_s) * np.array([[0.0, 1.0, 0.0, -1.0]]))
    G = B[:, 0] * (2.0 * motor.stall_torque_nm / MAX_COMMAND)
    return F[np.ix_(_REDUCED, _REDUCED)], G[_REDUCED]


def feedback_gains(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """Rule 1's law: the gains ``k = -K`` of the continuous LQR of ``(A, B)`` with
    weights ``Q``, ``R`` (:func:`agents.control.lqr`, ``u = -K x``), for a law written
    ``u = k . x``; their scales are ``|k|`` and signs ``sgn k``. Returns ``(k, E)``,
    ``E`` the LQR's closed-loop eigenvalues."""
    K, _, E = lqr(A, np.asarray(B, dtype=float).reshape(len(A), 1), Q, R)
    return -K[0], E


def _resting_angle(model, robot: BalancerParams) -> float:
    """The tilt where the robot rests on its (forward) bumper with the motors off."""

    def accel(th: float) -> float:
        return float(model.f(np.array([0.0, 0.0, th, 0.0]), 0.0)[3])

    lo, hi = robot.bumper_angle_rad + 1e-9, math.pi / 2 - 1e-9
    if not (accel(lo) > 0.0 > accel(hi)):
        raise ValueError("the bumper does not hold the robot before it lies flat (no resting contact below 90 deg)")
    return float(scipy.optimize.brentq(accel, lo, hi, xtol=1e-14))


def _loop_growth(F: np.ndarray, G: np.ndarray, omega: float, beta: float) -> float:
    """The largest real part of the eigenvalues of the lying body with the CPG
    ``x_c' = omega y_c + beta theta_dot``, ``y_c' = -omega x_c``, command ``-y_c``."""
    M = np.zeros((5, 5))
    M[:3, :3] = F
    M[:3, 4] = -G
    M[3, 4], M[3, 2], M[4, 3] = omega, beta, -omega
    return float(np.linalg.eigvals(M).real.max())


def bounce(robot: BalancerParams, motor: MotorParams | None, full_input: float) -> MappingProxyType:
    """Rules 2 and 3: the bumper bounce of ``robot`` and the CPG's scales. ``motor``
    given: the input is the command of both wheels with the motor folded in
    (``full_input`` = MAX_COMMAND); None: the model's own input, the total wheel torque
    (``full_input`` its limit, N m). Returns the resting contact ``resting_angle_rad``,
    ``bounce_eigenvalue``, ``bounce_rad_s`` (omega_b, omega's scale),
    ``bounce_rate_full_input_rad_s`` (the body rate of a full input at omega_b), ``beta``
    (beta_s = full_input omega_b / that rate, beta's scale, in input units per rad),
    ``growth_per_s`` (the lying loop's growth with +-omega_b) and ``omega_sign``, and
    ``lying_eigenvalues`` (the lying body's own, no input)."""
    lying = derive_balancer(robot.replace(bumper_friction=0.0))
    theta_r = _resting_angle(lying, robot)
    Fb, Gb = _folded(lying, np.array([0.0, 0.0, theta_r, 0.0]), motor)
    eig = np.linalg.eigvals(Fb)
    pair = eig[eig.imag > 0]
    if len(pair) != 1:
        raise ValueError(f"the robot does not bounce on its bumper: eigenvalues {np.round(eig, 3)} have no complex pair")
    eigenvalue = complex(pair[0])
    omega_b = abs(eigenvalue)
    H = np.linalg.solve(1j * omega_b * np.eye(3) - Fb, Gb)[2]  # theta_dot per unit input
    rate_full = float(full_input * abs(H))
    beta = full_input * omega_b / rate_full
    growth = {s: _loop_growth(Fb, Gb, s * omega_b, beta) for s in (1, -1)}
    return MappingProxyType(
        {
            "resting_angle_rad": theta_r,
            "bounce_eigenvalue": eigenvalue,
            "bounce_rad_s": omega_b,
            "bounce_rate_full_input_rad_s": rate_full,
            "beta": beta,
            "growth_per_s": MappingProxyType({"+omega": growth[1], "-omega": growth[-1]}),
            "omega_sign": 1 if growth[1] > growth[-1] else -1,
            "lying_eigenvalues": tuple(complex(e) for e in eig),
        }
    )


def _per_wheel(name: str) -> str:
    return name[:-2] if name.endswith(("_L", "_R")) else name


def scales(robot: BalancerParams = ARENA_ROBOT, motor: MotorParams | None = None) -> Scales:
    """The reference scales, signs and positivity of every layer parameter of
    :data:`behaviours.layers.LAYERS` for ``robot`` driven by ``motor`` (module
    docstring for the rules). A ValueError says which rule the robot defeats (no
    stabilizing LQR, no resting contact, no bounce)."""
    motor = MotorParams() if motor is None else motor
    w0, C = motor.no_load_speed_rad_s, MAX_COMMAND

    # 1. balance gains: LQR upright with the motor folded in
    F, G = _folded(derive_balancer(robot), np.zeros(4), motor)
    k, E = feedback_gains(F, G, np.diag(LQR_Q), np.array([[LQR_R]]))
    k_phid, k_th, k_thd = k.tolist()
    gains = {"k_th": k_th, "k_thd": k_thd, "k_phid": k_phid}

    # 2, 3. the bounce on the bumper and the CPG
    b = bounce(robot, motor, C)
    omega_b, beta, omega_sign = b["bounce_rad_s"], b["beta"], b["omega_sign"]

    # 4, 5. the goal terms and avoid's rules
    phid_goal = GOAL_SPEED_FRACTION * w0
    c_g = abs(k_phid) * phid_goal
    d_act = LAYERS["avoid"].defaults["d_act_m"]
    v_goal = c_g / abs(k_phid) * robot.wheel_radius_m
    psi_dot = (math.pi / 2) / (d_act / v_goal)
    k_turn = psi_dot * robot.wheel_separation_m / robot.wheel_radius_m * C / w0 / d_act
    rules = {
        **{g: (abs(v), 1 if v > 0 else -1, True) for g, v in gains.items()},
        "omega": (omega_b, omega_sign, True),
        "beta": (beta, 1, True),
        "ref": (c_g, -1, False),
        "k_c": (c_g / CUE_RANGE, 0, False),
        "k_d": (c_g / D_SPAN_DM, -1, False),
        "k_brake": (c_g / (d_act - RANGE_MIN_M), 1, True),
        "k_turn": (k_turn, 1, True),
        "k_spin": (k_turn, 1, True),
    }
    out = {"scale": {}, "sign": {}, "positive": {}}
    for name, layer in LAYERS.items():
        rows = []
        for p in layer.names:
            base = _per_wheel(p)
            if base not in rules:
                raise KeyError(f"no scale rule for parameter {p!r} of layer {name!r} (rules: {', '.join(rules)})")
            rows.append(rules[base])
        for j, key in enumerate(("scale", "sign", "positive")):
            out[key][name] = tuple(row[j] for row in rows)
    figures = {
        "lqr_closed_loop_eigenvalues": tuple(complex(e) for e in E),
        "resting_angle_rad": b["resting_angle_rad"],
        "bounce_eigenvalue": b["bounce_eigenvalue"],
        "bounce_rad_s": omega_b,
        "bounce_rate_full_command_rad_s": b["bounce_rate_full_input_rad_s"],
        "growth_per_s": b["growth_per_s"],
        "goal_wheel_speed_rad_s": phid_goal,
        "goal_speed_m_s": v_goal,
        "goal_command": c_g,
        "d_act_m": d_act,
    }
    return Scales(*(MappingProxyType(out[k]) for k in ("scale", "sign", "positive")), MappingProxyType(figures))


def initialization(name: str, robot: BalancerParams = ARENA_ROBOT, motor: MotorParams | None = None) -> tuple:
    """``(eta0, sigma0)`` of the layer ``name`` from ``robot`` and ``motor``: its spec's
    rule per parameter (:attr:`behaviours.contract.LayerSpec.robot_init`, in reference
    scales) times the robot's signed scales (mean) and scales (spread). A ValueError
    names a parameter whose rule gives it a mean where the robot leaves its sign free."""
    spec = LAYERS[name]
    s = scales(robot, motor)
    rel_mean, rel_sigma = spec.robot_init
    for p, a, sign in zip(spec.params, rel_mean, s.sign[name]):
        if a != 0.0 and sign == 0:
            raise ValueError(f"the {name} layer's {p.name}: its robot rule sets a mean, and the robot leaves its sign free")
    return from_rules(rel_mean, rel_sigma, s.scale[name], s.sign[name])


def with_balance_below(name: str, params, balance) -> tuple:
    """The layer ``name``'s ``params`` with its balance genes (``k_th``, ``k_thd``,
    ``k_phid``, per wheel where it has them, ``omega``, ``beta``) taken from ``balance``,
    the five parameters of the balance layer below it in its stack; its other genes as
    given. The thesis's procedure: its approach layer's eta0 is its stand-up result in
    those places ([250, 1000, -9, ..., -6, 17] beside {248.66, 1007.23, -8.51, -5.85,
    17.15}, §3.4.3), so a goal layer starts able to stand up and balance as the layer
    below does, and learns its goal (docs/scales.md)."""
    names = LAYERS[name].names
    from_balance = dict(zip(LAYERS["balance"].names, balance))
    if len(params) != len(names) or len(from_balance) != len(balance):
        raise ValueError(f"with_balance_below: {len(params)} params for the {name} layer's {len(names)}, {len(balance)} balance params")
    return tuple(float(from_balance.get(_per_wheel(n), v)) for n, v in zip(names, params))


def from_rules(rel_mean, rel_sigma, scale, sign) -> tuple:
    """``(eta0, sigma0)`` from per-parameter rules ``(a, b)`` in reference scales:
    ``eta0 = a sign scale``, ``sigma0 = b scale`` (the one law of every robot
    initialization: the layers' and chapter 3's balancer task's)."""
    eta0 = tuple(a * g * v + 0.0 for a, g, v in zip(rel_mean, sign, scale))  # + 0.0: no -0.0
    sigma0 = tuple(b * v for b, v in zip(rel_sigma, scale))
    return eta0, sigma0


#: the gradient methods' learning rates in normalized coordinates ``z = theta / sigma0``
#: with returns in units of the task's return scale (the most an episode returns): the
#: thesis's chapter-3 PGPE rates at sigma0 = 1 with returns up to T = 1000 (alpha_eta
#: 1e-3, alpha_sigma 1e-4, thesis §3.3.2) are 1 and 0.1 there
PGPE_RATES = (1.0, 0.1)
#: finite differences' rate in the same coordinates: its least-squares gradient estimates
#: the same dR/dtheta as PGPE's mean gradient (on a linear return both step alpha dR/dtheta),
#: so the same dimensionless rate as PGPE's mean
FD_RATE = 1.0


def gradient_rate(rate: float, sigma0, return_scale: float) -> np.ndarray:
    """A learning rate per coordinate from its dimensionless ``rate``: a gradient ascent
    step ``alpha dR/dtheta`` is ``rate (dR / R_s) / (dz)`` in ``z = theta / sigma0``,
    so ``alpha = rate sigma0^2 / R_s`` (``R_s = return_scale``)."""
    if not return_scale > 0:
        raise ValueError(f"return_scale must be > 0, got {return_scale!r}")
    return rate * np.asarray(sigma0, dtype=float) ** 2 / return_scale
