r"""The behaviour layers, one file each (pure Python: the phone imports them), and their
order of priority.

Each file holds a layer's spec (``SPEC``, a :class:`behaviours.contract.LayerSpec`: its
parameters with units and reference scales, ``eta0``/``sigma0``, options, survival,
sensors, thesis section) and its law (``Law``, a :class:`behaviours.contract.Law`, written
once for floats and arrays). :mod:`behaviours.stack` runs the laws on numpy arrays (the
simulator), :mod:`hw.runtime` on floats (the phone); neither names a layer.

:data:`ORDER` is the one list of layer names in the package, bottom (survival) to top:
balance < approach < mate < forage < avoid (hunger subsumes mating: the population's
stack; collision avoidance, the thesis's next layer (ch. 4.4, ch. 7), subsumes the goal
layers, but only while something is within its activation distance). Adding a layer is
adding its file here and its name to :data:`ORDER`, at its priority.
"""

from __future__ import annotations

import importlib
from types import MappingProxyType

__all__ = ["ORDER", "LAYERS", "LAWS", "load", "spec", "law"]

#: the layers' names in their order of priority, bottom (survival) to top; each is a
#: module of this package with ``SPEC`` and ``Law``
ORDER = ("balance", "approach", "mate", "forage", "avoid")



def load(order) -> tuple:
    """``(specs, laws)``: read-only maps name -> ``SPEC`` and name -> ``Law`` of the
    modules of this package named in ``order``, in that order; an ImportError names a
    module whose ``SPEC`` has another name or is not its ``Law``'s."""
    modules = [importlib.import_module(f"{__name__}.{name}") for name in order]
    for name, module in zip(order, modules):
        if module.SPEC.name != name or module.Law.spec is not module.SPEC:
            raise ImportError(f"behaviours/layers/{name}.py: its SPEC must be named {name!r} and be its Law's spec")
    return MappingProxyType({n: m.SPEC for n, m in zip(order, modules)}), MappingProxyType(
        {n: m.Law for n, m in zip(order, modules)}
    )


#: name -> spec, and name -> law class, in the order of priority
LAYERS, LAWS = load(ORDER)


def spec(name: str):
    """The spec of the layer ``name``; a KeyError naming the layers there are."""
    try:
        return LAYERS[name]
    except (KeyError, TypeError):
        raise KeyError(f"{name!r} is not a layer (layers: {', '.join(LAYERS)})") from None


def law(name: str):
    """The law class of the layer ``name``; a KeyError naming the layers there are."""
    return LAWS[spec(name).name]
