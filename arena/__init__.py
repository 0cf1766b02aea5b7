"""Worlds: the chapter-3 single-body benchmarks, each a batched task and a gymnasium
environment (:mod:`arena.classic`, registered here as ``phonebots/...`` ids); the pymunk
arena of many balancers with chargers, batteries and cameras (:mod:`arena.world`,
:mod:`arena.sensors`) as a PettingZoo parallel environment (:func:`parallel_env`,
:class:`BalancerArena`) and a gymnasium one-robot wrapper (``phonebots/Arena-v0``); the
layer-learning tasks in that arena (:mod:`arena.layer_tasks`). All tasks share the
interface of :class:`arena.task.Task`; :data:`TASKS` names them.

The arena's names (and ``TASKS``, which holds its tasks) are imported on first use
(PEP 562), so :mod:`arena.classic` loads without pymunk.

Built on :mod:`agents` and :mod:`behaviours`.
"""

import functools
import importlib

import gymnasium as gym

from arena import classic

classic.register_envs()
if "phonebots/Arena-v0" not in gym.registry:
    gym.register(id="phonebots/Arena-v0", entry_point="arena.balancer_arena:SingleRobotEnv", max_episode_steps=None)

_NAMES = {name: "arena.balancer_arena" for name in ("BalancerArena", "SingleRobotEnv", "parallel_env")}

__all__ = ["TASKS", "BalancerArena", "SingleRobotEnv", "parallel_env"]


@functools.cache
def _tasks() -> dict:
    """The one registry of task names: the classic benchmarks, then the layer tasks."""
    from arena import layer_tasks

    return {**classic.TASKS, **layer_tasks.TASKS}


def __getattr__(name):
    if name == "TASKS":
        return _tasks()
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'arena' has no attribute {name!r}")
