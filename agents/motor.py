r"""DC gear motor of a HUB-EE wheel: motor command (±1000) to wheel torque, batched.

The phone sends each wheel a signed command ``c`` in ``[-1000, 1000]`` (thesis §2.2:
direction pins plus a PWM duty ``|c| / 1000``). With the driver's average terminal
voltage ``V = (c / 1000) V_s`` a permanent-magnet DC motor behind a gearbox gives, at the
wheel (steady-state armature current, inductance neglected: its time constant is well
under the 5 ms control period)::

    I   = (V - k_e w) / R_a       = I_stall (c / 1000 - w / w_0)
    tau = k_t I                   = tau_stall (c / 1000 - w / w_0),  |tau| <= tau_limit
    P   = V I                                                   (drawn from the supply)

with ``w`` the wheel's speed relative to the body (what the encoder measures, the model's
``phi_i_dot - theta_dot``), ``w_0 = V_s / k_e`` the no-load speed and
``tau_stall = k_t V_s / R_a`` the stall torque, both at full command, both at the wheel
(after the gearbox). ``tau_limit`` is the driver's current limit. Power flowing back
(``P < 0``, braking against the back-EMF) is not credited to the battery.

Default values and how to fit them
----------------------------------
The thesis gives no motor data. The defaults describe a 120:1 HUB-EE wheel at the 5 V
the IOIO board supplies: a no-load speed of 120 rpm (12.6 rad/s), a stall torque of
0.15 N m and a stall current of 0.6 A. They are assumptions; to fit a real wheel:

1. *No-load speed* ``w_0``: wheel in the air, command 1000, read the encoder's steady
   speed (the IOIO thread samples it every 1 ms). Repeat at 500: the speed should halve;
   if it does not, the driver has a dead band (add it to the command).
2. *Stall torque* ``tau_stall``: hold the wheel with a lever of length ``L`` on a kitchen
   scale at command 1000: ``tau_stall = m g L``. Alternatively identify it from balancing
   data: the input column ``B`` of the identified linear model (``agents.identify``)
   equals ``d(theta_ddot)/d(tau)`` times ``tau_stall / 1000`` per command unit.
3. *Stall current* ``I_stall``: the supply current at stall (a USB power meter).

Public API::

    motor = DCMotor(MotorParams())
    tau = motor.torque(commands, wheel_rate_rel)          # (n, 2) each
    watts = motor.supply_power(commands, wheel_rate_rel)  # (n, 2), >= 0
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from agents.command import MAX_COMMAND
from agents.params import check_numbers

__all__ = ["MotorParams", "DCMotor", "MAX_COMMAND", "MOTOR_PARAM_NAMES"]


@dataclass(frozen=True)
class MotorParams:
    """One wheel's motor, at the wheel shaft (SI units)."""

    supply_v: float = 5.0
    no_load_speed_rad_s: float = 12.6
    stall_torque_nm: float = 0.15
    stall_current_a: float = 0.6
    torque_limit_nm: float = 0.15

    def __post_init__(self) -> None:
        check_numbers(self, [f.name for f in fields(self)])

    def vector(self) -> list[float]:
        """The figures in :data:`MOTOR_PARAM_NAMES` order (the motor step's parameter
        row after the body's, :mod:`agents.model`)."""
        return [float(getattr(self, name)) for name in MOTOR_PARAM_NAMES]


#: the motor's figures in the order of :meth:`MotorParams.vector`
MOTOR_PARAM_NAMES = tuple(f.name for f in fields(MotorParams))


class DCMotor:
    """Batched DC motor: every method takes arrays of commands and relative wheel rates.

    The equations are written once (:meth:`equations`) over ``fmin``/``fmax``, so the
    same lines evaluate on numpy arrays and on casadi expressions (the arena compiles
    them into its step)."""

    def __init__(self, params: MotorParams | None = None) -> None:
        self.params = params or MotorParams()

    def equations(self, command, wheel_rate_rel, fmin=np.fmin, fmax=np.fmax, params=None):
        """``(torque N m, current A, supply power W)`` of commands and relative rates.
        ``params``: figures to use instead of :attr:`params` (any object with
        :class:`MotorParams`'s attributes: the motor step of :mod:`agents.model` passes
        casadi symbols, so its C takes the figures as inputs)."""
        p = self.params if params is None else params
        duty = fmin(fmax(command / MAX_COMMAND, -1.0), 1.0)
        drive = duty - wheel_rate_rel / p.no_load_speed_rad_s
        torque = fmin(fmax(p.stall_torque_nm * drive, -p.torque_limit_nm), p.torque_limit_nm)
        limit = p.stall_current_a * p.torque_limit_nm / p.stall_torque_nm
        current = fmin(fmax(p.stall_current_a * drive, -limit), limit)
        power = fmax(duty * p.supply_v * current, 0.0)
        return torque, current, power

    def _eval(self, command, wheel_rate_rel):
        return self.equations(np.asarray(command, dtype=float), np.asarray(wheel_rate_rel, dtype=float))

    def torque(self, command, wheel_rate_rel) -> np.ndarray:
        """Wheel torque in N m; commands beyond ±1000 count as ±1000."""
        return self._eval(command, wheel_rate_rel)[0]

    def current(self, command, wheel_rate_rel) -> np.ndarray:
        """Armature current in A, limited in proportion to the torque limit."""
        return self._eval(command, wheel_rate_rel)[1]

    def supply_power(self, command, wheel_rate_rel) -> np.ndarray:
        """Electrical power drawn from the supply in W (``V I``, never negative)."""
        return self._eval(command, wheel_rate_rel)[2]
