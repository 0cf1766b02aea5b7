r"""The approach layer (thesis §3.4.3.2): approach a coloured target to a distance.

Fourteen parameters, per wheel ``w`` (L, R) on the target's cue ``c`` (its ``c_x``; the
forage layer's ``delta``) and its distance ``D`` (dm)::

    u_w = -(k_th,w theta + k_thd,w theta_dot + k_phid,w s_w + ref_w + k_c,w c + k_d,w (D - d_target))

and the CPG of eq. (3.14) on ``omega`` and ``beta`` outside the switching threshold (the
same command to both wheels); the motors get ``clip(-u_w)``. Options: the target's
``colour`` and ``d_target`` (dm), and ``wheel_speed``, what ``s_w`` is:

* ``"mean"`` (the default): the mean wheel speed ``(phi_dot_L + phi_dot_R) / 2`` for both
  wheels, as the balance layer feeds back;
* ``"own"``: each wheel's own speed ``phi_dot_w``, as the thesis's equation writes it.

Why the default is not the thesis's: with each wheel's own speed, ``k_phid`` is the gain
of the differential (yaw) mode as well as of the mean (pitch) mode. Linearized upright
with our motor, the yaw mode's eigenvalue is ``-197 + 2.463 k_phid`` /s: stable only below
the back-EMF gain ``C / w0 = 79.4`` commands per rad/s, while the pitch loop has a positive
real root for every ``(k_th, k_thd)`` below ``k_phid = 80`` (the two change sign where
the speed feedback cancels the back-EMF). No per-wheel gain keeps both stable on our
motor (docs/behaviours.md, "Why the per-wheel law fails on our robot"). With the mean
speed the yaw mode keeps the motor's damping (-197 /s) and the pitch loop is the balance
layer's; steering stays the cue terms' and the offsets' difference.

Active on every upright robot; the phone's runtime stops the motors at
``D <= forced_stop_dm`` (thesis §6).
"""

from __future__ import annotations

from agents.observation import INDEX, TARGET_COLOURS, vision_index
from behaviours.contract import (
    ANGLE_UNIT,
    CPG_UNITS,
    GAIN_UNITS,
    ROBOT_BETA,
    ROBOT_DISTANCE,
    ROBOT_FREE,
    ROBOT_GAIN,
    ROBOT_OMEGA,
    ROBOT_REST,
    CPGLaw,
    LayerSpec,
    Option,
    Out,
    make_params,
    robot_init,
)

__all__ = ["SPEC", "Law", "WHEEL_NAMES", "WHEEL_UNITS", "WHEEL_ROBOT_INIT", "WHEEL_SPEED"]


#: the 14 parameters of the per-wheel law, on the steering cue c (c_x; forage's option)
_PER_WHEEL = ("k_th", "k_thd", "k_phid")
WHEEL_NAMES = (
    tuple(f"{k}_{w}" for w in "LR" for k in _PER_WHEEL)
    + ("ref_L", "ref_R", "k_c_L", "k_d_L", "k_c_R", "k_d_R")
    + ("omega", "beta")
)


#: what each wheel's speed gain multiplies (module docstring): the mean wheel speed or its own
WHEEL_SPEED = Option("wheel_speed", str, "mean", ("mean", "own"))
#: the 14 parameters' units
WHEEL_UNITS = GAIN_UNITS * 2 + ("cmd", "cmd", "cmd", "cmd/dm", "cmd", "cmd/dm") + CPG_UNITS
#: the 14 parameters' initialization from the robot: the LQR gains per wheel, no offset
#: (the rest point is the target distance), the steering gains free (their signs are the
#: task's), the distance gains with their robot's sign, the CPG's rules
WHEEL_ROBOT_INIT = robot_init(
    *(ROBOT_GAIN,) * 6, ROBOT_REST, ROBOT_REST, ROBOT_FREE, ROBOT_DISTANCE, ROBOT_FREE, ROBOT_DISTANCE, ROBOT_OMEGA, ROBOT_BETA
)

SPEC = LayerSpec(
    name="approach",
    section="§3.4.3.2",
    params=make_params(
        WHEEL_NAMES,
        WHEEL_UNITS,
        (250, 1000, -9, 250, 1000, -9, 200, 200, 0, 0, 0, 0, -6, 17),
        (50, 50, 10, 50, 50, 10, 500, 500, 2000, 100, 2000, 100, 10, 10),
        **WHEEL_ROBOT_INIT,
    ),
    options=(
        ANGLE_UNIT,
        Option("colour", str, "green", TARGET_COLOURS),  # the target's colour
        Option("d_target", float, 5.0, (0.0, 15.0)),  # the distance D to approach to, dm
        WHEEL_SPEED,
    ),
)

_TH, _THD, _PL, _PR = INDEX["theta"], INDEX["theta_dot"], INDEX["phi_dot_L"], INDEX["phi_dot_R"]


class Law(CPGLaw):
    spec = SPEC
    #: the cue the law steers on
    cue = "c_x"

    def setup(self) -> None:
        self.colour, self.d_target = self.options["colour"], float(self.options["d_target"])
        self.i_cue, self.i_d = vision_index(self.colour, self.cue), vision_index(self.colour, "D")
        self.i_visible = vision_index(self.colour, "visible")
        self.own_speed = self.options["wheel_speed"] == "own"

    def distance(self, obs):
        """The distance cue D (dm): the observation's (the blob's area cue)."""
        return self.o.field(obs, self.i_d)

    def command(self, obs) -> tuple:
        """The approach law's motor commands ``(left, right)``; steps the CPG."""
        o, p, a = self.o, self.p, self.angle_scale
        th, thd = a * o.field(obs, _TH), a * o.field(obs, _THD)
        pl, pr = a * o.field(obs, _PL), a * o.field(obs, _PR)
        if not self.own_speed:
            pl = pr = 0.5 * (pl + pr)
        c, d = o.field(obs, self.i_cue), self.distance(obs) - self.d_target
        y = self.cpg.step(thd)  # thesis eq. (3.14)
        left = -(p["k_th_L"] * th + p["k_thd_L"] * thd + p["k_phid_L"] * pl + p["ref_L"] + p["k_c_L"] * c + p["k_d_L"] * d)
        right = -(p["k_th_R"] * th + p["k_thd_R"] * thd + p["k_phid_R"] * pr + p["ref_R"] + p["k_c_R"] * c + p["k_d_R"] * d)
        fallen = o.abs(o.field(obs, _TH)) >= self.theta_thre_rad
        return o.command(o.where(fallen, y, left)), o.command(o.where(fallen, y, right))

    def law(self, obs, below, messages):
        left, right = self.command(obs)
        return Out(left, right, below.screen, self.o.full(self.n, True), below.payload)
