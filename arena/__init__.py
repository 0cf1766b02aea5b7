"""Worlds: the pymunk arena with chargers and cameras as a PettingZoo parallel env,
and the single-robot and classic benchmark tasks as gymnasium envs.

Built on :mod:`agents` (the yaw model :func:`agents.derive_balancer` with ``yaw=True``)
and :mod:`behaviours`; arrives with the arena issue.
"""
