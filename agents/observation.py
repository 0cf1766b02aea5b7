"""The phone's observation vector: what a robot knows each control period.

One layout for the simulator (:class:`arena.sensors.observer.Observer`), the behaviour layers
(:mod:`behaviours.layers`) and, later, the phone runtime. Units: rad, rad/s; vision
features as :mod:`agents.perception` defines them, with the thesis's substitutes for an
invisible target (§6): ``c_x = delta = +-0.4`` (sign of the last visible value),
``D = 15`` dm, ``c_y = 0``.

====================  ===========================================================
``theta``             body tilt (rad, + leaning forward)
``theta_dot``         tilt rate (rad/s)
``phi_dot_L``,        wheel speeds relative to the body (rad/s, what the encoders
``phi_dot_R``         measure)
``battery_leds``      lit battery LEDs / 4 (0, 0.25, ..., 1): all the phone can read
``charging``          1 while the Qi sheet charges
``<c>_visible``       1 when a blob of colour c (green, red, blue) is seen
``<c>_c_x``, ``_c_y``  blob centre in [-0.3, 0.3] (+ right, + down)
``<c>_D``             distance cue a / sqrt(area), dm
``<c>_delta``         steering cue (leftmost minus rightmost extreme point height)
====================  ===========================================================
"""

from __future__ import annotations

__all__ = ["OBSERVATION_NAMES", "TARGET_COLOURS", "INDEX", "INVISIBLE_CX", "INVISIBLE_D", "vision_index"]

TARGET_COLOURS = ("green", "red", "blue")
VISION_FEATURES = ("visible", "c_x", "c_y", "D", "delta")
OBSERVATION_NAMES = ("theta", "theta_dot", "phi_dot_L", "phi_dot_R", "battery_leds", "charging") + tuple(
    f"{c}_{k}" for c in TARGET_COLOURS for k in VISION_FEATURES
)
INDEX = {name: k for k, name in enumerate(OBSERVATION_NAMES)}
INVISIBLE_CX, INVISIBLE_D = 0.4, 15.0


def vision_index(colour: str, feature: str) -> int:
    """The column of ``<colour>_<feature>``; a clear error for an unknown one."""
    name = f"{colour}_{feature}"
    if name not in INDEX:
        raise ValueError(f"no observation {name!r}: colours {TARGET_COLOURS}, features {VISION_FEATURES}")
    return INDEX[name]
