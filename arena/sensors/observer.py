"""What the robots of a :class:`arena.world.World` observe: the vector of
:mod:`agents.observation`, with vision refreshed once per camera frame.

Shared by the PettingZoo environment and the batched behaviour tasks, so both see the
same observations.

Tilt and tilt rate: exact (the world's ``theta`` and ``theta_dot`` at the tick), or, with
``imu`` (:class:`agents.imu.ImuParams`), the phone's IMU of :mod:`agents.imu`, the model
the hardware-in-the-loop robot's phone reads: each robot's newest sample (bias, white
noise, 5-6 ms apart, so 0-6 ms old at a tick). The world's state is seen once per
control period, so a sample taken at ``s`` inside a period ``(t0, t1]`` reads the true
state linearly interpolated between the period's ends (:meth:`agents.imu.PhoneImu.sample`,
in :meth:`Observer.after_step`). Each robot's IMU draws from its own generator, derived
from its room's episode generator (``imu_rngs``, :func:`agents.imu.imu_generators`), so an episode's samples do not depend
on the other rooms of its batch."""

from __future__ import annotations

import math

import numpy as np

from agents.snapshot import load_attrs, pack, save_attrs, unpack

from agents.imu import ImuParams, PhoneImu, imu_generators
from agents.observation import BATTERY_LEDS, CORE_NAMES, INVISIBLE_CX, INVISIBLE_D, RANGE_NAMES, TARGET_COLOURS
from agents.ranger import RangeParams
from arena.sensors import blobs, qr
from arena.sensors._geometry import Addresses
from arena.sensors.camera import Camera, CameraParams
from arena.sensors.range import RangeSensor

__all__ = ["Observer", "qr_reader"]


def qr_reader(read_qr, vision: str) -> str | None:
    """The QR reader that ``read_qr`` (True, False, "decode" or "geometry") names for
    ``vision``: None when off."""
    if read_qr is True:
        return "decode" if vision == "camera" else "geometry"
    if read_qr is False or read_qr is None:
        return None
    if read_qr in ("decode", "geometry"):
        return read_qr
    raise ValueError(f"read_qr must be True, False, 'decode' or 'geometry', got {read_qr!r}")


class Observer:
    """``vision``: "camera" (rendered frames read by OpenCV), "analytic" (geometry) or
    "none"; ``read_qr``: read QR screens in view each frame (``qr`` holds, per robot,
    ``(sender index, text)`` or None for the latest frame): "decode" (the rendered crop
    through ``cv2.QRCodeDetector``), "geometry" (the decoder's fitted envelope,
    :func:`arena.sensors.qr.read_all_qr`), True (the one that matches ``vision``: "decode"
    with cameras, else "geometry") or False. ``camera``: the cameras' parameters, of which
    the observer builds its :class:`arena.sensors.camera.Camera` for ``world``
    (``self.camera``, which keeps the views' caches). ``ranging``: the infrared range
    sensor's figures (:class:`agents.ranger.RangeParams`), or None (off, the
    default): when on, ``self.range`` is its :class:`~arena.sensors.range.RangeSensor`
    and the observation's fields :data:`names` end with its readings. ``imu``: the
    phone IMU's figures (:class:`agents.imu.ImuParams`), or None (exact tilt and rate,
    the default); ``imu_rngs``: one generator per room of the world, from which each
    robot's IMU generator is derived (:func:`agents.imu.imu_generators`; default: from
    generators spawned from ``default_rng(0)``)."""

    def __init__(
        self,
        world,
        camera: CameraParams | None = None,
        vision: str = "analytic",
        read_qr=True,
        scales=None,
        ranging: RangeParams | None = None,
        imu: ImuParams | None = None,
        imu_rngs=None,
    ):
        if vision not in ("camera", "analytic", "none"):
            raise ValueError(f"vision must be 'camera', 'analytic' or 'none', got {vision!r}")
        self.qr_reader = qr_reader(read_qr, vision)
        self.world = world
        self.camera = Camera(world, camera)
        self.vision = vision
        self.read_qr = self.qr_reader is not None
        cfg = world.config
        self.scales = scales or {
            c: blobs.distance_scale(self.camera.params, c, cfg.robot, cfg.charger_radius_m) for c in TARGET_COLOURS
        }
        n = world.n
        self.features = np.zeros((n, len(TARGET_COLOURS), 6))
        self._last_sign = np.ones((n, len(TARGET_COLOURS), 2))  # of the last visible c_x, delta
        self.qr: list = [None] * n
        self._address = Addresses()
        self._chunk, self._chunk_ptr, self._chunk_next = None, 0, self._CHUNK
        self._block_ptr, self._block_ptr_of = 0, None
        if self.qr_reader == "geometry":
            qr.code_modules(self.camera)  # the payloads' code sizes (one encoding per size class)
        self._next_frame_s = 0.0
        self.range = None if ranging is None else RangeSensor(world, ranging)
        #: the observation's fields, in column order
        self.names = CORE_NAMES + (() if self.range is None else RANGE_NAMES)
        #: the optional sensors that are on (:data:`agents.observation.SENSOR_FIELDS`)
        self.sensors = () if self.range is None else ("range",)
        #: the robots' phone IMUs (:class:`agents.imu.PhoneImu`), or None: exact tilt and rate
        self.imu = None
        if imu is not None:
            rooms = world.config.n_rooms
            gens = list(imu_rngs) if imu_rngs is not None else np.random.default_rng(0).spawn(rooms)
            if len(gens) != rooms:
                raise ValueError(f"imu_rngs must hold one generator per room ({rooms}), got {len(gens)}")
            per_room = world.n // rooms
            robots = [g for room in gens for g in imu_generators(room, per_room)]
            self.imu = PhoneImu(imu, robots, world.x[:, 2:4], world.time_s)
            self._imu_truth, self._imu_t = world.x[:, 2:4].copy(), world.time_s
        self.refresh()

    _STATE = ("features", "_last_sign", "_next_frame_s", "_block")

    def snapshot(self) -> dict:
        """The observer's state as JSON data (the last frame's features, blocks and QR
        reads, and when the next frame is due; the range sensor's, where it is on)."""
        data = {**save_attrs(self, self._STATE), "qr": pack([None if q is None else list(q) for q in self.qr])}
        if self.range is not None:
            data["range"] = self.range.snapshot()
        if self.imu is not None:
            data["imu"] = {**self.imu.snapshot(), "truth": pack(self._imu_truth), "t": pack(self._imu_t)}
        return data

    def restore(self, data: dict) -> None:
        if ("range" in data) != (self.range is not None):
            raise ValueError("the snapshot is of an observer " + ("without" if self.range else "with") + " a range sensor")
        if ("imu" in data) != (self.imu is not None):
            raise ValueError("the snapshot is of an observer " + ("without" if self.imu else "with") + " an IMU")
        load_attrs(self, self._STATE, data)
        self.qr = [None if q is None else tuple(q) for q in unpack(data["qr"])]
        self._block_ptr_of = None
        if self.range is not None:
            self.range.restore(data["range"])
        if self.imu is not None:
            self.imu.restore(data["imu"])
            self._imu_truth, self._imu_t = unpack(data["imu"]["truth"]), unpack(data["imu"]["t"])

    def refresh(self) -> None:
        """Take a camera frame now (vision features, QR codes)."""
        w = self.world
        period = self.camera.params.frame_period_s
        self._next_frame_s = (math.floor(w.time_s / period + 1e-9) + 1) * period
        if self.vision == "analytic":
            self.features = blobs.analytic_features(self.camera, self.scales)
        elif self.vision == "camera":
            self.features = blobs.rendered_features(self.camera, self.scales)
        vis = self.features
        lib = w.backend.lib  # the world's compiled readouts, or None: its numpy lines
        if lib is not None:
            block = np.empty((w.n, len(TARGET_COLOURS), 5))
            addr = self._address
            self._block_ptr = block.ctypes.data
            lib.pb_block(
                vis.shape[0] * vis.shape[1],
                addr("features", vis, float),
                addr("last_sign", self._last_sign, float, writable=True),
                self._block_ptr,
                INVISIBLE_CX,
                INVISIBLE_D,
            )
            self._block = self._block_ptr_of = block.reshape(w.n, -1)
            self._read_qr(w)
            return
        seen = vis[:, :, 0] > 0
        for k, col in ((0, 1), (1, 5)):
            vals = vis[:, :, col]
            self._last_sign[:, :, k] = np.where(seen & (vals != 0), np.sign(vals), self._last_sign[:, :, k])
        block = np.empty((w.n, len(TARGET_COLOURS), 5))
        block[:, :, 0] = seen
        block[:, :, 1] = np.where(seen, vis[:, :, 1], INVISIBLE_CX * self._last_sign[:, :, 0])
        block[:, :, 2] = np.where(seen, vis[:, :, 2], 0.0)
        block[:, :, 3] = np.where(seen, vis[:, :, 4], INVISIBLE_D)
        block[:, :, 4] = np.where(seen, vis[:, :, 5], INVISIBLE_CX * self._last_sign[:, :, 1])
        self._block = block.reshape(w.n, -1)
        self._read_qr(w)

    def _read_qr(self, w) -> None:
        self.qr = [None] * w.n
        if self.read_qr:
            for i, got in qr.read_all_qr(self.camera, reader=self.qr_reader).items():
                self.qr[i] = got

    #: observations carved from one allocation (one address look-up per chunk)
    _CHUNK = 16

    def _next_obs(self) -> tuple[np.ndarray, int]:
        k = self._chunk_next
        if k >= self._CHUNK:
            self._chunk = np.empty((self._CHUNK, self.world.n, len(CORE_NAMES)), dtype=np.float32)
            self._chunk_ptr = self._chunk.ctypes.data
            k = 0
        self._chunk_next = k + 1
        return self._chunk[k], self._chunk_ptr + k * self._chunk.strides[0]

    def after_step(self) -> None:
        """Call after each world step: takes a frame, and a range reading, when one is
        due, and the IMU samples taken during the step."""
        w = self.world
        if self.imu is not None:
            truth = w.x[:, 2:4]
            self.imu.sample(self._imu_t, self._imu_truth, w.time_s, truth)
            self._imu_truth, self._imu_t = truth.copy(), w.time_s
        if w.time_s + 1e-12 >= self._next_frame_s:
            self.refresh()
        if self.range is not None:
            self.range.after_step()

    def observe(self) -> np.ndarray:
        """A fresh (n, len(names)) float32 array (rows handed out earlier are never
        overwritten): the core fields, then the range readings where that sensor is on."""
        core = self._observe_core()
        if self.imu is not None:
            core[:, 0:2] = self.imu.value
        if self.range is None:
            return core
        obs = np.empty((self.world.n, len(self.names)), dtype=np.float32)
        obs[:, : len(CORE_NAMES)] = core
        obs[:, len(CORE_NAMES) :] = self.range.reading
        return obs

    def _observe_core(self) -> np.ndarray:
        w = self.world
        lib = w.backend.lib  # the world's compiled readouts, or None: its numpy lines
        if lib is not None:
            obs, ptr = self._next_obs()
            p_x, p_rates, p_energy, p_charging, _ = w.backend.state_addresses()
            block = self._block
            p_block = self._block_ptr if self._block_ptr_of is block else self._address("block", block, float)
            lib.pb_observe(
                w.n, p_x, p_rates, p_energy, w.batteries.params.capacity_j, BATTERY_LEDS, p_charging, block.shape[1], p_block, ptr
            )
            return obs
        obs = np.empty((w.n, len(CORE_NAMES)), dtype=np.float32)
        obs[:, 0:2] = w.x[:, 2:4]
        obs[:, 2:4] = w.wheel_rates
        obs[:, 4] = w.batteries.leds()
        obs[:, 4] /= BATTERY_LEDS
        obs[:, 5] = w.charging
        obs[:, 6:] = self._block
        return obs
