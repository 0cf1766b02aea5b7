"""The robot itself, without a world: parameters, the casadi-derived model, control design.

Public API::

    from agents import BalancerParams, derive_balancer, lqr, dlqr, identify
    m = derive_balancer(BalancerParams())
    xdot = m.f(x, u)          # x: (n, 4), u: (n,)
    A, B = m.linearize()      # at upright
    E = m.energy(x)
"""

from agents.control import ctrb, dlqr, identify, is_controllable, lqr
from agents.model import PLANAR_STATE, YAW_STATE, BalancerModel, derive_balancer
from agents.params import PARAM_NAMES, BalancerParams

__all__ = [
    "BalancerParams",
    "PARAM_NAMES",
    "BalancerModel",
    "derive_balancer",
    "PLANAR_STATE",
    "YAW_STATE",
    "lqr",
    "dlqr",
    "ctrb",
    "is_controllable",
    "identify",
]
