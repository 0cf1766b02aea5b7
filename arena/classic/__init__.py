r"""The chapter-3 benchmarks (thesis §3.3.2, Appendix): single bodies, no arena. Each
file holds one benchmark's batched task (:class:`arena.task.Task`) and its gymnasium
environment, which steps the task's own ``step`` and ``reward`` with a batch of one, so
a policy trained on the environment and one learned with :mod:`learning` on the task see
the same problem:

* :mod:`arena.classic.pendulum`: pendulum swing-up with limited torque (256 RBF weights);
* :mod:`arena.classic.cartpole`: cart-pole balancing with dynamics noise (4 gains);
* :mod:`arena.classic.balancer`: the balancer standing up from its bumper (7 parameters).

Reward (3.13) for every benchmark: ``r_t = exp(-x_t' Q x_t - u_t' R u_t)``, summed over
the episode (at most T); after a terminal state the remaining steps earn 0.

This package imports neither pymunk nor the arena's world or cameras.
"""

import gymnasium as gym

from arena.classic.balancer import BalancerStandUp, BalancerStandUpEnv
from arena.classic.cartpole import CartPole, CartPoleEnv
from arena.classic.pendulum import PendulumSwingUp, PendulumSwingUpEnv

__all__ = [
    "TASKS",
    "ENVS",
    "register_envs",
    "PendulumSwingUp",
    "PendulumSwingUpEnv",
    "CartPole",
    "CartPoleEnv",
    "BalancerStandUp",
    "BalancerStandUpEnv",
]

#: The classic part of ``arena.TASKS``: task name -> task class.
TASKS = {cls.name: cls for cls in (PendulumSwingUp, CartPole, BalancerStandUp)}

#: gymnasium id -> environment class.
ENVS = {
    "phonebots/PendulumSwingUp-v0": PendulumSwingUpEnv,
    "phonebots/CartPole-v0": CartPoleEnv,
    "phonebots/BalancerStandUp-v0": BalancerStandUpEnv,
}


def register_envs() -> None:
    """Register :data:`ENVS` with gymnasium (done on ``import arena``; idempotent)."""
    for env_id, cls in ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{cls.__module__}:{cls.__name__}")
