r"""The layer contract: what every behaviour layer is made of, in pure Python.

Nothing here (nor anything it imports) loads numpy, so the phone imports it too. A layer
is one file of :mod:`behaviours.layers` holding its :class:`LayerSpec` (``SPEC``) and its
:class:`Law` (``Law``), written once; :data:`behaviours.layers.LAYERS` lists the layers
in their order of priority. Two hosts run every law: :mod:`behaviours.stack` on numpy
arrays (a batch of robots, the simulator) and :mod:`hw.runtime` on floats (one robot,
the phone).

A layer's spec (:class:`LayerSpec`, frozen) holds

* ``name``: the bundle's ``type``, and the key of :data:`behaviours.layers.LAYERS`;
* ``params``: its parameters in order (:class:`Param`), each with its name, unit (for
  ``angle_unit = "rad"``; with ``"deg"`` the gains are per degree), the initial mean
  ``eta0`` and spread ``sigma0`` of its search distribution, and its reference **scale**;
* ``options``: its options (:class:`Option`) with kinds, defaults and, for those a bundle
  may set, the bounds :func:`behaviours.bundle_format.check_bundle` checks; an option
  without bounds is a fixed value of the layer (the forage layer's green target);
* ``survival``: whether it drives a fallen robot (``|theta| >= THETA_THRE_RAD``);
* ``section``: the thesis section it comes from;
* ``sensors``: the optional sensors whose observation fields it reads (names of
  :data:`agents.observation.SENSOR_FIELDS`; the avoid layer's ``("range",)``): a
  stack with it refuses an observation without them, naming the layer and the sensor.

Reference scale. A parameter's scale is the size of the values the initial search
distribution ``N(eta0, sigma0**2)`` covers: ``max(|eta0|, sigma0)``, the initial mean's
magnitude or, where that is smaller (every balance gain: eta0 = 0), the initial spread.
A relative measure of a parameter (a population's spread of a gene, a relative
tolerance, a perturbation of 5 %) is taken against it; it is never 0 (``sigma0 > 0``).

A law (:class:`Law`) is written once for both hosts, on the operations of ``self.o``:
:class:`Floats` here (``where(c, a, b)`` is ``a if c else b``) or numpy's
(:class:`behaviours.stack.Arrays`, ``numpy.where``). It reads

* ``self.p[name]``: a parameter (a float, or one value per robot), under the spec's
  names;
* ``self.options``: the spec's options, resolved; ``self.angle_scale`` (1, or 180/pi
  for ``angle_unit = "deg"``); ``self.dt_s``, the control period; ``self.theta_thre_rad``;
  ``self.n``, the number of robots (1 on the phone);
* its inputs (:attr:`Law.INPUTS`: the mate layer's roles and payloads), as attributes.

It defines ``setup()`` (once, from the options), ``start()`` (the state of an episode:
:attr:`Law.STATE` names it) and ``law(obs, below, messages) -> Out``: from the
observation ``obs`` (read with ``o.field(obs, INDEX[name])``), the :class:`Out` of the
layers below and the QR texts decoded this period (``None`` where none), its motor
commands, screen, activity and QR payload. The hosts do the rest: parameters, batching,
the stack's arbitration, snapshots, the phone's safety.

Shared laws, written once for floats (the phone) and numpy arrays (a batch):

* the CPG destabilizer of thesis eq. (3.14), ``x_c' = omega y_c + beta theta_dot``,
  ``y_c' = -omega x_c``, ``u = y_c``, stepped with the exact zero-order hold of
  ``theta_dot`` over one control period ``dt`` (:class:`CPG`, :func:`cpg_step`)::

      x_c <- x_c cos(w dt) + y_c sin(w dt) + theta_dot beta dt sinc(w dt)
      y_c <- -x_c sin(w dt) + y_c cos(w dt) - theta_dot beta dt sin(w dt / 2) sinc(w dt / 2)

  (``beta sin(w dt) / w`` and ``beta (1 - cos(w dt)) / w``, finite as ``omega -> 0``);
  ``sin``, ``cos`` and ``sinc`` are arguments (``math``'s by default, numpy's for a batch);
* the forage layer's hunger on the battery's LED readout (thesis §4.2.1: 4 level LEDs; the
  observation carries lit / 4): hungry from ``low_leds`` lit LEDs or fewer until all are
  lit (:func:`hungry`);
* the motor command of a thesis-convention control ``u``: ``clip(-u, +-MAX_COMMAND)``
  (``o.command``; chapter 3's sign: a positive command drives the wheels forward and
  pitches the body back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agents.command import MAX_COMMAND
from agents.observation import BATTERY_LEDS, SENSOR_FIELDS

__all__ = [
    "Param",
    "Option",
    "LayerSpec",
    "make_params",
    "robot_init",
    "ROBOT_GAIN",
    "ROBOT_OMEGA",
    "ROBOT_BETA",
    "ROBOT_REST",
    "ROBOT_HANDSHAKE",
    "ROBOT_DISTANCE",
    "ROBOT_FREE",
    "ANGLE_UNIT",
    "GAIN_UNITS",
    "CPG_UNITS",
    "Law",
    "CPGLaw",
    "Out",
    "Floats",
    "clip",
    "THETA_THRE_RAD",
    "DT_S",
    "CPG",
    "cpg_step",
    "sinc",
    "hungry",
]

#: the switching threshold of the thesis's robot tasks (§3.4.3): linear feedback inside,
#: the CPG outside, and only survival layers drive a robot beyond it (rad)
THETA_THRE_RAD = math.radians(20.0)
#: the control period of the thesis's robot tasks (§3.4.3), s
DT_S = 0.005


@dataclass(frozen=True)
class Param:
    """One layer parameter: its name, unit, the initial mean ``eta0`` and spread
    ``sigma0`` of the thesis's search (or, for a layer of ours, of its written rules),
    and the robot's initialization (:func:`behaviours.scales.initialization`): the mean
    ``robot_mean`` signed reference scales of the robot, the spread ``robot_sigma``
    scales (a free sign, 0 in the robot's scales, needs ``robot_mean = 0``)."""

    name: str
    unit: str
    eta0: float
    sigma0: float
    robot_mean: float = 0.0
    robot_sigma: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eta0) and math.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"{self.name}: eta0 must be finite and sigma0 finite and > 0")
        if not (math.isfinite(self.robot_mean) and math.isfinite(self.robot_sigma) and self.robot_sigma > 0):
            raise ValueError(f"{self.name}: robot_mean must be finite and robot_sigma finite and > 0")

    @property
    def scale(self) -> float:
        """The reference scale ``max(|eta0|, sigma0)`` (module docstring)."""
        return max(abs(self.eta0), self.sigma0)


@dataclass(frozen=True)
class Option:
    """A layer option: ``kind`` (int, float or str), ``default`` and ``bounds``: ``(lo,
    hi)`` for a number or the allowed values for a str, which a bundle may then set;
    ``()`` for a fixed value of the layer (code may pass another, a bundle may not)."""

    name: str
    kind: type
    default: object
    bounds: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in (int, float, str) or type(self.default) is not self.kind:
            raise ValueError(f"option {self.name}: the default {self.default!r} is not of its kind {self.kind}")

    @property
    def in_bundle(self) -> bool:
        return bool(self.bounds)

    @property
    def check(self) -> tuple:
        """What the bundle check takes: ``(str, allowed)`` or ``(kind, lo, hi)``."""
        return (str, self.bounds) if self.kind is str else (self.kind, *self.bounds)


@dataclass(frozen=True)
class LayerSpec:
    """A layer's declaration (module docstring)."""

    name: str
    section: str
    params: tuple
    options: tuple
    survival: bool = False
    sensors: tuple = ()

    def __post_init__(self) -> None:
        for sensor in self.sensors:
            if sensor not in SENSOR_FIELDS:
                raise ValueError(f"layer {self.name}: no sensor {sensor!r} (sensors: {', '.join(SENSOR_FIELDS)})")
        for what, items in (("parameter", self.params), ("option", self.options)):
            names = [p.name for p in items]
            if len(set(names)) != len(names):
                raise ValueError(f"layer {self.name}: a {what} is declared twice in {names}")

    @property
    def dim(self) -> int:
        return len(self.params)

    @property
    def names(self) -> tuple:
        return tuple(p.name for p in self.params)

    @property
    def units(self) -> tuple:
        return tuple(p.unit for p in self.params)

    @property
    def eta0(self) -> tuple:
        return tuple(p.eta0 for p in self.params)

    @property
    def sigma0(self) -> tuple:
        return tuple(p.sigma0 for p in self.params)

    @property
    def scales(self) -> tuple:
        return tuple(p.scale for p in self.params)

    @property
    def robot_init(self) -> tuple:
        """``(robot_mean, robot_sigma)``: the robot's initialization in reference scales."""
        return tuple(p.robot_mean for p in self.params), tuple(p.robot_sigma for p in self.params)

    @property
    def fields(self) -> tuple:
        """The observation fields of its :attr:`sensors`, in their order."""
        return tuple(f for sensor in self.sensors for f in SENSOR_FIELDS[sensor])

    def missing(self, names) -> tuple:
        """The sensors it reads whose fields ``names`` (an observation's) lack."""
        return tuple(s for s in self.sensors if not set(SENSOR_FIELDS[s]) <= set(names))

    @property
    def defaults(self) -> dict:
        """Every option's default, name -> value."""
        return {o.name: o.default for o in self.options}

    @property
    def bundle_options(self) -> dict:
        """The options a bundle may set, name -> :attr:`Option.check`, in declared order."""
        return {o.name: o.check for o in self.options if o.in_bundle}

    def resolve(self, options: dict) -> dict:
        """``options`` with every other option at its default; a TypeError names an
        option the layer does not have."""
        defaults = self.defaults
        for key in options:
            if key not in defaults:
                raise TypeError(f"the {self.name} layer has no option {key!r} (options: {', '.join(defaults)})")
        return {**defaults, **options}


def make_params(names, units, eta0, sigma0, robot_mean=None, robot_sigma=None) -> tuple:
    """The :class:`Param` rows of a spec from its columns (one entry per parameter; the
    robot's initialization defaults to mean 0, spread 1 scale)."""
    n = len(names)
    robot_mean = (0.0,) * n if robot_mean is None else tuple(robot_mean)
    robot_sigma = (1.0,) * n if robot_sigma is None else tuple(robot_sigma)
    if not n == len(units) == len(eta0) == len(sigma0) == len(robot_mean) == len(robot_sigma):
        raise ValueError("names, units, eta0, sigma0, robot_mean and robot_sigma must have one entry per parameter")
    return tuple(Param(*row) for row in zip(names, units, eta0, sigma0, robot_mean, robot_sigma))


# The robot's initialization of a parameter, (mean, spread) in its reference scales
# (behaviours.scales; Param.robot_mean, robot_sigma), by rules written before any
# learning run (docs/scales.md, "The robot's initialization"):
#: a feedback gain the robot's LQR gives: that value; 2 sigma spans +-50 % of it (the
#: linear design is a model's: the phone's IMU and the encoders' relative wheel speed
#: are not in it)
ROBOT_GAIN = (1.0, 0.25)
#: the CPG's omega: the bumper's bounce frequency, with the sign for which the lying
#: body and the CPG grow; a quarter of it
ROBOT_OMEGA = (1.0, 0.25)
#: the CPG's beta: 0, so that the initial mean lies still and fails (nothing starts at
#: the answer); one scale of spread, so that samples pump the bounce with either sign
ROBOT_BETA = (0.0, 1.0)
#: the goal layers' offset: 0, so that the law's rest point is its target distance (with
#: ``ref + k_d (D - d_target) = 0`` only at ``D = d_target``, the distance term alone
#: drives); half the goal speed's offset of spread
ROBOT_REST = (0.0, 0.5)
#: the mate layer's offset: the goal speed's (as ``ref``'s first rule), half of it of
#: spread. The sender needs no rest point: the layer itself stops the approach at
#: ``D <= d_thre`` to show its code (behaviours/layers/mate.py), so the law drives at the
#: goal speed until then. (With ``ROBOT_REST`` it rested on d_thre and reached it only in
#: infinite time; resting 1 dm inside it, the slowing law still took longer than the
#: task's 15 s: docs/scales.md.)
ROBOT_HANDSHAKE = (1.0, 0.5)
#: the distance gain: its robot's sign (a far target drives forward), one scale
ROBOT_DISTANCE = (1.0, 1.0)
#: a gain whose sign the task's geometry sets (steering, distance): 0, one scale
ROBOT_FREE = (0.0, 1.0)


def robot_init(*rules) -> dict:
    """The keywords ``robot_mean``, ``robot_sigma`` of :func:`make_params` from one
    ``(mean, spread)`` rule per parameter."""
    return {"robot_mean": tuple(r[0] for r in rules), "robot_sigma": tuple(r[1] for r in rules)}


#: the option every layer has: the unit its gains multiply angles and rates in
ANGLE_UNIT = Option("angle_unit", str, "rad", ("rad", "deg"))
#: the linear feedback's units: k_th (per rad), k_thd and k_phid (per rad/s)
GAIN_UNITS = ("cmd/rad", "cmd s/rad", "cmd s/rad")
#: the CPG's omega and beta: x_c' = omega y_c + beta theta_dot in commands per second
CPG_UNITS = ("rad/s", "cmd/rad")


def sinc(x: float) -> float:
    """``sin(x) / x``, 1 at 0, evaluated as ``numpy.sinc(x / pi)`` evaluates it, so that a
    float and an array element give the same bits."""
    y = math.pi * (x / math.pi)
    return 1.0 if y == 0 else math.sin(y) / y


def cpg_step(xc, yc, rate, c, s, a, b):
    """One control period of the CPG: the new ``(x_c, y_c)`` from ``theta_dot`` = ``rate``
    held over it, with the coefficients ``(c, s, a, b)`` of :class:`CPG`. Plain
    arithmetic: floats, numpy arrays or casadi expressions."""
    return xc * c + yc * s + rate * a, -xc * s + yc * c - rate * b  # thesis eq. (3.14)


class CPG:
    """The CPG destabilizer of thesis eq. (3.14) (module docstring), output ``u = y_c``.

    ``omega`` (rad/s) and ``beta`` are floats, or arrays of one value per robot with
    numpy's ``sin``, ``cos`` and ``sinc(x) = numpy.sinc(x / pi)`` passed; ``dt_s`` is the
    control period. The state starts at ``(x_c, y_c) = (0, 0)``; :attr:`STATE` names the
    attributes that hold the oscillator (its coefficients and its state)."""

    STATE = ("c", "s", "a", "b", "xc", "yc")

    def __init__(self, omega, beta, dt_s: float, sin=math.sin, cos=math.cos, sinc=sinc) -> None:
        w = omega * dt_s
        self.c, self.s = cos(w), sin(w)
        self.a = beta * dt_s * sinc(w)  # beta sin(w dt) / omega
        self.b = beta * dt_s * sin(w / 2) * sinc(w / 2)  # beta (1 - cos(w dt)) / omega
        self.xc = self.yc = 0.0

    def step(self, rate):
        """Advance one period with ``theta_dot = rate``; returns ``y_c``."""
        self.xc, self.yc = cpg_step(self.xc, self.yc, rate, self.c, self.s, self.a, self.b)
        return self.yc


def hungry(was_hungry, leds, low_leds):
    """The forage layer's hunger after a reading ``leds`` (the observation's lit LEDs / 4):
    from ``low_leds`` lit LEDs or fewer until all :data:`agents.observation.BATTERY_LEDS` are lit. Bools and
    floats (the phone) or numpy bool and float arrays (a batch)."""
    return (was_hungry | (leds <= low_leds / BATTERY_LEDS + 1e-9)) & (leds < 1.0 - 1e-9)


class Out:
    """A layer's output for its robots (floats, or one value per robot): the motor
    commands ``left`` and ``right``, the ``screen`` (0 off, 1 heart, 2 blue, 3 QR), whether
    it is ``active`` (drives the robot this period) and the QR ``payload`` its screen shows
    (``None``: none)."""

    __slots__ = ("left", "right", "screen", "active", "payload")

    def __init__(self, left, right, screen, active, payload) -> None:
        self.left, self.right, self.screen, self.active, self.payload = left, right, screen, active, payload


def clip(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v


class Floats:
    """The operations a law is written on, for one robot's floats (the phone). The
    batch's are :class:`behaviours.stack.Arrays`, with the same names on numpy arrays;
    ``rows`` are the robots a per-robot operation addresses (here ``None``: the one)."""

    sin, cos, sinc = staticmethod(math.sin), staticmethod(math.cos), staticmethod(sinc)
    abs = staticmethod(abs)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def maximum(a, b):
        """As ``numpy.maximum``: NaN if either is NaN."""
        return a if a >= b or a != a else b

    @staticmethod
    def minimum(a, b):
        """As ``numpy.minimum``: NaN if either is NaN."""
        return a if a <= b or a != a else b

    @staticmethod
    def not_(cond) -> bool:
        return not cond

    @staticmethod
    def full(n: int, value):
        """``value`` for every robot (here: the one)."""
        return value

    @staticmethod
    def field(obs, i: int) -> float:
        """Field ``i`` (:data:`agents.observation.INDEX`) of the observation."""
        return obs[i]

    @staticmethod
    def command(u: float) -> float:
        """The motor command of a thesis-convention control ``u``: ``clip(-u)``."""
        return clip(-u, MAX_COMMAND)

    @staticmethod
    def rows(mask) -> tuple:
        """The robots ``mask`` selects, to address one at a time (a message decoded)."""
        return (None,) if mask else ()

    @staticmethod
    def per_robot(value, n: int):
        """``value`` (one, or a list of one per robot) for each robot."""
        return value[0] if isinstance(value, (list, tuple)) else value

    @staticmethod
    def ints(value, n: int) -> int:
        """``value`` (one, or a list of one) as an int."""
        return int(value[0] if isinstance(value, (list, tuple)) else value)

    @staticmethod
    def items(values) -> tuple:
        """The robots' values one by one."""
        return (values,)

    @staticmethod
    def present(values):
        """Where ``values`` (texts, or None) hold something."""
        return values is not None

    @staticmethod
    def get(values, row):
        return values

    @staticmethod
    def put(values, rows, value):
        """``values`` with the robots ``rows`` set to ``value`` (arrays: in place)."""
        return value


class Law:
    """A layer's law, written once on ``self.o`` (module docstring). A layer file
    subclasses it with ``spec``, and ``setup``, ``start`` and ``law``; :attr:`INPUTS` are
    its inputs other than parameters and options (name -> default), :attr:`STATE` the
    attributes ``start`` sets (a snapshot's)."""

    spec: LayerSpec = None
    INPUTS: dict = {}
    STATE: tuple = ()

    def setup(self) -> None:
        """Read the options (``self.options``) and the inputs; once."""

    def renew(self) -> None:
        """Follow new parameters (``self.p``): the hosts call it when they change."""

    def start(self) -> None:
        """The state of an episode for ``self.n`` robots."""

    def law(self, obs, below: Out, messages) -> Out:
        raise NotImplementedError

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def survival(self) -> bool:
        return self.spec.survival

    @classmethod
    def phone_inputs(cls, params, role: str, robot_id: str) -> dict:
        """The inputs of the layer on a phone with this ``role`` and ``robot_id`` (the mate
        layer's: its role and its genome's QR text); by default none."""
        return {}


class CPGLaw(Law):
    """A law that drives a fallen robot by the CPG of eq. (3.14) on its genes ``omega``
    and ``beta``: ``self.cpg``, made by :meth:`renew` (which the hosts call whenever the
    parameters change, keeping the oscillator's state), zeroed by ``start``."""

    def renew(self) -> None:
        o, old = self.o, getattr(self, "cpg", None)
        self.cpg = CPG(self.p["omega"], self.p["beta"], self.dt_s, o.sin, o.cos, o.sinc)
        if old is not None:
            self.cpg.xc, self.cpg.yc = old.xc, old.yc

    def start(self) -> None:
        self.cpg.xc = self.cpg.yc = self.o.full(self.n, 0.0)
