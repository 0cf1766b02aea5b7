r"""The avoid layer: collision avoidance on the range sensor, the thesis's named next layer.

The thesis names it (ch. 4.4 and 7) and gives no law; this one is ours. Seven parameters
``{k_th, k_thd, k_phid, ref, k_brake, k_turn, k_spin}`` on the range sensor's readings
``l, f, r`` (m: the left, front and right rays, :mod:`arena.sensors.range`; on the phone
:func:`hw.phone.range_from_volts` of the rangers' analog pins) and the activation
distance ``d_act`` (m, option ``d_act_m``); active while ``min(l, f, r) < d_act``
(option ``activation = "near"``) and, with ``activation = "near_moving"``, only while the
robot also drives forward, ``phi_dot >= phid_moving`` (option ``phid_moving_rad_s``, half
the goal layers' approach speed)::

    u_L,R = -(k_th theta + k_thd theta_dot + k_phid phi_dot + ref
              + k_brake (d_act - f)+  +- s),      s = k_turn (r - l) + k_spin (d_act - f)+

with ``phi_dot`` the mean wheel speed and ``(x)+ = max(x, 0)``: the balance feedback with
the goal layers' forward offset ``ref`` (cmd; negative drives forward), a brake that
cancels it as the front closes (cmd/m), and a turn ``s`` (cmd per wheel, + to the right:
the left wheel forward) away from the nearer side and, for a wall ahead, to the right
(cmd/m). It has no CPG: it never drives a fallen robot. It reads the range sensor's
fields (``sensors = ("range",)``), which an observation has only where that sensor is on.
"""

from __future__ import annotations

from agents.observation import INDEX, RANGE_MAX_M, RANGE_MIN_M
from behaviours.contract import ANGLE_UNIT, GAIN_UNITS, LayerSpec, Law as _Law, Option, Out, make_params, robot_init

__all__ = ["SPEC", "Law"]

# Collision avoidance (the thesis names it, ch. 4.4 and ch. 7, and gives no law): the
# rules that set eta0 and sigma0 from our robot, written before any run (docs/behaviours.md):
#: the balance gains: the hand-tuned balance layer the layer tasks freeze below
#: (arena.layer_tasks.base.FROZEN_BALANCE; a test keeps them equal); sigma0 10 % of each
_AVOID_BALANCE = (7694.0, 924.0, 208.0)
#: the forward offset: the hand-written goal layers' (HAND_GENES: ref = -300 cmd), so
#: the robot keeps the goal layers' approach speed, about |ref| / k_phid * r_wheel =
#: 300 / 208 * 0.03 m = 0.043 m/s; sigma0 a third of it
_AVOID_REF = -300.0
#: the activation distance: below the mating distance's reading (a sender stops at D =
#: 3 dm from the receiver's screen, its ray then reads about 0.33 m of the receiver), so
#: it does not stop mating, and above r_min with room to brake: 0.30 m
_AVOID_D_ACT_M = 0.30
#: the brake cancels the forward offset when the front reads r_min:
#: k_brake (d_act - r_min) = |ref|  ->  300 / 0.2 = 1500 cmd/m; sigma0 a third
_AVOID_K_BRAKE = float(round(-_AVOID_REF / (_AVOID_D_ACT_M - RANGE_MIN_M)))
#: the turn: at 0.043 m/s the robot covers d_act in T = 6.9 s; turning pi/2 (along the
#: obstacle's face) in T takes psi_dot = 0.23 rad/s, a wheel-speed difference
#: psi_dot b / r = 0.76 rad/s, a command difference of 0.76 * 1000 / 12.6 = 60 cmd
#: (the motor's no-load speed is 12.6 rad/s at 1000), +-30 cmd per wheel; at a range
#: difference of half d_act (0.15 m): k_turn = 30 / 0.15 = 200 cmd/m; sigma0 half of it.
#: The front's deficit turns as a side's of the same size would: k_spin = k_turn.
_AVOID_K_TURN = 200.0
#: the activation (option ``activation``): "near", active while the nearest reading is
#: below d_act; "near_moving", only while the robot also drives forward at half the goal
#: layers' approach speed or more, |ref| / k_phid / 2 = 300 / 208 / 2 = 0.72 rad/s of
#: mean wheel speed (0.022 m/s): a robot a goal holds still (a mating receiver, a sender
#: showing its code, a robot on the plate) is left standing, the robot that moves avoids
_AVOID_PHID_MOVING = -_AVOID_REF / _AVOID_BALANCE[2] / 2

SPEC = LayerSpec(
    name="avoid",
    section="ch. 4.4, ch. 7 (named, no law: ours)",
    params=make_params(
        ("k_th", "k_thd", "k_phid", "ref", "k_brake", "k_turn", "k_spin"),
        GAIN_UNITS + ("cmd", "cmd/m", "cmd/m", "cmd/m"),
        _AVOID_BALANCE + (_AVOID_REF, _AVOID_K_BRAKE, _AVOID_K_TURN, _AVOID_K_TURN),
        tuple(round(0.1 * g, 1) for g in _AVOID_BALANCE) + (100.0, 500.0, 100.0, 100.0),
        # from the robot (behaviours.scales, which computes the rules above): the same
        # relative spreads, the balance gains' 10 %, a third of ref and of the brake
        **robot_init(*((1.0, 0.1),) * 3, (1.0, 1 / 3), (1.0, 1 / 3), (1.0, 0.5), (1.0, 0.5)),
    ),
    options=(
        ANGLE_UNIT,
        # active while the nearest reading is below this, m (within the sensor's span)
        Option("d_act_m", float, _AVOID_D_ACT_M, (RANGE_MIN_M, RANGE_MAX_M)),
        Option("activation", str, "near", ("near", "near_moving")),
        # the forward wheel speed of "near_moving", rad/s (fixed: the rule above)
        Option("phid_moving_rad_s", float, _AVOID_PHID_MOVING),
    ),
    sensors=("range",),
)

_TH, _THD, _PL, _PR = INDEX["theta"], INDEX["theta_dot"], INDEX["phi_dot_L"], INDEX["phi_dot_R"]


class Law(_Law):
    spec = SPEC

    def setup(self) -> None:
        self.d_act_m = float(self.options["d_act_m"])
        self.moving_only = self.options["activation"] == "near_moving"
        self.phid_moving = float(self.options["phid_moving_rad_s"])
        self.i_left, self.i_front, self.i_right = (INDEX[n] for n in self.spec.fields)

    def law(self, obs, below, messages):
        o, p, a, d_act = self.o, self.p, self.angle_scale, self.d_act_m
        left, front, right = o.field(obs, self.i_left), o.field(obs, self.i_front), o.field(obs, self.i_right)
        phid = 0.5 * (o.field(obs, _PL) + o.field(obs, _PR))
        ahead = o.maximum(d_act - front, 0.0)
        common = (
            p["k_th"] * (a * o.field(obs, _TH))
            + p["k_thd"] * (a * o.field(obs, _THD))
            + p["k_phid"] * (a * phid)
            + p["ref"]
            + p["k_brake"] * ahead
        )
        s = p["k_turn"] * (right - left) + p["k_spin"] * ahead
        active = o.minimum(o.minimum(left, front), right) < d_act
        if self.moving_only:  # "near_moving": a robot its goal holds still is left standing
            active = active & (phid >= self.phid_moving)
        return Out(o.command(-(common + s)), o.command(-(common - s)), below.screen, active, below.payload)
