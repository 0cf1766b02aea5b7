r"""The mate layer (thesis §4.3, Table 6): the QR-code handshake, for senders and receivers.

Receiver: shows the heart (screen 1) and waits, standing (it passes the command from
below); when it decodes a QR code whose payload is a valid genome
(:func:`behaviours.genome.decode`) it records it (``received``), shows blue (2) for
``blue_s`` and is done (``completed``). An invalid payload is counted in ``rejected`` and
it keeps waiting.

Sender: approaches the red heart with the approach law (:mod:`behaviours.layers.approach`,
``d_target`` 3 dm); at ``D <= d_thre`` it stops and shows a QR code (3) of its genome
(``payload``); when it sees blue the mating is complete. If no blue comes within
``qr_timeout_s`` it stops showing the code and backs off for ``backoff_s`` (the command
from below with the opposite of the approach's forward offset ``(ref_L + ref_R) / 2``, so
that it keeps its balance while it retreats), then tries again, at most ``retries``
times; then it gives up (``failed``). A sender's states: 0 approach, 1 QR shown, 2
backing off; a receiver's: 0 heart, 1 blue.

Inputs: ``roles`` (per robot :attr:`Law.SENDER` or :attr:`Law.RECEIVER`; default all
senders) and ``payload`` (the text a sender shows: one, or one per robot). On a phone a
sender shows its own genome, the layer's parameters (:meth:`Law.phone_inputs`).
Initial search distribution: foraging's first stage (:data:`behaviours.layers.forage.ETA0`);
the robot's initialization (:data:`ROBOT_INIT`) drives at the goal speed until ``d_thre``.
"""

from __future__ import annotations

from agents.observation import vision_index
from behaviours.contract import ANGLE_UNIT, ROBOT_HANDSHAKE, LayerSpec, Option, Out, make_params
from behaviours.genome import Genome, GenomeError, decode, encode
from behaviours.layers import approach, forage

__all__ = ["SPEC", "Law", "ROBOT_INIT"]

#: the robot's initialization: the approach law's (:data:`approach.WHEEL_ROBOT_INIT`) with
#: the offsets at :data:`ROBOT_HANDSHAKE`, the goal speed's (the layer stops at d_thre)
_NAMES = approach.WHEEL_NAMES
ROBOT_INIT = {
    "robot_mean": tuple(ROBOT_HANDSHAKE[0] if n.startswith("ref_") else m for n, m in zip(_NAMES, approach.WHEEL_ROBOT_INIT["robot_mean"])),
    "robot_sigma": tuple(ROBOT_HANDSHAKE[1] if n.startswith("ref_") else v for n, v in zip(_NAMES, approach.WHEEL_ROBOT_INIT["robot_sigma"])),
}

SPEC = LayerSpec(
    name="mate",
    section="§4.3 (Table 6)",
    params=make_params(approach.WHEEL_NAMES, approach.WHEEL_UNITS, forage.ETA0, forage.SIGMA0, **ROBOT_INIT),
    options=(
        ANGLE_UNIT,
        approach.WHEEL_SPEED,
        Option("colour", str, "red"),  # the receiver's heart
        Option("d_target", float, 3.0),  # dm
        Option("d_thre", float, 3.0, (0.1, 15.0)),  # D at which the sender shows its code, dm
        Option("qr_timeout_s", float, 8.0, (0.1, 600.0)),  # how long it waits for blue
        Option("backoff_s", float, 1.0),  # how long it backs off after a timeout
        Option("retries", int, 3, (0, 100)),  # its retries before it gives up
        Option("blue_s", float, 2.0),  # how long the receiver shows blue
    ),
)


class Law(approach.Law):
    spec = SPEC
    RECEIVER, SENDER = 0, 1
    INPUTS = {"roles": None, "payload": None}
    STATE = ("roles", "state", "timer", "tries", "completed", "failed", "rejected", "payload")  # and received

    def setup(self) -> None:
        super().setup()
        o = self.options
        self.d_thre, self.qr_timeout_s, self.backoff_s = float(o["d_thre"]), float(o["qr_timeout_s"]), float(o["backoff_s"])
        self.retries, self.blue_s = int(o["retries"]), float(o["blue_s"])
        self.i_blue = vision_index("blue", "visible")
        roles = [] if self.roles is None else self.roles.tolist() if hasattr(self.roles, "tolist") else self.roles
        roles = roles if isinstance(roles, (list, tuple)) else [roles]
        bad = [r for r in roles if isinstance(r, bool) or r not in (self.RECEIVER, self.SENDER)]
        if bad:
            raise ValueError(f"mate roles are {self.SENDER} (sender) or {self.RECEIVER} (receiver), got {bad[0]!r:.40}")
        self._roles, self._payload = self.roles, self.payload  # the inputs; start() spreads them per robot

    @classmethod
    def phone_inputs(cls, params, role: str, robot_id: str) -> dict:
        if role not in ("sender", "receiver"):
            raise ValueError(f"a mate role is 'sender' or 'receiver', got {role!r}")
        text = encode(Genome(robot_id, cls.spec.name, tuple(float(v) for v in params)))
        return {"roles": cls.SENDER if role == "sender" else cls.RECEIVER, "payload": text}

    def start(self) -> None:
        super().start()
        o, n = self.o, self.n
        self.roles = o.ints(self.SENDER if self._roles is None else self._roles, n)
        # the payloads as shown, kept across resets (a genome adopted writes its robot's)
        self.payload = self._payload = o.per_robot(self._payload, n)
        self.state, self.timer, self.tries = o.full(n, 0), o.full(n, 0.0), o.full(n, 0)
        self.completed, self.failed = o.full(n, False), o.full(n, False)
        self.rejected, self.received = o.full(n, 0), o.per_robot(None, n)

    def rearm(self, rows, roles) -> None:
        """Make robots ``rows`` ready for a new mating in the given ``roles``."""
        o = self.o
        self.roles = o.put(self.roles, rows, roles)
        self.state, self.timer, self.tries = o.put(self.state, rows, 0), o.put(self.timer, rows, 0.0), o.put(self.tries, rows, 0)
        self.completed, self.failed = o.put(self.completed, rows, False), o.put(self.failed, rows, False)
        self.received = o.put(self.received, rows, None)

    def snapshot(self) -> dict:
        data = super().snapshot()
        data["received"] = [None if g is None else encode(g) for g in self.o.items(self.received)]
        return data

    def restore(self, data: dict) -> None:
        received = [None if t is None else decode(t) for t in data["received"]]
        super().restore({k: v for k, v in data.items() if k != "received"})
        self.received = self.o.per_robot(received, self.n)

    def _receive(self, waiting, messages) -> None:
        """The receivers ``waiting`` that got a message this period decode it."""
        o = self.o
        for i in o.rows(waiting & o.present(messages)):
            try:
                genome = decode(o.get(messages, i))
            except GenomeError:
                self.rejected = o.put(self.rejected, i, o.get(self.rejected, i) + 1)
                continue
            self.received = o.put(self.received, i, genome)
            self.state, self.timer = o.put(self.state, i, 1), o.put(self.timer, i, -self.dt_s)  # it starts below

    def law(self, obs, below, messages):
        o, dt = self.o, self.dt_s
        active = o.not_(self.completed | self.failed)
        approach_left, approach_right = self.command(obs)
        # receivers
        rcv = self.roles == self.RECEIVER
        self._receive(rcv & active & (self.state == 0), messages)
        blue = rcv & active & (self.state == 1)
        self.timer = o.where(blue, self.timer + dt, self.timer)
        self.completed = self.completed | (blue & (self.timer >= self.blue_s))
        screen = o.where(rcv, o.where(self.state == 1, 2, 1), below.screen)
        # senders: approach (0) -> QR shown (1) -> backing off (2) -> approach
        snd = o.not_(rcv) & active
        near = (o.field(obs, self.i_visible) > 0) & (o.field(obs, self.i_d) <= self.d_thre)
        sees_blue = o.field(obs, self.i_blue) > 0
        st = self.state
        start = snd & (st == 0) & near
        shown = snd & (st == 1)
        self.timer = o.where(shown, self.timer + dt, self.timer)
        self.completed = self.completed | (shown & sees_blue)
        timeout = shown & o.not_(sees_blue) & (self.timer >= self.qr_timeout_s)
        self.tries = o.where(timeout, self.tries + 1, self.tries)
        self.failed = self.failed | (timeout & (self.tries > self.retries))
        back = snd & (st == 2)
        self.timer = o.where(back, self.timer + dt, self.timer)
        resume = back & (self.timer >= self.backoff_s)
        self.state = o.where(start, 1, o.where(timeout, 2, o.where(resume, 0, st)))
        self.timer = o.where(start | timeout, 0.0, self.timer)
        approaching, backing = snd & (self.state == 0), snd & (self.state == 2)
        ref = 0.5 * (self.p["ref_L"] + self.p["ref_R"])
        left = o.where(approaching, approach_left, o.where(backing, below.left - ref, below.left))
        right = o.where(approaching, approach_right, o.where(backing, below.right - ref, below.right))
        showing = snd & (self.state == 1)
        screen = o.where(snd, o.where(showing, 3, 1), screen)
        return Out(left, right, screen, active, o.where(showing, self.payload, below.payload))
