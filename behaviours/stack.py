r"""The subsumption stack of behaviour layers (thesis §1.3, §4.1, §6), batched on numpy.

Every layer acts on a batch of ``n`` robots at once. It sees the observation array
``obs`` (n, 21 + sensors) of :mod:`agents.observation` and the command coming up from
the layers below, and returns a :class:`Command`:

* ``motors`` (n, 2): wheel commands in [-MAX_COMMAND, MAX_COMMAND];
* ``screen`` (n,): screen states (0 off, 1 heart, 2 blue, 3 QR);
* ``active`` (n,): the robots this layer drives this period;
* ``payloads`` (n,) object: the text each robot's QR screen shows, or None.

Where a layer is active, its command replaces the one from below (*suppression*); a
layer that outputs zero motors where active *inhibits* the layers below; an inactive
layer passes the command through. The :class:`Stack` runs the layers bottom to top, so
a later layer has priority, and applies one explicit arbitration rule: a robot that has
fallen (``|theta| >= theta_thre``) is driven by the survival layers only
(``LayerSpec.survival``).

The layers are the laws of :mod:`behaviours.layers`, one file each, written once for
floats and arrays (:class:`behaviours.contract.Law`); this module is their numpy host and
names none of them. :data:`LAYER_CLASSES` holds, for every layer of
:data:`behaviours.layers.LAYERS`, the law with :class:`BatchLayer` (parameters per robot,
batching, snapshots) and the numpy operations :class:`Arrays`; :func:`layer` builds one.
A layer is built with ``params`` of shape (d,) or (n, d), in the spec's order (default:
``eta0``), with the spec's options as keywords (the others take their defaults) and its
law's inputs (the mate layer's ``roles`` and ``payload``). The phone runs the same laws
one robot at a time (:mod:`hw.runtime`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from agents.command import MAX_COMMAND
from agents.observation import INDEX, SENSOR_FIELDS
from agents.snapshot import load_attrs, pack, unpack
from behaviours.contract import CPG, DT_S, THETA_THRE_RAD, Law, Out
from behaviours.layers import LAWS, spec
from behaviours.standup import _sinc

__all__ = ["Arrays", "Command", "BatchLayer", "LAYER_CLASSES", "hosted", "layer", "Masked", "Stack", "require_sensors"]

_TH = INDEX["theta"]


class Arrays:
    """The operations of :class:`behaviours.contract.Floats` on numpy arrays, one value
    per robot; ``rows`` are index arrays."""

    sin, cos, sinc, abs = staticmethod(np.sin), staticmethod(np.cos), staticmethod(_sinc), staticmethod(np.abs)
    where, maximum, minimum = staticmethod(np.where), staticmethod(np.maximum), staticmethod(np.minimum)
    not_ = staticmethod(np.logical_not)

    @staticmethod
    def full(n: int, value) -> np.ndarray:
        return np.full(n, value)

    @staticmethod
    def field(obs, i: int) -> np.ndarray:
        """Field ``i`` of every robot's observation, in double precision as the phone's
        floats are (the observer's block is float32: a law's sums of fields, as the
        mean wheel speed, would otherwise round to float32 here and not there)."""
        return obs[:, i].astype(np.float64)

    @staticmethod
    def command(u) -> np.ndarray:
        out = np.negative(u)
        return np.minimum(np.maximum(out, -MAX_COMMAND, out=out), MAX_COMMAND, out=out)

    @staticmethod
    def rows(mask) -> np.ndarray:
        return np.flatnonzero(mask)

    @staticmethod
    def per_robot(value, n: int) -> np.ndarray:
        """An object array (n,) of ``value``: one for every robot, or a list, tuple or
        array of one per robot (texts or None); a ValueError names a length other than n."""
        out = np.empty(n, dtype=object)
        if isinstance(value, (list, tuple, np.ndarray)):
            if len(value) != n:
                raise ValueError(f"one value per robot: got {len(value)} for {n} robots")
            out[:] = list(value)
        else:
            out[:] = [value] * n
        return out

    @staticmethod
    def ints(value, n: int) -> np.ndarray:
        """An int array (n,) of ``value``: one for every robot, or one per robot."""
        out = np.asarray(value, dtype=int)
        if out.ndim > 1 or (out.ndim == 1 and len(out) != n):
            raise ValueError(f"one value per robot: got shape {out.shape} for {n} robots")
        return np.broadcast_to(out, (n,)).copy()

    @staticmethod
    def items(values):
        return values

    @staticmethod
    def present(values) -> np.ndarray:
        return values != None  # noqa: E711 - elementwise on an object array

    @staticmethod
    def get(values, row):
        return values[row]

    @staticmethod
    def put(values, rows, value):
        values[rows] = value
        return values


def _rows(values, n: int) -> np.ndarray:
    """``values`` as an array of one per robot (a law may give one for all)."""
    values = np.asarray(values)
    return values if values.shape == (n,) else np.broadcast_to(values, (n,)).copy()


def _nothing(n: int) -> np.ndarray:
    return np.full(n, None, dtype=object)


@dataclass
class Command:
    motors: np.ndarray
    screen: np.ndarray
    active: np.ndarray
    payloads: np.ndarray  # (n,) object: the text a QR screen shows, or None

    @classmethod
    def idle(cls, n: int) -> "Command":
        return cls(np.zeros((n, 2)), np.zeros(n, dtype=int), np.zeros(n, dtype=bool), _nothing(n))


def require_sensors(layer, names) -> None:
    """A ValueError naming ``layer`` and the sensors it reads that an observation with
    fields ``names`` lacks (:attr:`behaviours.contract.LayerSpec.sensors`)."""
    missing = layer.spec.missing(names)
    if missing:
        fields = ", ".join(f for s in missing for f in SENSOR_FIELDS[s])
        raise ValueError(
            f"the {layer.spec.name} layer reads the {' and '.join(missing)} sensor's fields ({fields}), which this "
            f"observation does not have: turn the sensor on (arena.sensors.observer.Observer(..., ranging=RangeParams()))"
        )


class BatchLayer(Law):
    """The numpy host of a law (module docstring): ``params`` (n or 1, d), ``options``
    (the spec's, with defaults), the law's inputs as attributes."""

    o = Arrays

    def __init__(self, params=None, theta_thre_rad: float = THETA_THRE_RAD, dt_s: float = DT_S, **kw) -> None:
        inputs = {k: kw.pop(k) for k in list(kw) if k in self.INPUTS}
        self.options = self.spec.resolve(kw)
        angle_unit = self.options["angle_unit"]
        if angle_unit not in ("rad", "deg"):
            raise ValueError(f"angle_unit must be 'rad' or 'deg', got {angle_unit!r}")
        #: the gains multiply angles and rates in this unit (the thesis's phone app may
        #: have used degrees: docs/behaviours.md)
        self.angle_unit = angle_unit
        self.angle_scale = 180.0 / math.pi if angle_unit == "deg" else 1.0
        self.theta_thre_rad, self.dt_s, self.n = theta_thre_rad, dt_s, 0
        for k, default in self.INPUTS.items():
            setattr(self, k, inputs.get(k, default))
        p = np.asarray(self.spec.eta0 if params is None else params, dtype=float)
        p = p.reshape(1, -1) if p.ndim == 1 else p
        if p.ndim != 2 or p.shape[1] != self.spec.dim:
            raise ValueError(
                f"{type(self).__name__} takes {self.spec.dim} parameters {self.spec.names}, got shape {np.shape(params)}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError(f"{type(self).__name__} parameters must be finite")
        self.params = p
        self.setup()
        self._fields = max((INDEX[f] for f in self.spec.fields), default=-1)

    @property
    def params(self) -> np.ndarray:
        """The parameters (n or 1, d); assigning new ones renews the columns ``p``."""
        return self._params

    @params.setter
    def params(self, p: np.ndarray) -> None:
        self._params = p
        self.p = {name: p[:, j] for j, name in enumerate(self.spec.names)}
        self.renew()

    def reset(self, n: int) -> None:
        if self.params.shape[0] not in (1, n):
            raise ValueError(f"{type(self).__name__} has parameters for {self.params.shape[0]} robots, not {n}")
        self.n = n
        self.start()

    def set_params(self, rows, values) -> None:
        """Replace some robots' parameters (a genome adopted); the CPG keeps its state."""
        p = np.repeat(self.params, self.n, axis=0) if self.params.shape[0] == 1 else self.params.copy()
        p[np.asarray(rows, dtype=int)] = values
        self.params = p

    def act(self, obs: np.ndarray, below: Command, messages=None) -> Command:
        n = len(obs)
        if obs.shape[1] <= self._fields:
            require_sensors(self, tuple(name for name, k in INDEX.items() if k < obs.shape[1]))
        m = below.motors
        messages = _nothing(n) if messages is None else np.asarray(messages, dtype=object)
        out = self.law(obs, Out(m[:, 0], m[:, 1], below.screen, below.active, below.payloads), messages)
        motors = np.empty((n, 2))
        motors[:, 0], motors[:, 1] = out.left, out.right
        return Command(motors, _rows(out.screen, n), _rows(out.active, n), _rows(out.payload, n))

    def snapshot(self) -> dict:
        """The layer's parameters and runtime state as JSON data (:mod:`agents.snapshot`)."""
        data = {"params": pack(self.params)}
        for name in self.STATE:
            value = getattr(self, name)
            data[name] = pack(value.tolist() if isinstance(value, np.ndarray) and value.dtype == object else value)
        if hasattr(self, "cpg"):
            data["cpg"] = {k: pack(getattr(self.cpg, k)) for k in CPG.STATE}
        return data

    def restore(self, data: dict) -> None:
        params = unpack(data["params"])
        if not isinstance(params, np.ndarray) or params.ndim != 2 or params.shape[1] != self.spec.dim:
            raise ValueError(f"the snapshot of {type(self).__name__} has parameters of shape {np.shape(params)}")
        self.params = params
        load_attrs(self, self.STATE, data)
        for name in self.STATE:
            if isinstance(getattr(self, name), list):
                setattr(self, name, self.o.per_robot(getattr(self, name), self.n))
        if "cpg" in data:
            load_attrs(self.cpg, CPG.STATE, data["cpg"])


def hosted(laws) -> MappingProxyType:
    """name -> the numpy class of each law of ``laws`` (name -> law class): the law with
    :class:`BatchLayer`."""
    return MappingProxyType(
        {name: type(name.capitalize(), (law, BatchLayer), {"__module__": __name__}) for name, law in laws.items()}
    )


#: layer name -> its numpy class, in the order of priority
LAYER_CLASSES = hosted(LAWS)


def layer(name: str, params=None, **kw) -> BatchLayer:
    """The numpy layer ``name`` (:data:`behaviours.layers.LAYERS`) with ``params`` and the
    options and inputs ``kw``; a KeyError names the layers there are."""
    return LAYER_CLASSES[spec(name).name](params, **kw)


class Masked:
    """Another layer restricted to some robots (``mask``): elsewhere it is inactive."""

    def __init__(self, inner: BatchLayer, mask) -> None:
        self.layer, self.mask, self.spec = inner, np.asarray(mask, dtype=bool), inner.spec

    @property
    def name(self) -> str:
        return f"{self.layer.name}[masked]"

    @property
    def survival(self) -> bool:
        return self.spec.survival

    def reset(self, n: int) -> None:
        if self.mask.shape != (n,):
            raise ValueError(f"Masked: the mask has shape {self.mask.shape}, the batch {n} robots")
        self.layer.reset(n)

    def snapshot(self) -> dict:
        return self.layer.snapshot()

    def restore(self, data: dict) -> None:
        self.layer.restore(data)

    def act(self, obs, below, messages=None):
        out = self.layer.act(obs, below, messages)
        return Command(out.motors, out.screen, out.active & self.mask, out.payloads)


class Stack:
    """Layers bottom (survival) to top (goals); see the module docstring."""

    def __init__(self, layers: list, theta_thre_rad: float = THETA_THRE_RAD) -> None:
        if not layers:
            raise ValueError("a stack needs at least one layer")
        self.layers = list(layers)
        self.theta_thre_rad = theta_thre_rad

    def check(self, names) -> None:
        """Refuse an observation with fields ``names`` (an observer's ``names``) that
        lacks a sensor one of the layers reads (:func:`require_sensors`)."""
        for lay in self.layers:
            require_sensors(lay, names)

    def reset(self, n: int) -> None:
        for lay in self.layers:
            lay.reset(n)

    def snapshot(self) -> list:
        """Every layer's :meth:`BatchLayer.snapshot`, bottom to top."""
        return [lay.snapshot() for lay in self.layers]

    def restore(self, data: list) -> None:
        if not isinstance(data, list) or len(data) != len(self.layers):
            raise ValueError(f"the snapshot is of a stack of another size than {len(self.layers)} layers")
        for lay, d in zip(self.layers, data):
            lay.restore(d)

    def act(self, obs: np.ndarray, messages=None) -> Command:
        """The stack's command; ``driver`` records which layer (index) drove each robot.
        ``messages`` (n,) object: per robot the QR text decoded this period, or None."""
        n = len(obs)
        messages = _nothing(n) if messages is None else np.asarray(messages, dtype=object)
        cmd = Command.idle(n)
        driver = np.full(n, -1)
        upright = np.abs(obs[:, _TH]) < self.theta_thre_rad
        for k, lay in enumerate(self.layers):
            out = lay.act(obs, cmd, messages)
            use = out.active if lay.survival else out.active & upright
            cmd = Command(
                np.where(use[:, None], out.motors, cmd.motors),
                np.where(use, out.screen, cmd.screen),
                cmd.active | use,
                np.where(use, out.payloads, cmd.payloads),
            )
            driver = np.where(use, k, driver)
        self.driver = driver
        return cmd
