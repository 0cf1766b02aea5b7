"""The motor-command scale at the hardware edge (thesis §2.2): a command is an amplitude
in [-MAX_COMMAND, MAX_COMMAND], its sign the direction. Pure Python, so the phone
runtime imports it too; the motor model (:mod:`agents.motor`), the layers, the bundle
format's calibration bound and the runtime's clip all read it here."""

__all__ = ["MAX_COMMAND"]

#: the command range of the phone-side motor API (IOIO PWM duty x 1000)
MAX_COMMAND = 1000.0
