r"""The layer contract: every behaviour layer declared once, in pure Python.

Nothing here (nor anything it imports) loads numpy, so the phone imports it too. The
numpy layers (:mod:`behaviours.layers`), the bundle format (:mod:`behaviours.bundle_format`,
:mod:`behaviours.bundle`) and the phone's scalar twins (:mod:`hw.runtime`) read it.

A layer's spec (:class:`LayerSpec`, frozen) holds

* ``name``: the bundle's ``type``, and the key of :data:`LAYERS`;
* ``params``: its parameters in order (:class:`Param`), each with its name, unit (for
  ``angle_unit = "rad"``; with ``"deg"`` the gains are per degree), the thesis's initial
  mean ``eta0`` and spread ``sigma0`` (thesis §3.4.3 and §4, as the layers had them),
  and its reference **scale**;
* ``options``: its options (:class:`Option`) with kinds, defaults and, for those a bundle
  may set, the bounds :func:`behaviours.bundle_format.check_bundle` checks; an option
  without bounds is a fixed value of the layer (the forage layer's green target);
* ``survival``: whether it drives a fallen robot (``|theta| >= THETA_THRE_RAD``);
* ``section``: the thesis section it comes from;
* ``sensors``: the optional sensors whose observation fields it reads (names of
  :data:`agents.observation.SENSOR_FIELDS`; the avoid layer's ``("range",)``): a
  stack with it refuses an observation without them, naming the layer and the sensor.

:data:`LAYERS` maps names to specs in the order of priority, bottom (survival) to top:
balance < approach < mate < forage < avoid (hunger subsumes mating: the population's
stack; collision avoidance, the thesis's next layer (ch. 4.4, ch. 7), subsumes the goal
layers, but only while something is within its activation distance).
It is the only list of layer names in the package; :func:`spec` looks one up.

Reference scale. A parameter's scale is the size of the values the thesis's initial
search distribution ``N(eta0, sigma0**2)`` covers: ``max(|eta0|, sigma0)``, the initial
mean's magnitude or, where that is smaller (every balance gain: eta0 = 0), the initial
spread. A relative measure of a parameter (a population's spread of a gene, a relative
tolerance, a perturbation of 5 %) is taken against it; it is never 0 (``sigma0 > 0``).

Registration. An implementation registers against a spec with one line, the class
decorator of a :class:`Implementations` table: ``@LAYER_CLASSES.register("balance")``
(numpy, :mod:`behaviours.layers`), ``@TWINS.register("balance")`` (scalar, :mod:`hw.runtime`).
The decorator gives the class its ``spec``; :meth:`Implementations.of` names a layer of
:data:`LAYERS` that has no implementation.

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
  lit (:func:`hungry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from agents.observation import BATTERY_LEDS, RANGE_MAX_M, RANGE_MIN_M, SENSOR_FIELDS, TARGET_COLOURS

__all__ = [
    "Param",
    "Option",
    "LayerSpec",
    "LAYERS",
    "spec",
    "Implementations",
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
    """One layer parameter: its name, unit, the thesis's initial mean and spread."""

    name: str
    unit: str
    eta0: float
    sigma0: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eta0) and math.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"{self.name}: eta0 must be finite and sigma0 finite and > 0")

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


def _params(names, units, eta0, sigma0) -> tuple:
    if not len(names) == len(units) == len(eta0) == len(sigma0):
        raise ValueError("names, units, eta0 and sigma0 must have one entry per parameter")
    return tuple(Param(*row) for row in zip(names, units, eta0, sigma0))


_ANGLE_UNIT = Option("angle_unit", str, "rad", ("rad", "deg"))
_GAINS = ("cmd/rad", "cmd s/rad", "cmd s/rad")  # k_th (per rad), k_thd and k_phid (per rad/s)
#: the CPG's omega and beta: x_c' = omega y_c + beta theta_dot in commands per second
_CPG_UNITS = ("rad/s", "cmd/rad")


def _wheel_law(cue: str) -> tuple:
    """The 14 names of the per-wheel approach law with cue ``cue`` (c for c_x, delta)."""
    per_wheel = ("k_th", "k_thd", "k_phid")
    return (
        tuple(f"{k}_{w}" for w in "LR" for k in per_wheel)
        + ("ref_L", "ref_R", f"k_{cue}_L", "k_d_L", f"k_{cue}_R", "k_d_R")
        + ("omega", "beta")
    )


_WHEEL_UNITS = _GAINS * 2 + ("cmd", "cmd", "cmd", "cmd/dm", "cmd", "cmd/dm") + _CPG_UNITS
#: foraging's first stage (thesis §4.2), which mating starts from as well (§4.3)
_FORAGE_ETA0 = (290, 955, 4, 226, 1096, 9, 204, 189, -2000, 0, 2000, 0, -16, 38)
_FORAGE_SIGMA0 = (50, 100, 10, 50, 100, 10, 50, 50, 500, 100, 500, 100, 10, 10)

_BALANCE = LayerSpec(
    name="balance",
    section="§3.4.3.1",
    params=_params(
        ("k_th", "k_thd", "k_phid", "omega", "beta"),
        _GAINS + _CPG_UNITS,
        (0.0, 0.0, 0.0, 0.0, 0.0),
        (100.0, 200.0, 20.0, 20.0, 20.0),
    ),
    options=(_ANGLE_UNIT,),
    survival=True,
)
_APPROACH = LayerSpec(
    name="approach",
    section="§3.4.3.2",
    params=_params(
        _wheel_law("c"),
        _WHEEL_UNITS,
        (250, 1000, -9, 250, 1000, -9, 200, 200, 0, 0, 0, 0, -6, 17),
        (50, 50, 10, 50, 50, 10, 500, 500, 2000, 100, 2000, 100, 10, 10),
    ),
    options=(
        _ANGLE_UNIT,
        Option("colour", str, "green", TARGET_COLOURS),  # the target's colour
        Option("d_target", float, 5.0, (0.0, 15.0)),  # the distance D to approach to, dm
    ),
)
_MATE = LayerSpec(
    name="mate",
    section="§4.3 (Table 6)",
    params=_params(_wheel_law("c"), _WHEEL_UNITS, _FORAGE_ETA0, _FORAGE_SIGMA0),
    options=(
        _ANGLE_UNIT,
        Option("colour", str, "red"),  # the receiver's heart
        Option("d_target", float, 3.0),  # dm
        Option("d_thre", float, 3.0, (0.1, 15.0)),  # D at which the sender shows its code, dm
        Option("qr_timeout_s", float, 8.0, (0.1, 600.0)),  # how long it waits for blue
        Option("backoff_s", float, 1.0),  # how long it backs off after a timeout
        Option("retries", int, 3, (0, 100)),  # its retries before it gives up
        Option("blue_s", float, 2.0),  # how long the receiver shows blue
    ),
)
_FORAGE = LayerSpec(
    name="forage",
    section="§4.2",
    params=_params(_wheel_law("delta"), _WHEEL_UNITS, _FORAGE_ETA0, _FORAGE_SIGMA0),
    options=(
        _ANGLE_UNIT,
        Option("colour", str, "green"),  # the charger's circle
        Option("d_target", float, 0.0),  # on the plate, dm
        Option("low_leds", int, 1, (0, BATTERY_LEDS)),  # hungry from this many lit LEDs or fewer
    ),
)

# Collision avoidance (the thesis names it, ch. 4.4 and ch. 7, and gives no law): the
# rules that set eta0 and sigma0 from our robot, written before any run (docs/behaviours.md):
#: the balance gains: the hand-tuned balance layer the layer tasks freeze below
#: (arena.layer_tasks.base.FROZEN_BALANCE; a test keeps them equal); sigma0 10 % of each
_AVOID_BALANCE = (7694.0, 924.0, 208.0)
#: the forward offset: the hand-written goal layers' (HAND_GENES: ref = -300 cmd), so
#: the robot keeps the goal layers' approach speed, about |ref| / k_phid * r_wheel =
#: 300 / 208 * 0.03 m = 0.043 m/s; sigma0 a third of it
_AVOID_REF = -300.0
#: the activation distance: below the mating distance's reading (a sender stops at D =
#: 3 dm from the receiver's screen, its ray then reads about 0.33 m of the receiver), so
#: it does not stop mating, and above r_min with room to brake: 0.30 m
_AVOID_D_ACT_M = 0.30
#: the brake cancels the forward offset when the front reads r_min:
#: k_brake (d_act - r_min) = |ref|  ->  300 / 0.2 = 1500 cmd/m; sigma0 a third
_AVOID_K_BRAKE = float(round(-_AVOID_REF / (_AVOID_D_ACT_M - RANGE_MIN_M)))
#: the turn: at 0.043 m/s the robot covers d_act in T = 6.9 s; turning pi/2 (along the
#: obstacle's face) in T takes psi_dot = 0.23 rad/s, a wheel-speed difference
#: psi_dot b / r = 0.76 rad/s, a command difference of 0.76 * 1000 / 12.6 = 60 cmd
#: (the motor's no-load speed is 12.6 rad/s at 1000), +-30 cmd per wheel; at a range
#: difference of half d_act (0.15 m): k_turn = 30 / 0.15 = 200 cmd/m; sigma0 half of it.
#: The front's deficit turns as a side's of the same size would: k_spin = k_turn.
_AVOID_K_TURN = 200.0
#: the activation (option ``activation``): "near", active while the nearest reading is
#: below d_act; "near_moving", only while the robot also drives forward at half the goal
#: layers' approach speed or more, |ref| / k_phid / 2 = 300 / 208 / 2 = 0.72 rad/s of
#: mean wheel speed (0.022 m/s): a robot a goal holds still (a mating receiver, a sender
#: showing its code, a robot on the plate) is left standing, the robot that moves avoids
_AVOID_PHID_MOVING = -_AVOID_REF / _AVOID_BALANCE[2] / 2

_AVOID = LayerSpec(
    name="avoid",
    section="ch. 4.4, ch. 7 (named, no law: ours)",
    params=_params(
        ("k_th", "k_thd", "k_phid", "ref", "k_brake", "k_turn", "k_spin"),
        _GAINS + ("cmd", "cmd/m", "cmd/m", "cmd/m"),
        _AVOID_BALANCE + (_AVOID_REF, _AVOID_K_BRAKE, _AVOID_K_TURN, _AVOID_K_TURN),
        tuple(round(0.1 * g, 1) for g in _AVOID_BALANCE) + (100.0, 500.0, 100.0, 100.0),
    ),
    options=(
        _ANGLE_UNIT,
        # active while the nearest reading is below this, m (within the sensor's span)
        Option("d_act_m", float, _AVOID_D_ACT_M, (RANGE_MIN_M, RANGE_MAX_M)),
        Option("activation", str, "near", ("near", "near_moving")),
        # the forward wheel speed of "near_moving", rad/s (fixed: the rule above)
        Option("phid_moving_rad_s", float, _AVOID_PHID_MOVING),
    ),
    sensors=("range",),
)

#: name -> spec, in the order of priority, bottom (survival) to top
LAYERS = MappingProxyType({s.name: s for s in (_BALANCE, _APPROACH, _MATE, _FORAGE, _AVOID)})


def spec(name: str) -> LayerSpec:
    """The spec of the layer ``name``; a KeyError naming the layers there are."""
    try:
        return LAYERS[name]
    except (KeyError, TypeError):
        raise KeyError(f"{name!r} is not a layer (layers: {', '.join(LAYERS)})") from None


class Implementations(dict):
    """Layer name -> the class that implements it (``what``: 'numpy layer', 'scalar
    twin'), filled by the one-line decorator :meth:`register`."""

    def __init__(self, what: str, where: str) -> None:
        super().__init__()
        self.what, self.where = what, where

    def register(self, name: str):
        """A class decorator: the class implements the layer ``name`` of :data:`LAYERS`
        and gets its ``spec``."""
        layer_spec = spec(name)

        def add(cls):
            if name in self:
                raise ValueError(f"{self.what} of {name!r} registered twice: {self[name].__name__}, {cls.__name__}")
            cls.spec = layer_spec
            self[name] = cls
            return cls

        return add

    def of(self, name: str):
        """The class of layer ``name``; a LookupError naming a layer of :data:`LAYERS`
        that has none here."""
        spec(name)
        if name not in self:
            raise LookupError(f"the layer {name!r} of behaviours.contract.LAYERS has no {self.what} in {self.where}")
        return self[name]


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
