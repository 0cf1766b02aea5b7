r"""Scenarios as data, and the one loop that runs a behaviour stack in a world.

The scenario class
    :class:`Scenario` says, for one kind of run in the arena, what VMAS's
    ``BaseScenario`` says for its worlds (``make_world``, ``reset_world_at``,
    ``reward``, ``done``), in our own terms:

    * the **world**: :meth:`Scenario.config` gives its :class:`arena.world.ArenaConfig`
      for a batch of rooms, :meth:`Scenario.world` lays each room out from its own
      episode generator;
    * the **placements**: :meth:`Scenario.place` moves the start poses after the
      world's layout (default: as laid out);
    * the **stack**: built from its description (:class:`StackSpec`, data: the class's
      :attr:`Scenario.default_stack` or a scenario file's ``[stack]``) and the
      parameters of the learned layer (:meth:`Scenario.stack`);
    * the **rewards** and the **episode end**: :meth:`Scenario.reward` ``(world, obs,
      stack) -> (reward, ended)`` per period, over :attr:`Scenario.horizon` periods;
    * hooks: :meth:`Scenario.screens` (what the phones show instead of the stack's
      screens), :meth:`Scenario.make_layer` (a layer given roles or restricted to some
      robots), and per-step recording through :func:`run_stack`'s callbacks.

    The layer-learning tasks (:mod:`arena.layer_tasks`) are scenarios; so is the
    population (:mod:`scenarios.population`).

The stack description
    A stack is a list of layers bottom (survival) to top, each named by its contract
    name (:data:`behaviours.layers.LAYERS`), with its parameters and options, and at
    most one of them **learned**. :meth:`StackSpec.from_table` reads it from a table
    of the scenario file's shape::

        {"layers": [{"name": "balance", "params": "hand"},
                    {"name": "forage", "params": "eta0", "options": {"angle_unit": "rad"}}],
         "learned": "forage"}

    ``params`` is a list of numbers in the spec's order, a named set of
    :data:`PARAMETER_SETS` (``"eta0"``, the default: the thesis's initial mean;
    ``"hand"``: the hand-tuned genes :data:`FROZEN_BALANCE`, :data:`HAND_GENES` and
    :data:`HAND_FORAGE`),
    or, as ``bundle = PATH`` instead of ``params``, the parameters of that layer in a
    bundle file (:func:`behaviours.bundle.read_bundle`; its options are the defaults of
    the entry's). ``options`` are the ones the spec lets a bundle set, within their
    bounds. A learned layer's parameters are where its search starts (the task's
    ``initial_mean``). Every problem is a :class:`StackError` naming the field.

The loop
    :func:`run_stack` is the one obs -> act -> payloads -> step loop (the layer tasks,
    the population and ``benchmarks/runtime.py`` run it)::

        obs_k = observer.observe()
        for t = k .. steps - 1:
            cmd = stack.act(obs_t, qr_texts)        # the QR texts read in the last frame
            world.set_payloads(mask, texts)         # where the stack set a payload
            died = world.step(cmd.motors, screens(cmd.screen))
            observer.after_step()
            on_step(t, obs_t, cmd, died)            # events, recording, checkpoints
            obs_{t+1} = observer.observe()
            if on_observe(t, obs_{t+1}): stop       # rewards on the new observation

    It starts at period ``k`` (``first``: a run resumed from a checkpoint) and has no
    Python loop over robots: the payloads and the QR texts pass as masked object
    arrays, and only the robots that read a QR code this frame are visited.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from agents.motor import MotorParams
from agents.params import ARENA_ROBOT
from agents.ranger import RangeParams
from arena.sensors.observer import Observer
from arena.world import ArenaConfig, World
from behaviours.bundle_format import MAX_ABS_PARAM
from behaviours.layers import LAYERS
from behaviours import stack as batch
from behaviours.scales import initialization
from behaviours.stack import Stack

__all__ = [
    "FROZEN_BALANCE",
    "HAND_GENES",
    "HAND_FORAGE",
    "PARAMETER_SETS",
    "StackError",
    "LayerUse",
    "StackSpec",
    "Scenario",
    "run_stack",
]

#: The hand-tuned balance layer the upper layers' tasks keep frozen below them: the
#: LQR gains of the arena robot with the motor model (docs/behaviours.md) and a CPG
#: that stands it up from its bumper.
FROZEN_BALANCE = (7694.0, 924.0, 208.0, 27.0, 10000.0)
#: The hand-written 14 genes of the approach-shaped layers on a figure (approach, mate):
#: the balance gains per wheel (FROZEN_BALANCE's LQR gains), a forward offset, steering
#: on the cue c_x (docs/behaviours.md). They feed back the mean wheel speed (the layers'
#: default ``wheel_speed = "mean"``): with each wheel's own speed, k_phid = 208 makes the
#: yaw mode grow at +315 /s, and no per-wheel k_phid keeps both the yaw and the pitch
#: mode stable on our motor (behaviours/layers/approach.py). Signs: positive on the left
#: wheel turns towards a target on the right (c_x > 0).
HAND_GENES = (7694.0, 924.0, 208.0, 7694.0, 924.0, 208.0, -300.0, -300.0, 600.0, 0.0, -600.0, 0.0, 27.0, 10000.0)
#: The hand-written forage genes: HAND_GENES with the steering +-2000 on the circle's c_x
#: (the size of the thesis's forage stage-one k_Delta, §4.2). A figure's c_x is a point's
#: bearing; the charger circle's shrinks with the distance to the plate (about 0.85 r at
#: 90 deg off, r in m), so at +-600 the robots orbit the plate at 0.14 m and none
#: charges; at +-2000 16 of 16 rooms charge within 30 s (docs/behaviours.md, "The forage
#: cues").
HAND_FORAGE = HAND_GENES[:8] + (2000.0, 0.0, -2000.0, 0.0) + HAND_GENES[12:]

#: The arena robot's initialization of every layer (:func:`behaviours.scales.initialization`
#: for :data:`agents.params.ARENA_ROBOT` and its motor): name -> (eta0, sigma0).
_ROBOT_INIT = {name: initialization(name, ARENA_ROBOT, MotorParams()) for name in LAYERS}

#: Named parameter sets: set name -> layer name -> parameters. ``"eta0"`` is every
#: layer's spec ``eta0`` (the thesis's initial mean), ``"robot"`` the initial mean the
#: arena robot's reference scales give (docs/scales.md), ``"hand"`` hand-tuned genes.
PARAMETER_SETS = MappingProxyType(
    {
        "eta0": MappingProxyType({name: s.eta0 for name, s in LAYERS.items()}),
        "robot": MappingProxyType({name: init[0] for name, init in _ROBOT_INIT.items()}),
        "hand": MappingProxyType({"balance": FROZEN_BALANCE, "approach": HAND_GENES, "mate": HAND_GENES,
                                  "forage": HAND_FORAGE}),  # fmt: skip
    }
)
#: The search's initial spread that comes with a set's mean, for a learned layer whose
#: parameters name the set: set name -> layer name -> sigma0 (a set without one, and
#: explicit numbers, take the spec's sigma0).
PARAMETER_SPREADS = MappingProxyType(
    {
        "eta0": MappingProxyType({name: s.sigma0 for name, s in LAYERS.items()}),
        "robot": MappingProxyType({name: init[1] for name, init in _ROBOT_INIT.items()}),
    }
)

#: the most layers a stack holds (as a bundle)
MAX_LAYERS = 16


class StackError(ValueError):
    """A stack description that is not valid: ``field`` is the path of the bad entry in
    the stack's table (``layers.1.params``, ``learned``), ``reason`` what is wrong."""

    def __init__(self, field: str, reason: str) -> None:
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


def _real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class LayerUse:
    """One layer of a stack: its contract ``name``, its ``params`` (floats in the spec's
    order) and its ``options`` (the ones given, in the order given)."""

    name: str
    params: tuple
    options: dict = field(default_factory=dict)
    #: the parameter set the params were named by (:data:`PARAMETER_SETS`), or None
    named: str | None = None

    @property
    def sigma0(self) -> tuple:
        """The initial spread of a search from these params: the named set's
        (:data:`PARAMETER_SPREADS`), else the spec's ``sigma0``."""
        return tuple(PARAMETER_SPREADS.get(self.named, {}).get(self.name, LAYERS[self.name].sigma0))


@dataclass(frozen=True)
class StackSpec:
    """A stack as data: ``layers`` bottom to top, and the ``learned`` layer's name (or
    None). Read one from a table with :meth:`from_table`."""

    layers: tuple
    learned: str | None = None

    @property
    def names(self) -> tuple:
        return tuple(u.name for u in self.layers)

    def index(self, name: str) -> int:
        """The position of the layer ``name`` (its first, bottom up)."""
        return self.names.index(name)

    @property
    def learned_use(self) -> LayerUse | None:
        return None if self.learned is None else self.layers[self.index(self.learned)]

    def bundle_layers(self, theta=None) -> list:
        """The stack as bundle layers ``(type, params, options)`` (:mod:`behaviours.bundle`),
        the learned layer with ``theta``."""
        return [
            (u.name, [float(v) for v in (theta if u.name == self.learned and theta is not None else u.params)], dict(u.options))
            for u in self.layers
        ]

    @classmethod
    def from_table(cls, table, folder: str | Path | None = None) -> "StackSpec":
        """The stack a table of the scenario file's shape describes (module docstring),
        checked; a bundle path is read relative to ``folder`` (default: the current
        folder). A :class:`StackError` names the first bad field."""
        if not isinstance(table, dict):
            raise StackError("(stack)", "must be a table with layers and learned")
        for key in table:
            if key not in ("layers", "learned"):
                raise StackError(str(key), "unknown key (allowed: layers, learned)")
        entries = table.get("layers")
        if not isinstance(entries, (list, tuple)) or not 1 <= len(entries) <= MAX_LAYERS:
            raise StackError("layers", f"must be a list of 1 to {MAX_LAYERS} layers, bottom to top")
        layers = tuple(_layer_use(e, f"layers.{k}", folder) for k, e in enumerate(entries))
        learned = table.get("learned")
        if learned is not None:
            names = [u.name for u in layers]
            if not isinstance(learned, str) or learned not in names:
                raise StackError("learned", f"{learned!r} is not a layer of the stack (its layers: {', '.join(names)})")
            if names.count(learned) > 1:
                raise StackError("learned", f"{learned!r} is {names.count(learned)} layers of the stack; the learned one must be one")
        return cls(layers, learned)


def _layer_use(entry, where: str, folder) -> LayerUse:
    if not isinstance(entry, dict):
        raise StackError(where, "a layer is a table {name, params or bundle, options}")
    for key in entry:
        if key not in ("name", "params", "bundle", "options"):
            raise StackError(f"{where}.{key}", "unknown key (allowed: name, params, bundle, options)")
    name = entry.get("name")
    if name is None:
        raise StackError(f"{where}.name", f"missing (layers: {', '.join(LAYERS)})")
    if not isinstance(name, str) or name not in LAYERS:
        raise StackError(f"{where}.name", f"{name!r} is not a layer (layers: {', '.join(LAYERS)})")
    spec = LAYERS[name]
    options: dict = {}
    if "bundle" in entry:
        if "params" in entry:
            raise StackError(where, "give params or bundle, not both")
        params, options = _from_bundle(entry["bundle"], name, f"{where}.bundle", folder)
        named = None
    else:
        value = entry.get("params", "eta0")
        params = _params(value, spec, f"{where}.params")
        named = value if isinstance(value, str) else None
    given = entry.get("options", {})
    if not isinstance(given, dict):
        raise StackError(f"{where}.options", "must be a table of the layer's options")
    allowed = spec.bundle_options
    for key, value in given.items():
        path = f"{where}.options.{key}"
        if key not in allowed:
            raise StackError(path, f"not an option of the {name} layer a stack sets (options: {', '.join(allowed) or 'none'})")
        options[key] = _option(value, allowed[key], path)
    return LayerUse(name, params, options, named)


def _params(value, spec, where: str) -> tuple:
    if isinstance(value, str):
        if value not in PARAMETER_SETS:
            raise StackError(where, f"{value!r} is not a parameter set (sets: {', '.join(PARAMETER_SETS)}) nor a list of numbers")
        named = PARAMETER_SETS[value]
        if spec.name not in named:
            raise StackError(where, f"the {value!r} set has no {spec.name} parameters (it has: {', '.join(named)})")
        return tuple(float(v) for v in named[spec.name])
    if not isinstance(value, (list, tuple)):
        raise StackError(where, f"must be a list of numbers or a parameter set ({', '.join(PARAMETER_SETS)})")
    if len(value) != spec.dim:
        raise StackError(where, f"has {len(value)} values; the {spec.name} layer takes {spec.dim} ({', '.join(spec.names)})")
    for j, v in enumerate(value):
        if not _real(v) or not math.isfinite(v) or abs(v) > MAX_ABS_PARAM:
            raise StackError(f"{where}.{j}", f"must be a finite number of size at most {MAX_ABS_PARAM:g}, got {v!r:.60}")
    return tuple(float(v) for v in value)


def _option(value, check: tuple, where: str):
    kind = check[0]
    if kind is str:
        if not isinstance(value, str) or value not in check[1]:
            raise StackError(where, f"must be one of {', '.join(check[1])}, got {value!r:.60}")
        return value
    lo, hi = check[1], check[2]
    if not _real(value) or (kind is int and not isinstance(value, numbers.Integral)):
        raise StackError(where, f"must be {'an integer' if kind is int else 'a number'} in [{lo}, {hi}], got {value!r:.60}")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise StackError(where, f"must lie in [{lo}, {hi}], got {value!r:.60}")
    return kind(value)


def _from_bundle(path, name: str, where: str, folder) -> tuple[tuple, dict]:
    from behaviours.bundle import BundleError, read_bundle

    if not isinstance(path, str) or not path:
        raise StackError(where, "must be the path of a bundle file")
    full = Path(folder or ".") / path
    try:
        data = read_bundle(full)
    except BundleError as exc:
        raise StackError(where, str(exc)) from None
    for layer in data["layers"]:
        if layer["type"] == name:
            return tuple(float(v) for v in layer["params"]), dict(layer.get("options", {}))
    raise StackError(where, f"{path} has no {name} layer (its layers: {', '.join(la['type'] for la in data['layers'])})")


class Scenario:
    """One kind of run in the arena (module docstring). A subclass gives:

    * ``name``, ``default_stack`` (a table of :meth:`StackSpec.from_table`'s shape: the
      stack when the scenario file has none) and ``needs`` (the layers its own code
      reads, which every stack must hold);
    * :meth:`config` (the world's configuration for ``n_rooms`` rooms) and where needed
      :meth:`place`, :meth:`make_layer`, :meth:`screens`;
    * for a learning scenario :meth:`reward` and ``horizon``.

    ``vision`` and ``read_qr`` configure the observer (:class:`arena.sensors.observer.Observer`); ``ranging`` (the range
    sensor's :class:`agents.ranger.RangeParams`, or None: off) turns the range sensor on.
    """

    name = "scenario"
    default_stack: dict | None = None
    needs: tuple = ()
    vision = "none"
    read_qr = False
    ranging = None
    horizon = 1

    def __init__(self, stack: StackSpec | dict | None = None) -> None:
        if stack is None:
            stack = self.default_stack
        if isinstance(stack, dict):
            stack = StackSpec.from_table(stack)
        if not isinstance(stack, StackSpec):
            raise TypeError(f"{self.name}: the stack must be a StackSpec or a table, got {type(stack).__name__}")
        self.check_stack(stack)
        self.stack_spec = stack

    @classmethod
    def check_stack(cls, stack: StackSpec) -> None:
        """A :class:`StackError` if this scenario cannot run ``stack`` (default: it lacks
        a layer of ``needs``)."""
        for name in cls.needs:
            if name not in stack.names:
                raise StackError("layers", f"the {cls.name} scenario needs a {name} layer (the stack has: {', '.join(stack.names)})")

    # -- the world -----------------------------------------------------------------
    def config(self, n_rooms: int) -> ArenaConfig:
        raise NotImplementedError

    def world(self, rngs) -> World:
        """The world of a batch: one room per generator of ``rngs``, each laid out from its own."""
        return World(self.config(len(rngs)), rngs[0], room_rngs=rngs)

    def place(self, world: World, rngs) -> None:
        """Adjust the start poses after the world laid out its rooms (default: as laid out)."""

    #: the seed of the range sensor's noise when the stack turns it on (a scenario with a
    #: seed of its own gives it here)
    sensor_seed = 0

    #: the phone IMU's figures (:class:`agents.imu.ImuParams`: tilt and rate as the phone
    #: reads them), or None: exact tilt and rate
    imu = None

    def observer(self, world: World, rngs=None) -> Observer:
        """The batch's observer: ``vision``, ``read_qr``, the range sensor where
        ``ranging`` says so or a layer of the stack reads it (its spec's ``sensors``;
        then with the default :class:`RangeParams` seeded by :attr:`sensor_seed`), and
        the phone IMU where :attr:`imu` is set, each robot's spawned from its room's
        episode generator of ``rngs``."""
        ranging = self.ranging
        if ranging is None and any("range" in LAYERS[u.name].sensors for u in self.stack_spec.layers):
            ranging = RangeParams(seed=self.sensor_seed)
        return Observer(world, vision=self.vision, read_qr=self.read_qr, ranging=ranging, imu=self.imu, imu_rngs=rngs)

    # -- the stack -----------------------------------------------------------------
    def make_layer(self, use: LayerUse, params, n: int):
        """One layer of the stack for ``n`` robots: the contract's numpy class with
        ``params`` and the use's options (a task that gives a layer roles or restricts
        it to some robots overrides this)."""
        return batch.layer(use.name, params, **use.options)

    def stack(self, n: int, params=None) -> Stack:
        """The stack for ``n`` robots; the learned layer gets ``params`` (one row per
        robot) where given, every other layer its description's parameters."""
        learned = self.stack_spec.learned
        return Stack(
            [
                self.make_layer(u, params if params is not None and u.name == learned else u.params, n)
                for u in self.stack_spec.layers
            ]
        )

    def layer(self, stack: Stack, name: str):
        """The layer ``name`` of a stack this scenario built."""
        return stack.layers[self.stack_spec.index(name)]

    def start(self, params, rngs) -> tuple[World, Observer, Stack]:
        """A batch's world (laid out, placed), its observer and its reset stack, the
        learned layer with ``params`` (one row per robot)."""
        world = self.world(rngs)
        self.place(world, rngs)
        world.sync()
        observer = self.observer(world, rngs)
        stack = self.stack(world.n, params)
        stack.reset(world.n)
        return world, observer, stack

    # -- rewards, screens ------------------------------------------------------------
    def reward(self, world: World, obs: np.ndarray, stack: Stack) -> tuple[np.ndarray, np.ndarray]:
        """Per period: the reward and whether the episode ended, per episode."""
        raise NotImplementedError

    def screens(self, screen: np.ndarray) -> np.ndarray:
        """The screens to show this period (default: the stack's)."""
        return screen


def _qr_texts(qr: list):
    """Per robot, the text it read in its last frame or None, as an object array (None
    when no robot read one); only the readers are visited."""
    if qr.count(None) == len(qr):
        return None
    got = np.fromiter(qr, dtype=object, count=len(qr))
    texts = np.full(len(qr), None, dtype=object)
    for i in np.flatnonzero(got != None):  # noqa: E711 - elementwise on an object array
        texts[i] = got[i][1]
    return texts


def run_stack(world, observer, stack, steps: int, first: int = 0, screens=None, on_step=None, on_observe=None) -> int:
    """Run ``stack`` in ``world`` from period ``first`` to ``steps`` (module docstring).

    ``screens(screen)`` replaces the stack's screens; ``on_step(t, obs, cmd, died)`` is
    called after each step with the observation the stack acted on, before the next
    observation (the place for events, recording and checkpoints; it may call
    ``world.sync()``); ``on_observe(t, obs)`` gets the next observation (rewards) and
    ends the run by returning True. Returns the number of the period after the last
    one run. The payloads are set when the stack's differ from the ones it set last
    (a code shown for seconds is set once); a callback that writes ``world.payloads``
    replaces the list (as :meth:`arena.world.World.set_payloads` does), not an item."""
    obs = observer.observe()
    seen_qr, texts = None, None
    set_payloads, set_on = None, None  # the stack's payloads last set, and the list they were set on
    t = first
    while t < steps:
        if observer.read_qr and observer.qr is not seen_qr:  # a new frame's reads
            seen_qr = observer.qr
            texts = _qr_texts(seen_qr)
        cmd = stack.act(obs, texts)
        payloads = cmd.payloads
        mask = payloads != None  # noqa: E711 - elementwise on an object array
        if mask.any() and not (world.payloads is set_on and np.array_equal(payloads, set_payloads)):
            world.set_payloads(mask, payloads[mask])
            set_payloads, set_on = payloads, world.payloads
        died = world.step(cmd.motors, cmd.screen if screens is None else screens(cmd.screen))
        observer.after_step()
        if on_step is not None:
            on_step(t, obs, cmd, died)
        obs = observer.observe()
        t += 1
        if on_observe is not None and on_observe(t - 1, obs):
            break
    return t
