r"""The thesis's printed equations (2.1)-(2.2), kept only as a documented comparison.

The model phonebots uses is the derived one (:mod:`agents.model`). This module writes
eqs. (2.1)-(2.2) exactly as printed, with ``alpha = I_p + m_p l^2`` and
``beta = 2 I_w - m_p r^2 - 2 m_c r^2`` where the undefined ``m_c`` is read as the wheel
mass ``m_w``, and ``F_s = k h (cos theta_0 - cos theta) + c theta_dot`` applied only for
``|theta| > theta_0``. It works in the thesis's own sign convention (torque and wheel
angle counter-clockwise, tilt clockwise); :func:`printed_f_ours` converts to this
package's convention: with Table 3's values the printed equations agree in sign with the
derived ones when only the torque is negated (``u_ours = -u_thesis``; phi and theta keep
their signs), which is how :mod:`behaviours.standup` translates the thesis's
destabilizer signs.

``docs/model.md`` compares it with the derived model numerically; run
``python -m agents.printed`` to print that comparison.
"""

from __future__ import annotations

import numpy as np

from agents.params import BalancerParams

__all__ = ["printed_f", "printed_f_ours", "printed_linear"]


def _consts(p: BalancerParams, corrected_beta: bool = False):
    m_p, m_w, l, r = p.body_mass_kg, p.wheel_mass_kg, p.com_length_m, p.wheel_radius_m
    alpha = p.I_p + m_p * l**2
    if corrected_beta:  # -(the wheel row of the mass matrix): 2 I_w enters with a minus
        beta = -2 * p.I_w - m_p * r**2 - 2 * m_w * r**2
    else:  # as printed, with m_c read as m_w
        beta = 2 * p.I_w - m_p * r**2 - 2 * m_w * r**2
    return m_p, l, r, alpha, beta


def printed_f(x, u, p: BalancerParams, corrected_beta: bool = False) -> np.ndarray:
    """Eqs. (2.1)-(2.2) as printed; ``x = [phi, phi_dot, theta, theta_dot]`` (thesis signs).

    ``corrected_beta=True`` uses ``beta = -2 I_w - m_p r^2 - 2 m_w r^2``; with that, zero
    friction and zero damping the printed equations equal the derived model exactly
    (tested), which locates the misprint in beta.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.broadcast_to(np.asarray(u, dtype=float), (len(x),))
    phi_d, th, th_d = x[:, 1], x[:, 2], x[:, 3]
    m_p, l, r, alpha, beta = _consts(p, corrected_beta)
    g, b, h = p.gravity_m_s2, p.axle_friction_nms, p.bumper_height_m
    s, c = np.sin(th), np.cos(th)
    Fs = np.where(
        np.abs(th) > p.bumper_angle_rad,
        p.spring_n_per_m * h * (np.cos(p.bumper_angle_rad) - c) + p.damper_ns_per_rad * th_d,
        0.0,
    )
    den = alpha * beta + m_p**2 * l**2 * r**2 * c**2
    phi_dd = (
        (alpha + m_p * l * r * c) * u
        + m_p**2 * l**2 * r * g * s * c
        - m_p * l * r * alpha * th_d**2 * s
        - m_p * l * r * s * c * Fs * h
        - 2 * b * phi_d * (m_p * l * r * c + alpha)
    ) / den
    th_dd = (
        (beta - m_p * l * r * c) * u
        + m_p**2 * l**2 * r**2 * th_d**2 * s * c
        + m_p * l * beta * g * s
        - beta * s * Fs * h
        + 2 * b * phi_d * (m_p * l * r * c - beta)
    ) / den
    return np.stack([phi_d, phi_dd, th_d, th_dd], axis=1)


def printed_f_ours(x, u, p: BalancerParams, corrected_beta: bool = False) -> np.ndarray:
    """The printed model in this package's convention (the torque negated)."""
    return printed_f(x, -np.asarray(u, dtype=float), p, corrected_beta)


def printed_linear(p: BalancerParams) -> tuple[np.ndarray, np.ndarray]:
    """The printed linearization (A, B) of §2.3.2.1, in the thesis's convention."""
    m_p, l, r, alpha, beta = _consts(p)
    g, b = p.gravity_m_s2, p.axle_friction_nms
    den = alpha * beta + m_p**2 * l**2 * r**2
    A = np.array(
        [
            [0, 1, 0, 0],
            [0, 2 * b * (m_p * l * r + alpha) / den, m_p**2 * l**2 * r * g / den, 0],
            [0, 0, 0, 1],
            [0, 2 * b * (m_p * l * r - beta) / den, m_p * g * l * beta / den, 0],
        ]
    )
    B = np.array([[0], [(alpha + m_p * l * r) / den], [0], [(beta - m_p * l * r) / den]])
    return A, B


def _report() -> None:  # pragma: no cover - documentation helper
    from agents.model import derive_balancer

    p = BalancerParams()
    m_p, l, r, alpha, beta = _consts(p)
    print(f"alpha = {alpha:.6e} kg m^2, beta (printed) = {beta:.6e} kg m^2")
    print(f"printed denominator at upright alpha*beta + m_p^2 l^2 r^2 = {alpha * beta + m_p**2 * l**2 * r**2:.6e}")
    A, B = derive_balancer(p).linearize()
    Ap, Bp = printed_linear(p)
    Ap_o, Bp_o = Ap, -Bp
    np.set_printoptions(precision=5, suppress=False, linewidth=120)
    print("derived A (ours):\n", A, "\nderived B:\n", B.ravel())
    print("printed A (converted to our signs):\n", Ap_o, "\nprinted B:\n", Bp_o.ravel())
    rng = np.random.default_rng(0)
    from agents.model import derive_balancer as d

    m = d(p)
    for th_deg in (0.0, 30.0, 61.0, 70.0):
        x = np.array([[0.0, 1.0, np.radians(th_deg), 2.0]])
        print(
            f"theta = {th_deg:5.1f} deg: derived f = {m.f(x, [0.05])[0]}, printed f = {printed_f_ours(x, 0.05, p)[0]}"
        )
    del rng


if __name__ == "__main__":  # pragma: no cover
    _report()
