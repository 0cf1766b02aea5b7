"""Independent runs of a strategy on a problem, stepped in lockstep as one batch.

:func:`independent_runs` makes ``n_runs`` strategies from one seed (run ``r`` gets the
``r``-th child of ``numpy.random.SeedSequence(seed)``), and at every iteration asks
each for its population, evaluates all populations as one batch of episodes on the
executor, and tells each its returns. Each episode draws its randomness from a child
of its own run's strategy generator, so a run's trajectory is the same whether it runs
alone, in lockstep with others, or on any executor.

The problem is any object with ``episodes(thetas, rngs) -> returns`` (and, for the
``success`` column, ``successes(thetas) -> bool array``); ``learning`` knows nothing
else about it.

Per iteration and run the record holds: ``episodes`` (cumulative), ``return_mean``,
``return_std`` (of the batch), ``eval_return`` (one episode of the distribution's mean,
from the run's own evaluation generator), ``success`` (the problem's criterion on the
mean), ``discarded`` (samples with zero weight in the update) and ``degenerate``.

Resume: ``checkpoint(state)`` is called after every iteration with the whole search as
JSON-able data (every strategy's :meth:`~learning.base.Strategy.to_dict` with its
generator's seed sequence, the evaluation generators, the episode counts and the
records so far); ``resume=state`` continues from it, and the records it returns are
the ones an uninterrupted call gives, bit for bit. Strategies that cannot save their
state (CMA-ES, whose state lives in pycma's objects) are never
checkpointed (their ``to_dict`` raises NotImplementedError), so such a run restarts
from its beginning.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from learning.base import Strategy
from learning.executors import InProcess, evaluate_batch
from learning.generators import generator_from_dict, generator_to_dict

__all__ = ["independent_runs"]


def independent_runs(
    make_strategy: Callable[[int, np.random.Generator, np.random.Generator], object],
    problem,
    n_runs: int,
    iterations: int,
    seed: int = 0,
    executor=None,
    n_starts: int = 1,
    progress=None,
    keep_returns: bool = False,
    checkpoint: Callable[[dict], None] | None = None,
    resume: dict | None = None,
) -> list[dict]:
    """Run ``n_runs`` independent searches for ``iterations`` updates; returns records.

    ``make_strategy(run, init_rng, rng)`` builds run ``run``'s strategy: ``init_rng`` is
    the run's generator for its initialization (e.g. a random initial mean), ``rng`` the
    one to hand the strategy as its ``seed`` (it also seeds the episodes). With
    ``keep_returns`` each record also holds the batch's returns (``returns``). Every
    record holds the run's distribution mean after that iteration (``mean``).
    ``progress(1, info)`` is called after each iteration with the episodes so far and the
    batch's best and mean return.
    """
    executor = executor or InProcess()
    seqs = np.random.SeedSequence(seed).spawn(n_runs)
    strategies, eval_rngs = [], []
    for r, ss in enumerate(seqs):
        init_ss, strat_ss, eval_ss = ss.spawn(3)
        strategies.append(make_strategy(r, np.random.Generator(np.random.PCG64(init_ss)), np.random.Generator(np.random.PCG64(strat_ss))))
        eval_rngs.append(np.random.Generator(np.random.PCG64(eval_ss)))
    episodes = np.zeros(n_runs, dtype=int)
    records: list[dict] = []
    first = 0
    if resume is not None:
        first, records, episodes, strategies, eval_rngs = _restore(resume, n_runs, iterations)
    for it in range(first, iterations + 1):
        means = np.array([s.mean for s in strategies])
        eval_ret = evaluate_batch(executor, problem, means, [g.spawn(1)[0] for g in eval_rngs])
        success = problem.successes(means) if hasattr(problem, "successes") else np.zeros(n_runs, dtype=bool)
        if it > 0:
            for r in range(n_runs):
                records[-n_runs + r].update(eval_return=float(eval_ret[r]), success=bool(success[r]), mean=means[r].tolist())
        else:
            for r in range(n_runs):
                records.append({"run": r, "iteration": 0, "episodes": 0, "return_mean": None, "return_std": None, "eval_return": float(eval_ret[r]), "success": bool(success[r]), "discarded": 0, "degenerate": "", "mean": means[r].tolist()})
        if it == iterations:
            break
        batches = [s.ask() for s in strategies]
        sizes = [len(b) for b in batches]
        thetas = np.vstack(batches)
        rngs = [child for s, n in zip(strategies, sizes) for child in s.rng.spawn(n * n_starts)]
        rep = np.repeat(thetas, n_starts, axis=0)
        returns = evaluate_batch(executor, problem, rep, rngs).reshape(len(thetas), n_starts).mean(axis=1)
        start = 0
        for r, (s, n) in enumerate(zip(strategies, sizes)):
            R = returns[start : start + n]
            info = s.tell(batches[r], R)
            start += n
            episodes[r] += n * n_starts
            records.append(
                {
                    "run": r,
                    "iteration": it + 1,
                    "episodes": int(episodes[r]),
                    "return_mean": float(np.mean(R)),
                    "return_std": float(np.std(R)),
                    "eval_return": None,
                    "success": False,
                    "discarded": int(info.get("discarded", 0)),
                    "degenerate": info.get("degenerate", ""),
                    **({"returns": R.tolist()} if keep_returns else {}),
                }
            )
        if progress:
            progress(1, {"episodes": int(episodes.sum()), "best": float(returns.max()), "mean": float(returns.mean())})
        if checkpoint is not None:
            try:
                saved = [s.to_dict() for s in strategies]
            except NotImplementedError:  # a strategy that cannot save its state
                checkpoint = None
            else:
                checkpoint(
                    {
                        "next_iteration": it + 1,
                        "records": records,
                        "episodes": episodes.tolist(),
                        "strategies": saved,
                        "eval_rngs": [generator_to_dict(g) for g in eval_rngs],
                    }
                )
    return records


def _restore(state: dict, n_runs: int, iterations: int):
    """The loop's variables from a checkpoint (ValueError when it does not fit)."""
    try:
        first = state["next_iteration"]
        if isinstance(first, bool) or not isinstance(first, int) or not 1 <= first <= iterations:
            raise ValueError(f"next_iteration must be an integer in [1, {iterations}], got {first!r}")
        if len(state["strategies"]) != n_runs or len(state["eval_rngs"]) != n_runs or len(state["episodes"]) != n_runs:
            raise ValueError(f"the checkpoint holds another number of runs than {n_runs}")
        strategies = [Strategy.from_dict(saved) for saved in state["strategies"]]
        eval_rngs = [generator_from_dict(g) for g in state["eval_rngs"]]
        records = list(state["records"])
        episodes = np.array(state["episodes"], dtype=int)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"not a checkpoint of independent runs: {exc!r}") from None
    return first, records, episodes, strategies, eval_rngs
