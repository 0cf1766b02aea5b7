"""The robot's compiled kernels: C sources built into shared libraries by the package
build (``setup.py``; how, in :mod:`agents.kernels.compiler`), loaded by
:mod:`agents._compiled`.

* ``integrate.c`` / ``integrate.h``: batches, RK4 substeps split at the bumper, closed
  loops, and an interpreter of casadi's instruction list for the functions built at
  run time (hand-written);
* ``model_planar.c`` / ``model_yaw.c`` and their headers: the model's functions as
  casadi's code generator writes them (:mod:`agents.kernels.generate`; committed).

See ``docs/kernels.md``.
"""
