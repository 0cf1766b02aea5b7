r"""Stand-up controllers: stabilizer, destabilizers, the CPG oscillator, the switch.

Every controller is batch-capable: it acts on states ``x`` of shape ``(n, 4)`` ordered
``[phi, phi_dot, theta, theta_dot]`` (the planar model's, :mod:`agents.model`) and
returns the total wheel torque ``u = T_L + T_R`` in N m, shape ``(n,)``. Parameters
(gains, thresholds, amplitudes, frequencies) may be scalars or arrays of length ``n``,
one per robot, so a batch can hold a whole parameter sweep or a population of sampled
policies. Controllers with memory (the CPG) have ``reset(n)``; all have
``__call__(t_s, x)``. Arithmetic is element-wise (no matrix products), so a robot's
command does not depend on which batch it is in.

Thesis §2.3.2 and eq. (3.14), in this package's sign convention (a positive ``u``
accelerates the wheels forward and pitches the body backward, as in the thesis's
printed linearization):

* stabilizer ``u_S = -K x`` (:class:`LinearStabilizer`), ``K`` from :func:`agents.lqr`;
* energy pumping ``u_D = T_max sgn(theta_dot)`` (:class:`EnergyPumping`);
* square wave ``u_D = s T_max sgn(sin 2 pi f t)`` and sine wave
  ``u_D = s T_max sin 2 pi f t`` (:class:`SquareWave`, :class:`SineWave`).

  The thesis's convention turns torque and wheel angle counter-clockwise and the body
  clockwise, ours turns all three the same way, so ``u_ours = -u_thesis``: the thesis's
  energy pumping ``+T_max sgn(theta_dot)`` is ``sign = -1`` here, and its preferred
  *negative* waves ``-T_max sin 2 pi f t`` are ``sign = +1`` here (the defaults);
* CPG destabilizer (3.14) ``x_c' = omega y_c + beta theta_dot``, ``y_c' = -omega x_c``,
  ``u = y_c`` (:class:`CPGOscillator`), stepped with the exact zero-order-hold solution
  for ``theta_dot`` held over one control period ``dt``:
  ``x_c <- x_c cos(w dt) + y_c sin(w dt) + a sin(w dt)/w``,
  ``y_c <- -x_c sin(w dt) + y_c cos(w dt) - a (1 - cos(w dt))/w`` with ``a = beta theta_dot``
  (finite as ``omega -> 0``). The law is written once, :class:`behaviours.contract.CPG`
  (pure Python, the phone's too); :class:`CPGOscillator` is it on numpy arrays;
* switching rule (:class:`SwitchingController`): ``u = u_S`` if ``|theta| < inner``,
  ``u_D`` if ``|theta| > outer``, else 0; chapter 2 uses inner 12 deg, outer 40 deg,
  chapter 3 one threshold ``theta_thre`` for both;
* saturation ``|u| <= T_max`` (:func:`saturate`).

:func:`cpg_switching_sx` is chapter 3's whole switching policy (linear feedback inside
``theta_thre``, the CPG outside, saturation) as one casadi expression, which
:meth:`agents.model.BalancerModel.closed_loop` runs with the model (as C generated
ahead, ``agents/kernels/controllers.c``, or interpreted) so an episode runs without
Python in the loop. It computes what ``SwitchingController(
LinearStabilizer(-k), CPGOscillator(omega, -beta, dt), T_max, thre, thre)`` computes
(tested to 1e-12). Its step is :func:`behaviours.contract.cpg_step` on casadi expressions;
its coefficients are the same ones written with casadi's ``if_else`` for ``omega -> 0``
(tested equal to the pure-Python CPG to 1e-12).
"""

from __future__ import annotations

import math

import numpy as np

from behaviours.contract import CPG, cpg_step

__all__ = [
    "saturate",
    "LinearStabilizer",
    "EnergyPumping",
    "SquareWave",
    "SineWave",
    "CPGOscillator",
    "SwitchingController",
    "CH2_INNER_RAD",
    "CH2_OUTER_RAD",
    "cpg_switching_sx",
]

#: Chapter 2's switching thresholds (thesis §2.3.3.2).
CH2_INNER_RAD = math.radians(12.0)
CH2_OUTER_RAD = math.radians(40.0)


def _torque_limit(t_max_nm) -> np.ndarray:
    t_max = np.asarray(t_max_nm, dtype=float)
    if np.any(t_max < 0) or not np.all(np.isfinite(t_max)):
        raise ValueError(f"t_max_nm must be finite and >= 0, got {t_max_nm!r}")
    return t_max


def saturate(u, t_max_nm) -> np.ndarray:
    """Clip ``u`` to ``[-T_max, T_max]`` (element-wise; ``T_max`` scalar or per robot)."""
    t_max = _torque_limit(t_max_nm)
    return np.clip(np.asarray(u, dtype=float), -t_max, t_max)


class LinearStabilizer:
    """``u = -K x`` with ``K`` of shape ``(4,)`` (shared) or ``(n, 4)`` (per robot)."""

    def __init__(self, K) -> None:
        K = np.asarray(K, dtype=float)
        K = K.reshape(-1) if K.ndim == 2 and K.shape[0] == 1 else K
        if K.shape[-1] != 4 or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be finite with 4 gains per robot, got shape {K.shape}")
        self.K = K

    def reset(self, n: int) -> None:
        return None

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        K = self.K.T if self.K.ndim == 2 else self.K
        return -(K[0] * x[:, 0] + K[1] * x[:, 1] + K[2] * x[:, 2] + K[3] * x[:, 3])


def _check_sign(sign) -> float:
    if sign not in (-1, 1, -1.0, 1.0):
        raise ValueError(f"sign must be -1 or +1, got {sign!r}")
    return float(sign)


class EnergyPumping:
    """Positive feedback on the tilt rate: ``u_D = sign * T_max * sgn(theta_dot)``.

    The default ``sign = -1`` is the thesis's ``u_D = T_max sgn(theta_dot)`` translated
    to this package's convention, where a positive torque pitches the body backward:
    the torque then always adds pitch energy (``u * d(theta_ddot)/du * theta_dot > 0``).
    """

    def __init__(self, t_max_nm, sign: float = -1.0) -> None:
        self.t_max_nm = np.asarray(t_max_nm, dtype=float)
        self.sign = _check_sign(sign)

    def reset(self, n: int) -> None:
        return None

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        return self.sign * self.t_max_nm * np.sign(x[:, 3])


class _Wave:
    """Open-loop waves. ``sign = +1`` (default) is the thesis's *negative* sign
    (``u_D = -T_max ...`` in its convention, whose torque axis is opposite to ours)."""

    def __init__(self, t_max_nm, f_hz, sign: float = 1.0) -> None:
        self.t_max_nm = np.asarray(t_max_nm, dtype=float)
        self.f_hz = np.asarray(f_hz, dtype=float)
        self.sign = _check_sign(sign)

    def reset(self, n: int) -> None:
        return None


class SquareWave(_Wave):
    """``u_D = sign * T_max * sgn(sin(2 pi f t))``."""

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        return self.sign * self.t_max_nm * np.sign(np.sin(2 * np.pi * self.f_hz * t_s)) * np.ones(len(x))


class SineWave(_Wave):
    """``u_D = sign * T_max * sin(2 pi f t)``."""

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        return self.sign * self.t_max_nm * np.sin(2 * np.pi * self.f_hz * t_s) * np.ones(len(x))


def _sinc(x):
    """``sin(x) / x`` on arrays (1 at 0), as :func:`behaviours.contract.sinc` on floats."""
    return np.sinc(x / np.pi)


class CPGOscillator(CPG):
    """The CPG destabilizer of eq. (3.14) on numpy arrays, driven by ``theta_dot``; output
    ``u = y_c`` (:class:`behaviours.contract.CPG`, numpy's ``sin``, ``cos`` and ``sinc``).

    ``omega`` (rad/s) and ``beta`` may be per robot. ``dt_s`` is the control period
    between calls; the state starts at ``(x_c, y_c) = (0, 0)`` on ``reset``. ``step(rate)``
    advances it with the tilt rates (the layers' use); a call ``(t_s, x)`` with the
    states' ``theta_dot`` (the controllers' interface).
    """

    def __init__(self, omega, beta, dt_s: float) -> None:
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
        self.omega = np.asarray(omega, dtype=float)
        self.beta = np.asarray(beta, dtype=float)
        self.dt_s = float(dt_s)
        super().__init__(self.omega, self.beta, self.dt_s, np.sin, np.cos, _sinc)
        self.xc = self.yc = np.zeros(0)

    @property
    def state(self) -> np.ndarray:
        """The oscillator states ``[x_c, y_c]``, shape (n, 2)."""
        return np.stack([self.xc, self.yc], axis=1)

    def reset(self, n: int) -> None:
        self.xc, self.yc = np.zeros(n), np.zeros(n)

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        if self.xc.shape[0] != len(x):
            self.reset(len(x))
        return self.step(x[:, 3])


class SwitchingController:
    """Switch between a stabilizer and a destabilizer on ``|theta|``, then saturate.

    ``u = u_S`` where ``|theta| < inner_rad``, ``u_D`` where ``|theta| > outer_rad``,
    0 in between; finally ``|u| <= t_max_nm``. With ``inner_rad == outer_rad`` (the
    single threshold of chapter 3) the dead band vanishes. The destabilizer may be
    ``None`` (LQR only: then set ``inner_rad = inf``).
    """

    def __init__(self, stabilizer, destabilizer, t_max_nm, inner_rad=CH2_INNER_RAD, outer_rad=CH2_OUTER_RAD) -> None:
        inner = np.asarray(inner_rad, dtype=float)
        outer = np.asarray(outer_rad, dtype=float)
        if np.any(inner > outer):
            raise ValueError(f"inner_rad ({inner_rad}) must not exceed outer_rad ({outer_rad})")
        self.stabilizer = stabilizer
        self.destabilizer = destabilizer
        self.t_max_nm = _torque_limit(t_max_nm)
        self.inner_rad = inner
        self.outer_rad = outer

    def reset(self, n: int) -> None:
        self.stabilizer.reset(n)
        if self.destabilizer is not None:
            self.destabilizer.reset(n)

    def __call__(self, t_s: float, x: np.ndarray) -> np.ndarray:
        abs_theta = np.abs(x[:, 2])
        u_s = self.stabilizer(t_s, x)
        u_d = self.destabilizer(t_s, x) if self.destabilizer is not None else np.zeros(len(x))
        u = np.where(abs_theta < self.inner_rad, u_s, np.where(abs_theta > self.outer_rad, u_d, 0.0))
        return np.clip(u, -self.t_max_nm, self.t_max_nm)


def cpg_switching_sx(obs, c, theta, dt_s, t_max_nm):
    """Chapter 3's switching policy for one control period, as casadi expressions.

    ``obs``: the observed state ``[phi, phi_dot, theta, theta_dot]`` (4); ``c``: the CPG
    state ``[x_c, y_c]`` (2); ``theta = [k_phi, k_phi_dot, k_th, k_th_dot, th_thre_deg,
    omega, beta]`` in the thesis's torque convention (``u_th = -k . obs`` inside the
    threshold, ``u_th = y_c`` of (3.14) outside). Returns ``(u, c_next)`` with ``u`` in
    this package's convention (``u = -u_th``), saturated to ``T_max``; the CPG is
    advanced every period with the exact zero-order hold of :class:`CPGOscillator`.
    ``dt_s`` and ``t_max_nm`` are numbers or casadi symbols (the function's inputs).
    """
    import casadi as ca  # only here: behaviours.stack imports this module (the sinc on arrays)

    k, thre = theta[0:4], theta[4] * (math.pi / 180.0)
    omega, beta = theta[5], theta[6]
    rate = obs[3]
    wdt = omega * dt_s
    cw, sw, sh = ca.cos(wdt), ca.sin(wdt), ca.sin(wdt / 2)
    small = ca.fabs(wdt) < 1e-8
    s_over_w = beta * ca.if_else(small, dt_s, sw / omega)  # beta sin(w dt) / w
    # (dt_s dt_s) omega: the product casadi folds a number dt_s * (omega dt_s) into, so that
    # a dt_s given as a symbol (an input) computes the same bits
    c_over_w = beta * ca.if_else(small, dt_s * dt_s * omega / 2, 2 * sh * sh / omega)  # beta (1 - cos(w dt)) / w
    xc, yc = cpg_step(c[0], c[1], rate, cw, sw, s_over_w, c_over_w)  # thesis eq. (3.14)
    u_stab = k[0] * obs[0] + k[1] * obs[1] + k[2] * obs[2] + k[3] * obs[3]  # -u_th of -k.obs
    tilt = ca.fabs(obs[2])
    u = ca.if_else(tilt < thre, u_stab, ca.if_else(tilt > thre, -yc, 0.0))
    u = ca.fmin(ca.fmax(u, -t_max_nm), t_max_nm)
    return u, ca.vertcat(xc, yc)
