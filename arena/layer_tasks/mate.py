"""The mating task: the sender's mate layer with a fixed receiver (thesis §4.3)."""

from __future__ import annotations

import numpy as np

from arena.layer_tasks.base import FROZEN_BALANCE, _approach_reward, _PairTask
from behaviours.genome import Genome, encode
from behaviours.layers import Balance, Stack
from behaviours.layers import Mate as MateLayer

__all__ = ["Mate"]


class Mate(_PairTask):
    """Mate with a fixed receiver (thesis §4.3): the sender's mate layer (the approach law
    to D = 3 dm on the receiver's heart, then the QR handshake) above a frozen balance
    layer; the receiver runs the mate layer's receiver role.

    Start: 1 m from the receiver, facing it (or turned 10 or 20 deg). Reward: the approach
    reward toward D = 3 (Z_D = 10, the thesis's invisible D) plus r_m = 2T/3 when the
    mating completes, which ends the episode. T = 3000 (15 s). Thesis initialization
    (as foraging stage one). Success: the mean policy completes from at least 3 of 4
    starts."""

    name = "mate"
    horizon = 3000
    read_qr = True
    starts = ((1.0, 0.0), (1.0, 10.0), (1.0, -20.0), (0.8, 20.0))

    @property
    def layer_class(self):
        return MateLayer

    def stack(self, thetas):
        n = len(thetas)
        params = np.repeat(thetas, 2, axis=0)
        roles = np.tile([MateLayer.SENDER, MateLayer.RECEIVER], n)
        payloads = [encode(Genome(f"robot_{j}", "mate", tuple(float(v) for v in thetas[j // 2]))) for j in range(2 * n)]
        self._mate = MateLayer(params, roles=roles, payload=payloads, angle_unit=self.angle_unit)
        return Stack([Balance(FROZEN_BALANCE), self._mate])

    def bundle_layers(self, theta):
        return [("balance", list(FROZEN_BALANCE), {}), ("mate", list(theta), {"angle_unit": self.angle_unit})]

    def reward(self, world, obs, stack):
        done = self._mate.completed[self.learners]
        return _approach_reward(obs, "red", 3.0, 10.0) + np.where(done, 2 * self.horizon / 3, 0.0), done

    def succeeded(self, out) -> np.ndarray:
        return out["done"]
