r"""Hardware in the loop: a simulated IOIO board and robot, spoken to over loopback TCP.

The phone program (:class:`hw.phone.PhoneLoop` with :class:`hw.runtime.Runtime`) runs
unmodified; only its IMU and the far end of its board link are simulated.

* :class:`SimRobot`, the body: the foundation's yaw model (:func:`agents.derive_balancer`,
  the arena's robot :data:`agents.params.ARENA_ROBOT`) integrated with RK4 in steps of
  at most ``physics_dt_s`` (1 ms), its wheel torques from :class:`agents.motor.DCMotor`
  of the commands the board's pins express, evaluated inside each RK4 stage (the
  wheels' back-EMF time constant is about 6 ms, close to the control period, so a
  torque held over a step would misstate it): the model's motor step
  (:mod:`agents.model`), the one the arena steps with.
  Quadrature encoders on the relative wheel angles ``phi_i - theta``
  (``phi_L,R = phi -+ (d / 2r) psi``), ``counts_per_rev`` per turn. The phone's IMU
  is :class:`agents.imu.PhoneImu` (the arena's observer reads the same model): a
  sample every 5-6 ms, tilt and gyro with bias and white noise, the physics step cut
  at each sample's time; its generator is derived from the run's
  (:func:`agents.imu.imu_generators`), so its samples are
  what the arena's IMU gives for the same generator.
* Its surroundings, optional (:class:`Scene`): a room's walls and boxes on the floor,
  the robot's start point and heading. The three infrared rangers see them by the
  arena's law (:mod:`agents.ranger`: the same rays, wall and box geometry, noise
  ``s0 + s1 d`` from the ranger's own generator, :class:`agents.ranger.RangeParams`
  seeded like the run, and the 38.3 ms hold: a reading at the end of the first physics
  step at or after ``k period``), and each reading's output voltage is
  :func:`hw.phone.volts_from_range` of it. The body has no contact forces: a robot that
  reaches a surface passes into it; the run records the least clearance (axle point to
  surface) and the first contact (within ``footprint_radius_m`` + 1 mm,
  :data:`agents.ranger.CONTACT_MARGIN_M`), and with a scene a contact fails the run.
  Without a scene the rangers see nothing: their pins read 0 V, which the phone reads
  as r_max.
* :class:`SimBoard`, the IOIO: a TCP server on 127.0.0.1 that sends the
  establish-connection message, answers the interface check, keeps the pin state from
  :class:`hw.ioio.HostDecoder`'s messages, drives the motors (TB6593FNG: In1/In2 give
  the sign, the PWM duty over the period the magnitude) and reports every encoder edge
  on a change-notify pin as a digital-input message. Analog inputs the host opens and
  samples (the rangers' pins; any other analog pin reads 0 V) get the analog format
  when the sampled set changes and an analog status whenever a sample changed (the
  firmware samples at 1 kHz; the values between are the same), each voltage rounded
  to the 10-bit ADC's step (:func:`hw.ioio.analog_code`). A soft close, a protocol
  error or a dropped connection resets every pin (motors off), as the firmware does.
* :func:`run_hil`, the harness, in simulated time: events at the phone's ticks
  (5 ms apart with Gaussian jitter), the watchdog's 1 ms polls and injected faults;
  between events the board integrates the robot. Bytes really cross the loopback
  socket; the harness waits for them to arrive before the other side acts, so a run
  is deterministic for a seed.

The disturbance of an upright start: :func:`run_hil` with ``start="upright"`` starts
the body tilted by :data:`UPRIGHT_TILT_DEG` (5 deg), forward or back by the seed, at
rest. Exactly upright is an equilibrium that even a zero controller (all gains 0)
"holds" forever, so a success from there would prove nothing; from 5 deg a robot with
no control falls onto its bumper and fails, and a balancing controller must first
bring the tilt back within the +-5 deg band (standing is only counted from there).
:func:`run_hil_realtime` (a timing tool with no success verdict) starts exactly upright.

Arguments are checked: ``seconds`` a finite time > 0, ``excite`` in [0,
:data:`MAX_EXCITE`] (the command range), ``stand_within_s`` finite > 0, every fault
time finite and >= 0; a bad one raises :class:`ValueError` naming it.

Fault injection (``faults``, each at a time ``t_s``): ``stall`` (the phone's tick thread
blocks for ``duration_s``), ``drop_link`` (the connection breaks), ``corrupt`` (the
board sends a byte outside the protocol) and ``stale_imu`` (the IMU stops
delivering). Each fault's ``motors_off_after_s`` is the time from the fault to the
moment the board's both motor commands are 0.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from agents import derive_balancer
from agents.imu import ImuParams, PhoneImu, imu_generators
from agents.model import custom_step_backend, motor_parameter_row
from agents.body import BodyGeometry
from agents.motor import DCMotor, MotorParams
from agents.observation import INDEX as OBSERVATION_INDEX
from agents.observation import RANGE_NAMES
from agents.params import ARENA_ROBOT, BalancerParams
from agents.ranger import CONTACT_MARGIN_M, RangeParams, next_reading_s, rays, reading, surface_clearance, surface_distances
from hw import ioio
from hw.phone import ImuSample, PhoneLoop, volts_from_range
from hw.runtime import Runtime, Safety
from hw.telemetry import Telemetry
from hw.transport import LinkLost, TcpLink
from untrusted import short

__all__ = [
    "Scene",
    "SimRobot",
    "SimBoard",
    "HilResult",
    "run_hil",
    "run_hil_realtime",
    "FAULTS",
    "UPRIGHT_TILT_DEG",
    "MAX_EXCITE",
]

FAULTS = ("stall", "drop_link", "corrupt", "stale_imu")
#: the initial tilt of :func:`run_hil`'s upright start (module docstring)
UPRIGHT_TILT_DEG = 5.0
#: the largest excitation step: the motor command range
MAX_EXCITE = 1000.0
_GRAY = ((0, 0), (0, 1), (1, 1), (1, 0))
#: a scene's coordinates and sizes are within this (m), its boxes at most this many
MAX_SCENE_M = 1000.0
MAX_BOXES = 256
SUPPORTED_INTERFACES = (b"IOIO0003", b"IOIO0004", b"IOIO0005")


def _numbers(value, k: int, name: str) -> tuple:
    """``value`` as ``k`` finite floats within +-MAX_SCENE_M, else a ValueError naming it."""
    if not isinstance(value, (list, tuple)) or len(value) != k:
        raise ValueError(f"{name} must be {k} numbers, got {short(value)}")
    out = []
    for j, v in enumerate(value):
        f = _finite(v)
        if f is None or abs(f) > MAX_SCENE_M:
            raise ValueError(f"{name}[{j}] must be a finite number of metres within +-{MAX_SCENE_M:g}, got {short(v)}")
        out.append(f)
    return tuple(out)


def _rectangle(value, name: str) -> tuple:
    x0, y0, x1, y1 = _numbers(value, 4, name)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"{name} must be (x_min, y_min, x_max, y_max) with x_min < x_max and y_min < y_max, got {short(value)}")
    return (x0, y0, x1, y1)


@dataclass(frozen=True)
class Scene:
    """The simulated robot's surroundings (module docstring), in floor coordinates (m):
    ``room_m`` the rectangle ``(x_min, y_min, x_max, y_max)`` of the walls' surfaces
    (None: no walls), ``boxes_m`` axis-aligned boxes of the same form, the robot's
    ``start_m`` (its axle's floor point) and ``heading_deg`` (0: along +x, + counter-
    clockwise), and its ``footprint_radius_m`` (the rays start at its edge; the arena's
    robot's, :attr:`agents.body.BodyGeometry.footprint_radius_m`, as :class:`arena.world.ArenaConfig`'s). Checked when made: a bad field raises a
    ValueError naming it, and so does a start that touches a surface."""

    room_m: tuple | None = None
    boxes_m: tuple = ()
    start_m: tuple = (0.0, 0.0)
    heading_deg: float = 0.0
    footprint_radius_m: float = BodyGeometry.footprint_radius_m

    FIELDS = ("room_m", "boxes_m", "start_m", "heading_deg", "footprint_radius_m")

    def __post_init__(self) -> None:
        if self.room_m is not None:
            object.__setattr__(self, "room_m", _rectangle(self.room_m, "scene.room_m"))
        if not isinstance(self.boxes_m, (list, tuple)) or len(self.boxes_m) > MAX_BOXES:
            raise ValueError(f"scene.boxes_m must be a list of at most {MAX_BOXES} boxes, got {short(self.boxes_m)}")
        boxes = tuple(_rectangle(b, f"scene.boxes_m[{k}]") for k, b in enumerate(self.boxes_m))
        object.__setattr__(self, "boxes_m", boxes)
        object.__setattr__(self, "start_m", _numbers(self.start_m, 2, "scene.start_m"))
        heading = _finite(self.heading_deg)
        if heading is None or abs(heading) > 360.0:
            raise ValueError(f"scene.heading_deg must be a finite angle within +-360 deg, got {short(self.heading_deg)}")
        object.__setattr__(self, "heading_deg", heading)
        r = _finite(self.footprint_radius_m)
        if r is None or not 0.0 < r <= 1.0:
            raise ValueError(f"scene.footprint_radius_m must be in (0, 1] m, got {short(self.footprint_radius_m)}")
        object.__setattr__(self, "footprint_radius_m", r)
        if self.room_m is not None and not self._inside(self.start_m, self.room_m):
            raise ValueError(f"scene.start_m {self.start_m} is outside scene.room_m {self.room_m}")
        if self.clearance(np.asarray([self.start_m])) <= r + CONTACT_MARGIN_M:
            raise ValueError(f"scene.start_m {self.start_m}: the robot (radius {r} m) starts touching a wall or a box")

    @staticmethod
    def _inside(p, rect) -> bool:
        return rect[0] < p[0] < rect[2] and rect[1] < p[1] < rect[3]

    @classmethod
    def from_data(cls, data) -> Scene:
        """A scene from untrusted JSON data (a dict of :attr:`FIELDS`; unknown keys are errors)."""
        if not isinstance(data, dict):
            raise ValueError(f"a scene is a JSON object with keys among {', '.join(cls.FIELDS)}, got {short(data)}")
        for key in data:
            if key not in cls.FIELDS:
                raise ValueError(f"scene: unknown key {short(key)} (keys: {', '.join(cls.FIELDS)})")
        return cls(**data)

    def distances(self, p: np.ndarray, psi: float) -> np.ndarray:
        """The true distances (m) along the rays of a robot at ``p`` heading ``psi``, (1, K)."""
        o, u = rays(np.asarray([p], dtype=float), np.asarray([psi], dtype=float), self.footprint_radius_m)
        return surface_distances(o, u, self.room_m, 0.0, self.boxes_m)

    def clearance(self, p: np.ndarray) -> float:
        """The distance (m) from the floor point ``p`` (1, 2) to the nearest surface."""
        return float(surface_clearance(np.asarray(p, dtype=float), self.room_m, 0.0, self.boxes_m)[0])


def _physics():
    """The backend of one RK4 step of the body with its motors inside the derivative:
    the model's motor step (:mod:`agents.model`, ``functions["motor_step"]``, the one
    the arena steps with), its C generated ahead; numpy replays it where the kernels
    were not built. Its parameter row is :func:`agents.model.motor_parameter_row`."""
    return custom_step_backend(derive_balancer(yaw=True).functions["motor_step"])


class SimRobot:
    """The simulated body, motors, encoders, IMU and rangers (module docstring).
    ``start``: ``"lying"`` on the bumper (front or back by ``rng``) or ``"upright"``,
    tilted by ``tilt_rad`` (0: exactly upright), at rest; with a ``scene``, at its start
    point and heading among its walls and boxes, the rangers' figures and noise
    generator ``ranging`` (default :class:`agents.ranger.RangeParams`)."""

    def __init__(
        self,
        rng: np.random.Generator,
        params: BalancerParams = ARENA_ROBOT,
        motor: MotorParams | None = None,
        start: str = "lying",
        imu: ImuParams | None = None,
        physics_dt_s: float = 0.001,
        counts_per_rev: int = 1920,
        tilt_rad: float = 0.0,
        scene: Scene | None = None,
        ranging: RangeParams | None = None,
    ) -> None:
        self.params, self.rng = params, rng
        self.motor = DCMotor(motor)
        self.half = params.wheel_separation_m / (2 * params.wheel_radius_m)
        self._p = motor_parameter_row(params, self.motor.params)
        self._backend = _physics()
        self.x = np.zeros(8)
        if start == "lying":
            self.x[2] = (1.0 if rng.random() < 0.5 else -1.0) * params.bumper_angle_rad
        elif start != "upright":
            raise ValueError(f"start must be 'lying' or 'upright', got {start!r}")
        elif _finite(tilt_rad) is None or not abs(tilt_rad) < params.bumper_angle_rad:
            raise ValueError(f"tilt_rad must be finite and short of the bumper, got {tilt_rad!r}")
        else:
            self.x[2] = tilt_rad
        self.t = 0.0
        self.dt = physics_dt_s
        self.commands = np.zeros(2)
        self.cpr = counts_per_rev
        self.counts = [0, 0]
        #: the phone's IMU (:class:`agents.imu.PhoneImu`), its generator derived from ``rng``
        self.imu = PhoneImu(imu or ImuParams(), imu_generators(rng, 1), self.x[2:4].reshape(1, 2), 0.0)
        self.imu_samples: list[ImuSample] = []
        self._keep_imu_sample()
        self.imu_on = True
        self.trace_t: list[float] = []
        self.trace_theta: list[float] = []
        self.scene = scene
        #: the rangers' held reading (m, RANGE_NAMES's order), None without a scene
        self.range_m: tuple | None = None
        #: every reading: (t, p_x, p_y, psi, reading), for the sim/phone comparison
        self.range_trace: list[tuple] = []
        self.min_clearance_m: float | None = None
        self.touched_at_s: float | None = None
        if scene is not None:
            self.x[6:8] = scene.start_m
            self.x[4] = math.radians(scene.heading_deg)
            self.ranging = ranging or RangeParams()
            self._range_rng = np.random.default_rng(self.ranging.seed)
            self._take_reading()
            self._check_contact()

    def _take_reading(self) -> None:
        """A ranger reading now (:mod:`agents.ranger`), held until the next is due."""
        x = self.x
        z = reading(self.scene.distances(x[6:8], x[4]), self.ranging, self._range_rng)[0]
        self.range_m = tuple(float(v) for v in z)
        self.range_trace.append((self.t, float(x[6]), float(x[7]), float(x[4]), self.range_m))
        self._next_range_s = next_reading_s(self.t, self.ranging.period_s)

    def _check_contact(self) -> None:
        c = self.scene.clearance(self.x[6:8].reshape(1, 2))
        if self.min_clearance_m is None or c < self.min_clearance_m:
            self.min_clearance_m = c
        if self.touched_at_s is None and c <= self.scene.footprint_radius_m + CONTACT_MARGIN_M:
            self.touched_at_s = self.t

    def range_volts(self) -> tuple:
        """The rangers' output voltages (V): the held reading through the curve's
        inverse, 0 V without a scene (nothing fitted: the pins pulled low)."""
        if self.range_m is None:
            return (0.0,) * len(RANGE_NAMES)
        return tuple(volts_from_range(z) for z in self.range_m)

    def rel_angles(self) -> tuple[float, float]:
        x = self.x
        return x[0] - self.half * x[4] - x[2], x[0] + self.half * x[4] - x[2]

    def _keep_imu_sample(self) -> None:
        imu = self.imu
        self.imu_samples.append(ImuSample(float(imu.value[0, 0]), float(imu.value[0, 1]), float(imu.stamp_s[0])))

    def latest(self, now_s: float):
        """The phone's IMU reading: the newest sample taken at or before ``now_s``."""
        s = self.imu_samples
        return s[-1] if s and s[-1].stamp_s <= now_s else (s[-2] if len(s) > 1 else None)

    def advance(self, t_end: float) -> list[tuple[int, int]]:
        """Integrate to ``t_end``; returns the encoder edges in order, as
        ``(wheel, channel, new level)``."""
        edges = []
        while self.t < t_end - 1e-12:
            h = min(self.dt, t_end - self.t)
            next_imu = float(self.imu.next_s[0])
            if self.imu_on and next_imu <= self.t + h:
                h = max(next_imu - self.t, 1e-9)
            self.x = self._backend.step(self.x.reshape(1, 8), self.commands.reshape(1, 2), self._p, h, 1)[0]
            self.t += h
            if not np.all(np.isfinite(self.x)):
                raise FloatingPointError(f"the simulated robot's state is not finite at t = {self.t:.3f} s")
            for k, ang in enumerate(self.rel_angles()):
                c = math.floor(ang / (2 * math.pi) * self.cpr)
                while c != self.counts[k]:
                    old = self.counts[k]
                    self.counts[k] += 1 if c > old else -1
                    a0, _ = _GRAY[old % 4]
                    a1, b1 = _GRAY[self.counts[k] % 4]
                    edges.append((k, 0, a1) if a0 != a1 else (k, 1, b1))
            if self.imu_on and self.t >= next_imu - 1e-12:
                self.imu.take([0], self.x[2:4], [self.t])
                self._keep_imu_sample()
            if self.scene is not None:
                self._check_contact()
                if self.t + 1e-12 >= self._next_range_s:
                    self._take_reading()
            self.trace_t.append(self.t)
            self.trace_theta.append(float(self.x[2]))
        return edges

    def levels(self, wheel: int) -> tuple[int, int]:
        return _GRAY[self.counts[wheel] % 4]


class SimBoard:
    """The simulated IOIO-OTG (module docstring): ``accept()``, then ``pump()`` to
    take the host's bytes and ``advance(t)`` to move the robot and report edges."""

    def __init__(self, robot: SimRobot, battery_leds: int = 4) -> None:
        self.robot = robot
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.link: TcpLink | None = None
        self.decoder = ioio.HostDecoder()
        self.battery_leds = battery_leds
        self.corrupt_next = False
        self.closed_reason = ""
        self.off_since: float | None = 0.0
        self._reset_pins()

    def _reset_pins(self) -> None:
        self.levels: dict[int, bool] = {}
        self.notify: set[int] = set()
        self.pwm_of_pin: dict[int, int] = {}
        self.duty: dict[int, int] = {}
        self.period: dict[int, int] = {}
        self.analog: set[int] = set()  # pins opened as analog inputs
        self.sampled: list[int] = []  # the analog format: pins sampled, in report order
        self._sent_samples: tuple | None = None
        self._apply_motors()

    def accept(self, timeout_s: float = 5.0) -> None:
        self.server.settimeout(timeout_s)
        sock, _ = self.server.accept()
        self.link = TcpLink(sock)
        self.link.send(ioio.establish_connection(b"SPRK0020", b"IOIO0400", b"IOIO0507"))

    def _input_level(self, pin: int) -> bool:
        for k, side in enumerate(("left", "right")):
            p = ioio.PINS[side]
            if pin in (p["enc_a"], p["enc_b"]):
                return bool(self.robot.levels(k)[0 if pin == p["enc_a"] else 1])
        leds = ioio.PINS["battery_leds"]
        if pin in leds:
            return leds.index(pin) < self.battery_leds
        return False

    def _samples(self) -> tuple:
        """The ADC's samples of the sampled pins: the rangers' voltages, 0 V elsewhere."""
        volts = dict(zip(ioio.PINS["rangers"], self.robot.range_volts()))
        return tuple(ioio.analog_code(volts.get(pin, 0.0)) for pin in self.sampled)

    def _command(self, side: str) -> float:
        p = ioio.PINS[side]
        in1, in2 = self.levels.get(p["in1"], False), self.levels.get(p["in2"], False)
        pwm = self.pwm_of_pin.get(p["pwm"])
        if pwm is None or in1 == in2 or not self.period.get(pwm):
            return 0.0
        frac = min(1.0, self.duty.get(pwm, 0) / self.period[pwm])
        return 1000.0 * frac * (1.0 if in1 else -1.0)

    def _apply_motors(self) -> None:
        c = np.array([self._command("left"), self._command("right")])
        self.robot.commands = c
        if np.all(c == 0):
            if self.off_since is None:
                self.off_since = self.robot.t
        else:
            self.off_since = None

    def close(self, reason: str) -> None:
        """Drop the connection and reset every pin (motors off)."""
        if self.link is not None:
            self.link.close()
        self.closed_reason = self.closed_reason or reason
        self._reset_pins()

    def pump(self, expect_total: int | None = None, timeout_s: float = 2.0) -> None:
        """Take the host's bytes; with ``expect_total``, wait until that many have come."""
        if self.link is None or self.link.closed:
            return
        out = b""
        try:
            while True:
                data = self.link.receive(0.0 if expect_total is None else timeout_s)
                for msg in self.decoder.feed(data):
                    out += self._handle(msg)
                    if self.link.closed:
                        return
                if expect_total is None or self.link.bytes_received >= expect_total or not data:
                    break
            if out:
                self.link.send(out)
        except ioio.ProtocolError as exc:
            self.close(f"protocol error: {exc}")
        except LinkLost as exc:
            self.close(f"link lost: {exc}")

    def _not_analog(self, pin: int) -> bytes:
        """A pin set digital stops being an analog input (a new format if it was sampled)."""
        self.analog.discard(pin)
        self._apply_motors()
        if pin not in self.sampled:
            return b""
        self.sampled.remove(pin)
        self._sent_samples = None
        return ioio.report_analog_in_format(self.sampled)

    def _handle(self, msg: tuple) -> bytes:
        kind = msg[0]
        if kind == "check_interface":
            return ioio.check_interface_response(msg[1] in SUPPORTED_INTERFACES)
        if kind == "digital_out":
            self.levels[msg[1]] = msg[2]
            return self._not_analog(msg[1])
        elif kind == "digital_out_level":
            self.levels[msg[1]] = msg[2]
        elif kind == "digital_in":
            self.levels.pop(msg[1], None)
            return self._not_analog(msg[1])
        elif kind == "pin_analog_in":
            self.levels.pop(msg[1], None)
            self.analog.add(msg[1])
        elif kind == "analog_sampling":
            pin, enable = msg[1], msg[2]
            if pin not in self.analog:
                raise ioio.ProtocolError(f"analog sampling of pin {pin}, which is not an analog input")
            if enable == (pin in self.sampled):
                return b""
            if enable:
                self.sampled.append(pin)
            else:
                self.sampled.remove(pin)
            self._sent_samples = None  # a new format: its first status is due
            return ioio.report_analog_in_format(self.sampled)
        elif kind == "change_notify":
            if msg[2]:
                self.notify.add(msg[1])
                self._apply_motors()
                return ioio.report_digital_in(msg[1], self._input_level(msg[1]))
            self.notify.discard(msg[1])
        elif kind == "pin_pwm":
            if msg[3]:
                self.pwm_of_pin[msg[1]] = msg[2]
            else:
                self.pwm_of_pin.pop(msg[1], None)
        elif kind == "pwm_period":
            self.period[msg[1]] = msg[2] + 1
        elif kind == "pwm_duty":
            self.duty[msg[1]] = msg[2]
        elif kind in ("soft_reset", "hard_reset"):
            self._reset_pins()
        elif kind == "soft_close":
            try:
                self.link.send(ioio.soft_close())
            except LinkLost:
                pass
            self.close("soft close")
            return b""
        self._apply_motors()
        return b""

    def advance(self, t_end: float) -> None:
        """Integrate the robot to ``t_end`` and report the encoder edges."""
        edges = self.robot.advance(t_end)
        if self.link is None or self.link.closed:
            return
        out = bytearray()
        for wheel, ch, level in edges:
            p = ioio.PINS[("left", "right")[wheel]]
            pin = p["enc_a"] if ch == 0 else p["enc_b"]
            if pin in self.notify:
                out += ioio.report_digital_in(pin, bool(level))
        if self.sampled:
            samples = self._samples()
            if samples != self._sent_samples:
                out += ioio.report_analog_in_status(samples)
                self._sent_samples = samples
        if self.corrupt_next:
            out += b"\x7f"
            self.corrupt_next = False
        if out:
            try:
                self.link.send(bytes(out))
            except LinkLost as exc:
                self.close(f"link lost: {exc}")


class _SyncedLink:
    """The phone's end of the loopback link in the harness: a receive first waits for
    every byte the board has sent so far (simulated time stands still meanwhile)."""

    def __init__(self, link: TcpLink, board: SimBoard) -> None:
        self.inner, self.board = link, board

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def send(self, data: bytes) -> None:
        self.inner.send(data)

    def receive(self, timeout_s: float = 0.0) -> bytes:
        out = b""
        board = self.board.link
        want = board.bytes_sent if board is not None else 0
        while True:
            try:
                data = self.inner.receive(0.0 if self.inner.bytes_received >= want else 2.0)
            except LinkLost:
                if out:
                    return out
                raise
            out += data
            if self.inner.bytes_received >= want or not data:
                return out


@dataclass
class HilResult:
    """The outcome of a hardware-in-the-loop run (times in simulated seconds)."""

    duration_s: float
    stood_up_at_s: float | None
    balanced_s: float
    max_tilt_after_stand_deg: float
    last10_within_5deg: bool
    success: bool
    ticks: int
    phone_fault: str
    board_closed: str
    faults: list = field(default_factory=list)
    tick_compute_us: dict = field(default_factory=dict)
    telemetry: list = field(default_factory=list)
    diverged: str = ""  # why the simulation stopped, if its state stopped being finite
    start_tilt_deg: float = 0.0  # the body's tilt at t = 0 (the upright start's disturbance)
    # with a scene: the least axle-to-surface distance (m) and the first contact (s);
    # the heading's change (deg, + counter-clockwise); per tick the ranges the phone's
    # observation carried and the simulator's held reading ({"t", "phone", "sim"}, m,
    # RANGE_NAMES's order; sim None without a scene); every reading the simulator took
    # with the pose it took it at ((t, p_x, p_y, psi, reading))
    min_clearance_m: float | None = None
    touched_at_s: float | None = None
    yaw_change_deg: float = 0.0
    ranges: list = field(default_factory=list)
    range_readings: list = field(default_factory=list)

    def summary(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k not in ("telemetry", "ranges", "range_readings")}
        return out


def _finite(value) -> float | None:
    """``value`` as a float if it is a real, finite number (not a bool), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        v = float(value)  # an int beyond any float overflows here, not later
    except OverflowError:
        return None
    return v if math.isfinite(v) else None


def _check_time(name: str, value, positive: bool = True) -> float:
    if _finite(value) is None:
        raise ValueError(f"{name} must be a finite time in seconds, got {short(value)}")
    value = float(value)
    if value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} s, got {value!r}")
    return float(value)




def _check_scene(scene) -> None:
    if scene is not None and not isinstance(scene, Scene):
        raise ValueError(f"scene must be a hw.hil.Scene (Scene.from_data reads JSON data), got {short(scene)}")


def _check_faults(faults) -> list[dict]:
    out = []
    for f in faults or ():
        if not isinstance(f, dict) or f.get("kind") not in FAULTS:
            raise ValueError(f"a fault is a dict with kind in {FAULTS}, got {short(f)}")
        t = f.get("t_s")
        if _finite(t) is None or t < 0:
            raise ValueError(f"fault {f['kind']}: t_s must be a finite time >= 0, got {short(t)}")
        duration = _check_time(f"fault {f['kind']}: duration_s", f.get("duration_s", 0.1), positive=False)
        out.append({"kind": f["kind"], "t_s": float(t), "duration_s": duration})
    return sorted(out, key=lambda f: f["t_s"])


def run_hil(
    bundle: dict,
    seconds: float = 60.0,
    seed: int = 0,
    start: str = "lying",
    stand_within_s: float = 30.0,
    dt_s: float = 0.005,
    tick_jitter_s: float = 0.0003,
    faults=None,
    imu: ImuParams | None = None,
    safety: Safety | None = None,
    excite: float = 0.0,
    keep_telemetry: bool = False,
    telemetry_stream=None,
    scene: Scene | None = None,
    ranging: RangeParams | None = None,
) -> HilResult:
    """Stand the simulated robot up with ``bundle``'s stack over the real protocol.

    The robot stands up when it stays within +-5 deg for 1 s (from the start of that
    second); the run lasts until ``seconds`` of balancing after that, or
    ``stand_within_s + seconds`` at most. Success: it stood up
    within ``stand_within_s``, never touched its bumper again, and kept within
    +-5 deg over the last 10 s. ``excite`` adds a random step to each wheel's command
    (uniform in +-``excite``, new every 50 ms, independent per wheel) for
    identification runs (:mod:`hw.identify`). With faults the run stops 0.5 s after
    the last one. Starting upright, the body is tilted :data:`UPRIGHT_TILT_DEG` at
    t = 0 (the disturbance of the module docstring; ``start_tilt_deg`` in the result).

    ``scene`` (:class:`Scene`) puts walls and boxes around the robot for its rangers
    (``ranging``: their figures, default :class:`agents.ranger.RangeParams` seeded with
    ``seed``); the result then has the least clearance, the first contact (which fails
    the run), the heading's change and, per tick, the ranges the phone's observation
    carried beside the simulator's held reading (``ranges``)."""
    seconds = _check_time("seconds", seconds)
    stand_within_s = _check_time("stand_within_s", stand_within_s)
    if _finite(excite) is None or not 0 <= excite <= MAX_EXCITE:
        raise ValueError(f"excite must be a command step in [0, {MAX_EXCITE:g}], got {short(excite)}")
    rng = np.random.default_rng(seed)
    faults = _check_faults(faults)
    tilt = 0.0
    if start == "upright":
        tilt = (1.0 if rng.random() < 0.5 else -1.0) * math.radians(UPRIGHT_TILT_DEG)
    _check_scene(scene)
    if scene is not None and ranging is None:
        ranging = RangeParams(seed=seed)
    robot = SimRobot(rng, start=start, imu=imu, tilt_rad=tilt, scene=scene, ranging=ranging)
    psi0 = float(robot.x[4])
    board = SimBoard(robot)
    link = TcpLink.connect("127.0.0.1", board.port)
    board.accept()
    runtime = Runtime(bundle, dt_s=dt_s, safety=safety)
    if excite:
        runtime = _Excited(runtime, excite, np.random.default_rng(seed + 1))
    telem = Telemetry(stream=telemetry_stream, keep=keep_telemetry)
    phone = PhoneLoop(runtime, _SyncedLink(link, board), robot, telemetry=telem)
    phone.connect(between=lambda: board.pump())
    board.pump(expect_total=phone.link.bytes_sent)

    theta0 = robot.params.bumper_angle_rad
    limit = stand_within_s + seconds
    if faults:
        limit = min(limit, faults[-1]["t_s"] + faults[-1]["duration_s"] + 0.5)
    t, next_tick, next_poll = 0.0, 0.0, 0.001
    stood, within_since, touched, max_after = None, None, False, 0.0
    diverged = ""
    blocked_until = -1.0
    pending = list(faults)
    records = []
    ranges = []
    range_index = [OBSERVATION_INDEX[name] for name in RANGE_NAMES]
    while t < limit - 1e-12:
        t = min(next_tick, next_poll, pending[0]["t_s"] if pending else math.inf, limit)
        try:
            board.advance(t)
        except FloatingPointError as exc:  # flagged in the result, never passed on
            diverged = str(exc)
            break
        while pending and pending[0]["t_s"] <= t + 1e-12:
            f = pending.pop(0)
            f["off_before"] = board.off_since is not None
            records.append(f)
            if f["kind"] == "stall":
                blocked_until = t + f["duration_s"]
            elif f["kind"] == "drop_link":
                link.sock.shutdown(socket.SHUT_RDWR)
                board.pump()
            elif f["kind"] == "corrupt":
                board.corrupt_next = True
            else:
                robot.imu_on = False
        if t >= next_tick - 1e-12:
            if t >= blocked_until:
                if phone.tick(t) is not None:
                    obs = phone.observation
                    sim = list(robot.range_m) if robot.range_m is not None else None
                    ranges.append({"t": t, "phone": [obs[k] for k in range_index], "sim": sim})
                board.pump(expect_total=phone.link.bytes_sent if not phone.link.closed else None)
            next_tick = t + max(0.0005, dt_s + tick_jitter_s * rng.standard_normal())
        if t >= next_poll - 1e-12:
            if phone.watchdog(t):
                board.pump(expect_total=phone.link.bytes_sent)
            next_poll = t + 0.001
        th = abs(robot.x[2])
        if stood is None:
            if th >= math.radians(5.0):
                within_since = None
            elif within_since is None:
                within_since = t
            elif t - within_since >= 1.0:  # within +-5 deg for 1 s: standing
                stood = within_since
                limit = min(limit, stood + seconds) if not faults else limit
        else:
            max_after = max(max_after, th)
            touched = touched or th >= theta0 - 1e-9
        for f in records:
            if "motors_off_after_s" not in f and board.off_since is not None and not f["off_before"]:
                f["motors_off_after_s"] = max(0.0, board.off_since - f["t_s"])
        if stood is None and t > stand_within_s:
            break
    phone.close()
    board.pump(expect_total=link.bytes_sent if not link.closed else None)
    board.close("end of run")
    board.server.close()
    tt, th = np.asarray(robot.trace_t), np.abs(np.asarray(robot.trace_theta))
    last10 = bool(len(tt) and np.all(th[tt >= tt[-1] - 10.0] < math.radians(5.0)))
    balanced = 0.0 if stood is None else t - stood
    for f in records:
        f.pop("off_before", None)
        f.setdefault("motors_off_after_s", None)
    return HilResult(
        duration_s=t,
        stood_up_at_s=stood,
        balanced_s=balanced,
        max_tilt_after_stand_deg=math.degrees(max_after),
        last10_within_5deg=last10,
        success=bool(
            not diverged
            and robot.touched_at_s is None
            and stood is not None
            and stood <= stand_within_s
            and not touched
            and last10
            and balanced >= seconds - 1e-6
        ),
        ticks=runtime.ticks,
        phone_fault=phone.fault,
        board_closed=board.closed_reason,
        faults=records,
        tick_compute_us={k: v * 1e6 for k, v in runtime.jitter_percentiles().items()},
        telemetry=telem.records,
        diverged=diverged,
        start_tilt_deg=math.degrees(tilt),
        min_clearance_m=robot.min_clearance_m,
        touched_at_s=robot.touched_at_s,
        yaw_change_deg=math.degrees(float(robot.x[4]) - psi0),
        ranges=ranges,
        range_readings=robot.range_trace,
    )


class _Excited:
    """A runtime whose commands carry a random step per wheel (identification)."""

    def __init__(self, runtime: Runtime, amplitude: float, rng: np.random.Generator) -> None:
        self.inner, self.amplitude, self.rng = runtime, amplitude, rng
        self.offset, self.next_change, self.hold_s = (0.0, 0.0), 0.0, 0.05

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, obs, stamp_s, now_s, message=None):
        if now_s >= self.next_change:
            self.offset = tuple(self.rng.uniform(-self.amplitude, self.amplitude, 2))
            self.next_change = now_s + self.hold_s
        tick = self.inner.step(obs, stamp_s, now_s, message)
        if not tick.stopped:
            m = tuple(max(-1000.0, min(1000.0, c + o)) for c, o in zip(tick.motors, self.offset))
            tick.motors = m
        return tick


class _BoardThread:
    """The simulated board in real time: integrate to the wall clock and answer the
    host every half millisecond, in its own thread."""

    def __init__(self, board: SimBoard, clock) -> None:
        self.board, self.clock = board, clock
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="phonebots-sim-board", daemon=True)

    def _run(self) -> None:
        try:
            while not self.stop.is_set():
                self.board.advance(self.clock())
                self.board.pump()
                time.sleep(0.0005)
        except BaseException as exc:  # reported by the caller, never lost in the thread
            self.error = exc
            self.board.close(f"simulation stopped: {exc}")  # the phone sees the link drop


def run_hil_realtime(
    bundle: dict,
    seconds: float = 10.0,
    seed: int = 0,
    start: str = "upright",
    imu: ImuParams | None = None,
    telemetry_stream=None,
    stop=None,
    scene: Scene | None = None,
) -> dict:
    """The phone loop (:meth:`hw.phone.PhoneLoop.run`) against the simulated board in
    real time: the board in its own thread, the watchdog in another, the same loopback
    protocol. For the loop's timing on this machine (lateness and period percentiles)
    and for ``phonebots phone --hil``; the outcome is what the wall clock allowed.
    ``seconds`` may be ``math.inf`` (until ``stop`` is set); the start is exactly
    upright or lying (no disturbance: there is no success verdict here); ``scene`` as in
    :func:`run_hil` (the rangers' noise seeded with ``seed``; the result has the least
    clearance and the first contact)."""
    if not (seconds == math.inf or (_finite(seconds) is not None and seconds >= 0)):
        raise ValueError(f"seconds must be a time >= 0 (inf: until stopped), got {seconds!r}")
    rng = np.random.default_rng(seed)
    _check_scene(scene)
    robot = SimRobot(rng, start=start, imu=imu, scene=scene, ranging=RangeParams(seed=seed) if scene else None)
    board = SimBoard(robot)
    t0 = time.monotonic()

    def clock():
        return time.monotonic() - t0

    link = TcpLink.connect("127.0.0.1", board.port)
    board.accept()
    runner = _BoardThread(board, clock)
    runner.thread.start()
    runtime = Runtime(bundle)
    phone = PhoneLoop(runtime, link, robot, telemetry=Telemetry(stream=telemetry_stream, keep=False))
    try:
        phone.connect(timeout_s=5.0)
        timing = phone.run(seconds, clock=clock, stop=stop)
        phone.close()
    finally:
        time.sleep(0.01)
        runner.stop.set()
        runner.thread.join(timeout=2.0)
        board.close("end of run")
        board.server.close()
    if runner.error is not None and not isinstance(runner.error, FloatingPointError):
        raise runner.error
    th = np.abs(np.asarray(robot.trace_theta))
    return {
        "seconds": clock(),
        "ticks": timing["ticks"],
        "lateness_ms": {k: v * 1e3 for k, v in timing["lateness_s"].items()},
        "period_ms": {k: v * 1e3 for k, v in timing["period_s"].items()},
        "tick_compute_us": {k: v * 1e6 for k, v in runtime.jitter_percentiles().items()},
        "max_tilt_deg": float(np.degrees(th.max())) if len(th) else 0.0,
        "phone_fault": phone.fault,
        "min_clearance_m": robot.min_clearance_m,
        "touched_at_s": robot.touched_at_s,
        "watchdog_stops": phone.watchdog_stops,
        "diverged": str(runner.error) if runner.error is not None else "",
    }
