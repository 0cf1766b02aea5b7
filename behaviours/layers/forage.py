r"""The forage layer (thesis §4.2): find a charger when hungry.

The approach law (:mod:`behaviours.layers.approach`) on the charger's green circle, with
the cue ``delta`` (its gains ``k_delta_L``, ``k_delta_R``) and ``d_target = 0``: onto the
plate. It is active from the moment the battery shows ``low_leds`` lit LEDs or fewer
until it is full again (:func:`behaviours.contract.hungry`), except on the plate
(``charging``), where it passes the layer below (balance: stand still). Initial search
distribution: the thesis's foraging first stage, from which mating starts as well (§4.3).
"""

from __future__ import annotations

from agents.observation import BATTERY_LEDS, INDEX
from behaviours.contract import ANGLE_UNIT, LayerSpec, Option, Out, hungry, make_params
from behaviours.layers import approach

__all__ = ["SPEC", "Law", "ETA0", "SIGMA0"]

#: foraging's first stage (thesis §4.2), which mating starts from as well (§4.3)
ETA0 = (290, 955, 4, 226, 1096, 9, 204, 189, -2000, 0, 2000, 0, -16, 38)
SIGMA0 = (50, 100, 10, 50, 100, 10, 50, 50, 500, 100, 500, 100, 10, 10)

SPEC = LayerSpec(
    name="forage",
    section="§4.2",
    params=make_params(approach.wheel_law("delta"), approach.WHEEL_UNITS, ETA0, SIGMA0, **approach.WHEEL_ROBOT_INIT),
    options=(
        ANGLE_UNIT,
        approach.WHEEL_SPEED,
        Option("colour", str, "green"),  # the charger's circle
        Option("d_target", float, 0.0),  # on the plate, dm
        Option("low_leds", int, 1, (0, BATTERY_LEDS)),  # hungry from this many lit LEDs or fewer
    ),
)

_LEDS, _CHARGING = INDEX["battery_leds"], INDEX["charging"]


class Law(approach.Law):
    spec = SPEC
    cue = "delta"
    aliases = {"k_c_L": "k_delta_L", "k_c_R": "k_delta_R"}  # the approach law's names
    STATE = ("hungry",)

    def setup(self) -> None:
        super().setup()
        self.low_leds = self.options["low_leds"]

    def start(self) -> None:
        super().start()
        self.hungry = self.o.full(self.n, False)

    def law(self, obs, below, messages):
        o = self.o
        self.hungry = hungry(self.hungry, o.field(obs, _LEDS), self.low_leds)
        left, right = self.command(obs)
        return Out(left, right, below.screen, self.hungry & (o.field(obs, _CHARGING) < 0.5), below.payload)
