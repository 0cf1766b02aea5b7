"""The robot itself, without a world: parameters, the casadi-derived model, control design.

Public API::

    from agents import BalancerParams, derive_balancer, lqr, dlqr, identify
    m = derive_balancer(BalancerParams())
    xdot = m.f(x, u)          # x: (n, 4), u: (n,)
    A, B = m.linearize()      # at upright
    E = m.energy(x)
"""

import importlib

_NAMES = {
    **{n: "agents.control" for n in ("ctrb", "dlqr", "identify", "is_controllable", "lqr")},
    **{n: "agents.model" for n in ("PLANAR_STATE", "YAW_STATE", "BalancerModel", "derive_balancer")},
    **{n: "agents.params" for n in ("PARAM_NAMES", "BalancerParams")},
}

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


def __getattr__(name):
    # imported on first use (PEP 562): pure-Python submodules such as agents.observation
    # load without numpy or casadi (the phone runtime imports them)
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
