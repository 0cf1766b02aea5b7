r"""The phone runtime: a behaviour bundle's stack in a fixed-rate loop, in pure Python.

Nothing in this module imports numpy, casadi or OpenCV, so the control path runs on a
phone under Chaquopy or Termux. Each tick takes a sensor snapshot (the observation
vector of :mod:`agents.observation` as a list of floats, its timestamp and, optionally,
a decoded QR text) and returns the motor commands and the screen state.

The layers compute what :mod:`behaviours.layers` computes, one robot at a time (the
same laws, signs and CPG zero-order hold; tested to 1e-9 on the same observations).
Supported now: balance, approach, forage (the mate layer runs in the simulator only).

Safety, applied after the stack on every tick:

* **stale or stalled**: the snapshot is older than ``stale_s`` (20 ms), or the previous
  tick was more than ``stall_s`` (20 ms) ago → motors off;
* **fall cutoff**: ``|theta| > fall_cutoff_rad`` (80 deg: lying beyond the bumper) → off;
* **forced stop** (thesis §6): an approach layer's target seen at ``D <= 1`` dm → off;
* **limits**: every command within ±``max_command`` and changing by at most
  ``max_slew`` per tick.
"""

from __future__ import annotations

import math
import time

from behaviours.bundle_format import LAYER_PARAMS, OBS_INDEX, check_bundle

__all__ = ["Runtime", "Safety", "Tick"]

THETA_THRE_RAD = math.radians(20.0)
_TH, _THD, _PL, _PR = OBS_INDEX["theta"], OBS_INDEX["theta_dot"], OBS_INDEX["phi_dot_L"], OBS_INDEX["phi_dot_R"]
_LEDS, _CHARGING = OBS_INDEX["battery_leds"], OBS_INDEX["charging"]


class _CPG:
    def __init__(self, omega: float, beta: float, dt_s: float) -> None:
        w = omega * dt_s
        self.c, self.s = math.cos(w), math.sin(w)
        sinc = 1.0 if w == 0 else math.sin(w) / w
        half = w / 2
        sinc_half = 1.0 if half == 0 else math.sin(half) / half
        self.a = beta * dt_s * sinc
        self.b = beta * dt_s * math.sin(half) * sinc_half
        self.xc = self.yc = 0.0

    def __call__(self, rate: float) -> float:
        xc, yc = self.xc, self.yc
        self.xc = xc * self.c + yc * self.s + rate * self.a
        self.yc = -xc * self.s + yc * self.c - rate * self.b
        return self.yc


def _clip(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v


class _Layer:
    survival = False

    def __init__(self, kind: str, params: list, options: dict, dt_s: float) -> None:
        self.p = dict(zip(LAYER_PARAMS[kind], params))
        self.scale = 180.0 / math.pi if options.get("angle_unit", "rad") == "deg" else 1.0
        self.cpg = _CPG(self.p["omega"], self.p["beta"], dt_s)


class _Balance(_Layer):
    survival = True

    def act(self, obs, below):
        a, p = self.scale, self.p
        th, thd = obs[_TH], obs[_THD]
        phid = 0.5 * (obs[_PL] + obs[_PR])
        y = self.cpg(a * thd)
        lin = -a * (p["k_th"] * th + p["k_thd"] * thd + p["k_phid"] * phid)
        u = lin if abs(th) < THETA_THRE_RAD else y
        c = _clip(-u, 1000.0)
        return (c, c), True


class _Approach(_Layer):
    cue = "c_x"
    gain = "k_c"

    def __init__(self, kind, params, options, dt_s) -> None:
        super().__init__(kind, params, options, dt_s)
        colour = options.get("colour", "green" if kind == "forage" else "blue")
        self.d_target = float(options.get("d_target", 0.0 if kind == "forage" else 5.0))
        self.ic, self.idist = OBS_INDEX[f"{colour}_{self.cue}"], OBS_INDEX[f"{colour}_D"]
        self.ivisible = OBS_INDEX[f"{colour}_visible"]

    def command(self, obs):
        a, p, g = self.scale, self.p, self.gain
        th, thd, pl, pr = a * obs[_TH], a * obs[_THD], a * obs[_PL], a * obs[_PR]
        c, d = obs[self.ic], obs[self.idist] - self.d_target
        y = self.cpg(thd)
        left = -(
            p["k_th_L"] * th + p["k_thd_L"] * thd + p["k_phid_L"] * pl + p["ref_L"] + p[g + "_L"] * c + p["k_d_L"] * d
        )
        right = -(
            p["k_th_R"] * th + p["k_thd_R"] * thd + p["k_phid_R"] * pr + p["ref_R"] + p[g + "_R"] * c + p["k_d_R"] * d
        )
        if abs(obs[_TH]) >= THETA_THRE_RAD:
            left = right = y
        return _clip(-left, 1000.0), _clip(-right, 1000.0)

    def act(self, obs, below):
        return self.command(obs), True


class _Forage(_Approach):
    cue = "delta"
    gain = "k_delta"

    def __init__(self, kind, params, options, dt_s) -> None:
        super().__init__(kind, params, options, dt_s)
        self.low = float(options.get("low_leds", 1)) / 4.0
        self.hungry = False

    def act(self, obs, below):
        leds = obs[_LEDS]
        self.hungry = (self.hungry or leds <= self.low + 1e-9) and leds < 1.0 - 1e-9
        motors = self.command(obs)
        return motors, self.hungry and obs[_CHARGING] < 0.5


_KINDS = {"balance": _Balance, "approach": _Approach, "forage": _Forage}


class Safety:
    """The runtime's limits (module docstring)."""

    def __init__(
        self, stale_s=0.012, stall_s=0.02, fall_cutoff_rad=math.radians(80.0), max_command=1000.0, max_slew=200.0
    ):
        self.stale_s, self.stall_s, self.fall_cutoff_rad = stale_s, stall_s, fall_cutoff_rad
        self.max_command, self.max_slew = max_command, max_slew


class Tick:
    """One tick's outcome: ``motors`` (left, right), ``screen``, ``stopped`` (a safety
    reason, or '')."""

    __slots__ = ("motors", "screen", "stopped")

    def __init__(self, motors, screen, stopped) -> None:
        self.motors, self.screen, self.stopped = motors, screen, stopped


class Runtime:
    """A bundle's stack, one robot, one tick at a time."""

    def __init__(self, bundle: dict, dt_s: float = 0.005, safety: Safety | None = None) -> None:
        check_bundle(bundle)
        unsupported = [layer["type"] for layer in bundle["layers"] if layer["type"] not in _KINDS]
        if unsupported:
            raise ValueError(f"the phone runtime does not run these layers yet: {', '.join(unsupported)}")
        self.dt_s = dt_s
        self.layers = [
            _KINDS[layer["type"]](layer["type"], layer["params"], layer.get("options", {}), dt_s)
            for layer in bundle["layers"]
        ]
        self.safety = safety or Safety()
        self.last = (0.0, 0.0)
        self.last_tick_s = None
        self.ticks = 0
        self.durations: list[float] = []

    def command(self, obs: list) -> tuple:
        """The stack's motor commands for one observation (before the safety limits):
        layers bottom to top, a later active layer replacing the command, and only the
        survival layers acting on a fallen robot, as :class:`behaviours.layers.Stack`."""
        motors, upright = (0.0, 0.0), abs(obs[_TH]) < THETA_THRE_RAD
        for layer in self.layers:
            out, active = layer.act(obs, motors)
            if active and (layer.survival or upright):
                motors = out
        return motors

    def step(self, obs: list, stamp_s: float, now_s: float) -> Tick:
        """Commands for the snapshot ``obs`` taken at ``stamp_s``, at time ``now_s``."""
        t0 = time.perf_counter()
        sf = self.safety
        stopped = ""
        if now_s - stamp_s > sf.stale_s:
            stopped = "stale sensors"
        elif self.last_tick_s is not None and now_s - self.last_tick_s > sf.stall_s:
            stopped = "stalled loop"
        self.last_tick_s = now_s
        motors = self.command(obs)
        if not stopped and abs(obs[_TH]) > sf.fall_cutoff_rad:
            stopped = "fallen"
        if not stopped:
            for layer in self.layers:
                if isinstance(layer, _Approach) and not isinstance(layer, _Forage):
                    if obs[layer.ivisible] > 0 and obs[layer.idist] <= 1.0:
                        stopped = "forced stop at D <= 1"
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
        return Tick(motors, 0, stopped)

    def jitter_percentiles(self) -> dict:
        """Tick computation time percentiles (s) over the run so far."""
        d = sorted(self.durations)
        if not d:
            return {}
        pick = lambda q: d[min(len(d) - 1, int(q * (len(d) - 1)))]  # noqa: E731
        return {"p50": pick(0.5), "p90": pick(0.9), "p99": pick(0.99), "max": d[-1]}
