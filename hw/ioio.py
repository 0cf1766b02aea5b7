r"""The IOIO-OTG wire protocol (the subset the robot needs), the thesis's pin map, motor
commands to pins, and quadrature decoding. Pure Python: it runs on the phone.

Host to board (every message is an opcode byte and its arguments; multi-byte numbers
little-endian), from the IOIO protocol definition:

=====================  ======  =====================================================
message                opcode  arguments
=====================  ======  =====================================================
hard reset             0x00    ``'I' 'O' 'I' 'O'``
soft reset             0x01    —
check interface        0x02    8-byte interface id
set pin digital out    0x03    ``pin << 2 | value << 1 | open_drain``
set digital out level  0x04    ``pin << 2 | level``
set pin digital in     0x05    ``pin << 2 | pull`` (0 floating, 1 up, 2 down)
set change notify      0x06    ``pin << 2 | enable``
set pin PWM            0x08    ``pin & 0x3F``, ``enable << 7 | pwm``
set PWM duty cycle     0x09    ``pwm << 2 | fraction``, 2-byte duty
set PWM period         0x0A    ``(scale & 2) << 6 | pwm << 1 | (scale & 1)``, 2-byte period
set pin analog in      0x0B    ``pin`` (an analog-capable pin, :data:`ANALOG_PINS`)
set analog in sampling 0x0C    ``enable << 7 | pin``
soft close             0x1D    — (the board answers with the same byte and drops the link)
=====================  ======  =====================================================

PWM clock scales are encoded 1x → 0, 8x → 3, 64x → 2, 256x → 1; the period register
counts ``16 MHz / scale / f - 1``.

Board to host (:class:`Decoder`): establish connection (0x00, ``'IOIO'``, 8-byte hardware,
bootloader and firmware ids), soft reset (0x01), check-interface response (0x02, bit 0:
supported), digital input status (0x04, ``pin << 2 | level``) and the change-notify echo
(0x06, ``pin << 2 | enable``) and soft close (0x1D). Any other byte is a protocol error:
the decoder raises :class:`ProtocolError` and the caller soft-closes (a robot must not
guess at commands).

Analog inputs, as the IOIO samples them (the phone's ``AnalogInput.getVoltage()``): the
host opens a pin as an analog input (0x0B) and turns its sampling on (0x0C); the board
answers with the **analog format** (0x0C, ``n``, then the ``n`` sampled pins in the
order their samples will come, ``n <= 16``), and from then on sends **analog status**
messages (0x0B) of one 10-bit sample per pin of the last format: for every group of 4
pins a header byte with the samples' 2 low bits (the first pin's in bits 0-1, the
second's in 2-3, ...), then each sample's 8 high bits. A status is as long as the last
format says (``ceil(n / 4) + n`` argument bytes), so the decoder keeps that format; a
status before any format, a format of more than 16 pins, of a pin that is not
analog-capable or of a pin twice is a protocol error, and a soft reset forgets the
format. A sample ``s`` in [0, 1023] is ``s / 1023`` of the 3.3 V reference
(:func:`analog_code` rounds a voltage to it, :data:`Decoder` gives the voltage back).

The board's side (:class:`HostDecoder`, :func:`establish_connection`,
:func:`report_digital_in`, :func:`check_interface_response`) is what the
hardware-in-the-loop simulator (:mod:`hw.hil`) speaks: the same table read the other way.

Pin map (thesis Table 1): left wheel In1 = 10, In2 = 11, PWM = 12, encoder A/B = 36/37;
right wheel In1 = 5, In2 = 6, PWM = 7, encoder A/B = 34/35; battery LEDs on 22-25; and
ours (the thesis's robot has no ranger): the three infrared rangers' outputs on the
analog pins 31, 32, 33 (left, front, right: the order of
:data:`agents.observation.RANGE_NAMES`).
A motor command ``c`` in [-1000, 1000] drives the TB6593FNG as In1/In2 = (1, 0) forward,
(0, 1) backward, (0, 0) stop, with PWM duty ``|c| / 1000`` of the period.
"""

from __future__ import annotations

import math

__all__ = [
    "ProtocolError",
    "Decoder",
    "Quadrature",
    "PINS",
    "hard_reset",
    "soft_reset",
    "check_interface",
    "set_pin_digital_out",
    "set_digital_out_level",
    "set_pin_digital_in",
    "set_change_notify",
    "set_pin_pwm",
    "set_pwm_duty_cycle",
    "set_pwm_period",
    "set_pin_analog_in",
    "set_analog_in_sampling",
    "ranger_setup",
    "pwm_period_for",
    "motor_setup",
    "motor_command",
    "soft_close",
    "HostDecoder",
    "establish_connection",
    "report_digital_in",
    "check_interface_response",
    "report_analog_in_format",
    "report_analog_in_status",
    "analog_code",
    "ANALOG_PINS",
    "ANALOG_REF_V",
]

NUM_PINS = 48
NUM_PWM = 9
_SCALES = {1: 0, 8: 3, 64: 2, 256: 1}
CLOCK_HZ = 16_000_000
#: the IOIO-OTG's analog-capable pins, its ADC's reference (V) and largest sample
ANALOG_PINS = frozenset(range(31, 47))
ANALOG_REF_V = 3.3
ANALOG_MAX = 1023

#: thesis Table 1 (and §4.2.1 for the battery LEDs)
PINS = {
    "left": {"in1": 10, "in2": 11, "pwm": 12, "enc_a": 36, "enc_b": 37, "pwm_module": 0},
    "right": {"in1": 5, "in2": 6, "pwm": 7, "enc_a": 34, "enc_b": 35, "pwm_module": 1},
    "battery_leds": (22, 23, 24, 25),
    "rangers": (31, 32, 33),  # left, front, right: agents.observation.RANGE_NAMES's order
}


class ProtocolError(ValueError):
    """A byte stream or an argument that the protocol does not allow."""


def _pin(pin: int) -> int:
    if isinstance(pin, bool) or not isinstance(pin, int) or not 0 <= pin < NUM_PINS:
        raise ProtocolError(f"pin must be an integer in [0, {NUM_PINS}), got {pin!r}")
    return pin


def _analog_pin(pin: int) -> int:
    if _pin(pin) not in ANALOG_PINS:
        raise ProtocolError(f"pin {pin} is not an analog input (analog pins: {min(ANALOG_PINS)}-{max(ANALOG_PINS)})")
    return pin


def _pwm(num: int) -> int:
    if isinstance(num, bool) or not isinstance(num, int) or not 0 <= num < NUM_PWM:
        raise ProtocolError(f"PWM module must be an integer in [0, {NUM_PWM}), got {num!r}")
    return num


def _u16(v: int, name: str) -> bytes:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
        raise ProtocolError(f"{name} must be an integer in [0, 65535], got {v!r}")
    return bytes((v & 0xFF, v >> 8))


def hard_reset() -> bytes:
    return b"\x00IOIO"


def soft_reset() -> bytes:
    return b"\x01"


def soft_close() -> bytes:
    return b"\x1d"


def check_interface(interface_id: bytes) -> bytes:
    if not isinstance(interface_id, (bytes, bytearray)) or len(interface_id) != 8:
        raise ProtocolError("the interface id must be exactly 8 bytes")
    return b"\x02" + bytes(interface_id)


def set_pin_digital_out(pin: int, value: bool, open_drain: bool = False) -> bytes:
    return bytes((0x03, _pin(pin) << 2 | (2 if value else 0) | (1 if open_drain else 0)))


def set_digital_out_level(pin: int, level: bool) -> bytes:
    return bytes((0x04, _pin(pin) << 2 | (1 if level else 0)))


def set_pin_digital_in(pin: int, pull: str = "floating") -> bytes:
    codes = {"floating": 0, "up": 1, "down": 2}
    if pull not in codes:
        raise ProtocolError(f"pull must be one of {sorted(codes)}, got {pull!r}")
    return bytes((0x05, _pin(pin) << 2 | codes[pull]))


def set_change_notify(pin: int, enable: bool) -> bytes:
    return bytes((0x06, _pin(pin) << 2 | (1 if enable else 0)))


def set_pin_pwm(pin: int, pwm: int, enable: bool = True) -> bytes:
    return bytes((0x08, _pin(pin) & 0x3F, (0x80 if enable else 0) | _pwm(pwm)))


def set_pwm_duty_cycle(pwm: int, duty: int, fraction: int = 0) -> bytes:
    if isinstance(fraction, bool) or not isinstance(fraction, int) or not 0 <= fraction <= 3:
        raise ProtocolError(f"fraction must be 0..3, got {fraction!r}")
    return bytes((0x09, _pwm(pwm) << 2 | fraction)) + _u16(duty, "duty")


def set_pwm_period(pwm: int, period: int, scale: int = 1) -> bytes:
    if scale not in _SCALES:
        raise ProtocolError(f"scale must be one of {sorted(_SCALES)}, got {scale!r}")
    enc = _SCALES[scale]
    return bytes((0x0A, (enc & 2) << 6 | _pwm(pwm) << 1 | (enc & 1))) + _u16(period, "period")


def set_pin_analog_in(pin: int) -> bytes:
    return bytes((0x0B, _analog_pin(pin)))


def set_analog_in_sampling(pin: int, enable: bool) -> bytes:
    return bytes((0x0C, (0x80 if enable else 0) | _analog_pin(pin)))


def ranger_setup() -> bytes:
    """Open the rangers' pins as analog inputs and turn their sampling on."""
    out = b""
    for pin in PINS["rangers"]:
        out += set_pin_analog_in(pin) + set_analog_in_sampling(pin, True)
    return out


def pwm_period_for(freq_hz: float) -> tuple[int, int]:
    """``(period, scale)`` for a PWM frequency: the smallest scale whose period fits."""
    for scale in (1, 8, 64, 256):
        period = round(CLOCK_HZ / scale / freq_hz) - 1
        if 0 <= period <= 0xFFFF:
            return period, scale
    raise ProtocolError(f"no PWM period fits {freq_hz!r} Hz")


def motor_setup(freq_hz: float = 1000.0) -> bytes:
    """Open both wheels' direction pins (low) and PWM outputs (duty 0)."""
    period, scale = pwm_period_for(freq_hz)
    out = b""
    for side in ("left", "right"):
        p = PINS[side]
        out += set_pin_digital_out(p["in1"], False) + set_pin_digital_out(p["in2"], False)
        out += set_pin_pwm(p["pwm"], p["pwm_module"]) + set_pwm_period(p["pwm_module"], period, scale)
        out += set_pwm_duty_cycle(p["pwm_module"], 0)
        out += set_pin_digital_in(p["enc_a"]) + set_change_notify(p["enc_a"], True)
        out += set_pin_digital_in(p["enc_b"]) + set_change_notify(p["enc_b"], True)
    return out


def motor_command(side: str, command: float, period: int) -> bytes:
    """Direction pins and PWM duty for a command in [-1000, 1000] (clipped; NaN refused)."""
    if side not in ("left", "right"):
        raise ProtocolError(f"side must be 'left' or 'right', got {side!r}")
    if not isinstance(command, (int, float)) or isinstance(command, bool) or not math.isfinite(command):
        raise ProtocolError(f"a motor command must be a finite number, got {command!r}")
    c = max(-1000.0, min(1000.0, float(command)))
    p = PINS[side]
    forward, backward = c > 0, c < 0
    duty = round(abs(c) / 1000.0 * period)
    return (
        set_digital_out_level(p["in1"], forward)
        + set_digital_out_level(p["in2"], backward)
        + set_pwm_duty_cycle(p["pwm_module"], duty)
    )


class _StreamDecoder:
    """An incremental decoder of one direction's messages: ``feed(bytes)`` returns the
    complete messages as tuples (``_message``), keeps a partial one for the next call,
    and raises :class:`ProtocolError` on an opcode outside ``_LENGTHS`` (argument bytes
    per opcode; ``None``: the message's own bytes say, :meth:`_length`) or a bad
    argument."""

    _LENGTHS: dict[int, int | None] = {}
    _FROM = ""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple]:
        self._buf += data
        out = []
        while self._buf:
            op = self._buf[0]
            if op not in self._LENGTHS:
                raise ProtocolError(f"unexpected opcode 0x{op:02x} from the {self._FROM}")
            args = self._LENGTHS[op]
            need = 1 + (args if args is not None else self._length(op, self._buf))
            if len(self._buf) < need:
                break
            msg, self._buf = bytes(self._buf[:need]), self._buf[need:]
            out.append(self._message(op, msg))
        return out

    def _length(self, op: int, buf: bytearray) -> int:
        """The argument bytes of a variable-length message from its first bytes (more
        than ``buf`` holds when they have not all come)."""
        raise NotImplementedError

    def _message(self, op: int, msg: bytes) -> tuple:
        raise NotImplementedError


class Decoder(_StreamDecoder):
    """The host's decoder of the board's messages (module docstring): an analog format
    gives ``("analog_format", pins)``, an analog status ``("analog_in", ((pin, volts),
    ...))`` in the format's order, each voltage ``sample / 1023 * 3.3`` as
    ``AnalogInput.getVoltage()`` gives it."""

    _LENGTHS = {0x00: 28, 0x01: 0, 0x02: 1, 0x04: 1, 0x06: 1, 0x0B: None, 0x0C: None, 0x1D: 0}
    _FROM = "board"

    def __init__(self) -> None:
        super().__init__()
        self.analog_pins: tuple = ()  # the last analog format's pins

    def _length(self, op: int, buf: bytearray) -> int:
        if op == 0x0C:  # analog format: n, then n pins
            if len(buf) < 2:
                return 1
            n = buf[1]
            if n > len(ANALOG_PINS):
                raise ProtocolError(f"analog format: {n} pins, the board has {len(ANALOG_PINS)} analog inputs")
            return 1 + n
        n = len(self.analog_pins)  # analog status: as the last format says
        if n == 0:
            raise ProtocolError("analog status before any analog format (or of no pins)")
        return (n + 3) // 4 + n

    def _message(self, op: int, msg: bytes) -> tuple:
        if op == 0x00:
            if msg[1:5] != b"IOIO":
                raise ProtocolError("bad establish-connection magic")
            return ("established", msg[5:13], msg[13:21], msg[21:29])
        if op == 0x01:
            self.analog_pins = ()
            return ("soft_reset",)
        if op == 0x0C:
            pins = tuple(msg[2:])
            for pin in pins:
                if pin not in ANALOG_PINS:
                    raise ProtocolError(f"analog format: pin {pin} is not an analog input")
            if len(set(pins)) != len(pins):
                raise ProtocolError(f"analog format: a pin is listed twice in {list(pins)}")
            self.analog_pins = pins
            return ("analog_format", pins)
        if op == 0x0B:
            values, k = [], 1
            for i, pin in enumerate(self.analog_pins):
                if i % 4 == 0:
                    header, k = msg[k], k + 1
                values.append((pin, (msg[k] << 2 | (header >> (2 * (i % 4))) & 3) * ANALOG_REF_V / ANALOG_MAX))
                k += 1
            return ("analog_in", tuple(values))
        if op == 0x02:
            return ("interface", bool(msg[1] & 1))
        if op == 0x04:
            return ("digital_in", msg[1] >> 2, bool(msg[1] & 1))
        if op == 0x1D:
            return ("soft_close",)
        return ("change_notify", msg[1] >> 2, bool(msg[1] & 1))


# ----------------------------------------------------------------------------- board side
def establish_connection(hardware: bytes, bootloader: bytes, firmware: bytes) -> bytes:
    for name, v in (("hardware", hardware), ("bootloader", bootloader), ("firmware", firmware)):
        if not isinstance(v, (bytes, bytearray)) or len(v) != 8:
            raise ProtocolError(f"the {name} id must be exactly 8 bytes")
    return b"\x00IOIO" + bytes(hardware) + bytes(bootloader) + bytes(firmware)


def check_interface_response(supported: bool) -> bytes:
    return bytes((0x02, 1 if supported else 0))


def report_digital_in(pin: int, level: bool) -> bytes:
    return bytes((0x04, _pin(pin) << 2 | (1 if level else 0)))


def analog_code(volts: float) -> int:
    """The ADC's sample of a voltage: ``round(V / 3.3 * 1023)`` within [0, 1023]."""
    if isinstance(volts, bool) or not isinstance(volts, (int, float)) or not math.isfinite(volts):
        raise ProtocolError(f"a voltage must be a finite number, got {volts!r}")
    return max(0, min(ANALOG_MAX, round(volts / ANALOG_REF_V * ANALOG_MAX)))


def report_analog_in_format(pins) -> bytes:
    pins = tuple(pins)
    if len(pins) > len(ANALOG_PINS) or len(set(pins)) != len(pins):
        raise ProtocolError(f"an analog format lists at most {len(ANALOG_PINS)} distinct pins, got {pins!r}")
    return bytes((0x0C, len(pins))) + bytes(_analog_pin(p) for p in pins)


def report_analog_in_status(samples) -> bytes:
    """An analog status of 10-bit ``samples``, one per pin of the last format, in its order."""
    samples = tuple(samples)
    for s in samples:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= ANALOG_MAX:
            raise ProtocolError(f"an analog sample must be an integer in [0, {ANALOG_MAX}], got {s!r}")
    out = bytearray((0x0B,))
    for g in range(0, len(samples), 4):
        group = samples[g : g + 4]
        out.append(sum((s & 3) << (2 * i) for i, s in enumerate(group)))
        out += bytes(s >> 2 for s in group)
    return bytes(out)


class HostDecoder(_StreamDecoder):
    """The board's incremental decoder of the host's messages (the module table):
    ``feed(bytes)`` returns complete messages as tuples, ``("pwm_duty", pwm, duty,
    fraction)``, ``("digital_out_level", pin, level)`` and so on, keeps a partial one,
    and raises :class:`ProtocolError` on an opcode outside the table or a bad argument
    (a pin beyond 47, a PWM module beyond 8, the hard reset's magic, an analog input on
    a pin that has none). ``("pin_analog_in", pin)`` and ``("analog_sampling", pin,
    enable)`` are the analog messages."""

    _LENGTHS = {
        0x00: 4, 0x01: 0, 0x02: 8, 0x03: 1, 0x04: 1, 0x05: 1, 0x06: 1, 0x08: 2, 0x09: 3, 0x0A: 3, 0x0B: 1, 0x0C: 1,
        0x1D: 0,
    }  # fmt: skip
    _FROM = "host"
    _SCALE_OF = {v: k for k, v in _SCALES.items()}

    def _message(self, op: int, m: bytes) -> tuple:
        if op == 0x00:
            if m[1:5] != b"IOIO":
                raise ProtocolError("bad hard-reset magic")
            return ("hard_reset",)
        if op == 0x01:
            return ("soft_reset",)
        if op == 0x02:
            return ("check_interface", m[1:9])
        if op == 0x1D:
            return ("soft_close",)
        if op == 0x0B:
            return ("pin_analog_in", _analog_pin(m[1]))
        if op == 0x0C:
            return ("analog_sampling", _analog_pin(m[1] & 0x7F), bool(m[1] & 0x80))
        if op in (0x03, 0x04, 0x05, 0x06):
            pin, low = _pin(m[1] >> 2), m[1] & 3
            if op == 0x03:
                return ("digital_out", pin, bool(low & 2), bool(low & 1))
            if op == 0x04:
                return ("digital_out_level", pin, bool(low & 1))
            if op == 0x05:
                if low == 3:
                    raise ProtocolError("pull code 3 is not defined")
                return ("digital_in", pin, ("floating", "up", "down")[low])
            return ("change_notify", pin, bool(low & 1))
        if op == 0x08:
            return ("pin_pwm", _pin(m[1] & 0x3F), _pwm(m[2] & 0x7F), bool(m[2] & 0x80))
        if op == 0x09:
            return ("pwm_duty", _pwm(m[1] >> 2), m[2] | m[3] << 8, m[1] & 3)
        enc = (m[1] >> 6) & 2 | (m[1] & 1)
        return ("pwm_period", _pwm((m[1] >> 1) & 0x1F), m[2] | m[3] << 8, self._SCALE_OF[enc])


class Quadrature:
    """Quadrature decoding of encoder channel levels into counts, wheel angle and speed.

    ``update(a, b)`` takes the levels after an edge; a valid transition adds ±1 count
    (the Gray sequence AB = 00, 01, 11, 10, that is B leading A, counts up; which way that
    turns the wheel is a wiring fact to check once), an impossible one (both channels
    changed: a missed edge) is counted in ``errors`` and ignored. ``sample(t_s)``, once
    per control tick, sets ``speed_rad_s`` to the counts since the previous sample over
    the time between them (a window shorter than ``min_window_s`` keeps the last
    speed). ``counts_per_rev`` is the wheel's (measure it: turn the wheel once by hand
    and read ``count``)."""

    _STEP = {(0, 1): 1, (1, 3): 1, (3, 2): 1, (2, 0): 1, (1, 0): -1, (3, 1): -1, (2, 3): -1, (0, 2): -1}

    def __init__(self, counts_per_rev: int = 1920, min_window_s: float = 0.004) -> None:
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) or counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
        self.counts_per_rev = counts_per_rev
        self.min_window_s = min_window_s
        self.state = None
        self.count = 0
        self.errors = 0
        self.speed_rad_s = 0.0
        self._last_count, self._last_t = 0, None

    def update(self, a: bool, b: bool) -> None:
        s = (1 if a else 0) << 1 | (1 if b else 0)
        if self.state is not None and s != self.state:
            step = self._STEP.get((self.state, s))
            if step is None:
                self.errors += 1
            else:
                self.count += step
        self.state = s

    def sample(self, t_s: float) -> float:
        if self._last_t is None:
            self._last_count, self._last_t = self.count, t_s
        elif t_s - self._last_t >= self.min_window_s:
            self.speed_rad_s = (
                (self.count - self._last_count) * 2 * math.pi / self.counts_per_rev / (t_s - self._last_t)
            )
            self._last_count, self._last_t = self.count, t_s
        return self.speed_rad_s

    @property
    def angle_rad(self) -> float:
        return self.count * 2 * math.pi / self.counts_per_rev
