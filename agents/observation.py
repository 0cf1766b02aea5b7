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
``range_left_m``,     the infrared range sensor's readings (m, in [r_min, r_max]
``range_front_m``,    = [0.10, 0.80]; r_max when nothing is in range) on rays at
``range_right_m``     +40, 0 and -40 deg about the heading (+ to the left), from the
                      footprint's edge (:mod:`arena.sensors.range`)
====================  ===========================================================

:data:`OBSERVATION_NAMES` is the whole layout. Every observer and phone loop gives the
first :data:`CORE_NAMES` (21 fields); an optional sensor's fields come after them, in
the order of :data:`SENSOR_FIELDS`, only where that sensor is on (the range sensor:
:data:`RANGE_NAMES`). A layer that reads a sensor's fields names the sensor in its spec
(:attr:`behaviours.contract.LayerSpec.sensors`).
"""

from __future__ import annotations

__all__ = [
    "OBSERVATION_NAMES",
    "CORE_NAMES",
    "RANGE_NAMES",
    "RANGE_ANGLES_DEG",
    "RANGE_MIN_M",
    "RANGE_MAX_M",
    "SENSOR_FIELDS",
    "TARGET_COLOURS",
    "BATTERY_LEDS",
    "INDEX",
    "INVISIBLE_CX",
    "INVISIBLE_D",
    "vision_index",
]

TARGET_COLOURS = ("green", "red", "blue")
#: the battery's level LEDs (thesis §4.2.1); the observation's ``battery_leds`` is lit / BATTERY_LEDS
BATTERY_LEDS = 4
VISION_FEATURES = ("visible", "c_x", "c_y", "D", "delta")
#: what every observer gives: the IMU, the encoders, the battery LEDs, the charger, vision
CORE_NAMES = ("theta", "theta_dot", "phi_dot_L", "phi_dot_R", "battery_leds", "charging") + tuple(
    f"{c}_{k}" for c in TARGET_COLOURS for k in VISION_FEATURES
)
#: the range sensor's rays: body angles (deg, + to the left of the heading) and fields
RANGE_ANGLES_DEG = (40.0, 0.0, -40.0)
RANGE_NAMES = ("range_left_m", "range_front_m", "range_right_m")
#: the range sensor's span (m): a Sharp GP2Y0A21-class ranger's 10-80 cm
RANGE_MIN_M, RANGE_MAX_M = 0.10, 0.80
#: optional sensor -> its fields, in the order they follow the core fields
SENSOR_FIELDS = {"range": RANGE_NAMES}
OBSERVATION_NAMES = CORE_NAMES + tuple(f for fields in SENSOR_FIELDS.values() for f in fields)
INDEX = {name: k for k, name in enumerate(OBSERVATION_NAMES)}
INVISIBLE_CX, INVISIBLE_D = 0.4, 15.0


def vision_index(colour: str, feature: str) -> int:
    """The column of ``<colour>_<feature>``; a clear error for an unknown one."""
    name = f"{colour}_{feature}"
    if name not in INDEX:
        raise ValueError(f"no observation {name!r}: colours {TARGET_COLOURS}, features {VISION_FEATURES}")
    return INDEX[name]
