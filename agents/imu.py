r"""The phone's IMU as the behaviour stack reads it: tilt and tilt rate with bias, white
noise and the age of the latest sample, for a batch of robots.

One model for the arena's observer (:class:`arena.sensors.observer.Observer`, where
the observation's ``theta`` and ``theta_dot`` come from it) and the hardware-in-the-loop
robot (:class:`hw.hil.SimRobot`, whose phone reads it through
:meth:`hw.hil.SimRobot.latest`), so a bundle learned in the arena meets the sensor it
meets in the HIL.

The model (all SI: rad, rad/s, s)
    The phone's sensor fusion delivers a sample of the body's tilt and tilt rate every
    ``T_k`` seconds, ``T_k ~ U[period_min_s, period_max_s]`` independently per sample
    (5-6 ms: Android's ``SENSOR_DELAY_FASTEST`` on a phone of the Nexus 4's class
    delivers at about 180-200 Hz, unevenly). Sample ``k`` of a robot, taken at ``s_k``::

        theta_k     = theta(s_k)     + b_theta + sigma_theta n_k1
        theta_dot_k = theta_dot(s_k) + b_rate  + sigma_rate  n_k2,     n ~ N(0, 1)

    The phone's control loop reads, at its tick ``t``, the newest sample with
    ``s_k <= t``: its value, and its age ``t - s_k``, which lies in ``[0,
    period_max_s]`` (so the stack acts on a tilt up to 6 ms old, held between samples).

Defaults (:class:`ImuParams`) are those the HIL always had, assumptions for a
phone-grade MEMS unit behind the phone's fusion (the thesis gives no IMU data): tilt
noise 2 mrad (0.11 deg) and bias 3 mrad, gyro noise 0.02 rad/s and bias 0.01 rad/s
(1.1 and 0.57 deg/s: a MEMS gyro's few-deg/s-class zero-rate offset after the phone's
calibration). ``bias="fixed"`` (the default) gives every robot those biases;
``bias="drawn"`` draws each robot's biases once per episode, ``b ~ N(0, bias^2)``, from
its generator. ``hw.identify`` fits the biases back from HIL runs.

Randomness
    Every robot has its own ``numpy.random.Generator`` (:func:`imu_generators`: the arena
    derives them from each room's episode generator, the HIL from its run's, without
    drawing from that generator), and draws from it in one fixed
    order: its biases when drawn (2 normals), the phase of the first sample (1 uniform:
    the first sample is ``U[0, period_min_s]`` old at the start), then blocks of
    :attr:`PhoneImu.BLOCK` samples, each block ``standard_normal((BLOCK, 2))`` then
    ``random(BLOCK)`` (sample ``k``'s noise and the interval to sample ``k + 1``).
    So the same generators give the same samples to the arena and the HIL, whatever
    else either draws, and a robot's samples do not depend on the other robots.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from agents.params import check_numbers
from agents.snapshot import load_attrs, save_attrs

__all__ = ["ImuParams", "PhoneImu", "imu_generators", "IMU_SPAWN_KEY"]


@dataclass(frozen=True)
class ImuParams:
    """The phone IMU's figures (module docstring); ``bias`` "fixed" or "drawn"."""

    period_min_s: float = 0.005
    period_max_s: float = 0.006
    tilt_noise_rad: float = 0.002
    tilt_bias_rad: float = 0.003
    gyro_noise_rad_s: float = 0.02
    gyro_bias_rad_s: float = 0.01
    bias: str = "fixed"

    def __post_init__(self) -> None:
        check_numbers(self, ("period_min_s", "period_max_s"))
        check_numbers(self, [f.name for f in fields(self)][2:6], strict=False)
        if self.period_max_s < self.period_min_s:
            raise ValueError(f"ImuParams.period_max_s must be >= period_min_s, got {self.period_max_s!r} < {self.period_min_s!r}")
        if self.bias not in ("fixed", "drawn"):
            raise ValueError(f"ImuParams.bias must be 'fixed' or 'drawn', got {self.bias!r}")


#: the spawn-key entry under which the IMUs' generators derive from an episode's
#: (:func:`imu_generators`), apart from the children ``Generator.spawn`` numbers 0, 1, ...
IMU_SPAWN_KEY = 0x1B0_1B0


def imu_generators(rng: np.random.Generator, count: int) -> list[np.random.Generator]:
    """The generators of ``count`` robots' IMUs, derived from the episode generator
    ``rng``: children of its seed sequence under :data:`IMU_SPAWN_KEY` (robot ``j`` the
    key ``(..., IMU_SPAWN_KEY, j)``). Nothing is drawn from ``rng`` and its seed sequence
    is not spawned from (its count of children is not touched), so the episode's other
    draws are the same with the IMU on or off, and generators made from one shared seed
    sequence get the same IMU streams. A generator without a seed sequence (its state
    set by hand) gives one draw of its own for a seed."""
    ss = rng.bit_generator.seed_seq
    if not isinstance(ss, np.random.SeedSequence):
        ss = np.random.SeedSequence(int(rng.integers(2**63)))
    return [np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, IMU_SPAWN_KEY, j),
                                                         pool_size=ss.pool_size)) for j in range(count)]  # fmt: skip


def _rng_state(rng: np.random.Generator) -> list:
    st = rng.bit_generator.state  # PCG64: two 128-bit integers and a buffered word
    return [st["bit_generator"], hex(st["state"]["state"]), hex(st["state"]["inc"]), st["has_uint32"], st["uinteger"]]


def _set_rng_state(rng: np.random.Generator, data) -> None:
    name, state, inc, has_uint32, uinteger = data
    rng.bit_generator.state = {"bit_generator": name, "state": {"state": int(state, 16), "inc": int(inc, 16)},
                               "has_uint32": has_uint32, "uinteger": uinteger}  # fmt: skip


class PhoneImu:
    """The IMUs of ``len(rngs)`` robots (module docstring), each with its generator of
    ``rngs``, started at ``t0_s`` on a body whose true ``[theta, theta_dot]`` is
    ``truth0`` (n, 2) (at rest: the first sample's value is taken from it).

    ``value`` (n, 2) and ``stamp_s`` (n,) are each robot's newest sample, ``next_s``
    (n,) when its next is due. :meth:`take` takes the due samples of some robots from
    their true states at those times (the HIL integrates to each sample's time);
    :meth:`sample` takes every sample due in a period from the true states at its two
    ends, linearly interpolated (the arena's observer, which sees the state once per
    control period)."""

    #: samples drawn at once per robot
    BLOCK = 128

    def __init__(self, params: ImuParams, rngs, truth0, t0_s: float = 0.0) -> None:
        self.params = p = params
        self.rngs = list(rngs)
        n = self.n = len(self.rngs)
        truth0 = np.asarray(truth0, dtype=float).reshape(n, 2)
        self.bias = np.tile([p.tilt_bias_rad, p.gyro_bias_rad_s], (n, 1))
        phase = np.empty(n)
        for i, g in enumerate(self.rngs):
            if p.bias == "drawn":
                self.bias[i] *= g.standard_normal(2)
            phase[i] = g.random()
        self._sd = np.array([p.tilt_noise_rad, p.gyro_noise_rad_s])
        #: the drawn block: each sample's bias plus noise (n, BLOCK, 2) and the interval
        #: to the next (n, BLOCK), and how many of each robot's are used
        self._offset = np.empty((n, self.BLOCK, 2))
        self._gap = np.empty((n, self.BLOCK))
        self._k = np.zeros(n, dtype=np.int64)
        self._draw(np.arange(n))
        self.value = np.empty((n, 2))
        self.stamp_s = np.empty(n)
        self.next_s = np.empty(n)
        self._record(np.arange(n), truth0, t0_s - p.period_min_s * phase)

    def _draw(self, rows) -> None:
        p = self.params
        for i in rows:
            g = self.rngs[i]
            self._offset[i] = self.bias[i] + self._sd * g.standard_normal((self.BLOCK, 2))
            self._gap[i] = p.period_min_s + (p.period_max_s - p.period_min_s) * g.random(self.BLOCK)
        self._k[rows] = 0

    def _record(self, rows: np.ndarray, truth: np.ndarray, stamps: np.ndarray) -> None:
        k = self._k[rows]
        self.value[rows] = truth + self._offset[rows, k]
        self.stamp_s[rows] = stamps
        self.next_s[rows] = stamps + self._gap[rows, k]
        k += 1
        self._k[rows] = k
        if k.max() >= self.BLOCK:
            self._draw(rows[k >= self.BLOCK])

    def due(self, t_s: float) -> np.ndarray:
        """Which robots have a sample due at or before ``t_s`` (n,) bool."""
        return self.next_s <= t_s + 1e-12

    def take(self, rows, truth, stamps=None) -> None:
        """Take the due sample of robots ``rows`` (indices) from their true ``[theta,
        theta_dot]`` ``truth`` (m, 2), stamped ``stamps`` (default: when it was due)."""
        rows = np.asarray(rows, dtype=np.int64)
        stamps = self.next_s[rows] if stamps is None else np.asarray(stamps, dtype=float)
        self._record(rows, np.asarray(truth, dtype=float).reshape(len(rows), 2), stamps)

    def sample(self, t0_s: float, truth0: np.ndarray, t1_s: float, truth1: np.ndarray) -> None:
        """Take every sample due in ``(t0_s, t1_s]``, each from the true states ``truth0``
        at ``t0_s`` and ``truth1`` at ``t1_s`` (n, 2) interpolated linearly to its time."""
        span, last = t1_s - t0_s, t1_s + 1e-12
        rows = np.flatnonzero(self.next_s <= last)
        while rows.size:
            s = self.next_s[rows]
            a = truth0[rows]
            if span > 0:
                w = (s - t0_s) / span
                np.clip(w, 0.0, 1.0, out=w)
                truth = a + w[:, None] * (truth1[rows] - a)
            else:
                truth = truth1[rows]
            self._record(rows, truth, s)
            rows = rows[self.next_s[rows] <= last]

    def age_s(self, t_s: float) -> np.ndarray:
        """The age (s) of each robot's newest sample at ``t_s``."""
        return t_s - self.stamp_s

    _STATE = ("bias", "value", "stamp_s", "next_s", "_offset", "_gap", "_k")

    def snapshot(self) -> dict:
        """The IMUs' state as JSON data (the drawn block and the generators' states)."""
        return {**save_attrs(self, self._STATE), "rngs": [_rng_state(g) for g in self.rngs]}

    def restore(self, data: dict) -> None:
        if len(data["rngs"]) != self.n:
            raise ValueError(f"the snapshot is of {len(data['rngs'])} IMUs, not {self.n}")
        load_attrs(self, self._STATE, data)
        for g, st in zip(self.rngs, data["rngs"]):
            _set_rng_state(g, st)

