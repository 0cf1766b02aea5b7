r"""The phone runtime: a behaviour bundle's stack in a fixed-rate loop, in pure Python.

Nothing in this module imports numpy, casadi or OpenCV, so the control path runs on a
phone under Chaquopy or Termux. Each tick takes a sensor snapshot (the observation
vector of :mod:`agents.observation` as a list of floats, its timestamp and, optionally,
a decoded QR text) and returns the motor commands and the screen state.

The layers are the laws of :mod:`behaviours.layers` (one file each, pure Python),
which the simulator runs on numpy arrays (:mod:`behaviours.stack`): here each runs on
floats, one robot, hosted by :class:`Twin` (its parameters by name, its options, its
inputs; :data:`TWINS` holds one for every layer; only the forced stop below reads a
layer by name, the approach layer's target). The CPG,
the hunger rule and the mate handshake's genome codec (:mod:`behaviours.genome`) are
pure Python too. tests/hw/test_runtime.py checks every layer of the registry against the
simulator's on random observations and parameters.

Safety, applied after the stack on every tick:

* **stale or stalled**: the snapshot is older than ``stale_s`` (12 ms: a 5-6 ms IMU
  sample missed twice; with a 5 ms tick the motors are off within 20 ms of the last
  sample), or the previous tick was more than ``stall_s`` (20 ms) ago → motors off (a
  stalled tick thread cannot do this itself: :meth:`hw.phone.PhoneLoop.watchdog` does);
* **non-finite**: an observation field that is NaN or infinite (a sensor fault, a ranger's
  voltage outside its curve) → off, and the layers do not see it (their state, the
  CPG's, stays finite); a non-finite command → off;
* **fall cutoff**: ``|theta| > fall_cutoff_rad`` (80 deg: lying beyond the bumper) → off;
* **forced stop** (thesis §6): an approach layer's target seen at ``D <= forced_stop_dm``
  (1 dm) → off;
* **limits**: every command within ±``max_command`` and changing by at most
  ``max_slew`` per tick.

The bundle's ``calibration.thresholds`` and ``motor.max_command`` set these
(:class:`Safety`); a ``safety`` argument overrides them.

A bundle is untrusted (it may have come over the bridge): :class:`Runtime` checks it
with :func:`behaviours.bundle_format.check_bundle` first, so a bundle nested too deep,
with a number beyond any float, a bool for a number, the wrong version or a missing or
wrong hash is refused with a :class:`behaviours.bundle_format.BundleError` (a
``ValueError``) before any layer is built.
"""

from __future__ import annotations

import math
import time
from types import MappingProxyType

from agents.command import MAX_COMMAND
from agents.observation import INDEX
from behaviours.bundle_format import calibration, check_bundle
from behaviours.contract import DT_S, THETA_THRE_RAD, Floats, Law, Out, clip
from behaviours.layers import LAWS

__all__ = ["Runtime", "Safety", "Tick", "Twin", "TWINS", "twins", "percentiles"]

_TH = INDEX["theta"]
_NAMES = {i: name for name, i in INDEX.items()}


class Twin(Law):
    """The phone's host of a law (module docstring): ``params`` in the spec's order,
    ``options`` from a checked bundle (the others at the spec's defaults), the control
    period ``dt_s``, the law's inputs; one robot."""

    o = Floats
    n = 1

    def __init__(self, params: list, options: dict, dt_s: float, **inputs) -> None:
        self.options = self.spec.resolve(options)
        self.angle_scale = 180.0 / math.pi if self.options["angle_unit"] == "deg" else 1.0
        self.dt_s, self.theta_thre_rad = dt_s, THETA_THRE_RAD
        for k, default in self.INPUTS.items():
            setattr(self, k, inputs.get(k, default))
        self.p = dict(zip(self.spec.names, params))
        self.renew()
        self.setup()
        self.start()

    @classmethod
    def build(cls, params: list, options: dict, dt_s: float, role: str, robot_id: str):
        """The twin for a bundle's layer (``role`` and ``robot_id``: the law's
        :meth:`behaviours.contract.Law.phone_inputs`)."""
        return cls(params, options, dt_s, **cls.phone_inputs(params, role, robot_id))

    def act(self, obs, below: tuple, message):
        """``(motors, screen, active, payload)`` from the command ``below`` = ``(motors,
        screen, payload)`` of the layers below."""
        (left, right), screen, payload = below
        out = self.law(obs, Out(left, right, screen, True, payload), message)
        return (out.left, out.right), out.screen, out.active, out.payload


def twins(laws) -> MappingProxyType:
    """name -> the scalar twin of each law of ``laws`` (name -> law class): the law with
    :class:`Twin`."""
    return MappingProxyType(
        {name: type(f"{name.capitalize()}Twin", (law, Twin), {"__module__": __name__}) for name, law in laws.items()}
    )


#: layer name (:data:`behaviours.layers.LAYERS`) -> its scalar twin
TWINS = twins(LAWS)


class Safety:
    """The runtime's limits (module docstring); a bundle's ``calibration.thresholds``
    sets them (:meth:`from_bundle`)."""

    def __init__(
        self,
        stale_s=0.012,
        stall_s=0.02,
        fall_cutoff_rad=math.radians(80.0),
        max_command=MAX_COMMAND,
        max_slew=200.0,
        forced_stop_dm=1.0,
    ):
        self.stale_s, self.stall_s, self.fall_cutoff_rad = stale_s, stall_s, fall_cutoff_rad
        self.max_command, self.max_slew, self.forced_stop_dm = max_command, max_slew, forced_stop_dm

    @classmethod
    def from_bundle(cls, bundle: dict) -> Safety:
        cal = calibration(bundle)
        th = cal["thresholds"]
        return cls(
            stale_s=th["stale_s"],
            stall_s=th["stall_s"],
            fall_cutoff_rad=math.radians(th["fall_cutoff_deg"]),
            max_command=cal["motor"]["max_command"],
            max_slew=th["max_slew"],
            forced_stop_dm=th["forced_stop_dm"],
        )


class Tick:
    """One tick's outcome: ``motors`` (left, right), ``screen`` (0 off, 1 heart, 2 blue,
    3 QR), ``payload`` (the text a QR screen shows, else None), ``stopped`` (a safety
    reason, or '')."""

    __slots__ = ("motors", "screen", "stopped", "payload")

    def __init__(self, motors, screen, stopped, payload=None) -> None:
        self.motors, self.screen, self.stopped, self.payload = motors, screen, stopped, payload


class Runtime:
    """A bundle's stack, one robot, one tick at a time. ``role`` is the mate layer's
    (``"sender"`` or ``"receiver"``), ``robot_id`` names the genome a sender shows: the
    mate layer's own parameters (:mod:`behaviours.genome`)."""

    def __init__(
        self,
        bundle: dict,
        dt_s: float = DT_S,
        safety: Safety | None = None,
        role: str = "sender",
        robot_id: str = "robot_0",
    ) -> None:
        check_bundle(bundle)  # the one validator (behaviours.bundle_format): limits, schema, hash
        if isinstance(dt_s, bool) or not isinstance(dt_s, (int, float)) or not 0.0 < dt_s <= 1.0:
            raise ValueError(f"dt_s must be a control period in (0, 1] s, got {dt_s!r:.60}")
        self.dt_s = dt_s
        self.bundle = bundle
        self.layers = []
        for layer in bundle["layers"]:
            twin = TWINS[layer["type"]]  # check_bundle let only layers of behaviours.layers.LAYERS through
            self.layers.append(twin.build(layer["params"], layer.get("options", {}), dt_s, role, robot_id))
        self.safety = safety or Safety.from_bundle(bundle)
        self.last = (0.0, 0.0)
        self.last_tick_s = None
        self.ticks = 0
        self.durations: list[float] = []

    def command(self, obs: list, message: str | None = None) -> tuple:
        """The stack's ``(motors, screen, payload)`` for one observation (before the
        safety limits): layers bottom to top, a later active layer replacing the
        command, and only the survival layers acting on a fallen robot, as
        :class:`behaviours.stack.Stack`. ``message``: a QR text decoded this tick."""
        out, upright = ((0.0, 0.0), 0, None), abs(obs[_TH]) < THETA_THRE_RAD
        for layer in self.layers:
            motors, screen, active, payload = layer.act(obs, out, message)
            if active and (layer.survival or upright):
                out = (motors, screen, payload)
        return out

    def step(self, obs: list, stamp_s: float, now_s: float, message: str | None = None) -> Tick:
        """Commands for the snapshot ``obs`` taken at ``stamp_s``, at time ``now_s``;
        ``message`` is a QR text the phone decoded from this tick's camera frame."""
        t0 = time.perf_counter()
        sf = self.safety
        stopped = ""
        if now_s - stamp_s > sf.stale_s:
            stopped = "stale sensors"
        elif self.last_tick_s is not None and now_s - self.last_tick_s > sf.stall_s:
            stopped = "stalled loop"
        self.last_tick_s = now_s
        bad = next((i for i, v in enumerate(obs) if not math.isfinite(v)), None)
        if bad is not None:  # never into the layers' state (a NaN would stay in the CPG)
            motors, screen, payload = (0.0, 0.0), 0, None
            stopped = stopped or f"non-finite sensor {_NAMES.get(bad, bad)}"
        else:
            motors, screen, payload = self.command(obs, message)
        if not stopped and not all(math.isfinite(m) for m in motors):
            stopped = "non-finite command"
        if not stopped and abs(obs[_TH]) > sf.fall_cutoff_rad:
            stopped = "fallen"
        if not stopped:
            for layer in self.layers:
                if layer.spec.name == "approach":
                    if obs[layer.i_visible] > 0 and obs[layer.i_d] <= sf.forced_stop_dm:
                        stopped = f"forced stop at D <= {sf.forced_stop_dm:g}"
        if stopped:
            motors = (0.0, 0.0)
        lim, slew = sf.max_command, sf.max_slew
        motors = tuple(
            clip(max(prev - slew, min(prev + slew, clip(m, lim))), lim) if not stopped else 0.0
            for m, prev in zip(motors, self.last)
        )
        self.last = motors
        self.ticks += 1
        self.durations.append(time.perf_counter() - t0)
        return Tick(motors, screen, stopped, payload)

    def jitter_percentiles(self) -> dict:
        """Tick computation time percentiles (s) over the run so far."""
        return percentiles(self.durations)


def percentiles(values) -> dict:
    """``{p50, p90, p99, max}`` of a list of numbers (empty: ``{}``)."""
    d = sorted(values)
    if not d:
        return {}
    pick = lambda q: d[min(len(d) - 1, int(q * (len(d) - 1)))]  # noqa: E731
    return {"p50": pick(0.5), "p90": pick(0.9), "p99": pick(0.99), "max": d[-1]}
