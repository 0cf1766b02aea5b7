"""Controllers as layers: what a layer is made of (:mod:`behaviours.contract`), the layers,
one file each with its spec and its law (:mod:`behaviours.layers`), their numpy host and
the subsumption stack (:mod:`behaviours.stack`), the stand-up controllers of thesis ch. 2
and eq. (3.14) (:mod:`behaviours.standup`), genome payloads (:mod:`behaviours.genome`)
and bundles (:mod:`behaviours.bundle`).

Names are imported on first use (PEP 562), so a pure-Python submodule such as
:mod:`behaviours.contract`, :mod:`behaviours.layers` or :mod:`behaviours.bundle_format` can be imported without
numpy (the phone runtime does).
"""

import importlib

_NAMES = {
    name: "behaviours.standup"
    for name in (
        "CH2_INNER_RAD",
        "CH2_OUTER_RAD",
        "CPGOscillator",
        "EnergyPumping",
        "LinearStabilizer",
        "SineWave",
        "SquareWave",
        "SwitchingController",
        "cpg_switching_sx",
        "saturate",
    )
}

__all__ = sorted(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'behaviours' has no attribute {name!r}")
