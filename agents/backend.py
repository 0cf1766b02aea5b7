"""The one switch between the compiled fast paths and their numpy specifications.

Every kernel in phonebots has a readable numpy version, which is its specification, and
may have a compiled one, tested against it. Which one runs is chosen in one place:

* ``PHONEBOTS_BACKEND`` in the environment: ``auto`` (default: compiled where the
  kernels are available, else numpy, said once), ``compiled`` (fail loudly when a
  kernel is unavailable) or ``numpy``;
* :func:`use` inside a process, e.g. in a test that compares both paths::

      with backend.use("numpy"):
          world = World(cfg, rng)        # built and stepped by the numpy lines

The choice is read when an object is built (a :class:`arena.world.World`, a
:class:`agents.model.BalancerModel`) or when a stateless kernel is called, so an object
keeps the backend it was built with.
"""

from __future__ import annotations

import contextlib
import os
import warnings

__all__ = ["CHOICES", "requested", "use", "compiled_allowed", "unavailable"]

CHOICES = ("auto", "compiled", "numpy")

_STACK: list[str] = []
_SAID: set[str] = set()


def _check(choice, where: str) -> str:
    value = str(choice).strip().lower()
    if value not in CHOICES:
        raise ValueError(f"{where} must be one of {', '.join(CHOICES)}, got {choice!r:.40}")
    return value


def requested() -> str:
    """The backend asked for now: the innermost :func:`use`, else ``$PHONEBOTS_BACKEND``."""
    if _STACK:
        return _STACK[-1]
    return _check(os.environ.get("PHONEBOTS_BACKEND", "auto") or "auto", "PHONEBOTS_BACKEND")


@contextlib.contextmanager
def use(choice: str):
    """Run the enclosed code with ``choice`` (``auto``, ``compiled`` or ``numpy``)."""
    _STACK.append(_check(choice, "backend"))
    try:
        yield
    finally:
        _STACK.pop()


def compiled_allowed() -> bool:
    """Whether a compiled kernel may run now (not under ``numpy``)."""
    return requested() != "numpy"


def unavailable(what: str, reason: str) -> None:
    """A compiled ``what`` could not be had: an error under ``compiled``, else the numpy
    path runs and this is said once per process and kernel."""
    if requested() == "compiled":
        raise RuntimeError(f"phonebots: compiled {what} unavailable ({reason}) and PHONEBOTS_BACKEND=compiled")
    if what not in _SAID:
        _SAID.add(what)
        warnings.warn(f"phonebots: compiled {what} unavailable ({reason}); using numpy", stacklevel=3)
