"""Physical parameters of the spring-bumper smartphone balancer, in SI units.

Defaults are the thesis's Table 3 (the simulator specification of the Nexus-4 robot):

=====================  ==========================  =====================================
field                  thesis symbol               default
=====================  ==========================  =====================================
body_mass_kg           m_p                         0.354 kg
wheel_mass_kg          m_w (each of two wheels)    0.024 kg
com_length_m           l  (axle -> body COM)       0.06 m
wheel_radius_m         r                           0.03 m
bumper_height_m        h  (bumper along the body)  0.096 m
wheel_inertia_kgm2     I_w (each wheel, spin)      1/2 m_w r^2 (derived when None)
body_inertia_kgm2      I_p (pitch, about COM)      4/3 m_p l^2 (derived when None)
gravity_m_s2           g                           9.8 m/s^2
axle_friction_nms      b (each axle)               1e-4 N m s/rad
spring_n_per_m         k (bumper spring)           1000 N/m (Table 3 leaves k to the scans;
                                                   1000 is the thesis's Fig. 12 example)
damper_ns_per_rad      c (bumper damper)           0.05 N s/rad (Table 3 prints "N^2/s";
                                                   the damper force is c * theta_dot)
bumper_angle_rad       theta_0                     60 deg
=====================  ==========================  =====================================

Two values are not in the thesis and are only used by the yaw model (``docs/model.md``):

* ``wheel_separation_m`` = 0.10 m: a Nexus 4 is 68.7 mm wide; a HUB-EE wheel adds about
  16 mm per side, so the wheel contact points sit about 10 cm apart.
* ``body_yaw_inertia_kgm2`` (I_zz, about the body's long axis) = m_p (w^2 + t^2) / 12
  with w = 0.07 m, t = 0.01 m: a uniform phone-sized slab. About the screen normal the
  body's inertia is taken as I_p + I_zz (perpendicular-axis theorem for a flat plate).

One value is not in the thesis's model at all: ``bumper_friction`` (mu, dimensionless,
default 0 so chapters 2 and 3 keep the thesis's frictionless bumper), the Coulomb
friction between a touching bumper and the floor. The arena sets it (a robot lying on
its bumper drags it over the floor; ``docs/arena.md``).

Every field is validated at construction: a non-finite value, a non-positive mass,
length or inertia, a negative friction, spring or damper coefficient, or a bumper angle
outside (0, 90) degrees raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

__all__ = ["BalancerParams", "PARAM_NAMES", "ARENA_ROBOT", "check_numbers"]


def check_numbers(obj, names, *, minimum: float = 0.0, strict: bool = True, integer: bool = False) -> None:
    """Raise ``ValueError("<Class>.<field> must be ...")`` unless every named field of a
    config object is a finite number (an integer when ``integer``) above ``minimum``
    (or at least it, when not ``strict``). The one validation the config classes share."""
    kind = "an integer" if integer else "a finite number"
    bound = f"{'>' if strict else '>='} {minimum:g}"
    for name in names:
        v = getattr(obj, name)
        ok = not isinstance(v, bool) and isinstance(v, int if integer else (int, float))
        ok = ok and math.isfinite(v) and (v > minimum if strict else v >= minimum)
        if not ok:
            raise ValueError(f"{type(obj).__name__}.{name} must be {kind} {bound}, got {v!r}")


_POSITIVE = {
    "body_mass_kg",
    "wheel_mass_kg",
    "com_length_m",
    "wheel_radius_m",
    "bumper_height_m",
    "wheel_inertia_kgm2",
    "body_inertia_kgm2",
    "gravity_m_s2",
    "wheel_separation_m",
    "body_yaw_inertia_kgm2",
}
_NON_NEGATIVE = {"axle_friction_nms", "spring_n_per_m", "damper_ns_per_rad", "bumper_friction"}

_PHONE_WIDTH_M = 0.07
_PHONE_THICKNESS_M = 0.01


@dataclass(frozen=True)
class BalancerParams:
    """Frozen, validated physical parameters of one balancer (SI units).

    ``wheel_inertia_kgm2``, ``body_inertia_kgm2`` and ``body_yaw_inertia_kgm2`` may be
    left ``None``; the properties ``I_w``, ``I_p`` and ``I_zz`` then derive them from
    the masses and lengths as Table 3 does.
    """

    body_mass_kg: float = 0.354
    wheel_mass_kg: float = 0.024
    com_length_m: float = 0.06
    wheel_radius_m: float = 0.03
    bumper_height_m: float = 0.096
    wheel_inertia_kgm2: float | None = None
    body_inertia_kgm2: float | None = None
    gravity_m_s2: float = 9.8
    axle_friction_nms: float = 1e-4
    spring_n_per_m: float = 1000.0
    damper_ns_per_rad: float = 0.05
    bumper_angle_rad: float = math.radians(60.0)
    wheel_separation_m: float = 0.10
    body_yaw_inertia_kgm2: float | None = None
    bumper_friction: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name.endswith("inertia_kgm2"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"BalancerParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"BalancerParams.{f.name} must be finite, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ValueError(f"BalancerParams.{f.name} must be > 0, got {value!r}")
            if f.name in _NON_NEGATIVE and value < 0:
                raise ValueError(f"BalancerParams.{f.name} must be >= 0, got {value!r}")
        for name, value, sources in (
            ("I_w", self.I_w, "wheel_mass_kg, wheel_radius_m"),
            ("I_p", self.I_p, "body_mass_kg, com_length_m"),
            ("I_zz", self.I_zz, "body_mass_kg"),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"BalancerParams: the derived inertia {name} = {value!r} is not finite and > 0 (check {sources})"
                )
        if not 0.0 < self.bumper_angle_rad < math.pi / 2:
            raise ValueError(
                "BalancerParams.bumper_angle_rad must lie in (0, 90) degrees, got "
                f"{math.degrees(self.bumper_angle_rad):.6g} deg"
            )

    # Derived values (properties, never stored defaults).
    @property
    def I_w(self) -> float:
        """Spin inertia of one wheel, kg m^2 (Table 3: 1/2 m_w r^2)."""
        if self.wheel_inertia_kgm2 is not None:
            return float(self.wheel_inertia_kgm2)
        return 0.5 * self.wheel_mass_kg * self.wheel_radius_m * self.wheel_radius_m

    @property
    def I_p(self) -> float:
        """Pitch inertia of the body about its centre of mass, kg m^2 (Table 3: 4/3 m_p l^2)."""
        if self.body_inertia_kgm2 is not None:
            return float(self.body_inertia_kgm2)
        return 4.0 / 3.0 * self.body_mass_kg * self.com_length_m * self.com_length_m

    @property
    def I_zz(self) -> float:
        """Inertia of the body about its long axis, kg m^2 (a 7 cm x 1 cm slab)."""
        if self.body_yaw_inertia_kgm2 is not None:
            return float(self.body_yaw_inertia_kgm2)
        return self.body_mass_kg * (_PHONE_WIDTH_M**2 + _PHONE_THICKNESS_M**2) / 12.0

    def vector(self) -> list[float]:
        """The numeric parameter vector in :data:`PARAM_NAMES` order (inertias resolved)."""
        resolved = asdict(self)
        resolved["wheel_inertia_kgm2"] = self.I_w
        resolved["body_inertia_kgm2"] = self.I_p
        resolved["body_yaw_inertia_kgm2"] = self.I_zz
        return [float(resolved[name]) for name in PARAM_NAMES]

    def replace(self, **changes: float) -> "BalancerParams":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


#: Order of the numeric parameter vector handed to the casadi functions: the fields'.
PARAM_NAMES = tuple(f.name for f in fields(BalancerParams))

#: The robot of the thesis's learning experiments (§6): spring 0.8869 N/mm, resting
#: angle 25 deg; bumper friction 0.4. The arena's robots and the hardware-in-the-loop
#: simulator's robot.
ARENA_ROBOT = BalancerParams(spring_n_per_m=886.9, bumper_angle_rad=math.radians(25.0), bumper_friction=0.4)
