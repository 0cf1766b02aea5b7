r"""The chapter-2 stand-up controllers by name (thesis §2.3.3): the registry that the
``ch2`` schema's ``sweep.controllers`` choices come from and :mod:`scenarios.ch2` builds
its trials with.

Every controller is a :class:`behaviours.standup.SwitchingController`: the LQR
stabilizer ``u_S = -K x`` inside ``inner_deg``, a destabilizer ``u_D`` outside
``outer_deg``, 0 between, saturated at ``T_max``:

* ``lqr``: no destabilizer, ``u = sat(-K x)`` everywhere;
* ``energy_pumping``: :class:`behaviours.standup.EnergyPumping`;
* ``square-``, ``square+``, ``sine-``, ``sine+``: a square or sine wave of frequency
  ``f_hz`` (the sweep's frequency axis); the signs are the thesis's (``-`` = its
  negative sign; its torque axis is opposite to this package's).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from behaviours.standup import EnergyPumping, LinearStabilizer, SineWave, SquareWave, SwitchingController

__all__ = ["CONTROLLERS", "WAVES", "Controller", "build"]


class Controller(NamedTuple):
    #: the destabilizer made from (t_max_nm, f_hz) arrays, or None (the LQR alone)
    destabilizer: Callable[[np.ndarray, np.ndarray], object] | None
    #: whether it has a frequency (the sweep's f_hz axis applies)
    wave: bool


def _wave(kind, thesis_sign: float) -> Controller:
    return Controller(lambda t_max, f: kind(t_max, f, sign=-thesis_sign), True)  # thesis sign -> ours


#: name -> controller
CONTROLLERS: dict[str, Controller] = {
    "lqr": Controller(None, False),
    "energy_pumping": Controller(lambda t_max, f: EnergyPumping(t_max), False),
    "square-": _wave(SquareWave, -1.0),
    "square+": _wave(SquareWave, 1.0),
    "sine-": _wave(SineWave, -1.0),
    "sine+": _wave(SineWave, 1.0),
}

#: the controllers with a frequency axis
WAVES = tuple(name for name, c in CONTROLLERS.items() if c.wave)


def build(name: str, K: np.ndarray, t_max: np.ndarray, f: np.ndarray, protocol) -> SwitchingController:
    """The controller ``name`` with gain ``K``, one robot per entry of ``t_max`` and
    ``f``, switching at the protocol's ``inner_deg`` and ``outer_deg``."""
    stab = LinearStabilizer(K)
    c = CONTROLLERS[name]
    if c.destabilizer is None:
        return SwitchingController(stab, None, t_max, math.inf, math.inf)
    return SwitchingController(stab, c.destabilizer(t_max, f), t_max, math.radians(protocol.inner_deg), math.radians(protocol.outer_deg))
