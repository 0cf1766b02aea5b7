"""Worlds: the chapter-3 benchmark tasks (batched, :mod:`arena.tasks`) and their
gymnasium environments (:mod:`arena.envs`, registered here as ``phonebots/...`` ids);
the pymunk arena with chargers and cameras as a PettingZoo parallel env arrives with the
arena issue.

Built on :mod:`agents` and :mod:`behaviours`.
"""

from arena.envs import register_envs
from arena.tasks import TASKS, BalancerStandUp, CartPole, PendulumSwingUp

register_envs()

__all__ = ["TASKS", "BalancerStandUp", "CartPole", "PendulumSwingUp", "register_envs"]
