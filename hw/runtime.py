r"""The phone runtime: a behaviour bundle's stack in a fixed-rate loop, in pure Python.

Nothing in this module imports numpy, casadi or OpenCV, so the control path runs on a
phone under Chaquopy or Termux. Each tick takes a sensor snapshot (the observation
vector of :mod:`agents.observation` as a list of floats, its timestamp and, optionally,
a decoded QR text) and returns the motor commands and the screen state.

The layers compute what :mod:`behaviours.layers` computes, one robot at a time: every
layer of :data:`behaviours.contract.LAYERS` has a scalar twin here, registered against
the same spec in one line (``@TWINS.register(name)``, which gives it the spec's parameter
names, option defaults and survival flag), with the same laws and signs, and the CPG
and the hunger rule of the contract itself (tests/hw/test_runtime.py checks every layer
of the registry against its numpy class on random observations and parameters). The
mate handshake's genome is decoded by :mod:`behaviours.genome`, pure Python too.

Safety, applied after the stack on every tick:

* **stale or stalled**: the snapshot is older than ``stale_s`` (12 ms: a 5-6 ms IMU
  sample missed twice; with a 5 ms tick the motors are off within 20 ms of the last
  sample), or the previous tick was more than ``stall_s`` (20 ms) ago → motors off (a
  stalled tick thread cannot do this itself: :meth:`hw.phone.PhoneLoop.watchdog` does);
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

from agents.command import MAX_COMMAND
from agents.observation import INDEX
from behaviours.bundle_format import calibration, check_bundle
from behaviours.contract import CPG, DT_S, THETA_THRE_RAD, Implementations, hungry
from behaviours.genome import Genome, GenomeError
from behaviours.genome import decode as decode_genome
from behaviours.genome import encode as encode_genome

__all__ = ["Runtime", "Safety", "Tick", "TWINS", "percentiles"]

#: layer name (:data:`behaviours.contract.LAYERS`) -> its scalar twin
TWINS = Implementations("scalar twin", "hw.runtime")

_TH, _THD, _PL, _PR = INDEX["theta"], INDEX["theta_dot"], INDEX["phi_dot_L"], INDEX["phi_dot_R"]
_LEDS, _CHARGING = INDEX["battery_leds"], INDEX["charging"]


def _clip(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v


class _Layer:
    """A scalar twin: ``params`` in the spec's order, ``options`` from a checked bundle
    (the others at the spec's defaults), the control period ``dt_s``."""

    spec = None

    def __init__(self, params: list, options: dict, dt_s: float) -> None:
        self.options = self.spec.resolve(options)
        self.survival = self.spec.survival
        self.p = dict(zip(self.spec.names, params))
        self.scale = 180.0 / math.pi if self.options["angle_unit"] == "deg" else 1.0
        # a layer without the CPG's genes (avoid) never drives a fallen robot
        self.cpg = CPG(self.p["omega"], self.p["beta"], dt_s) if "omega" in self.p else None

    @classmethod
    def build(cls, params: list, options: dict, dt_s: float, role: str, robot_id: str):
        """The twin for a bundle's layer (``role`` and ``robot_id``: the mate layer's)."""
        return cls(params, options, dt_s)


@TWINS.register("balance")
class _Balance(_Layer):
    def act(self, obs, below, message):
        a, p = self.scale, self.p
        th, thd = obs[_TH], obs[_THD]
        phid = 0.5 * (obs[_PL] + obs[_PR])
        y = self.cpg.step(a * thd)
        lin = -a * (p["k_th"] * th + p["k_thd"] * thd + p["k_phid"] * phid)
        u = lin if abs(th) < THETA_THRE_RAD else y
        c = _clip(-u, MAX_COMMAND)
        return (c, c), below[1], True, below[2]


@TWINS.register("approach")
class _Approach(_Layer):
    cue = "c_x"
    gain = "k_c"

    def __init__(self, params, options, dt_s) -> None:
        super().__init__(params, options, dt_s)
        colour = self.options["colour"]
        self.d_target = float(self.options["d_target"])
        self.ic, self.idist = INDEX[f"{colour}_{self.cue}"], INDEX[f"{colour}_D"]
        self.ivisible = INDEX[f"{colour}_visible"]

    def command(self, obs):
        a, p, g = self.scale, self.p, self.gain
        th, thd, pl, pr = a * obs[_TH], a * obs[_THD], a * obs[_PL], a * obs[_PR]
        c, d = obs[self.ic], obs[self.idist] - self.d_target
        y = self.cpg.step(thd)
        left = -(
            p["k_th_L"] * th + p["k_thd_L"] * thd + p["k_phid_L"] * pl + p["ref_L"] + p[g + "_L"] * c + p["k_d_L"] * d
        )
        right = -(
            p["k_th_R"] * th + p["k_thd_R"] * thd + p["k_phid_R"] * pr + p["ref_R"] + p[g + "_R"] * c + p["k_d_R"] * d
        )
        if abs(obs[_TH]) >= THETA_THRE_RAD:
            left = right = y
        return _clip(-left, MAX_COMMAND), _clip(-right, MAX_COMMAND)

    def act(self, obs, below, message):
        return self.command(obs), below[1], True, below[2]


@TWINS.register("forage")
class _Forage(_Approach):
    cue = "delta"
    gain = "k_delta"

    def __init__(self, params, options, dt_s) -> None:
        super().__init__(params, options, dt_s)
        self.low_leds = self.options["low_leds"]
        self.hungry = False

    def act(self, obs, below, message):
        self.hungry = hungry(self.hungry, obs[_LEDS], self.low_leds)
        motors = self.command(obs)
        return motors, below[1], self.hungry and obs[_CHARGING] < 0.5, below[2]


@TWINS.register("mate")
class _Mate(_Approach):
    """The handshake of thesis Table 6, as :class:`behaviours.layers.Mate` runs it for
    one robot: a receiver shows the heart until a valid genome arrives (``message``: the
    text the phone's QR decoder read), then blue for ``blue_s``; a sender approaches the
    heart, shows its genome's QR code at ``D <= d_thre``, completes on seeing blue, backs
    off and retries on a timeout."""

    def __init__(self, params, options, dt_s, role="sender", payload=None) -> None:
        super().__init__(params, options, dt_s)
        if role not in ("sender", "receiver"):
            raise ValueError(f"a mate role is 'sender' or 'receiver', got {role!r}")
        self.receiver = role == "receiver"
        self.payload = payload
        self.dt_s = dt_s
        o = self.options
        self.d_thre, self.qr_timeout_s, self.retries = float(o["d_thre"]), float(o["qr_timeout_s"]), int(o["retries"])
        self.blue_s, self.backoff_s = float(o["blue_s"]), float(o["backoff_s"])
        self.iblue = INDEX["blue_visible"]
        self.state, self.timer, self.tries = 0, 0.0, 0
        self.completed = self.failed = False
        self.rejected, self.received = 0, None

    @classmethod
    def build(cls, params, options, dt_s, role, robot_id):
        """A sender shows its own genome: this layer's parameters (:mod:`behaviours.genome`)."""
        text = encode_genome(Genome(robot_id, cls.spec.name, tuple(float(v) for v in params)))
        return cls(params, options, dt_s, role=role, payload=text)

    def act(self, obs, below, message):
        active = not (self.completed or self.failed)
        approach = self.command(obs)
        if self.receiver:
            if active and self.state == 0 and message is not None:
                try:
                    self.received = decode_genome(message)
                    self.state, self.timer = 1, -self.dt_s
                except GenomeError:
                    self.rejected += 1
            if active and self.state == 1:
                self.timer += self.dt_s
                self.completed = self.timer >= self.blue_s
            return below[0], 2 if self.state == 1 else 1, active, below[2]
        motors = below[0]
        if active:
            st = self.state
            if st == 0 and obs[self.ivisible] > 0 and obs[self.idist] <= self.d_thre:
                self.state, self.timer = 1, 0.0
            elif st == 1:
                self.timer += self.dt_s
                if obs[self.iblue] > 0:
                    self.completed = True
                elif self.timer >= self.qr_timeout_s:
                    self.tries += 1
                    self.failed = self.tries > self.retries
                    self.state, self.timer = 2, 0.0
            elif st == 2:
                self.timer += self.dt_s
                if self.timer >= self.backoff_s:
                    self.state = 0
            if self.state == 0:
                motors = approach
            elif self.state == 2:  # back off: balance from below minus the forward offset
                ref = 0.5 * (self.p["ref_L"] + self.p["ref_R"])
                motors = (below[0][0] - ref, below[0][1] - ref)
        showing = active and self.state == 1
        return motors, 3 if showing else 1, active, self.payload if showing else None


@TWINS.register("avoid")
class _Avoid(_Layer):
    """Collision avoidance on the range readings (:class:`behaviours.layers.Avoid`): the
    phone's observation carries them as ``range_left_m``, ``range_front_m`` and
    ``range_right_m`` (:func:`hw.phone.range_from_volts` of the ranger's analog pin)."""

    def __init__(self, params, options, dt_s) -> None:
        super().__init__(params, options, dt_s)
        self.d_act_m = float(self.options["d_act_m"])
        self.il, self.if_, self.ir = (INDEX[n] for n in self.spec.fields)

    def act(self, obs, below, message):
        a, p, d_act = self.scale, self.p, self.d_act_m
        left, front, right = obs[self.il], obs[self.if_], obs[self.ir]
        phid = 0.5 * (obs[_PL] + obs[_PR])
        ahead = max(d_act - front, 0.0)
        common = p["k_th"] * (a * obs[_TH]) + p["k_thd"] * (a * obs[_THD]) + p["k_phid"] * (a * phid) + p["ref"]
        common += p["k_brake"] * ahead
        s = p["k_turn"] * (right - left) + p["k_spin"] * ahead
        motors = (_clip(common + s, MAX_COMMAND), _clip(common - s, MAX_COMMAND))
        return motors, below[1], min(left, front, right) < d_act, below[2]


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
            twin = TWINS.of(layer["type"])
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
        :class:`behaviours.layers.Stack`. ``message``: a QR text decoded this tick."""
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
        motors, screen, payload = self.command(obs, message)
        if not stopped and abs(obs[_TH]) > sf.fall_cutoff_rad:
            stopped = "fallen"
        if not stopped:
            for layer in self.layers:
                if type(layer) is _Approach:
                    if obs[layer.ivisible] > 0 and obs[layer.idist] <= sf.forced_stop_dm:
                        stopped = f"forced stop at D <= {sf.forced_stop_dm:g}"
        if stopped:
            motors = (0.0, 0.0)
        lim, slew = sf.max_command, sf.max_slew
        motors = tuple(
            _clip(max(prev - slew, min(prev + slew, _clip(m, lim))), lim) if not stopped else 0.0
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
