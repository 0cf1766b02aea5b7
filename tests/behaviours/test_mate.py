import json
import math

import numpy as np
import pytest

from agents.observation import OBSERVATION_NAMES
from arena.sensors.observer import Observer
from arena.scenario import FROZEN_BALANCE, HAND_GENES
from arena.world import ArenaConfig, World
from behaviours.genome import Genome, encode
from behaviours.stack import LAYER_CLASSES, Command, Stack

Balance, Mate = LAYER_CLASSES["balance"], LAYER_CLASSES["mate"]

def _pair():
    w = World(ArenaConfig(n_robots=2, n_chargers=0, size_m=(3.0, 3.0), start="upright"), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[0, 6:8], w.x[0, 4] = (1.0, 1.5), 0.0  # receiver, facing the sender
    w.x[1, 6:8], w.x[1, 4] = (2.4, 1.6), math.pi  # sender, 1.4 m away
    w.sync()
    return w


def _run(mate, steps, reader="decode"):
    w = _pair()
    obs = Observer(w, vision="analytic", read_qr=reader)
    stack = Stack([Balance(FROZEN_BALANCE), mate])
    stack.reset(2)
    for t in range(steps):
        cmd = stack.act(obs.observe(), [None if q is None else q[1] for q in obs.qr])
        for i, p in enumerate(cmd.payloads):
            if p is not None:
                w.payloads[i] = p
        w.step(cmd.motors, cmd.screen)
        obs.after_step()
        if (mate.completed | mate.failed).all():
            return t, w
    return steps, w


@pytest.mark.parametrize("reader", ["decode", "geometry"])
def test_handshake_end_to_end_with_real_qr_codes(reader):
    """With OpenCV decoding the receiver's camera-resolution crop, and with the decoder's
    fitted envelope (the analytic mode's default)."""
    genome = Genome("robot_1", "approach", tuple(float(v) for v in HAND_GENES))
    mate = Mate(HAND_GENES, roles=[Mate.RECEIVER, Mate.SENDER], payload=encode(genome))
    steps, w = _run(mate, 6000, reader)
    assert mate.completed.all() and steps < 6000  # measured: about 9 s
    assert mate.received[0] == genome and mate.rejected[0] == 0 and mate.tries[1] == 0
    assert np.abs(w.x[:, 2]).max() < math.radians(20)  # both stayed up


def test_a_corrupted_genome_is_rejected_and_the_sender_retries_then_gives_up():
    good = json.loads(encode(Genome("robot_1", "approach", (1.0, 2.0))))
    good["theta"][0] = 9.0  # the checksum no longer matches
    mate = Mate(
        HAND_GENES, roles=[Mate.RECEIVER, Mate.SENDER], payload=json.dumps(good), qr_timeout_s=2.0, backoff_s=0.5, retries=1
    )
    steps, _ = _run(mate, 6000)
    assert mate.rejected[0] > 0 and mate.received[0] is None and not mate.completed[0]
    assert mate.failed[1] and mate.tries[1] == 2 and not mate.completed[1]


def test_receiver_rejects_bad_payloads_without_crashing():
    mate = Mate(HAND_GENES, roles=[Mate.RECEIVER] * 4)
    mate.reset(4)
    obs = np.zeros((4, len(OBSERVATION_NAMES)), dtype=np.float32)
    bad = ['{"v": 1, "id": "a", "layer": "b", "theta": [NaN], "crc": 0}', "x" * 5000, "not json", None]
    cmd = mate.act(obs, Command.idle(4), bad)
    assert mate.rejected.tolist() == [1, 1, 1, 0] and mate.received.tolist() == [None] * 4
    assert cmd.screen.tolist() == [1, 1, 1, 1]  # still showing the heart


def test_roles_are_checked_and_an_adopted_genomes_payload_survives_a_reset():
    with pytest.raises(ValueError, match=r"mate roles are 1 \(sender\) or 0 \(receiver\), got 'receiver'"):
        Mate(HAND_GENES, roles=["receiver", Mate.SENDER])
    with pytest.raises(ValueError, match="one value per robot: got 3 for 2 robots"):
        Mate(HAND_GENES, roles=[Mate.RECEIVER, Mate.SENDER], payload=["a", "b", "c"]).reset(2)
    mate = Mate(HAND_GENES, roles=[Mate.SENDER, Mate.RECEIVER], payload=["a", "b"])
    mate.reset(2)
    assert mate.roles.dtype.kind == "i" and mate.roles.tolist() == [1, 0]
    mate.payload[0] = "a, adopted"  # the population writes the code of a genome adopted
    mate.reset(2)
    assert mate.payload.tolist() == ["a, adopted", "b"]
