r"""The phone camera model: parameters, poses, view frustum and projection; and the
:class:`Camera` sensor of one world, which holds what its views keep between frames.

Camera model
------------
Each robot's phone camera is a pinhole on the screen side of the phone (the front
camera, so a robot sees the screens of robots that face it), ``mount_m`` along the body
from the axle and ``BodyGeometry.camera_offset_m`` in front of the body axis. With the
robot's axes of :mod:`agents.body` (lateral ``s``, body axis ``b``, front normal ``f``)
the camera's right, down and forward axes are ``-s``, ``-b`` and ``f``: leaning forward
tilts the view down. A world point ``P`` relative to the camera centre ``C`` has camera
coordinates ``(X, Y, Z) = ((P - C).(-s), (P - C).(-b), (P - C).f)`` and lands on pixel
``u = W/2 + F X / Z``, ``v = H/2 + F Y / Z`` with ``F = (W/2) / tan(fov/2)`` (pixel
``i`` spanning ``[i, i+1)``). The view frustum is the near plane ``Z >= NEAR_M`` (1 cm)
and the four sides ``|X| <= Z (W/2) / F``, ``|Y| <= Z (H/2) / F``.
Defaults: 160 x 120 pixels, 60 deg horizontal field of view, a frame every 30 ms (the
thesis's camera thread), mounted 0.125 m along the body (near the phone's top); QR
codes are read at the phone camera's own resolution, 1280 x 960 (the Nexus 4 front
camera's 1.3 MP).

What the camera sees is :mod:`arena.sensors.scene`; :mod:`arena.sensors.render` paints
it, :mod:`arena.sensors.blobs` gives the colour-blob features and
:mod:`arena.sensors.qr` reads QR screens, all for a :class:`Camera`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.body import BodyGeometry, axes
from agents.params import check_numbers
from arena.sensors import _geometry
from arena.sensors.scene import RobotTemplates, StaticScene

__all__ = ["CameraParams", "Camera", "camera_poses", "frustum", "project", "NEAR_M"]


NEAR_M = 0.01
#: the near plane alone, as (normal, offset) in camera coordinates
NEAR_PLANE = ((np.array([0.0, 0.0, 1.0]), NEAR_M),)
NEAR_PLANE[0][0].flags.writeable = False


@dataclass(frozen=True)
class CameraParams:
    width_px: int = 160
    height_px: int = 120
    fov_deg: float = 60.0
    frame_period_s: float = 0.03
    mount_m: float = 0.125
    qr_width_px: int = 1280
    qr_height_px: int = 960
    qr_max_range_m: float = 0.6  # no decode beyond 0.45 m in `python benchmarks/qr_range.py`
    #: no decode is attempted where the screen is turned further than this from the
    #: receiver (the normal against the line of sight); docs/arena.md: none beyond 57°
    qr_max_angle_deg: float = 70.0
    qr_blur_px: float = 0.8
    view_range_m: float = 5.0

    def __post_init__(self) -> None:
        check_numbers(
            self, ("width_px", "height_px", "qr_width_px", "qr_height_px"), minimum=8, strict=False, integer=True
        )
        check_numbers(self, ("frame_period_s", "mount_m", "qr_max_range_m", "view_range_m"))
        check_numbers(self, ("qr_blur_px",), strict=False)
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"CameraParams.fov_deg must lie in [1, 170], got {self.fov_deg!r}")
        if not 0.0 < self.qr_max_angle_deg <= 90.0:
            raise ValueError(f"CameraParams.qr_max_angle_deg must lie in (0, 90], got {self.qr_max_angle_deg!r}")

    def focal_px(self, width_px: int | None = None) -> float:
        return (width_px or self.width_px) / 2 / math.tan(math.radians(self.fov_deg) / 2)


def camera_poses(x: np.ndarray, body: BodyGeometry, cam: CameraParams):
    """Camera centres (n, 3) and rotations (n, 3, 3) whose rows are the camera axes
    (right, down, forward) of robots in states x (n, 8)."""
    h, lat, b, f = axes(x)
    centre = body.axles(x) + cam.mount_m * b + body.camera_offset_m * f
    R = np.empty((len(x), 3, 3))
    R[:, 0], R[:, 1], R[:, 2] = -lat, -b, f
    return centre, R


def frustum(cam: CameraParams) -> tuple:
    """The near plane and the four sides of the camera's view frustum, as (normal, offset)."""
    F = cam.focal_px()
    tx, ty = (cam.width_px / 2) / F, (cam.height_px / 2) / F
    planes = (
        (np.array([0.0, 0.0, 1.0]), NEAR_M),
        (np.array([1.0, 0.0, tx]), 0.0),
        (np.array([-1.0, 0.0, tx]), 0.0),
        (np.array([0.0, 1.0, ty]), 0.0),
        (np.array([0.0, -1.0, ty]), 0.0),
    )
    for normal, _ in planes:
        normal.flags.writeable = False
    return planes


def project(P: np.ndarray, cam_of: np.ndarray, C: np.ndarray, R: np.ndarray, F, w, h, nverts=None):
    """Polygons (p, k, 3) in world coordinates, polygon ``j`` seen by camera
    ``cam_of[j]`` (centres ``C`` (m, 3), rotations ``R`` (m, 3, 3)), to OpenCV fillPoly
    points (shift 4, pixel centres at integers): ``pts`` (p, cap, 2) int32, ``count``
    (p,) vertices after the near-plane clip, and ``show`` (p,): the polygon reaches into
    the frame."""
    uv, count, _ = _geometry.polygons(P, cam_of, C, R, NEAR_PLANE, F, w, h, nverts)
    pts, show = _geometry.points(uv, count, w, h)
    return pts, count, show


def kernel_lengths(body: BodyGeometry, cam: CameraParams) -> tuple:
    """The lengths of :func:`camera_poses` and of the figures on
    :meth:`agents.body.BodyGeometry.screen_frames`, in the order ``pb_analytic`` and
    ``pb_qr`` take them: wheel radius, camera mount along the body, camera offset along
    the front normal, screen centre along the body, screen offset along the normal,
    figure offset in front of the screen (m)."""
    return (body.wheel_radius_m, cam.mount_m, body.camera_offset_m, body.screen_centre_m, body.screen_offset_m,
            body.figure_gap_m)  # fmt: skip


class Camera:
    """The phone cameras of one world's robots: the model (``params``), the robots' body
    (``body``, on the wheels of the world's robot), and what their views keep between
    frames. That belongs to this sensor, never to the world, and is checked against the
    world state it was computed from:

    * :attr:`scene`, the static scene (chargers, plates, walls, obstacles), rebuilt when
      the world's chargers differ from those it was built for (the rooms, walls and
      obstacles are the world's fixed layout), with the compiled kernels bound to it
      (``kernels``: :mod:`arena.sensors.blobs`, :mod:`arena.sensors.qr`);
    * the module counts of the robots' QR codes, rebuilt when the payloads change, and
      the codes' sizes per encoding class and textures per text
      (:mod:`arena.sensors.qr`);
    * the sky and floor frames that :mod:`arena.sensors.render` copies rows from.

    Steps, deaths, :meth:`arena.world.World.sync` and :meth:`arena.world.World.restore`
    change nothing else that is kept; :meth:`invalidate` forgets everything."""

    def __init__(self, world, params: CameraParams | None = None) -> None:
        self.world = world
        self.params = params = params or CameraParams()
        self.body = BodyGeometry.of(world.config.robot)
        self.focal_px = params.focal_px()
        self.frustum = frustum(params)
        self.lengths = kernel_lengths(self.body, params)
        #: the robots' drawable parts on their own axes (constants of the body)
        self.templates = RobotTemplates(self.body)
        self.invalidate()

    def invalidate(self) -> None:
        """Forget every view computed from the world (built again when next asked)."""
        self._scene: StaticScene | None = None
        self._scene_chargers: np.ndarray | None = None
        #: compiled kernels bound to the scene: ("analytic", scales) and "qr"
        self.kernels: dict = {}
        #: hsv (bool) -> whole sky and floor frames
        self.backgrounds: dict = {}
        #: QR codes: (payloads, module counts (n,)) of the last payloads, the modules
        #: across a code per (mode, byte length), a texture per text (bounded)
        self.qr_modules: tuple | None = None
        self.qr_sizes: dict = {}
        self.qr_textures: dict = {}

    @property
    def scene(self) -> StaticScene:
        """The static scene of the world's chargers now."""
        chargers = self.world.chargers
        kept = self._scene_chargers
        if self._scene is None or kept.shape != chargers.shape or not (kept == chargers).all():
            self._scene = StaticScene(self.world)
            self._scene_chargers = np.array(chargers, dtype=float)
            self.kernels = {}
        return self._scene
