"""Controllers as layers. Now: the stand-up controllers of thesis ch. 2 and eq. (3.14)
(:mod:`behaviours.standup`); the subsumption layers arrive with the behaviour-stack issue."""

from behaviours.standup import (
    CH2_INNER_RAD,
    CH2_OUTER_RAD,
    CPGOscillator,
    EnergyPumping,
    LinearStabilizer,
    SineWave,
    SquareWave,
    SwitchingController,
    cpg_switching_sx,
    saturate,
)

__all__ = [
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
]
