r"""Behaviour layers and their subsumption stack (thesis §1.3, §4.1, §6), batched.

Every layer acts on a batch of ``n`` robots at once. It sees the observation array
``obs`` (n, 21) of :mod:`agents.observation` and the command coming up from the layers
below, and returns a :class:`Command`:

* ``motors`` (n, 2): wheel commands in [-1000, 1000];
* ``screen`` (n,): screen states (0 off, 1 heart, 2 blue, 3 QR);
* ``active`` (n,): the robots this layer drives this period.

Where a layer is active, its command replaces the one from below (*suppression*); a
layer that outputs zero motors where active *inhibits* the layers below; an inactive
layer passes the command through. The :class:`Stack` runs the layers bottom to top, so
a later layer has priority, and applies one explicit arbitration rule: a robot that has
fallen (``|theta| >= theta_thre``) is driven by the survival layers only
(``Layer.survival``). Adding a layer (the thesis's next one is collision avoidance) means
inserting it at its priority; no other layer changes.

Each layer class implements one spec of :data:`behaviours.contract.LAYERS`, which
declares its parameters (names, units, reference scales, the thesis's ``eta0`` and
``sigma0``), its options with their defaults and whether it is a survival layer; the
class is registered against it in one line, ``@LAYER_CLASSES.register(name)``, which
gives it ``spec``. Parameters are per robot: a layer is built with ``params`` of shape
(d,) or (n, d), in the spec's order (default: ``eta0``), and with the spec's options as
keywords (the others take their defaults).

Control laws, in the thesis's sign convention (``u_th``) and ``c = -u_th`` on our
motors (as in chapter 3: a positive command drives the wheels forward and pitches the
body back):

* balance (§3.4.3.1, 5 parameters ``{k_th, k_thd, k_phid, omega, beta}``):
  ``u_th = -(k_th theta + k_thd theta_dot + k_phid phi_dot)`` with ``phi_dot`` the mean
  of the two wheels, the same command to both wheels, while ``|theta| < theta_thre``
  (20 deg); outside, the CPG destabilizer (3.14) ``u_th = y_c`` driven by
  ``theta_dot`` (:class:`behaviours.contract.CPG`, on arrays through
  :class:`behaviours.standup.CPGOscillator`);
* approach (§3.4.3.2, 14 parameters): per wheel ``w``
  ``u_w = -(k_th,w theta + k_thd,w theta_dot + k_phid,w phi_dot_w + ref_w + k_c,w c +
  k_d,w (D - d_target))`` on a target colour's ``c = c_x`` (or ``delta`` for foraging)
  and ``D``; the same CPG outside the threshold;
* forage (§4.2): the approach law on the charger's green circle with ``c = delta`` and
  ``d_target = 0``; active from the moment the battery shows ``low_leds`` LEDs or fewer
  until it is full again (:func:`behaviours.contract.hungry`); on the plate it passes the
  layer below (balance: stand still);
* mate (§4.3, Table 6): the approach law toward the red heart and the QR handshake
  (:class:`Mate`);
* avoid (collision avoidance, named by the thesis's ch. 4.4 and 7, our law; 7
  parameters ``{k_th, k_thd, k_phid, ref, k_brake, k_turn, k_spin}``), on the range
  sensor's readings ``l, f, r`` (m: left, front, right rays) and the activation
  distance ``d_act`` (m, option ``d_act_m``); active while ``min(l, f, r) < d_act``::

      u_L,R = -(k_th theta + k_thd theta_dot + k_phid phi_dot + ref
                + k_brake (d_act - f)+  +- s),      s = k_turn (r - l) + k_spin (d_act - f)+

  with ``phi_dot`` the mean wheel speed and ``(x)+ = max(x, 0)``: the balance feedback
  with the goal layers' forward offset ``ref`` (cmd; negative drives forward), a brake
  that cancels it as the front closes (cmd/m), and a turn ``s`` (cmd per wheel, + to
  the right: the left wheel forward) away from the nearer side and, for a wall ahead,
  to the right (cmd/m) (:class:`Avoid`). It reads the range sensor's fields, which an
  observation has only where that sensor is on: on one without them it raises a
  ValueError naming the layer and the sensor.

The phone runs the same laws one robot at a time (:mod:`hw.runtime`, its scalar twins
registered against the same specs; tested equal on random observations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.motor import MAX_COMMAND
from agents.snapshot import load_attrs, pack, save_attrs, unpack
from agents.observation import INDEX, SENSOR_FIELDS, vision_index
from behaviours.contract import CPG, DT_S, THETA_THRE_RAD, Implementations, hungry
from behaviours.standup import CPGOscillator

__all__ = [
    "LAYER_CLASSES",
    "Command",
    "Layer",
    "Balance",
    "Approach",
    "Forage",
    "Mate",
    "Avoid",
    "Masked",
    "Stack",
]

#: layer name (:data:`behaviours.contract.LAYERS`) -> its numpy class; a bundle's layers
#: are built from it (:func:`behaviours.bundle.stack_from_bundle`)
LAYER_CLASSES = Implementations("numpy layer", "behaviours.layers")

_TH, _THD, _PL, _PR = INDEX["theta"], INDEX["theta_dot"], INDEX["phi_dot_L"], INDEX["phi_dot_R"]
_LEDS, _CHARGING = INDEX["battery_leds"], INDEX["charging"]


@dataclass
class Command:
    motors: np.ndarray
    screen: np.ndarray
    active: np.ndarray
    payloads: list | None = None  # per robot: the text a QR screen shows, or None

    @classmethod
    def idle(cls, n: int) -> "Command":
        return cls(np.zeros((n, 2)), np.zeros(n, dtype=int), np.zeros(n, dtype=bool), [None] * n)


class Layer:
    """Base class: ``spec`` (:class:`behaviours.contract.LayerSpec`, given by
    ``@LAYER_CLASSES.register(name)``), ``params`` (n or 1, d), ``options`` (the spec's,
    with defaults), ``survival`` (acts when fallen)."""

    spec = None
    #: other names for parameter columns (a subclass reusing its parent's law)
    aliases: dict = {}

    def __init__(self, params=None, **options) -> None:
        if self.spec is None:
            raise TypeError(f"{type(self).__name__} is not registered against a layer spec (@LAYER_CLASSES.register)")
        self.options = self.spec.resolve(options)
        angle_unit = self.options["angle_unit"]
        if angle_unit not in ("rad", "deg"):
            raise ValueError(f"angle_unit must be 'rad' or 'deg', got {angle_unit!r}")
        #: the gains multiply angles and rates in this unit (the thesis's phone app may
        #: have used degrees: docs/behaviours.md)
        self.angle_unit = angle_unit
        self.angle_scale = 180.0 / math.pi if angle_unit == "deg" else 1.0
        p = np.asarray(self.spec.eta0 if params is None else params, dtype=float)
        p = p.reshape(1, -1) if p.ndim == 1 else p
        if p.ndim != 2 or p.shape[1] != self.spec.dim:
            raise ValueError(
                f"{type(self).__name__} takes {self.spec.dim} parameters {self.spec.names}, got shape {np.shape(params)}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError(f"{type(self).__name__} parameters must be finite")
        self.params = p

    @property
    def params(self) -> np.ndarray:
        """The parameters (n or 1, d); assigning new ones renews the column views."""
        return self._params

    @params.setter
    def params(self, p: np.ndarray) -> None:
        self._params = p
        self._columns = {name: p[:, j] for j, name in enumerate(self.spec.names)}
        for alias, name in self.aliases.items():
            self._columns[alias] = self._columns[name]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def survival(self) -> bool:
        return self.spec.survival

    def column(self, name: str) -> np.ndarray:
        return self._columns[name]

    def reset(self, n: int) -> None:
        if self.params.shape[0] not in (1, n):
            raise ValueError(f"{type(self).__name__} has parameters for {self.params.shape[0]} robots, not {n}")

    def act(self, obs: np.ndarray, below: Command) -> Command:
        raise NotImplementedError

    #: a layer's runtime state beyond its parameters and its CPG (a subclass's names)
    _STATE: tuple = ()

    def snapshot(self) -> dict:
        """The layer's parameters and runtime state as JSON data (:mod:`agents.snapshot`)."""
        data = {"params": pack(self.params), **save_attrs(self, self._STATE)}
        if getattr(self, "cpg", None) is not None:
            data["cpg"] = save_attrs(self.cpg, CPG.STATE)
        return data

    def restore(self, data: dict) -> None:
        params = unpack(data["params"])
        if params.ndim != 2 or params.shape[1] != self.spec.dim:
            raise ValueError(f"the snapshot of {type(self).__name__} has parameters of shape {params.shape}")
        self.params = params
        load_attrs(self, self._STATE, data)
        if "cpg" in data:
            load_attrs(self.cpg, CPG.STATE, data["cpg"])


def _drive(u_th_left, u_th_right) -> np.ndarray:
    """Motor commands (n, 2) = -u_th per wheel, within +-MAX_COMMAND."""
    out = np.empty((len(u_th_left), 2))
    out[:, 0], out[:, 1] = u_th_left, u_th_right
    np.negative(out, out=out)
    return np.minimum(np.maximum(out, -MAX_COMMAND, out=out), MAX_COMMAND, out=out)


@LAYER_CLASSES.register("balance")
class Balance(Layer):
    """Stand up and balance: linear feedback inside ``theta_thre``, the CPG outside."""

    def __init__(self, params=None, theta_thre_rad: float = THETA_THRE_RAD, dt_s: float = DT_S, **options) -> None:
        super().__init__(params, **options)
        self.theta_thre_rad, self.dt_s = theta_thre_rad, dt_s
        self.cpg = CPGOscillator(self.column("omega"), self.column("beta"), dt_s)

    def reset(self, n: int) -> None:
        super().reset(n)
        self.cpg.reset(n)

    def act(self, obs, below):
        a = self.angle_scale
        th, thd = obs[:, _TH], obs[:, _THD]
        phid = 0.5 * (obs[:, _PL] + obs[:, _PR])
        y = self.cpg.step(a * thd)
        lin = -a * (self.column("k_th") * th + self.column("k_thd") * thd + self.column("k_phid") * phid)
        u = np.where(np.abs(th) < self.theta_thre_rad, lin, y)
        return Command(_drive(u, u), below.screen, np.ones(len(obs), dtype=bool))


@LAYER_CLASSES.register("approach")
class Approach(Layer):
    """Approach a coloured target to a distance (the 14-parameter law of §3.4.3.2)."""

    cue = "c_x"

    def __init__(self, params=None, theta_thre_rad: float = THETA_THRE_RAD, dt_s: float = DT_S, **options) -> None:
        super().__init__(params, **options)
        self.colour, self.d_target = self.options["colour"], float(self.options["d_target"])
        self._c, self._d = vision_index(self.colour, self.cue), vision_index(self.colour, "D")
        self.theta_thre_rad, self.dt_s = theta_thre_rad, dt_s
        self.cpg = CPGOscillator(self.column("omega"), self.column("beta"), dt_s)

    def reset(self, n: int) -> None:
        super().reset(n)
        self.cpg.reset(n)

    def command(self, obs) -> np.ndarray:
        a = self.angle_scale
        th, thd = a * obs[:, _TH], a * obs[:, _THD]
        pl, pr = a * obs[:, _PL], a * obs[:, _PR]
        c, d = obs[:, self._c], obs[:, self._d] - self.d_target
        y = self.cpg.step(thd)
        col = self.column
        left = -(
            col("k_th_L") * th
            + col("k_thd_L") * thd
            + col("k_phid_L") * pl
            + col("ref_L")
            + col("k_c_L") * c
            + col("k_d_L") * d
        )
        right = -(
            col("k_th_R") * th
            + col("k_thd_R") * thd
            + col("k_phid_R") * pr
            + col("ref_R")
            + col("k_c_R") * c
            + col("k_d_R") * d
        )
        fallen = np.abs(obs[:, _TH]) >= self.theta_thre_rad
        return _drive(np.where(fallen, y, left), np.where(fallen, y, right))

    def act(self, obs, below):
        return Command(self.command(obs), below.screen, np.ones(len(obs), dtype=bool))


@LAYER_CLASSES.register("forage")
class Forage(Approach):
    """Find a charger: the approach law on the green circle's delta, to D = 0; active
    while hungry (from ``low_leds`` lit LEDs or fewer until full); on the plate it
    passes the command from below."""

    cue = "delta"
    aliases = {"k_c_L": "k_delta_L", "k_c_R": "k_delta_R"}  # the approach law's names

    def __init__(self, params=None, **kw) -> None:
        super().__init__(params, **kw)
        self.low_leds = self.options["low_leds"]
        self.hungry = None

    _STATE = ("hungry",)

    def reset(self, n: int) -> None:
        super().reset(n)
        self.hungry = np.zeros(n, dtype=bool)

    def act(self, obs, below):
        self.hungry = hungry(self.hungry, obs[:, _LEDS], self.low_leds)
        motors = self.command(obs)
        active = self.hungry & (obs[:, _CHARGING] < 0.5)
        return Command(motors, below.screen, active)


@LAYER_CLASSES.register("mate")
class Mate(Approach):
    """The mating handshake of thesis Table 6, for senders and receivers.

    Receiver: shows the heart (1) and waits, standing (it passes the command from below);
    when it decodes a QR code whose payload is a valid genome
    (:func:`behaviours.genome.decode`) it records it, shows blue (2) for ``blue_s`` and is
    done. An invalid payload is counted in ``rejected`` and it keeps waiting.
    Sender: approaches the red heart with the approach law (``d_target`` 3 dm); at
    ``D <= d_thre`` it stops and shows a QR code of its genome (``payload``); when it sees
    blue the mating is complete (``completed``). If no blue comes within ``qr_timeout_s``
    it stops showing the code, backs off for ``backoff_s`` and tries again, at most
    ``retries`` times (then it gives up: ``failed``).
    """

    RECEIVER, SENDER = 0, 1

    def __init__(self, params=None, roles=None, payload=None, **kw) -> None:
        super().__init__(params, **kw)
        self.roles = None if roles is None else np.asarray(roles, dtype=int)
        self.payload = payload
        o = self.options
        self.d_thre, self.qr_timeout_s, self.backoff_s = float(o["d_thre"]), float(o["qr_timeout_s"]), float(o["backoff_s"])
        self.retries, self.blue_s = int(o["retries"]), float(o["blue_s"])
        self._blue = vision_index("blue", "visible")
        self._red_visible = vision_index("red", "visible")

    def reset(self, n: int) -> None:
        super().reset(n)
        self.roles_n = np.full(n, self.SENDER) if self.roles is None else np.broadcast_to(self.roles, (n,)).copy()
        self.state = np.zeros(n, dtype=int)  # sender: 0 approach, 1 QR shown, 2 backing off; receiver: 0 heart, 1 blue
        self.timer = np.zeros(n)
        self.tries = np.zeros(n, dtype=int)
        self.completed = np.zeros(n, dtype=bool)
        self.failed = np.zeros(n, dtype=bool)
        self.rejected = np.zeros(n, dtype=int)
        self.received: list = [None] * n
        self._inbox: list = [None] * n

    _STATE = ("roles_n", "state", "timer", "tries", "completed", "failed", "rejected", "_inbox", "payload")

    def snapshot(self) -> dict:
        from behaviours.genome import encode

        return {**super().snapshot(), "received": [None if g is None else encode(g) for g in self.received]}

    def restore(self, data: dict) -> None:
        from behaviours.genome import decode

        super().restore(data)
        self.received = [None if t is None else decode(t) for t in data["received"]]

    def receive(self, messages: list) -> None:
        self._inbox = list(messages)

    def rearm(self, rows, roles) -> None:
        """Make robots ``rows`` ready for a new mating in the given roles."""
        rows = np.asarray(rows, dtype=int)
        self.roles_n[rows] = roles
        self.state[rows], self.timer[rows], self.tries[rows] = 0, 0.0, 0
        self.completed[rows] = self.failed[rows] = False
        for i in rows:
            self.received[i] = None

    def set_params(self, rows, values) -> None:
        """Replace some robots' parameters (a genome adopted); the CPG follows."""
        if self.params.shape[0] == 1:
            self.params = np.repeat(self.params, len(self.roles_n), axis=0)
        self.params[np.asarray(rows, dtype=int)] = values
        old_x, old_y = self.cpg.xc, self.cpg.yc
        self.cpg = CPGOscillator(self.column("omega"), self.column("beta"), self.dt_s)
        self.cpg.xc, self.cpg.yc = old_x, old_y

    def act(self, obs, below):
        from behaviours.genome import GenomeError, decode

        n = len(obs)
        motors = np.array(below.motors, dtype=float)
        screen = np.array(below.screen)
        payloads = [None] * n
        active = ~(self.completed | self.failed)
        approach = self.command(obs)
        rcv = self.roles_n == self.RECEIVER
        # receivers: a message is decoded where one arrived (rare); the rest is array logic
        waiting = rcv & active & (self.state == 0)
        for i in np.flatnonzero(waiting):
            text = self._inbox[i]
            if text is not None:
                try:
                    self.received[i] = decode(text)
                    self.state[i], self.timer[i] = 1, -self.dt_s  # the timer starts below
                except GenomeError:
                    self.rejected[i] += 1
        blue = rcv & active & (self.state == 1)
        self.timer[blue] += self.dt_s
        self.completed |= blue & (self.timer >= self.blue_s)
        screen[rcv] = np.where(self.state[rcv] == 1, 2, 1)
        # senders: approach (0) -> QR shown (1) -> backing off (2) -> approach, as arrays
        snd = ~rcv & active
        near = (obs[:, self._red_visible] > 0) & (obs[:, self._d] <= self.d_thre)
        sees_blue = obs[:, self._blue] > 0
        st = self.state.copy()
        start = snd & (st == 0) & near
        shown = snd & (st == 1)
        self.timer[shown] += self.dt_s
        self.completed |= shown & sees_blue
        timeout = shown & ~sees_blue & (self.timer >= self.qr_timeout_s)
        self.tries[timeout] += 1
        self.failed |= timeout & (self.tries > self.retries)
        back = snd & (st == 2)
        self.timer[back] += self.dt_s
        resume = back & (self.timer >= self.backoff_s)
        self.state[start], self.timer[start] = 1, 0.0
        self.state[timeout], self.timer[timeout] = 2, 0.0
        self.state[resume] = 0
        approaching = snd & (self.state == 0)
        motors[approaching] = approach[approaching]
        backing = snd & (self.state == 2)
        # back off: the balancing command from below with the opposite of the approach's
        # forward offset (ref), so the robot keeps its balance while it retreats
        ref = 0.5 * (self.column("ref_L") + self.column("ref_R"))
        ref = np.broadcast_to(ref, (n,))
        motors[backing] = below.motors[backing] - ref[backing, None]
        showing = snd & (self.state == 1)
        screen[snd] = np.where(showing[snd], 3, 1)
        for i in np.flatnonzero(showing):
            payloads[i] = self.payload[i] if isinstance(self.payload, (list, tuple)) else self.payload
        return Command(motors, screen, active, payloads)


def require_sensors(layer: "Layer", names) -> None:
    """A ValueError naming ``layer`` and the sensors it reads that an observation with
    fields ``names`` lacks (:attr:`behaviours.contract.LayerSpec.sensors`)."""
    missing = layer.spec.missing(names)
    if missing:
        fields = ", ".join(f for s in missing for f in SENSOR_FIELDS[s])
        raise ValueError(
            f"the {layer.spec.name} layer reads the {' and '.join(missing)} sensor's fields ({fields}), which this "
            f"observation does not have: turn the sensor on (arena.sensors.observer.Observer(..., ranging=RangeParams()))"
        )


@LAYER_CLASSES.register("avoid")
class Avoid(Layer):
    """Collision avoidance on the range sensor (module docstring): active while the
    nearest of the left, front and right readings is below ``d_act_m``."""

    def __init__(self, params=None, **options) -> None:
        super().__init__(params, **options)
        self.d_act_m = float(self.options["d_act_m"])
        self._l, self._f, self._r = (INDEX[n] for n in self.spec.fields)

    def act(self, obs, below):
        if obs.shape[1] <= max(self._l, self._f, self._r):
            require_sensors(self, tuple(n for n, k in INDEX.items() if k < obs.shape[1]))
        a, col, d_act = self.angle_scale, self.column, self.d_act_m
        left, front, right = obs[:, self._l], obs[:, self._f], obs[:, self._r]
        phid = 0.5 * (obs[:, _PL] + obs[:, _PR])
        ahead = np.maximum(d_act - front, 0.0)
        common = (
            col("k_th") * (a * obs[:, _TH])
            + col("k_thd") * (a * obs[:, _THD])
            + col("k_phid") * (a * phid)
            + col("ref")
            + col("k_brake") * ahead
        )
        s = col("k_turn") * (right - left) + col("k_spin") * ahead
        active = np.minimum(np.minimum(left, front), right) < d_act
        return Command(_drive(-(common + s), -(common - s)), below.screen, active)


class Masked(Layer):
    """Another layer restricted to some robots (``mask``): elsewhere it is inactive."""

    def __init__(self, layer: Layer, mask) -> None:
        self.layer, self.mask, self.spec = layer, np.asarray(mask, dtype=bool), layer.spec
        if hasattr(layer, "receive"):
            self.receive = layer.receive

    @property
    def name(self) -> str:
        return f"{self.layer.name}[masked]"

    def reset(self, n: int) -> None:
        if self.mask.shape != (n,):
            raise ValueError(f"Masked: the mask has shape {self.mask.shape}, the batch {n} robots")
        self.layer.reset(n)

    def act(self, obs, below):
        out = self.layer.act(obs, below)
        return Command(out.motors, out.screen, out.active & self.mask, out.payloads)


class Stack:
    """Layers bottom (survival) to top (goals); see the module docstring."""

    def __init__(self, layers: list[Layer], theta_thre_rad: float = THETA_THRE_RAD) -> None:
        if not layers:
            raise ValueError("a stack needs at least one layer")
        self.layers = list(layers)
        self.theta_thre_rad = theta_thre_rad

    def check(self, names) -> None:
        """Refuse an observation with fields ``names`` (an observer's ``names``) that
        lacks a sensor one of the layers reads (:func:`require_sensors`)."""
        for layer in self.layers:
            require_sensors(layer, names)

    def reset(self, n: int) -> None:
        for layer in self.layers:
            layer.reset(n)

    def snapshot(self) -> list:
        """Every layer's :meth:`Layer.snapshot`, bottom to top."""
        return [layer.snapshot() for layer in self.layers]

    def restore(self, data: list) -> None:
        if not isinstance(data, list) or len(data) != len(self.layers):
            raise ValueError(f"the snapshot is of a stack of another size than {len(self.layers)} layers")
        for layer, d in zip(self.layers, data):
            layer.restore(d)

    def act(self, obs: np.ndarray, messages: list | None = None) -> Command:
        """The stack's command; ``driver`` records which layer (index) drove each robot.
        ``messages`` (per robot: a decoded QR text or None) go to layers that read them."""
        n = len(obs)
        for layer in self.layers:
            if hasattr(layer, "receive"):
                layer.receive(messages if messages is not None else [None] * n)
        cmd = Command.idle(n)
        driver = np.full(n, -1)
        upright = np.abs(obs[:, _TH]) < self.theta_thre_rad
        for k, layer in enumerate(self.layers):
            out = layer.act(obs, cmd)
            use = out.active if layer.survival else out.active & upright
            payloads = cmd.payloads
            if out.payloads is not None:
                payloads = [p if u else q for p, q, u in zip(out.payloads, payloads, use)]
            cmd = Command(
                np.where(use[:, None], out.motors, cmd.motors),
                np.where(use, out.screen, cmd.screen),
                cmd.active | use,
                payloads,
            )
            driver = np.where(use, k, driver)
        self.driver = driver
        return cmd
