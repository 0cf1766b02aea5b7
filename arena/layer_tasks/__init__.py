"""The layer-learning tasks (thesis §3.4.3, §4): each learns one behaviour layer of a
stack in the arena, the layers below it frozen, one file per task. Every episode of a
batch is one robot (and its partners) in its own room of one :class:`arena.world.World`.

* :mod:`arena.layer_tasks.base`: :class:`ArenaLayerTask` (the world, the episode loop,
  the recording), ``_PairTask`` (a learner and a fixed partner per room), the
  hand-tuned genes :data:`FROZEN_BALANCE` and :data:`HAND_GENES`, the approach reward;
* :mod:`arena.layer_tasks.standup`: stand up and balance (the balance layer);
* :mod:`arena.layer_tasks.forage`: find the charger (the forage layer);
* :mod:`arena.layer_tasks.approach`: approach a partner's figure (the approach layer);
* :mod:`arena.layer_tasks.mate`: the QR handshake with a receiver (the mate layer);
* :mod:`arena.layer_tasks.avoid`: reach the charger past dead robots without touching
  them (the avoid layer, on the range sensor).

A new layer's task is one new file here (a subclass of :class:`ArenaLayerTask` giving
``layer_class``, ``stack``, ``bundle_layers``, ``reward`` and ``successes``, and where
needed ``place``, ``screens``, ``final_ok``) and one line in :data:`TASKS`.
"""

from arena.layer_tasks.approach import Approach
from arena.layer_tasks.avoid import Avoid
from arena.layer_tasks.base import FROZEN_BALANCE, HAND_GENES, ArenaLayerTask
from arena.layer_tasks.forage import Forage
from arena.layer_tasks.mate import Mate
from arena.layer_tasks.standup import StandUp

__all__ = ["TASKS", "ArenaLayerTask", "StandUp", "Forage", "Approach", "Mate", "Avoid", "FROZEN_BALANCE", "HAND_GENES"]

#: The layer-learning part of ``arena.TASKS``: task name -> task class.
TASKS = {cls.name: cls for cls in (StandUp, Forage, Approach, Mate, Avoid)}
