"""``BatchSystem``: B independent copies of one scene topology, advanced in one compiled call.

The copies share the topology of a template ``ParticleSystem`` (particle count, force flags,
spring end points, user field) and each has its own state ``Y`` ``(B, n, 2, d)``, time ``t``
``(B,)``, control ``ctrl`` ``(B, n, d)`` and, for domain randomisation, its own per-particle
parameters ``pp``, gravity ``g``, spring parameters ``sp_par``, vortices ``vort`` and planes
``planes`` (leading axis B, then the single-system layout of :mod:`sim.kernels.layout`).

Each copy is stepped by the single-system kernel, so results are bitwise identical to stepping
each copy alone and do not depend on the thread count. Copies take the flat kernels whatever
their size (the streamed kernels of large single scenes give the same result). A batch whose
step costs enough runs its copies in chunks on several threads (:mod:`sim.threads`); a cheap one
runs serially, as handing chunks to other threads costs tens of microseconds.
"""

from __future__ import annotations

import time
import types

import numpy as np
from numpy.typing import ArrayLike

from . import aligned
from . import scene_params as sp
from . import validate as ck
from .forces import MagneticField, Tornado
from .kernels.layout import M_YOSHIDA4, PP_DRAG, PP_M, PP_QB, SP_KD, SP_KS, SP_REST
from .kernels.specialise import Spec, kernels
from .system import (
    ADAPTIVE_METHODS,
    METHOD_CODES,
    METHODS,
    ParticleSystem,
    _check_dt,
    _masses,
    _particle_rows,
    _write_masses,
    check_friction,
)
from .threads import available_cores, pool

#: serial seconds of work per ``advance`` from which an automatic batch (``num_threads=None``)
#: takes several threads: waking the workers and handing out chunks costs ~20-50 us on this
#: 2-core machine, so a cheaper advance stays on the calling thread
PARALLEL_MIN_SECONDS = 150e-6
#: the cores this process may run on, read once (``sim.threads.available_cores``)
CORES = available_cores()
#: chunks per thread: small enough that a worker the OS is slow to schedule holds back little
CHUNKS_PER_THREAD = 4
#: an automatic batch that costs enough for threads times each advance, threaded or serial,
#: and takes the faster; once every this many advances it takes the other way, to notice when
#: the other cores have become busy or idle again
RECHECK_EVERY = 32

#: the integrators a batch (and an environment) can use: ``sim.METHODS`` minus the adaptive ones
FIXED_STEP_METHODS: tuple[str, ...] = tuple(m for m in METHODS if m not in ADAPTIVE_METHODS)


def chunk_bounds(num: int, threads: int) -> np.ndarray:
    """``(threads, k + 1)`` int64: row t holds the bounds of thread t's ``k`` chunks of the
    ``num`` copies, ``CHUNKS_PER_THREAD`` each (fewer if there are fewer copies), the rows
    contiguous in order (see ``advance_batch`` in ``sim.kernels.steps``)."""
    k = max(1, min(CHUNKS_PER_THREAD, num // threads))
    edges = [(c * num) // (threads * k) for c in range(threads * k + 1)]
    return np.array([edges[t * k:(t + 1) * k + 1] for t in range(threads)], dtype=np.int64)


class BatchSystem:
    """``num`` copies of ``template``'s scene, all starting from its state.

    :param template: the system whose scene (forces, planes) and state every copy starts from.
    :param num: number of copies B, an integer in [1, 2**31] (``sim.validate.MAX_COPIES``);
        copies that do not fit in memory raise ``MemoryError`` naming ``num``.
    :param num_threads: threads that step the copies, an integer >= 1 (1: serial), or ``None``
        (the default) for automatic: serial until an advance is measured to cost at least
        ``PARALLEL_MIN_SECONDS``, then as many threads as the process has cores (at most one
        per copy) while those advances time faster than serial ones (not when the other cores
        are busy; see ``threads_for``). The threads are Python threads over GIL-free kernels
        (``sim.threads``), not numba's OpenMP pool, whose start would reset the thread count of
        every OpenMP user in the process (torch's included). Results do not depend on it.

    The per-copy arrays (``Y``, ``t``, ``ctrl``, ``pp``, ``g``, ``sp_par``, ``vort``, ``planes``)
    are meant to be written in place (``batch.pp[b] = ...``), never reassigned.
    """

    def __init__(self, template: ParticleSystem, num: int, *,
                 num_threads: int | None = None) -> None:
        if not isinstance(template, ParticleSystem):
            raise ValueError(f"template must be a sim.ParticleSystem, got {template!r}")
        num = ck.integer("num", num, 1, ck.MAX_COPIES)
        num_threads = None if num_threads is None else ck.integer("num_threads", num_threads, 1)
        scene = template.packed()
        field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv = template.kernel_args

        def rep(a: np.ndarray) -> np.ndarray:  # num copies of a, aligned (one allocation)
            out = aligned.empty((num, *a.shape), a.dtype)
            out[...] = a
            return out

        self.template = template
        self.num = num
        self.n = template.n
        self.dim = template.dim
        self.max_abs = template.max_abs
        per_copy = [template.state_view, pp, g, ctrl, sp_par, vort, planes, work, fxv]
        try:
            self.Y = rep(template.state_view)
            self.t = np.full(num, template.t)
            self.pp = rep(pp)
            self.g = rep(g)
            self.ctrl = aligned.zeros((num, *ctrl.shape))
            self.sp_par = rep(sp_par)
            self.vort = rep(vort)
            self.planes = rep(planes)
            self.work = aligned.zeros((num, *work.shape))
            self.fxv = aligned.zeros((num, *fxv.shape))
            self._status = np.zeros(num, dtype=np.int64)
            self._done = np.zeros(num, dtype=np.int64)
        except (MemoryError, ValueError) as exc:  # NumPy's "Unable to allocate", "too big"
            size = num * (sum(a.nbytes for a in per_copy) + 24) / 2**30
            raise MemoryError(f"num = {num} copies of this {self.n}-particle scene need about "
                              f"{size:.3g} GiB, more than can be allocated here: use fewer "
                              "copies") from exc
        self.field = int(field)
        self.flags = flags.copy()
        self.sp_ij = sp_ij.copy()
        self._keep_alive = scene.keep_alive  # a user field's compiled callback
        self._field = template._field
        self._owner: ParticleSystem | None = None
        self._num_threads = num_threads
        self._serial_cost = 0.0  # least seconds per copy-step measured serially (automatic)
        self._bind()

    @classmethod
    def over(cls, ps: ParticleSystem) -> BatchSystem:
        """A batch of one copy that *shares* ``ps``'s arrays: advancing it advances ``ps``."""
        if not isinstance(ps, ParticleSystem):
            raise ValueError(f"ps must be a sim.ParticleSystem, got {ps!r}")
        self = cls.__new__(cls)
        ps.packed()
        field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv = ps.kernel_args
        self.template = ps
        self.num = 1
        self.n = ps.n
        self.dim = ps.dim
        self.max_abs = ps.max_abs
        self.Y = ps.state_view[None]
        self.t = np.array([ps.t])
        self.field = int(field)
        self.flags = flags
        self.sp_ij = sp_ij
        self.pp = pp[None]
        self.g = g[None]
        self.ctrl = ctrl[None]
        self.sp_par = sp_par[None]
        self.vort = vort[None]
        self.planes = planes[None]
        self.work = work[None]
        self.fxv = fxv[None]
        self._keep_alive = ps.packed().keep_alive
        self._field = ps._field
        self._owner = ps
        self._num_threads = 1
        self._serial_cost = 0.0
        self._status = np.zeros(1, dtype=np.int64)
        self._done = np.zeros(1, dtype=np.int64)
        self._bind()
        return self

    def _bind(self) -> None:
        # the kernels' array arguments (the fields of sim.kernels.record.Scene), fixed: the
        # arrays are changed in place, never replaced
        self._arrays = (self.field, self.pp, self.g, self.flags, self.ctrl, self.sp_ij,
                        self.sp_par, self.vort, self.planes, self.work, self.fxv)
        self._modules: dict[int, types.ModuleType] = {}  # its kernels, by integrator code
        # the chunks of copies and their counters (see chunk_bounds), by thread count; on one
        # thread a single chunk of every copy
        self._whole = (np.array([[0, self.num]], dtype=np.int64), np.zeros(1, dtype=np.int64))
        self._chunks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._timed: set[int] = set()  # the integrator codes whose kernel has run here
        self._one_thread = self.num == 1 or self._num_threads == 1
        # automatic threads: recent seconds per copy-step of a serial and of a threaded
        # advance (0: not timed yet), and the advances that could take threads
        self._serial_recent = 0.0
        self._threaded_recent = 0.0
        self._auto_calls = 0
        self._pooled: set[int] = set()  # the thread counts this batch has run on

    @property
    def num_threads(self) -> int | None:
        """The threads that step the copies (``None``: automatic); see the constructor."""
        return self._num_threads

    @num_threads.setter
    def num_threads(self, value: int | None) -> None:
        self._num_threads = None if value is None else ck.integer("num_threads", value, 1)
        self._one_thread = self.num == 1 or self._num_threads == 1

    def threads_for(self, nsteps: int) -> int:
        """The threads an ``advance`` of ``nsteps`` steps would take now.

        Automatic (``num_threads=None``): one until the serial cost of such an advance is
        measured to reach ``PARALLEL_MIN_SECONDS``; then every core (at most one per copy)
        unless the advances timed since ran faster serially, which they do when the other
        cores are busy; every ``RECHECK_EVERY``-th such advance takes the other way and is
        timed too."""
        if self._num_threads is not None:
            return min(self._num_threads, self.num)
        work = self._serial_cost * self.num * nsteps
        threads = min(CORES, self.num)
        if work < PARALLEL_MIN_SECONDS or threads == 1:
            return 1
        threaded = self._threaded_recent
        faster = threads if threaded == 0.0 or threaded < self._serial_recent else 1
        if self._auto_calls % RECHECK_EVERY == RECHECK_EVERY - 1:
            return 1 if faster > 1 else threads
        return faster

    def _kernels(self, code: int) -> types.ModuleType:
        """The kernels compiled for the scene's composition and integrator ``code``."""
        module = self._modules.get(code)
        if module is None:
            module = self._modules[code] = kernels(Spec.of(code, self.dim, self.sp_ij.shape[0],
                                                           self.planes.shape[1],
                                                           self.vort.shape[1],
                                                           self.field != 0))
        return module

    # -- views -----------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """Positions (m), a ``(B, n, d)`` view."""
        return self.Y[:, :, 0]

    @property
    def v(self) -> np.ndarray:
        """Velocities (m/s), a ``(B, n, d)`` view."""
        return self.Y[:, :, 1]

    @property
    def m(self) -> np.ndarray:
        """Masses (kg), a read-only ``(B, n)`` view, ``inf`` for pinned particles; change them
        with ``set_mass``."""
        return _read_only(self.pp[:, PP_M])

    def reset_copy(self, b: int, x: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Set copy ``b``'s positions (m) and velocities (m/s), both ``(n, d)`` and finite, and
        time (s); nothing changes if one of them is refused."""
        b = ck.integer("b", b, 0, self.num - 1)
        shape = (self.n, self.dim)
        x_arr = ck.as_array("x", x, shape)
        v_arr = ck.as_array("v", v, shape)
        t = ck.real("t", t)
        self.Y[b, :, 0] = x_arr
        self.Y[b, :, 1] = v_arr
        self.t[b] = t
        if self._owner is not None:
            self._owner._t = t  # taken above

    def set_mass(self, b: ArrayLike, indices: ArrayLike, m: ArrayLike) -> None:
        """``ParticleSystem.set_mass`` per copy: the masses (kg) of particles ``indices`` of
        copies ``b``; ``inf`` pins them; the other copies and particles keep theirs.

        ``b`` is a copy index or one per entry of ``indices`` (the pairs (b[k], indices[k]) are
        set, so one call serves a whole batch); ``m`` a scalar or one value per pair.
        """
        bb, idx = self._pairs(b, indices)
        _, m_arr = _masses(idx, m, self.n)
        _write_masses(self.pp, (bb, idx), m_arr)
        if self._owner is not None:
            self._owner._m[idx] = m_arr

    def set_particles(self, b: ArrayLike, indices: ArrayLike, x: ArrayLike | None = None,
                      v: ArrayLike | None = None) -> None:
        """``ParticleSystem.set_particles`` per copy: positions ``x`` (m) and/or velocities
        ``v`` (m/s), ``(k, d)``, of the k pairs (copy ``b[k]``, particle ``indices[k]``);
        ``b`` may be one copy index for all."""
        bb, idx = self._pairs(b, indices)
        _, x_arr, v_arr = _particle_rows(idx, x, v, self.n, self.dim, checked=True)
        if x_arr is not None:
            self.Y[bb, idx, 0] = x_arr
        if v_arr is not None:
            self.Y[bb, idx, 1] = v_arr

    def set_springs(self, b: ArrayLike, indices: ArrayLike | None = None, *,
                    ks: ArrayLike | None = None, kd: ArrayLike | None = None,
                    rest: ArrayLike | None = None) -> None:
        """``ParticleSystem.set_springs`` per copy: the pairs (copy ``b[k]``, spring
        ``indices[k]``), ``b`` one copy for all; ``indices=None``: every spring of copies
        ``b``. Values a scalar or one per pair."""
        n_springs = self.sp_ij.shape[0]
        if indices is None:
            copies = ck.index_array("b", b, (None,), self.num, single=True)
            idx = np.tile(sp.spring_indices(None, n_springs), copies.shape[0])
            bb = np.repeat(copies, n_springs)
        else:
            bb, idx = self._pairs(b, sp.spring_indices(indices, n_springs), n_springs)
        for r, values in sp.spring_values(idx, ks, kd, rest).items():
            self.sp_par[bb, r, idx] = values

    def set_vortex(self, b: ArrayLike, k: int = 0, **changes: ArrayLike) -> None:
        """``ParticleSystem.set_vortex`` for copies ``b`` (one index or several): each change
        one value for all of them or one per copy along a leading axis; the parameters not
        given keep each copy's own values."""
        copies = ck.index_array("b", b, (None,), self.num, single=True)
        row, f_idx = sp.vortex_index(list(self.template.forces), k)
        cls = type(self.template.forces[f_idx])
        rows = sp.vortex_columns(self.vort[copies, row], self.dim, cls is Tornado, changes)
        if rows is None:  # a change of axis, tightness or core: through the constructor
            bases = [cls.from_row(self.vort[c, row], self.dim) for c in copies]
            _, rows = sp.vortex_rows(bases, self.dim, self.template.x, changes)
        self.vort[copies, row] = rows

    def set_planes(self, b: ArrayLike, indices: ArrayLike | None = None, *,
                   restitution: ArrayLike | None = None,
                   friction: ArrayLike | None = None) -> None:
        """``ParticleSystem.set_planes`` for copies ``b`` (one index or several): each value
        a scalar or one per plane index, the same for every copy given."""
        copies = ck.index_array("b", b, (None,), self.num, single=True)
        idx, cols = sp.plane_values(self.template.planes, indices, restitution, friction)
        for col, values in cols.items():
            self.planes[copies[:, None], idx[None, :], col] = values[None, :]

    def set_drag(self, b: ArrayLike, k: ArrayLike) -> None:
        """``ParticleSystem.set_drag`` for copies ``b``: ``k`` (kg/s) a scalar or one value
        per particle, the same for every copy given."""
        copies = ck.index_array("b", b, (None,), self.num, single=True)
        sp.drag_force(list(self.template.forces))
        self.pp[copies, PP_DRAG] = sp.drag_values(k, self.n)[None, :]

    @property
    def spring_stiffness(self) -> np.ndarray:
        """Each copy's spring stiffnesses (N/m), a read-only ``(B, n_springs)`` view (springs
        counted over all ``DampedSprings`` in the order added); change them with
        ``set_springs``. ``spring_damping`` (kg/s) and ``spring_rest`` (m) likewise."""
        return _read_only(self.sp_par[:, SP_KS])

    @property
    def spring_damping(self) -> np.ndarray:
        """Each copy's spring damping (kg/s), a read-only ``(B, n_springs)`` view."""
        return _read_only(self.sp_par[:, SP_KD])

    @property
    def spring_rest(self) -> np.ndarray:
        """Each copy's spring rest lengths (m), a read-only ``(B, n_springs)`` view."""
        return _read_only(self.sp_par[:, SP_REST])

    def set_magnetic_field(self, b: ArrayLike, B: ArrayLike) -> None:
        """``ParticleSystem.set_magnetic_field`` for copies ``b``: ``B`` (T) one field for all
        of them or one per copy (2-D ``(k,)``, 3-D ``(k, 3)``)."""
        copies = ck.index_array("b", b, (None,), self.num, single=True)
        forces = list(self.template.forces)
        field = forces[sp.magnetic_force(forces)]
        assert isinstance(field, MagneticField)
        _, rows = sp.magnetic_rows(field, B, self.template.x, self.n, copies.shape[0],
                                   keep=False)
        self.pp[copies, PP_QB:PP_QB + 3] = rows

    def _pairs(self, b: ArrayLike, indices: ArrayLike,
               count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Copy indices paired with item indices (particles, or ``count`` springs): two int64
        arrays of one shape (k,), ``b`` repeated when it is one copy."""
        idx = ck.index_array("indices", indices, (None,), self.n if count is None else count,
                             copy=False, single=True)
        bb = ck.index_array("b", b, (None,), self.num, copy=False, single=True)
        if bb.shape[0] == 1:
            bb = np.repeat(bb, idx.shape[0])
        elif bb.shape != idx.shape:
            raise ValueError(f"b must be one copy index or one per index (shape {idx.shape}), "
                             f"got shape {bb.shape}")
        return bb, idx

    # -- stepping --------------------------------------------------------------------------
    def advance(self, dt: float, nsteps: int = 1, method: str = "rk4") -> np.ndarray:
        """Advance every copy by ``nsteps`` steps (an integer in [0, 2**53]) of ``dt`` seconds
        with integrator ``method``.

        Returns a ``(B,)`` bool array, True for copies that diverged; those are left at their
        last finite state and their time counts only the steps completed. A call whose end time
        ``t + dt * nsteps`` would overflow float64 for a copy is refused (``ValueError``).
        """
        code = METHOD_CODES.get(method) if isinstance(method, str) else None
        if code is None or method in ADAPTIVE_METHODS:
            raise ValueError(f"unknown or adaptive method {method!r}; batches take the "
                             f"fixed-step methods {FIXED_STEP_METHODS}")
        self.advance_code(_check_dt(dt), ck.integer("nsteps", nsteps, 0, ck.MAX_STEPS), code)
        return self._status != 0

    def advance_code(self, dt: float, nsteps: int, code: int) -> int:
        """``advance`` with a checked ``dt`` and an integrator code from ``METHOD_CODES``;
        returns the number of copies that diverged (per-copy codes in ``status``)."""
        owner = self._owner
        if owner is not None:
            self.t[0] = owner.t
        span = dt * nsteps
        if not span < ck.SAFE_SPAN:  # only then can a finite t + span overflow (also inf)
            ck.end_time("dt", float(np.max(self.t)), span, "dt * nsteps")
        if code == M_YOSHIDA4:
            check_friction(code, self._arrays[8])
        step = self._kernels(code).advance_batch
        if self._one_thread:  # the common case first: a single env, or a serial batch
            whole, taken = self._whole
            taken[0] = 0
            bad = step(whole, taken, 0, self.Y, self.t, dt, nsteps, self.max_abs, self._status,
                       self._done, *self._arrays)
            return self._finish(bad)
        threads = self.threads_for(nsteps)
        args = (self.Y, self.t, dt, nsteps, self.max_abs, self._status, self._done,
                *self._arrays)
        automatic = self._num_threads is None
        # time an automatic advance, unless it compiles or loads the kernel or starts the
        # pool's threads
        measure = (automatic and nsteps > 0 and code in self._timed
                   and (threads == 1 or threads in self._pooled))
        start = time.perf_counter()
        if threads == 1:
            whole, taken = self._whole
            taken[0] = 0
            bad = step(whole, taken, 0, *args)
        else:
            found = self._chunks.get(threads)
            if found is None:
                found = self._chunks[threads] = (chunk_bounds(self.num, threads),
                                                 np.zeros(threads, dtype=np.int64))
            chunks, taken = found
            taken[:] = 0
            # each thread runs the kernel once, from its own chunks: it takes chunks until
            # none is left
            pool(threads).run(lambda t: step(chunks, taken, t, *args), threads)
            self._pooled.add(threads)
            bad = int(np.count_nonzero(self._status))
        if measure:
            self._timed_advance(threads, nsteps, time.perf_counter() - start)
        elif automatic:
            self._timed.add(code)
        return self._finish(bad)

    def _timed_advance(self, threads: int, nsteps: int, seconds: float) -> None:
        """Record an automatic advance of ``nsteps`` steps that took ``seconds`` on ``threads``
        threads (see ``threads_for``)."""
        cost = seconds / (self.num * nsteps)
        if self._serial_cost * self.num * nsteps >= PARALLEL_MIN_SECONDS:
            self._auto_calls += 1  # an advance that could take threads
        if threads == 1:
            known = self._serial_cost
            self._serial_cost = cost if known == 0.0 else min(cost, known)
            recent = self._serial_recent
            self._serial_recent = cost if recent == 0.0 else 0.5 * (recent + cost)
        else:
            recent = self._threaded_recent
            self._threaded_recent = cost if recent == 0.0 else 0.5 * (recent + cost)

    def _finish(self, bad: int) -> int:
        """After an advance: the owner's time, a user field's error; returns ``bad``."""
        owner = self._owner
        if owner is not None:
            owner._t = float(self.t[0])  # the kernels' own time: no check per step
        if self._field is not None and self._field.raised[0]:
            b = int(np.argmax(self._status != 0))
            err = self._field.take_error(float(self.t[b]), self.Y[b, :, 0], self.Y[b, :, 1])
            assert err is not None
            raise err
        return bad

    @property
    def status(self) -> np.ndarray:
        """Each copy's status after the last advance (0: OK, 1: diverged), ``(B,)`` int64."""
        return self._status.copy()

    @property
    def steps_done(self) -> np.ndarray:
        """Steps each copy completed in the last advance, ``(B,)`` int64."""
        return self._done.copy()

    # -- pickling and copying ------------------------------------------------------------
    def __reduce__(self) -> tuple[object, ...]:
        """A batch over a system (``over``) is rebuilt over that system's copy; another keeps
        its arrays, with the kernels' argument tuple bound to them again (a plain pickle would
        leave the tuple holding copies that ``advance`` writes instead of ``Y``, ``pp``, ...)."""
        if self._owner is not None:
            return (BatchSystem.over, (self._owner,))
        state = self.__dict__.copy()
        state.pop("_arrays", None)
        state.pop("_modules", None)
        return (_restore_batch, (state,))

    def __repr__(self) -> str:
        return f"BatchSystem(num={self.num}, n={self.n}, d={self.dim}, of {self.template!r})"


def _read_only(view: np.ndarray) -> np.ndarray:
    """``view`` marked read-only (the array it views stays writable)."""
    view.flags.writeable = False
    return view


def _restore_batch(state: dict[str, object]) -> BatchSystem:
    """Unpickle a ``BatchSystem``: its arrays aligned again and bound for the kernels."""
    batch = BatchSystem.__new__(BatchSystem)
    for name, value in state.items():
        if isinstance(value, np.ndarray) and value.dtype == np.float64:
            value = aligned.copy(value)
        setattr(batch, name, value)
    batch._bind()
    return batch


__all__ = ["FIXED_STEP_METHODS", "PARALLEL_MIN_SECONDS", "BatchSystem"]
