"""Policy search: the EPHE family and its peers, one ask/tell API (thesis ch. 3).

Depends on no other phonebots package: a strategy sees a problem only as "evaluate
these parameter vectors, get returns". Strategies maximize returns::

    from learning import EPHE
    es = EPHE(mean0, sigma0, weighting="ab-mean", popsize=20, seed=0)
    while not es.stop():
        thetas = es.ask()
        es.tell(thetas, evaluate(thetas))

Available: :class:`EPHE` (weightings ``none``, ``k-elite``, ``ab-mean``, ``ab-std``,
``fixed``, ``cmaes-rank``, ``reps``; sample reuse), :class:`PGPE`, :class:`NES`,
:class:`FEM`, :class:`FiniteDifference`, :class:`PoWER`, :class:`CEM` and
:class:`CMAES` (pycma, optional). ``Strategy.load(path)`` restores any saved strategy.

The registries: :data:`STRATEGIES` (name -> class, as scenario files name them) and
:data:`WEIGHTINGS` (name -> EPHE weighting). Each strategy's hyperparameters are its
``Options`` model (:mod:`learning.options`): the constructor's keyword options, with
their types, defaults and bounds declared there once.
"""

from learning.base import STRATEGIES, Strategy
from learning.cem import CEM
from learning.cmaes import CMAES
from learning.ephe import EPHE
from learning.fd import FiniteDifference
from learning.fem import FEM
from learning.nes import NES
from learning.pgpe import PGPE
from learning.power import PoWER
from learning.weightings import WEIGHTINGS, weights

__all__ = [
    "STRATEGIES",
    "Strategy",
    "EPHE",
    "PGPE",
    "NES",
    "FEM",
    "FiniteDifference",
    "PoWER",
    "CEM",
    "CMAES",
    "WEIGHTINGS",
    "weights",
]
