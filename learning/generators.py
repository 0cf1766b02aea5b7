"""Exact save and restore of a ``numpy.random.Generator``, as JSON-able data.

``bit_generator.state`` alone is not enough: :meth:`numpy.random.Generator.spawn` draws
its children from the bit generator's ``SeedSequence`` (entropy, spawn key, pool size and
how many children it has spawned), which the state leaves out. A restored generator
without it would draw the same numbers but spawn other children, and every episode
generator of a resumed run would differ.
"""

from __future__ import annotations

import numpy as np

__all__ = ["generator_to_dict", "generator_from_dict", "check_seed_seq"]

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


def check_seed_seq(seq) -> None:
    """ValueError unless ``seq`` is a seed sequence :func:`generator_to_dict` could have
    written (bounded: entropy and keys below 2**128, pool sizes 4..64, at most 64 keys)."""
    if seq is None:
        return

    def word(v, what):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**128:
            raise ValueError(f"seed_seq.{what} must be an integer in [0, 2**128), got {str(v)[:40]}")

    if not isinstance(seq, dict) or set(seq) != {"entropy", "spawn_key", "pool_size", "n_children_spawned"}:
        raise ValueError("seed_seq must hold exactly entropy, spawn_key, pool_size and n_children_spawned")
    entropy = seq["entropy"]
    for v in entropy if isinstance(entropy, list) and 0 < len(entropy) <= 64 else [entropy]:
        word(v, "entropy")
    keys = seq["spawn_key"]
    if not isinstance(keys, list) or len(keys) > 64:
        raise ValueError("seed_seq.spawn_key must be a list of at most 64 integers")
    for v in keys:
        word(v, "spawn_key")
    pool, spawned = seq["pool_size"], seq["n_children_spawned"]
    if isinstance(pool, bool) or not isinstance(pool, int) or not 4 <= pool <= 64:
        raise ValueError(f"seed_seq.pool_size must be an integer in [4, 64], got {str(pool)[:40]}")
    if isinstance(spawned, bool) or not isinstance(spawned, int) or not 0 <= spawned < 2**63:
        raise ValueError(f"seed_seq.n_children_spawned must be a non-negative integer, got {str(spawned)[:40]}")


def generator_from_dict(data: dict) -> np.random.Generator:
    """The generator :func:`generator_to_dict` saved; ValueError on malformed data."""
    try:
        state, seq = data["state"], data["seed_seq"]
        check_seed_seq(seq)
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
