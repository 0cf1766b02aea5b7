r"""The forage layer (thesis §4.2): find a charger when hungry.

The approach law (:mod:`behaviours.layers.approach`) on the charger's green circle, with
``d_target = 0`` (onto the plate), a steering cue and the thesis's distance regression
(§4.2.2)::

    D = b0 + b1 theta + b2 c_y + b3 theta_dot c_y      (dm; 15 while the circle is unseen)

``theta`` in rad, ``theta_dot`` in rad/s, ``c_y`` the circle blob's centroid height in
[-0.3, 0.3]. The ``b`` are the options ``d_b0``-``d_b3``, a calibration of the camera and
the robot: :func:`arena.sensors.blobs.charger_distance_fit` fits them (least squares,
the thesis used MATLAB's ``regress``); the defaults are its fit for the arena robot's
default camera (tests/behaviours/test_layers.py checks them). The blob's area cue, which
the approach layer uses on an upright figure, says nothing on a floor circle the robot
stands in: it grows again towards the plate (docs/behaviours.md, "The forage cues").

The steering cue is the option ``steer``: ``"c_x"`` (the default), the circle's
centroid, or ``"delta"``, the thesis's difference in height of the blob's left and right
extreme points. On our camera ``delta`` is not monotonic in the bearing: at the circle's
edge it reads 0.077 at 45 deg off the plate and 0.006 at 90 deg, so a robot driving along
the edge is not turned in; ``c_x`` reads 0.10 and 0.29 there (docs/behaviours.md).
Either way its gains are ``k_c_L``, ``k_c_R`` (the approach law's names).

Active from the moment the battery shows ``low_leds`` lit LEDs or fewer until it is full
again (:func:`behaviours.contract.hungry`), except on the plate (``charging``), where it
passes the layer below (balance: stand still). Initial search distribution: the thesis's
foraging first stage, from which mating starts as well (§4.3).
"""

from __future__ import annotations

from agents.observation import BATTERY_LEDS, INDEX, INVISIBLE_D, vision_index
from behaviours.contract import ANGLE_UNIT, LayerSpec, Option, Out, hungry, make_params
from behaviours.layers import approach

__all__ = ["SPEC", "Law", "ETA0", "SIGMA0", "DISTANCE_FIT", "charger_distance"]

#: foraging's first stage (thesis §4.2), which mating starts from as well (§4.3)
ETA0 = (290, 955, 4, 226, 1096, 9, 204, 189, -2000, 0, 2000, 0, -16, 38)
SIGMA0 = (50, 100, 10, 50, 100, 10, 50, 50, 500, 100, 500, 100, 10, 10)
#: b0-b3 of the distance regression for the arena robot's default camera
#: (arena.sensors.blobs.charger_distance_fit; RMS error 1.04 dm over 0-10 dm)
DISTANCE_FIT = (21.0472, -31.7591, -74.8818, 2.0302)

SPEC = LayerSpec(
    name="forage",
    section="§4.2",
    params=make_params(approach.WHEEL_NAMES, approach.WHEEL_UNITS, ETA0, SIGMA0, **approach.WHEEL_ROBOT_INIT),
    options=(
        ANGLE_UNIT,
        Option("colour", str, "green"),  # the charger's circle
        Option("d_target", float, 0.0),  # on the plate, dm
        Option("low_leds", int, 1, (0, BATTERY_LEDS)),  # hungry from this many lit LEDs or fewer
        Option("steer", str, "c_x", ("c_x", "delta")),  # the steering cue
        *(Option(f"d_b{k}", float, b, (-1e4, 1e4)) for k, b in enumerate(DISTANCE_FIT)),
        approach.WHEEL_SPEED,
    ),
)

_LEDS, _CHARGING = INDEX["battery_leds"], INDEX["charging"]
_TH, _THD = INDEX["theta"], INDEX["theta_dot"]


def charger_distance(o, obs, i_cy: int, i_visible: int, b) -> object:
    """The thesis's regression D (dm, module docstring) on the operations ``o``, from the
    observation's tilt (rad), rate (rad/s) and the circle's ``c_y``; 15 while unseen."""
    th, thd, cy = o.field(obs, _TH), o.field(obs, _THD), o.field(obs, i_cy)
    d = b[0] + b[1] * th + b[2] * cy + b[3] * thd * cy  # thesis §4.2.2
    return o.where(o.field(obs, i_visible) > 0.5, d, INVISIBLE_D)


class Law(approach.Law):
    spec = SPEC
    STATE = ("hungry",)

    def setup(self) -> None:
        self.cue = self.options["steer"]
        super().setup()
        self.low_leds = self.options["low_leds"]
        self.i_cy = vision_index(self.colour, "c_y")
        self.fit = tuple(float(self.options[f"d_b{k}"]) for k in range(4))

    def distance(self, obs):
        return charger_distance(self.o, obs, self.i_cy, self.i_visible, self.fit)

    def start(self) -> None:
        super().start()
        self.hungry = self.o.full(self.n, False)

    def law(self, obs, below, messages):
        o = self.o
        self.hungry = hungry(self.hungry, o.field(obs, _LEDS), self.low_leds)
        left, right = self.command(obs)
        return Out(left, right, below.screen, self.hungry & (o.field(obs, _CHARGING) < 0.5), below.payload)
