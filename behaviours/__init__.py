"""Controllers as layers: the layer contract that declares every layer once
(:mod:`behaviours.contract`), the stand-up controllers of thesis ch. 2 and eq. (3.14)
(:mod:`behaviours.standup`), the subsumption layers (:mod:`behaviours.layers`), genome
payloads (:mod:`behaviours.genome`) and bundles (:mod:`behaviours.bundle`).

Names are imported on first use (PEP 562), so a pure-Python submodule such as
:mod:`behaviours.contract` or :mod:`behaviours.bundle_format` can be imported without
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
