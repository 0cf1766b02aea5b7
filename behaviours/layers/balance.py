r"""The balance layer (thesis §3.4.3.1): stand up and balance; the survival layer.

Five parameters ``{k_th, k_thd, k_phid, omega, beta}``. Inside the switching threshold
(``|theta| < theta_thre``, 20 deg) the linear feedback, the same command to both wheels::

    u_th = -(k_th theta + k_thd theta_dot + k_phid phi_dot),    phi_dot = (phi_dot_L + phi_dot_R) / 2

outside it the CPG destabilizer of eq. (3.14), ``u_th = y_c`` driven by ``theta_dot``
(:class:`behaviours.contract.CPG`). The motors get ``c = clip(-u_th)``. It is active on
every robot, fallen or not. Initial search distribution: the thesis's eta0 = 0 and
sigma0, or the robot's (:func:`behaviours.scales.initialization`): the LQR's gains, the
bounce frequency, beta = 0 (the mean lies still).
"""

from __future__ import annotations

from agents.observation import INDEX
from behaviours.contract import (
    ANGLE_UNIT,
    CPG_UNITS,
    GAIN_UNITS,
    ROBOT_BETA,
    ROBOT_GAIN,
    ROBOT_OMEGA,
    CPGLaw,
    LayerSpec,
    Out,
    make_params,
    robot_init,
)

SPEC = LayerSpec(
    name="balance",
    section="§3.4.3.1",
    params=make_params(
        ("k_th", "k_thd", "k_phid", "omega", "beta"),
        GAIN_UNITS + CPG_UNITS,
        (0.0, 0.0, 0.0, 0.0, 0.0),
        (100.0, 200.0, 20.0, 20.0, 20.0),
        **robot_init(ROBOT_GAIN, ROBOT_GAIN, ROBOT_GAIN, ROBOT_OMEGA, ROBOT_BETA),
    ),
    options=(ANGLE_UNIT,),
    survival=True,
)

_TH, _THD, _PL, _PR = INDEX["theta"], INDEX["theta_dot"], INDEX["phi_dot_L"], INDEX["phi_dot_R"]


class Law(CPGLaw):
    spec = SPEC

    def law(self, obs, below, messages):
        o, p, a = self.o, self.p, self.angle_scale
        th, thd = o.field(obs, _TH), o.field(obs, _THD)
        phid = 0.5 * (o.field(obs, _PL) + o.field(obs, _PR))
        y = self.cpg.step(a * thd)  # thesis eq. (3.14)
        lin = -a * (p["k_th"] * th + p["k_thd"] * thd + p["k_phid"] * phid)
        c = o.command(o.where(o.abs(th) < self.theta_thre_rad, lin, y))
        return Out(c, c, below.screen, o.full(self.n, True), below.payload)
