"""Worlds: the chapter-3 benchmark tasks (batched, :mod:`arena.tasks`) and their
gymnasium environments (:mod:`arena.envs`, registered here as ``phonebots/...`` ids);
the pymunk arena of many balancers with chargers, batteries and cameras
(:mod:`arena.world`, :mod:`arena.sensors`) as a PettingZoo parallel environment
(:func:`parallel_env`, :class:`BalancerArena`) and a gymnasium one-robot wrapper
(``phonebots/Arena-v0``).

Built on :mod:`agents` and :mod:`behaviours`.
"""

from arena.balancer_arena import BalancerArena, SingleRobotEnv, parallel_env
from arena.envs import register_envs
from arena.tasks import TASKS, BalancerStandUp, CartPole, PendulumSwingUp

register_envs()

__all__ = [
    "TASKS",
    "BalancerStandUp",
    "CartPole",
    "PendulumSwingUp",
    "register_envs",
    "BalancerArena",
    "SingleRobotEnv",
    "parallel_env",
]
