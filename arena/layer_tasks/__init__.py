"""The layer-learning tasks (thesis §3.4.3, §4): each learns one behaviour layer of a
stack in the arena, the layers below it frozen, one file per task. Every episode of a
batch is one robot (and its partners) in its own room of one :class:`arena.world.World`.
Each task is a :class:`arena.scenario.Scenario`: its stack is data (``default_stack``,
or a scenario file's ``[stack]``), its episodes run through
:func:`arena.scenario.run_stack`.

* :mod:`arena.layer_tasks.base`: :class:`ArenaLayerTask` (the world, the episode's
  bookkeeping, the recording), ``_PairTask`` (a learner and a fixed partner per room),
  the approach reward;
* :mod:`arena.layer_tasks.standup`: stand up and balance (the balance layer);
* :mod:`arena.layer_tasks.forage`: find the charger (the forage layer);
* :mod:`arena.layer_tasks.approach`: approach a partner's figure (the approach layer);
* :mod:`arena.layer_tasks.mate`: the QR handshake with a receiver (the mate layer);
* :mod:`arena.layer_tasks.avoid`: reach the charger past dead robots without touching
  them (the avoid layer, on the range sensor).

A new layer's task is one new file here, a subclass of :class:`ArenaLayerTask` giving
``name``, ``horizon``, ``default_stack`` (the layers by contract name with their
parameters, and the learned one), ``reward(world, obs, stack) -> (reward, ended)`` and
``successes(thetas)``, and where needed ``place``, ``screens``, ``make_layer``,
``final_ok`` and the world's attributes (``vision``, ``n_chargers``, ...); and one line
in :data:`TASKS`.
"""

from arena.layer_tasks.approach import Approach
from arena.layer_tasks.avoid import Avoid
from arena.layer_tasks.base import ArenaLayerTask
from arena.layer_tasks.forage import Forage
from arena.layer_tasks.mate import Mate
from arena.layer_tasks.standup import StandUp

__all__ = ["TASKS", "ArenaLayerTask", "StandUp", "Forage", "Approach", "Mate", "Avoid"]

#: The layer-learning part of ``arena.TASKS``: task name -> task class.
TASKS = {cls.name: cls for cls in (StandUp, Forage, Approach, Mate, Avoid)}
