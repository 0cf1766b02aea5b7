"""Exact save and restore of a ``numpy.random.Generator``, as JSON-able data.

``bit_generator.state`` alone is not enough: :meth:`numpy.random.Generator.spawn` draws
its children from the bit generator's ``SeedSequence`` (entropy, spawn key, pool size and
how many children it has spawned), which the state leaves out. A restored generator
without it would draw the same numbers but spawn other children, and every episode
generator of a resumed run would differ.
"""

from __future__ import annotations

import numpy as np

__all__ = ["generator_to_dict", "generator_from_dict"]

_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")


def generator_to_dict(g: np.random.Generator) -> dict:
    bg = g.bit_generator
    ss = bg.seed_seq
    seq = None
    if isinstance(ss, np.random.SeedSequence):
        entropy = ss.entropy
        seq = {
            "entropy": [int(e) for e in entropy] if isinstance(entropy, (list, tuple, np.ndarray)) else int(entropy),
            "spawn_key": [int(k) for k in ss.spawn_key],
            "pool_size": int(ss.pool_size),
            "n_children_spawned": int(ss.n_children_spawned),
        }
    return {"state": bg.state, "seed_seq": seq}


def generator_from_dict(data: dict) -> np.random.Generator:
    """The generator :func:`generator_to_dict` saved; ValueError on malformed data."""
    try:
        state, seq = data["state"], data["seed_seq"]
        name = state["bit_generator"]
        if name not in _BIT_GENERATORS:
            raise ValueError(f"unknown bit generator {name!r}")
        if seq is None:
            bg = getattr(np.random, name)()
        else:
            ss = np.random.SeedSequence(
                seq["entropy"],
                spawn_key=tuple(seq["spawn_key"]),
                pool_size=seq["pool_size"],
                n_children_spawned=seq["n_children_spawned"],
            )
            bg = getattr(np.random, name)(ss)
        bg.state = state
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"not a saved generator: {exc}") from None
    return np.random.Generator(bg)
