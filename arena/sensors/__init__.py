"""The robots' sensors in the arena: what each robot's phone camera sees and observes.

:mod:`arena.sensors.camera` the camera model (parameters, poses, frustum, projection)
and the :class:`~arena.sensors.camera.Camera` sensor of one world, which holds the
views' caches; :mod:`arena.sensors.scene` what it can see (static scene, robots' parts,
palette); :mod:`arena.sensors.render` the pixel renderer; :mod:`arena.sensors.blobs` the
colour-blob features (analytic and from rendered frames); :mod:`arena.sensors.qr` QR
geometry, candidates and reading; :mod:`arena.sensors._geometry` the bindings of the C
kernels (``kernels/geometry.c``) with their numpy specification;
:mod:`arena.sensors.observer` the observation vector of every robot.
"""
