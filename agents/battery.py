r"""The robot's battery: capacity, drain, Qi charging and the 4-LED level readout, batched.

Thesis §4.2.1: a "Cheero Power Plus 3 mini" (6700 mAh) feeds the IOIO board, the phone and
the wheels at 5 V; its four LED indicators are read on IOIO pins 22-25; a Qi sheet under
the robot charges it when the sheet is over the plate. Energy balance per robot::

    dE/dt = -P_base - (P_motor,L + P_motor,R) / eta + P_charge * [charging]
    0 <= E <= E_max,   level = E / E_max,   LEDs lit = ceil(4 level)

Defaults (the thesis gives only the capacity): ``E_max`` = 6700 mAh at the 3.7 V cell
voltage = 24.8 Wh; ``P_base`` = 2.0 W for the phone with screen, camera and CPU busy plus
the IOIO board; ``eta`` = 0.9 for the 5 V boost converter; ``P_charge`` = 3.5 W (a 5 W Qi
plate at 70 % efficiency). A robot whose battery is empty is dead; it stays dead even if
it is charged again (``alive`` only goes from True to False).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from agents.observation import BATTERY_LEDS
from agents.params import check_numbers

__all__ = ["BatteryParams", "Batteries"]


@dataclass(frozen=True)
class BatteryParams:
    capacity_wh: float = 24.8
    baseline_w: float = 2.0
    converter_efficiency: float = 0.9
    charge_w: float = 3.5

    def __post_init__(self) -> None:
        check_numbers(self, [f.name for f in fields(self)], strict=False)
        check_numbers(self, ["capacity_wh"])
        if not 0 < self.converter_efficiency <= 1:
            raise ValueError(
                f"BatteryParams.converter_efficiency must lie in (0, 1], got {self.converter_efficiency!r}"
            )

    @property
    def capacity_j(self) -> float:
        return self.capacity_wh * 3600.0


class Batteries:
    """The batteries of ``n`` robots: energy in J, and which are still alive."""

    def __init__(self, params: BatteryParams, n: int, level=1.0) -> None:
        level = np.broadcast_to(np.asarray(level, dtype=float), (n,))
        if not np.all((level >= 0) & (level <= 1)):
            raise ValueError(f"battery level must lie in [0, 1], got {level!r}")
        self.params = params
        self.energy_j = level * params.capacity_j
        self.alive = self.energy_j > 0

    @property
    def level(self) -> np.ndarray:
        """State of charge in [0, 1]."""
        return self.energy_j / self.params.capacity_j

    def leds(self) -> np.ndarray:
        """How many of the level LEDs are lit (0..BATTERY_LEDS), as the IOIO reads them."""
        return np.ceil(np.round(BATTERY_LEDS * self.level, 12)).astype(int)

    @staticmethod
    def next_energy(params: BatteryParams, energy_j, dt_s, motor_w, charging, fmin=np.fmin, fmax=np.fmax):
        """The energy balance of one step, over ``fmin``/``fmax`` so that the same line
        evaluates on numpy arrays and on casadi expressions."""
        power = params.charge_w * charging - params.baseline_w - motor_w / params.converter_efficiency
        return fmin(fmax(energy_j + dt_s * power, 0.0), params.capacity_j)

    def set_energy(self, energy_j) -> np.ndarray:
        """Take new energies for the living robots; returns the robots that died."""
        self.energy_j = np.where(self.alive, energy_j, self.energy_j)
        died = self.alive & (self.energy_j <= 0)
        self.alive = self.alive & ~died
        return died

    def step(self, dt_s: float, motor_w, charging) -> np.ndarray:
        """Advance by ``dt_s``; ``motor_w`` (n,) is the motors' supply power, ``charging``
        (n,) bool. Returns the robots that died in this step."""
        charging = np.asarray(charging, dtype=bool).astype(float)
        return self.set_energy(
            self.next_energy(self.params, self.energy_j, dt_s, np.asarray(motor_w, dtype=float), charging)
        )
