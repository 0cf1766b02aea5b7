r"""The robot's body as the cameras see it: the phone slab, its screen and the wheels.

A robot with state ``x = [phi, phi_dot, theta, theta_dot, psi, psi_dot, p_x, p_y]`` has
heading ``h = (cos psi, sin psi, 0)``, lateral axis ``s = (-sin psi, cos psi, 0)`` (its
left), body axis ``b = sin(theta) h + cos(theta) z`` (along the phone, up when upright)
and front normal ``f = cos(theta) h - sin(theta) z`` (out of the screen; leaning forward
tilts it down). Its axle lies at ``A = (p_x, p_y, r)`` with ``r`` the wheel radius.

Measured from the axle (all lengths in metres, :class:`BodyGeometry`):

* the phone is a slab ``phone_width_m`` across ``s``, ``phone_length_m`` along ``b``
  (from the axle up) and ``phone_thickness_m`` along ``f``, centred at
  ``A + (phone_length_m / 2) b``;
* the screen, ``screen_width_m x screen_length_m``, is centred at
  ``A + screen_centre_m b + screen_offset_m f``, ``screen_gap_m`` in front of the front
  face (``screen_offset_m = phone_thickness_m / 2 + screen_gap_m``); the screen's figure
  (heart, blue square) and the QR code lie ``figure_gap_m`` further out;
* the front camera's centre lies ``camera_offset_m = phone_thickness_m / 2 +
  camera_gap_m`` along ``f``, at the camera's own mount along ``b``
  (:class:`arena.sensors.camera.CameraParams`);
* the wheels are rims of ``wheel_radius_m`` about the axle, drawn ``wheel_outset_m``
  outside the contact points, ``rim_offset_m = wheel_separation_m / 2 + wheel_outset_m``
  to either side along ``s``; they turn with the heading, not with the tilt.

Defaults: a Nexus 4 (68.7 x 133.9 x 9.1 mm, its 4.7" screen about 61 x 102 mm), with
the wheels of :class:`agents.params.BalancerParams` (:meth:`BodyGeometry.of` takes them
from a robot's parameters). The yaw inertia of :mod:`agents.params` uses its own rounded
7 x 1 cm slab.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from agents.params import BalancerParams, check_numbers

__all__ = ["BodyGeometry", "axes"]


@dataclass(frozen=True)
class BodyGeometry:
    """Frozen, validated lengths of a robot's visible body (m; see the module docstring)."""

    phone_width_m: float = 0.069
    phone_length_m: float = 0.134
    phone_thickness_m: float = 0.009
    screen_width_m: float = 0.061
    screen_length_m: float = 0.102
    screen_gap_m: float = 5e-4
    figure_gap_m: float = 2e-4
    camera_gap_m: float = 1e-3
    wheel_radius_m: float = BalancerParams.wheel_radius_m
    wheel_separation_m: float = BalancerParams.wheel_separation_m
    wheel_outset_m: float = 0.008
    #: the circle the robot covers on the floor (its wheels and bumper arms): the arena's
    #: pymunk body and the HIL scene's contact radius, where the range sensor's rays start
    footprint_radius_m: float = 0.07

    def __post_init__(self) -> None:
        check_numbers(self, [f.name for f in fields(self)])

    @classmethod
    def of(cls, robot: BalancerParams) -> BodyGeometry:
        """The default body on the wheels of ``robot``."""
        return cls(wheel_radius_m=robot.wheel_radius_m, wheel_separation_m=robot.wheel_separation_m)

    # derived lengths (properties, never stored)
    @property
    def screen_centre_m(self) -> float:
        """The screen's centre along the body axis from the axle (the slab's middle)."""
        return self.phone_length_m / 2

    @property
    def screen_offset_m(self) -> float:
        """The screen's plane along the front normal from the body axis."""
        return self.phone_thickness_m / 2 + self.screen_gap_m

    @property
    def camera_offset_m(self) -> float:
        """The camera's centre along the front normal from the body axis."""
        return self.phone_thickness_m / 2 + self.camera_gap_m

    @property
    def rim_offset_m(self) -> float:
        """Each wheel rim's distance from the body's midplane, along the lateral axis."""
        return self.wheel_separation_m / 2 + self.wheel_outset_m

    # where the parts are, for robots in states x (n, 8)
    def axles(self, x: np.ndarray) -> np.ndarray:
        """The axles' centres (n, 3)."""
        axle = np.empty((len(x), 3))
        axle[:, :2], axle[:, 2] = x[:, 6:8], self.wheel_radius_m
        return axle

    def screen_frames(self, x: np.ndarray):
        """Screen centres (n, 3), just in front of the phone's front face, with the robots'
        lateral and body axes and the screens' normals (n, 3 each)."""
        h, lat, b, f = axes(x)
        return self.axles(x) + self.screen_centre_m * b + self.screen_offset_m * f, lat, b, f


def axes(x: np.ndarray):
    """Heading h, lateral s, body axis b and front normal f (n, 3) of states x (n, 8)."""
    psi, theta = x[:, 4], x[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    ct, st = np.cos(theta), np.sin(theta)
    h, lat, b, f = np.empty((4, len(x), 3))
    h[:, 0], h[:, 1], h[:, 2] = c, s, 0.0
    lat[:, 0], lat[:, 1], lat[:, 2] = -s, c, 0.0
    b[:, 0], b[:, 1], b[:, 2] = st * c, st * s, ct
    f[:, 0], f[:, 1], f[:, 2] = ct * c, ct * s, -st
    return h, lat, b, f
