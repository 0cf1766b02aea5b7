r"""The plumbing of a :class:`arena.world.World`'s step, apart from what the step means.

The world's state is plain numpy arrays on the world (``x``, ``wheel_rates``,
``motor_w``, ``charging``, ``stands``, ``contact``, ``diverged``, the batteries' energy
and alive flags, ``screens``, ``payloads``, ``room``...) and its laws are the world's
own numpy lines (:meth:`World.advance`, :meth:`World._contacts`). What only makes the
step fast lives here, in one :class:`WorldBackend` per world, made when the world is
built and chosen then, once, by the switch :mod:`agents.backend`:

``lib``
    The compiled bookkeeping (``arena/kernels/world_step.c``, :func:`_step_lib`), or
    None: the world steps with its numpy lines (under ``numpy``, without a compiler, or
    when the model kernel itself runs in numpy). The observer's readouts take the same
    path as the world they read (:class:`arena.sensors.observer.Observer`).
The model kernel
    The closed loop of the world's period function and the model's motor step (the
    motors inside the RK4 stages, :mod:`agents.model`), bound once to its input
    buffers (:meth:`run_model`).
pymunk's body records
    The map from pymunk's native body order to robot indices and the record buffers
    (:meth:`bind_bodies`, after every change of the space's bodies), exchanged through
    pymunk's batch iterators called directly (:class:`BodyIO`).
The compiled step (:meth:`advance`)
    Two calls of the kernel library around pymunk's step, with their constant arguments
    packed once; a step's output arrays are rows of chunks allocated every ``_CHUNK``
    steps, so arrays handed out earlier are never overwritten. The data addresses of the
    state arrays are remembered (:attr:`address`, :meth:`state_addresses`), as is that
    of :attr:`command_buffer`, where the environment parses a step's motor commands.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pymunk.batch as pmb

from agents.model import motor_parameter_row
from arena.sensors._geometry import Addresses

__all__ = ["WorldBackend", "BodyIO"]


_FIELDS = pmb.BodyFields.ANGLE | pmb.BodyFields.POSITION | pmb.BodyFields.VELOCITY | pmb.BodyFields.ANGULAR_VELOCITY


def _step_lib():
    """The compiled bookkeeping of :meth:`World.step` and the observation readout of
    :class:`arena.sensors.observer.Observer` (``arena/kernels/world_step.c``; None where it
    was not built, or with ``PHONEBOTS_BACKEND=numpy``: then numpy does the same)."""
    from agents import _compiled

    return _compiled.kernel_library(Path(__file__).parent / "kernels", "world_step", "world step")


class BodyIO:
    """pymunk's batched body records in and out of one space: ``put()`` writes the records
    of ``source`` (a float64 array, pymunk's native body order) to the bodies, ``take()``
    copies the bodies' records into ``target``. Through ``pymunk.batch``, or, when
    pymunk's cffi internals are as pymunk 7 lays them out, through the same C iterator
    functions called directly (the batch functions' Python wrapping costs 2 µs a call;
    tested to give the same records)."""

    def __init__(self, space, source: np.ndarray, target: np.ndarray, direct: bool = True) -> None:
        self.space, self.source, self.target = space, source, target
        self._in = pmb.Buffer()
        self._in.set_float_buf(source.reshape(-1))
        self._out = pmb.Buffer()
        self._target_bytes = memoryview(target).cast("B")
        self.direct = False
        if direct:
            try:
                from pymunk._chipmunk_cffi import ffi, lib

                put, take = ffi.new("pmBatchedData *"), ffi.new("pmBatchedData *")
                for data, buf in ((put, self._in), (take, self._out)):
                    data.fields = _FIELDS.value
                    data.floatArray, data.intArray = buf._float_arr, buf._int_arr
                self._fns = (
                    lib.cpSpaceEachBody,
                    space._space,
                    ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched"),
                    ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched"),
                    put,
                    take,
                    ffi,
                )
                self.direct = True
            except (ImportError, AttributeError, TypeError, KeyError):  # another pymunk layout
                self.direct = False

    def put(self) -> None:
        if self.direct:
            each, sp, f_set, _, put, _, _ = self._fns
            arr = self._in._float_arr
            num, arr.num = arr.num, 0
            each(sp, f_set, put)
            arr.num = num
        else:
            pmb.set_space_bodies(self.space, _FIELDS, self._in)

    def take(self) -> None:
        if self.direct:
            each, sp, _, f_get, _, take, ffi = self._fns
            arr = self._out._float_arr
            arr.num = 0
            each(sp, f_get, take)
            ffi.memmove(self.target, arr.arr, 8 * min(arr.num, self.target.size))
        else:
            self._out.clear()
            pmb.get_space_bodies(self.space, _FIELDS, self._out)
            got = self._out.float_buf()
            self._target_bytes[: len(got)] = got


class _StateAddresses(Addresses):
    """:class:`Addresses` that knows the state arrays the last compiled step wrote
    (:meth:`WorldBackend.state_addresses`)."""

    _ROLES = {"x": 0, "wheel_rates": 1, "energy": 2, "charging": 3, "alive": 4}

    def __init__(self, backend: WorldBackend) -> None:
        super().__init__()
        self._backend = backend

    def __call__(self, role: str, arr, dtype, writable: bool = False) -> int:
        hit = self._memo.get(role)
        if hit is not None and hit[0] is arr:
            return hit[2]
        st = self._backend._state
        k = self._ROLES.get(role)
        if st is not None and k is not None and st[k] is arr:
            return st[5][k]
        return super().__call__(role, arr, dtype, writable)


class WorldBackend:
    """The plumbing of one world's step (see the module docstring). ``period`` is the
    world's period function for ``BalancerModel.closed_loop``; ``constants`` the reals
    of the contact, charging and stand-up rules: wheel radius (m), ``b / 2r``, plate
    radius (m), the upright limit (rad) and the stand-up limits (rad, rad/s)."""

    #: steps whose output arrays are carved from one allocation per field
    _CHUNK = 16

    def __init__(self, world, period, constants: tuple) -> None:
        cfg = world.config
        n = world.n
        self.world = world
        self._constants = tuple(float(v) for v in constants)
        #: where the environment parses the motor commands of a step (n, 2)
        self.command_buffer = np.zeros((n, 2))
        self._command_ptr = self.command_buffer.ctypes.data
        self._no_theta = np.zeros((n, 1))
        self._inputs = np.zeros((n, 1, 3))
        self._x_in = np.zeros((n, 8))
        self._e_in = np.zeros((n, 1))
        self._p_row = np.ascontiguousarray(motor_parameter_row(cfg.robot, cfg.motor))
        self._run_kernel = world.model.loop_backend(period, "motor_step").bind_loop(
            self._x_in, self._e_in, self._no_theta, self._inputs, self._p_row, cfg.dt_s / cfg.substeps, cfg.substeps
        )
        self._inv_dt = 1.0 / cfg.dt_s
        lib = _step_lib()
        #: data addresses of the world's arrays for the compiled calls (camera kernels too)
        self.address = _StateAddresses(self)
        c_loop = getattr(self._run_kernel, "c_loop", None)
        if c_loop is None:  # a numpy model kernel: the world's bookkeeping goes numpy too
            lib = None
        else:
            self._loop = c_loop
            self._memory_ptr = int(c_loop[3][8])
        #: the compiled bookkeeping and readouts (``world_step.c``), or None for numpy
        self.lib = lib
        self._chunk, self._chunk_next, self._const_for, self._state = None, self._CHUNK, (None, None), None

    # -- the model kernel ----------------------------------------------------------
    def run_model(self, commands, charging, x, energy_j):
        """The model kernel over one period for every robot (arrays of fixed shape), from
        the commands (n, 2), the charging flags, the states ``x`` (n, 8) and the energies
        (J): ``(returns, states, memory, rejected)`` of ``BalancerModel.closed_loop``."""
        inputs = self._inputs
        inputs[:, 0, :2] = commands
        inputs[:, 0, 2] = charging
        self._x_in[:] = x
        self._e_in[:, 0] = energy_j
        ret, states, _, memory, rejected = self._run_kernel()
        return ret, states, memory, rejected

    # -- pymunk's body records -----------------------------------------------------
    def bind_bodies(self, space, bodies: list) -> None:
        """Map pymunk's native body order in ``space`` to robot indices (``bodies[i]`` is
        robot ``i``'s body); call it whenever the space's bodies change."""
        buf = pmb.Buffer()
        pmb.get_space_bodies(space, pmb.BodyFields.BODY_ID | _FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        records = np.frombuffer(buf.float_buf(), dtype=float).reshape(len(ids), 6)
        where = {b.id: i for i, b in enumerate(bodies)}
        robots = np.array([int(k) in where for k in ids], dtype=bool)
        # pymunk iterates the dynamic bodies first, then the static body; a batched set
        # writes every body in that order, so the static body's own record is kept
        if not np.all(robots[: robots.sum()]):
            raise RuntimeError("pymunk's body order changed: robots are expected before static bodies")
        order = np.array([where[int(k)] for k in ids[robots]], dtype=int)
        nb = len(order)
        #: the batched record buffer: robots first, then the static body's own record
        self.body_records = np.empty((len(ids), 6))
        self.body_records[robots.sum() :] = records[~robots]
        #: pymunk's records of a step are copied here
        self.body_got = np.empty(self.body_records.size)
        self._pm_got_ptr = self.body_got.ctypes.data
        self._io = BodyIO(space, self.body_records, self.body_got)
        self._pose_cols = np.array([4, 6, 7])
        self._identity = nb == self.world.n and np.array_equal(order, np.arange(self.world.n))
        #: the robot index of each living robot's body record, in pymunk's order
        self.rows = np.ascontiguousarray(order, dtype=np.int64)
        self._order_ptr = self.rows.ctypes.data
        #: the living robots' records to write (heading, p_x, p_y, v_x, v_y, w) and those read
        self.records, self.got = self.body_records[:nb], self.body_got.reshape(-1, 6)[:nb]
        self._const_for = (None, None)  # the packed constants need the new order and buffers
        self._pm_ptr = self.body_records.ctypes.data

    def poses(self, x: np.ndarray) -> np.ndarray:
        """The heading and position ``(psi, p_x, p_y)`` of states ``x`` (n, 8) per record."""
        if self._identity:
            return x[:, self._pose_cols]
        return x[self.rows[:, None], self._pose_cols]

    def set_poses(self, x: np.ndarray, poses: np.ndarray) -> None:
        """Write ``(psi, p_x, p_y)`` per record into states ``x`` (n, 8)."""
        if self._identity:
            x[:, 4], x[:, 6:8] = poses[:, 0], poses[:, 1:3]
        else:
            x[self.rows[:, None], self._pose_cols] = poses

    def put_records(self) -> None:
        """Write :attr:`records` to the space's bodies."""
        self._io.put()

    def take_records(self) -> np.ndarray:
        """The bodies' records now, one row per record (:attr:`got`)."""
        self._io.take()
        return self.got

    # -- the compiled step ---------------------------------------------------------
    def advance(self, commands):
        """One period of the living robots in two compiled calls around pymunk's step:
        the kernel's inputs, the kernel and the bookkeeping before pymunk in the first,
        the contacts, encoders, batteries, charging and the stand-up predicate in the
        second; the numpy lines of :meth:`World.advance` are the same computation (tested
        bit for bit). Returns fresh arrays ``(x, motor_w, wheel_rates, energy_j, flags,
        deaths)``, ``flags`` being the rows alive, died, charging and stands."""
        w = self.world
        lib, n, addr = self.lib, w.n, self.address
        if commands is self.command_buffer:
            p_cmd = self._command_ptr
        else:
            if not (isinstance(commands, np.ndarray) and commands.shape == (n, 2)):
                commands = np.broadcast_to(np.asarray(commands, dtype=float), (n, 2))
            p_cmd = addr("commands", commands, float)
        if self._const_for[0] is not w.diverged or self._const_for[1] is not w.contact:
            self._pack_constants()
        I, D = self._const_ptrs
        p_x, _, p_energy, p_charging, p_alive = self.state_addresses()
        x, motor_w, energy, rates, flags, (px, pm, pe, pr, pflags) = self._outputs()
        if lib.pb_world_before(I, D, p_cmd, p_charging, p_x, p_energy, p_alive, px, pm, pflags):
            raise RuntimeError("compiled closed loop failed")
        io = self._io
        io.put()
        w.space.step(w.config.dt_s)
        io.take()
        deaths = lib.pb_world_after(
            I, D, px, pr, p_energy, pflags, pe, pflags + n, pflags + 2 * n, pflags + 3 * n, len(w.chargers),
            addr("chargers", w.chargers, float),
        )  # fmt: skip
        alive, died, charging, stands = flags
        # the very objects handed out, so that state_addresses knows them while the world keeps them
        self._state = (x, rates, energy, charging, alive, (px, pr, pe, pflags + 2 * n, pflags))
        return x, motor_w, rates, energy, (alive, died, charging, stands), deaths

    def commands_finite(self) -> bool:
        """Whether every value in :attr:`command_buffer` is finite."""
        if self.lib is not None:
            return bool(self.lib.pb_all_finite(2 * self.world.n, self._command_ptr))
        return bool(np.isfinite(self.command_buffer).all())

    def state_addresses(self) -> tuple[int, int, int, int, int]:
        """Data addresses of the world's ``x``, ``wheel_rates``, the batteries' energy,
        ``charging`` and ``alive``: those the last compiled step wrote while the arrays
        are still the same objects, else looked up (and copied to C-contiguous arrays if
        needed)."""
        w, st = self.world, self._state
        bat = w.batteries
        if (
            st is not None
            and st[0] is w.x
            and st[1] is w.wheel_rates
            and st[2] is bat.energy_j
            and st[3] is w.charging
            and st[4] is bat.alive
        ):
            return st[5]
        a = self.address
        return (
            a("x", w.x, float),
            a("wheel_rates", w.wheel_rates, float),
            a("energy", bat.energy_j, float),
            a("charging", w.charging, np.bool_),
            a("alive", bat.alive, np.bool_),
        )

    def forget(self) -> None:
        """Drop what was remembered of the world's arrays (after they were replaced)."""
        self._state, self._const_for = None, (None, None)

    def _pack_constants(self) -> None:
        """The constant arguments of the compiled step (``I_*``, ``D_*`` in the C source)."""
        w = self.world
        loop, li, h, lp = self._loop
        ints = np.array(
            [w.n, len(self.rows), self._order_ptr, loop, li.ctypes.data, lp.ctypes.data,
             w.diverged.ctypes.data, w.contact.ctypes.data, self._pm_ptr, self._pm_got_ptr, self._memory_ptr],
            dtype=np.int64,
        )  # fmt: skip
        reals = np.array([h, self._inv_dt, *self._constants])
        self._const = (ints, reals)
        self._const_ptrs = (ints.ctypes.data, reals.ctypes.data)
        self._const_for = (w.diverged, w.contact)

    def _outputs(self):
        """Fresh arrays for one step (x (n, 8), motor power, energy, encoder rates (n, 2),
        flags (4, n): alive, died, charging, stands) and their addresses: rows of chunks
        allocated every ``_CHUNK`` steps."""
        k = self._chunk_next
        if k >= self._CHUNK:
            S, n = self._CHUNK, self.world.n
            arrays = (np.empty((S, n, 8)), np.empty((S, n)), np.empty((S, n)), np.empty((S, n, 2)))
            flags = np.empty((S, 4, n), dtype=bool)
            self._chunk = (*arrays, flags)
            bases = [(a.ctypes.data, a[0].nbytes) for a in self._chunk]
            self._chunk_ptrs = [tuple(b + j * s for b, s in bases) for j in range(S)]
            k = 0
        self._chunk_next = k + 1
        c = self._chunk
        return c[0][k], c[1][k], c[2][k], c[3][k], c[4][k], self._chunk_ptrs[k]
