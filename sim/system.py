"""``ParticleSystem``: particles, their forces and planes, and the solver interface.

The solver interface is Witkin & Baraff's: ``state_dim``, ``get_state``/``set_state`` on the flat
state ``[x1, v1, x2, v2, ...]`` and ``deriv`` returning ``[v1, f1/m1, v2, f2/m2, ...]``. ``step``
and ``run`` advance the system with a named integrator in one compiled call.
"""

from __future__ import annotations

import functools
import math
import numbers
import types
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from . import aligned
from . import scene_params as sp
from . import validate as ck
from .errors import DivergenceError
from .forces import DampedSprings, Force, ForceField, MagneticField, ViscousDrag, Vortex
from .kernels.fused import stage_schedule, use_streamed
from .kernels.layout import (
    LEAST_STEP,
    M_BLANES_MOAN4,
    M_DOP853,
    M_EULER,
    M_IMPLICIT_EULER,
    M_MIDPOINT,
    M_RK4,
    M_RK45,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    M_YOSHIDA4,
    PL_KF,
    PP_DRAG,
    PP_M,
    PP_MINV,
    PP_QB,
    SP_KD,
    SP_KS,
    SP_REST,
    STEP_LIMIT,
    STEP_UNDERFLOW,
)
from .kernels.specialise import Spec, kernels
from .plane import Plane
from .scene import PackedScene
from .stability import BOUND_TEXT, stable_dt_from

METHOD_CODES: dict[str, int] = {
    "euler": M_EULER,
    "symplectic_euler": M_SYMPLECTIC_EULER,
    "midpoint": M_MIDPOINT,
    "rk4": M_RK4,
    "verlet": M_VERLET,
    "yoshida4": M_YOSHIDA4,
    "blanes_moan4": M_BLANES_MOAN4,
    "implicit_euler": M_IMPLICIT_EULER,
    "rk45": M_RK45,
    "dop853": M_DOP853,
}
METHODS: tuple[str, ...] = tuple(METHOD_CODES)
MIN_MASS = ck.MIN_MASS  # the least mass (kg): 1 / m must be finite
#: ``run`` takes rtol/atol and varies the step: Dormand-Prince 5(4) and 8(5,3)
ADAPTIVE_METHODS: tuple[str, ...] = ("rk45", "dop853")
ADAPTIVE_CODES: tuple[int, ...] = (M_RK45, M_DOP853)

DEFAULT_MAX_ABS = 1e12

#: the most substeps ``substeps="auto"`` picks; a scene that needs more is too stiff for an
#: explicit method at this dt (``implicit_euler`` takes any dt), and an explicit integer
#: ``substeps`` may still ask for more on purpose
MAX_AUTO_SUBSTEPS = 100_000


def _method_code(method: str) -> int:
    code = METHOD_CODES.get(method) if isinstance(method, str) else None
    if code is None:
        raise ValueError(f"unknown method {method!r}; choose one of sim.METHODS = {METHODS}")
    return code


def check_friction(code: int, planes: np.ndarray) -> None:
    """Refuse ``yoshida4`` on planes with friction (``planes`` ``(..., PL_COLS)``, a system's or
    a batch's): its middle Verlet step runs backwards in time (w0 = -1.70 h), where Coulomb
    friction, which opposes the sliding velocity, speeds a sliding particle up instead of
    stopping it (a particle sliding to rest kept 0.06 m/s). Called before each of its runs."""
    if code == M_YOSHIDA4 and planes.size and (planes[..., PL_KF] > 0.0).any():
        raise ValueError(
            "method='yoshida4' cannot take a plane with friction > 0: its middle Verlet step "
            "runs backwards in time (w0 = -1.70 h), where Coulomb friction speeds a sliding "
            "particle up. Set the planes' friction to 0 (set_planes), or use blanes_moan4, "
            "verlet or rk4")


def _masses(indices: ArrayLike, m: ArrayLike, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``set_mass``'s arguments checked: particle indices ``(k,)`` and masses ``(k,)`` (kg)."""
    idx = _particle_indices(indices, n)
    m_arr = ck.as_array("m", m, allow_inf=True, allowed=f">= {ck.MIN_MASS:.3g} kg or inf")
    m_arr = np.broadcast_to(m_arr, idx.shape) if m_arr.ndim == 0 else m_arr
    if m_arr.shape != idx.shape:
        raise ValueError(f"m must be a scalar or one mass per index (shape {idx.shape}), got "
                         f"shape {m_arr.shape}")
    if not (m_arr >= ck.MIN_MASS).all():
        raise ValueError(f"m must be >= {ck.MIN_MASS:.3g} kg (1/m finite) or inf (pinned), got "
                         f"{float(m_arr.min())!r}")
    return idx, m_arr


def _write_masses(pp: np.ndarray, idx: np.ndarray | tuple[np.ndarray, np.ndarray],
                  m: np.ndarray) -> None:
    """Write masses ``m`` (kg) into packed per-particle parameters: ``pp`` ``(PP_ROWS, n)`` at
    particles ``idx``, or a batch's ``(B, PP_ROWS, n)`` at pairs ``idx = (copies, particles)``."""
    pinned = np.isinf(m)
    minv = np.where(pinned, 0.0, 1.0 / np.where(pinned, 1.0, m))
    if isinstance(idx, tuple):
        pp[idx[0], PP_M, idx[1]] = m
        pp[idx[0], PP_MINV, idx[1]] = minv
    else:
        pp[PP_M, idx] = m
        pp[PP_MINV, idx] = minv


def _particle_indices(indices: ArrayLike, n: int) -> np.ndarray:
    """Particle indices ``(k,)`` into ``n`` particles, checked, for use at once (not kept)."""
    return ck.index_array("indices", indices, (None,), n, copy=False, single=True)


def _particle_rows(indices: ArrayLike | np.ndarray, x: ArrayLike | None, v: ArrayLike | None,
                   n: int, d: int, *, checked: bool = False
                   ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``set_particles``' arguments checked: indices ``(k,)`` (as they are if ``checked``),
    positions and velocities ``(k, d)``."""
    idx = indices if checked else _particle_indices(indices, n)
    assert isinstance(idx, np.ndarray)
    k = idx.shape[0]
    x_arr = None if x is None else ck.as_array("x", x, (k, d))
    v_arr = None if v is None else ck.as_array("v", v, (k, d))
    return idx, x_arr, v_arr


_F64 = np.dtype(np.float64)
_I64 = np.dtype(np.int64)

#: the largest state (entries, 2 n d) whose first packed scene is allocated with the state: the
#: allocations then cost one instead of two, and a later packing (after ``add``) leaves at most
#: WORK_ROWS * 8 KB (the first scene's scratch) unused in the state's allocation
_RESERVE_MAX_STATE = 1024
_at_least_min_mass = MIN_MASS.__le__  # MIN_MASS <= m: True for inf, False for NaN


def _initial_masses(m: ArrayLike, n: int) -> np.ndarray:
    """The constructor's masses (kg), ``(n,)``, a copy: a scalar or one per particle, each
    >= ``MIN_MASS`` or inf (a pinned particle)."""
    if type(m) is float and _at_least_min_mass(m):  # the common cases, fewer NumPy calls
        out = np.empty(n)
        out.fill(m)
        return out
    if (type(m) is np.ndarray and m.dtype is _F64 and m.shape == (n,) and n <= ck.SMALL
            and all(map(_at_least_min_mass, m.tolist()))):
        return m.copy()
    m_arr = ck.as_array("m", m, allow_inf=True, allowed="> 0 (inf pins a particle)")
    if m_arr.ndim == 0:
        m_arr = np.full(n, float(m_arr))
    if m_arr.shape != (n,):
        raise ValueError(f"m must be a scalar or shape ({n},), got {m_arr.shape}")
    ok = (all(map(_at_least_min_mass, m_arr.tolist())) if n <= ck.SMALL
          else (m_arr >= MIN_MASS).all())
    if not ok:
        raise ValueError(f"m must be >= {MIN_MASS:.3g} kg, the least mass whose inverse is "
                         f"finite in float64 (inf pins a particle), got {float(m_arr.min())!r}")
    return m_arr


@functools.lru_cache(maxsize=1024)
def _system_layout(n: int, d: int) -> aligned.Layout:
    """The one allocation of a small system of ``n`` particles in ``d`` dimensions: its state,
    control force and first packed scene's ``pp``, ``work`` and ``fxv``."""
    return aligned.layout(2 * n * d, (n, d), *PackedScene.block_shapes(n, d))


@functools.lru_cache(maxsize=1024)
def _composed_kernels(code: int, dim: int, n_springs: int, planes: bool, vortices: bool,
                      field: bool) -> types.ModuleType:
    """``kernels(Spec.of(...))`` for a scene's composition, remembered: a new system of a
    composition seen before finds its kernels with one look-up."""
    return kernels(Spec.of(code, dim, n_springs, int(planes), int(vortices), field))


def _is_one(substeps: object) -> bool:
    """``substeps`` is the integer 1 (the default), not ``True``, ``1.0`` or an array."""
    if type(substeps) is int:  # the common case, without the slower abstract-class checks
        return substeps == 1
    return isinstance(substeps, numbers.Integral) \
        and not isinstance(substeps, (bool, np.bool_)) and substeps == 1


def _check_method_args(method: str, code: int, substeps: int | str, rtol: float | None,
                       atol: float | None, max_steps: int | None) -> None:
    """Refuse the arguments ``method`` would ignore: tolerances and a step budget belong to the
    adaptive methods, substeps to the fixed-step ones."""
    if code in ADAPTIVE_CODES:
        if not _is_one(substeps):
            raise ValueError(f"substeps applies to the fixed-step methods only; {method!r} "
                             f"chooses its own steps (set rtol and atol), got substeps="
                             f"{substeps!r}")
        return
    if rtol is None and atol is None and max_steps is None:
        return  # the common case, first: this runs at every step() call
    given = [name for name, value in (("rtol", rtol), ("atol", atol), ("max_steps", max_steps))
             if value is not None]
    if given:
        verb = "applies" if len(given) == 1 else "apply"
        raise ValueError(f"{', '.join(given)} {verb} to the adaptive methods "
                         f"{ADAPTIVE_METHODS} only; {method!r} takes fixed steps of dt "
                         "(use substeps, or method='rk45' or 'dop853' for error control)")


def _check_dt(dt: float) -> float:
    if type(dt) is not float:  # the common case stays a single type check
        if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real):
            raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}")
        try:
            dt = float(dt)
        except OverflowError:  # a Python int beyond float64
            raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}") from None
    if not 0.0 < dt < math.inf:
        raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}")
    return dt


_INF = math.inf


def _step_count(duration: float, h: float) -> int:
    """The number of whole steps of ``h`` (s) in ``duration`` (s), at most ``MAX_STEPS``."""
    count = duration / h * (1.0 + 1e-12)
    if not count <= ck.MAX_STEPS:  # also inf, from a duration of 1e300 or a dt of 1e-320
        raise ValueError(f"duration / dt = {duration:g} s / {h:g} s = {count:.3g} steps, beyond "
                         f"the limit of 2**53 steps in one run: use a larger dt or a shorter "
                         "duration")
    return int(count)


class ParticleSystem:
    """``n`` point masses in ``d`` = 2 or 3 dimensions with forces and collision planes.

    :param x: positions (m), shape ``(n, d)``.
    :param v: velocities (m/s), shape ``(n, d)``; zeros when omitted.
    :param m: masses (kg) > 0, a scalar or shape ``(n,)``; ``inf`` pins a particle (no force moves
        it and planes ignore it; it keeps its velocity, zero for a fixed anchor).
    :param t: start time (s).
    :param max_abs: a state entry larger than this in magnitude counts as divergence.
    """

    def __init__(self, x: ArrayLike, v: ArrayLike | None = None, m: ArrayLike = 1.0, *,
                 t: float = 0.0, max_abs: float = DEFAULT_MAX_ABS) -> None:
        x_arr = ck.as_array("x", x, copy=False)  # copied into the state below
        if x_arr.ndim != 2 or x_arr.shape[1] not in (2, 3):
            raise ValueError(f"x must have shape (n, 2) or (n, 3), got {x_arr.shape}")
        n, d = x_arr.shape
        if n < 1:
            raise ValueError("x must hold at least one particle")
        v_arr = None if v is None else ck.as_array("v", v, (n, d), copy=False)
        self._m = _initial_masses(m, n)
        self.n = n
        self.dim = d
        self.state_dim = 2 * n * d
        self._t = ck.real("t", t)
        self._max_abs = ck.positive("max_abs", max_abs)
        # one zeroed allocation for the state and the control force, and for a small system
        # the first packed scene's arrays too (for a large one they are allocated when packed,
        # as a later packing allocates them anew)
        if self.state_dim <= _RESERVE_MAX_STATE:
            self._y, self._control, *scene_blocks = aligned.carve(_system_layout(n, d))
            self._reserve = aligned.Reserve(scene_blocks)
        else:
            self._y, self._control = aligned.blocks(self.state_dim, (n, d))
            self._reserve = aligned.Reserve()
        self._Y = self._y.reshape(n, 2, d)
        self._Y[:, 0] = x_arr
        if v_arr is not None:
            self._Y[:, 1] = v_arr
        self._forces: list[Force] = []
        self._planes: list[Plane] = []
        self._field: ForceField | None = None
        self._scene: PackedScene | None = None
        self._args: tuple = ()
        self._modules: dict[int, types.ModuleType] = {}  # its kernels, by integrator code
        self._h_adaptive = 0.0  # an adaptive method's next step, carried between calls
        self._stages: dict[int, np.ndarray] = {}  # adaptive methods' stage scratch, by code
        self.last_run_stats: dict[str, int] = {}

    # -- scene -----------------------------------------------------------------------------
    def add(self, *items: Force | Plane | Iterable[Plane]) -> ParticleSystem:
        """Add forces and planes (or lists of planes, such as ``sim.box(...)``); returns self."""
        flat: list[Force | Plane] = []
        for item in items:
            if isinstance(item, (Force, Plane)):
                flat.append(item)
            elif isinstance(item, Iterable):
                try:
                    flat.extend(item)
                except TypeError:  # iterable by type, not in fact (a 0-d array)
                    raise ValueError(f"add's arguments must be Force or Plane objects (or lists "
                                     f"of planes), got {item!r}") from None
            else:
                raise ValueError(f"add's arguments must be Force or Plane objects, got {item!r}")
        field = self._field
        x = self._Y[:, 0]  # the positions, read-only (as ``self.x``)
        x.setflags(False)
        for item in flat:
            if not isinstance(item, (Force, Plane)):
                raise ValueError(f"add's arguments must be Force or Plane objects, got {item!r}")
            if isinstance(item, ForceField):
                if field is not None:
                    raise ValueError("a system takes one ForceField, and this one has one "
                                     "already; sum several fields in one function")
                field = item
            item.bind(x)
        self._field = field
        for item in flat:
            if isinstance(item, Plane):
                self._planes.append(item)
            else:
                self._forces.append(item.bound_to(x))
        self._scene = None
        return self

    @property
    def forces(self) -> tuple[Force, ...]:
        return tuple(self._forces)

    @property
    def planes(self) -> tuple[Plane, ...]:
        return tuple(self._planes)

    def packed(self) -> PackedScene:
        """The arrays the kernels read, rebuilt after ``add``."""
        if self._scene is None:
            reserve = getattr(self, "_reserve", None)  # absent if pickled before it existed
            scene = PackedScene.empty(self._m, self.dim,
                                      None if reserve is None else reserve.take())
            for force in self._forces:
                force.pack(scene)
            if self._planes:
                scene.add_rows("planes", np.concatenate([plane.row() for plane in self._planes]))
            self._scene = scene
            self._args = (scene.field, scene.pp, scene.g, scene.flags, self._control,
                          scene.sp_ij, scene.sp_par, scene.vort, scene.planes, scene.work,
                          scene.fxv)
            # the fixed-step batch kernel's arguments for the scene as a batch of one copy
            # (views, made once): its chunks [[0, 1]], counter, home row, state and time, then
            # after dt, nsteps and max_abs its status and steps done and the scene. Python calls
            # the batch kernel itself: a kernel around it that made these views took numba
            # ~2 s of a cold scene's compile (it re-optimises the batch kernel linked into it)
            self._ints, self._ts = np.zeros(5, _I64), np.zeros(1)
            ints = self._ints
            ints[1] = 1
            self._one = (ints[0:2].reshape(1, 2), ints[2:3], 0, self._Y[None], self._ts)
            self._status_done = ints[3:5]
            self._one_scene = (ints[3:4], ints[4:5], scene.field, scene.pp[None],
                               scene.g[None], scene.flags, self._control[None], scene.sp_ij,
                               scene.sp_par[None], scene.vort[None], scene.planes[None],
                               scene.work[None], scene.fxv[None])
            self._modules = {}
            self._schedule: np.ndarray | None = None  # made when a streamed step needs it
            self._particle_run = scene.fixed_own_force() and scene.planes.shape[0] == 0
        return self._scene

    @property
    def kernel_args(self) -> tuple:
        """The scene as the kernels take it, after their state and step arguments:
        ``(field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)`` (see
        ``sim.kernels.layout``). The arrays are shared with the system, not copied."""
        self.packed()
        return self._args

    @property
    def state_view(self) -> np.ndarray:
        """The state as the kernels see it, ``(n, 2, d)``, shared and writable without checks
        (for batched code such as ``sim.batch``; use ``set_state`` otherwise)."""
        return self._Y

    # -- state -----------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """The time (s): advanced by ``step`` and ``run``; set it to any finite float."""
        return self._t

    @t.setter
    def t(self, value: float) -> None:
        self._t = ck.real("t", value)

    @property
    def max_abs(self) -> float:
        """The divergence bound: a run stops with ``DivergenceError`` when a coordinate or
        velocity exceeds it in magnitude (a float > 0)."""
        return self._max_abs

    @max_abs.setter
    def max_abs(self, value: float) -> None:
        self._max_abs = ck.positive("max_abs", value)

    @property
    def x(self) -> np.ndarray:
        """Positions (m), a read-only ``(n, d)`` view; assign ``ps.x = ...`` to change them."""
        view = self._Y[:, 0]
        view.flags.writeable = False
        return view

    @x.setter
    def x(self, value: ArrayLike) -> None:
        self._Y[:, 0] = ck.as_array("x", value, (self.n, self.dim))

    @property
    def v(self) -> np.ndarray:
        """Velocities (m/s), a read-only ``(n, d)`` view; assign ``ps.v = ...`` to change them."""
        view = self._Y[:, 1]
        view.flags.writeable = False
        return view

    @v.setter
    def v(self, value: ArrayLike) -> None:
        self._Y[:, 1] = ck.as_array("v", value, (self.n, self.dim))

    @property
    def m(self) -> np.ndarray:
        """Masses (kg), ``(n,)``, ``inf`` for pinned particles (a copy)."""
        return self._m.copy()

    def set_mass(self, indices: ArrayLike, m: ArrayLike) -> None:
        """Change the masses (kg) of particles ``indices`` between steps, without a rebuild.

        ``m`` is a scalar or one value per index, >= ``sim.validate.MIN_MASS`` or ``inf``:
        setting ``inf`` pins a particle (an anchor: no force moves it, planes ignore it, it
        keeps its velocity, so ``set_particles`` can move it at a set speed), a finite mass
        releases it. This is how a gripper holds a particle: pin it and move it.
        """
        idx, m_arr = _masses(indices, m, self.n)
        self._m[idx] = m_arr
        if self._scene is not None:
            _write_masses(self._scene.pp, idx, m_arr)

    def set_particles(self, indices: ArrayLike, x: ArrayLike | None = None,
                      v: ArrayLike | None = None) -> None:
        """Set the positions ``x`` (m) and/or velocities ``v`` (m/s) of particles ``indices``,
        each ``(k, d)`` for k indices, between steps (the rest of the state is unchanged)."""
        idx, x_arr, v_arr = _particle_rows(indices, x, v, self.n, self.dim)
        if x_arr is not None:
            self._Y[idx, 0] = x_arr
        if v_arr is not None:
            self._Y[idx, 1] = v_arr

    def set_springs(self, indices: ArrayLike | None = None, *, ks: ArrayLike | None = None,
                    kd: ArrayLike | None = None, rest: ArrayLike | None = None) -> None:
        """Change the stiffness ``ks`` (N/m), damping ``kd`` (kg/s) and/or rest length ``rest``
        (m) of springs ``indices`` between steps (springs counted over all ``DampedSprings`` in
        the order added; ``None``: all). Each value a scalar or one per index, finite, >= 0.
        A soft robot's muscles are springs whose rest length changes every step."""
        scene = self.packed()
        idx = sp.spring_indices(indices, scene.sp_ij.shape[0])
        rows = sp.spring_values(idx, ks, kd, rest)
        for f_idx, start, count in sp.spring_owners(self._forces):
            mine = (idx >= start) & (idx < start + count)
            if mine.any():
                springs = self._forces[f_idx]
                assert isinstance(springs, DampedSprings)
                part = [rows[r][mine] if r in rows else None for r in (SP_KS, SP_KD, SP_REST)]
                self._forces[f_idx] = springs.replaced(idx[mine] - start, *part)
        for r, values in rows.items():
            scene.sp_par[r, idx] = values

    def set_vortex(self, k: int = 0, **changes: ArrayLike) -> None:
        """Change vortex (or tornado) ``k``, counted in the order added, between steps:
        ``center`` (m), ``magnitude``, ``tightness``, ``axis``, ``core`` (m), ``pull`` (a
        Tornado's), with the constructor's ranges; the others keep their values. A tornado
        steered over a floor moves its ``center`` every step."""
        scene = self.packed()
        row, f_idx = sp.vortex_index(self._forces, k)
        vortex = self._forces[f_idx]
        assert isinstance(vortex, Vortex)
        new, rows = sp.vortex_rows([vortex], self.dim, self.x, changes)
        self._forces[f_idx] = new[0]
        scene.vort[row] = rows[0]

    def set_planes(self, indices: ArrayLike | None = None, *,
                   restitution: ArrayLike | None = None,
                   friction: ArrayLike | None = None) -> None:
        """Change the restitution (in [0, 1]) and/or friction coefficient (>= 0) of planes
        ``indices`` (counted in the order added; ``None``: all) between steps, each a scalar
        or one value per index."""
        idx, cols = sp.plane_values(self.planes, indices, restitution, friction)
        for k, i in enumerate(idx):
            self._planes[i] = sp.replaced_plane(self._planes[i], cols, k)
        if self._scene is not None:
            for col, values in cols.items():
                self._scene.planes[idx, col] = values

    def set_drag(self, k: ArrayLike) -> None:
        """Change the coefficient (kg/s) of the scene's one ``ViscousDrag`` between steps: a
        scalar or one value per particle, finite and >= 0."""
        f_idx = sp.drag_force(self._forces)
        k_arr = sp.drag_values(k, self.n)
        self._forces[f_idx] = ViscousDrag(k_arr).bound_to(self.x)
        if self._scene is not None:
            self._scene.pp[PP_DRAG] = k_arr

    def set_magnetic_field(self, B: ArrayLike) -> None:
        """Change the field ``B`` (T) of the scene's one ``MagneticField`` between steps: in
        2-D the out-of-plane scalar, in 3-D a 3-vector; its charges stay."""
        scene = self.packed()
        f_idx = sp.magnetic_force(self._forces)
        field = self._forces[f_idx]
        assert isinstance(field, MagneticField)
        new, rows = sp.magnetic_rows(field, B, self.x, self.n, 1)
        assert new is not None  # one copy: the field object comes back
        self._forces[f_idx] = new
        scene.pp[PP_QB:PP_QB + 3] = rows[0]

    @property
    def control(self) -> np.ndarray:
        """The control force (N) per particle, ``(n, d)``, read-only; see ``set_control``."""
        view = self._control.view()
        view.flags.writeable = False
        return view

    def set_control(self, u: ArrayLike) -> None:
        """Set the control force (N), shape ``(n, d)``; it acts only with a ``ControlForce``."""
        self._control[...] = ck.as_array("control", u, self._control.shape)

    def get_state(self) -> np.ndarray:
        """A copy of the state ``[x1, v1, x2, v2, ...]``, length ``state_dim``."""
        return self._y.copy()

    def set_state(self, y: ArrayLike, t: float | None = None) -> None:
        """Replace the state (and optionally the time) after checking shape and finiteness."""
        self._y[...] = ck.as_array("y", y, (self.state_dim,))
        if t is not None:
            self.t = ck.real("t", t)

    def deriv(self, y: ArrayLike | None = None, t: float | None = None) -> np.ndarray:
        """dy/dt = ``[v1, f1/m1, ...]`` at state ``y`` (default: current) and time ``t``.

        Contact forces are those of a particle in contact; friction is the uncapped Coulomb force.
        Raises ``DivergenceError`` where a force overflows float64 (never returns NaN or inf).
        """
        yy = self._y if y is None else ck.as_array("y", y, (self.state_dim,))
        tt = self.t if t is None else ck.real("t", t)
        self.packed()
        dy = np.empty(self.state_dim)
        shape = (self.n, 2, self.dim)
        Y = yy.reshape(shape)
        self._kernels(M_EULER).deriv_all(tt, Y, dy.reshape(shape), *self._args)
        if self._field is not None:
            self._check_field(tt, Y)
        with np.errstate(over="ignore", invalid="ignore"):  # inf + -inf is no warning here
            total = float(dy.sum())
        if not math.isfinite(total) and not np.isfinite(dy).all():  # sum first: cheaper
            i = int(np.flatnonzero(~np.isfinite(dy))[0]) // (2 * self.dim)
            raise DivergenceError(
                f"the derivative at t={tt:.6g} s is not finite (particle {i}): a force "
                "overflowed float64 at this state (a vortex with a steep falloff near its "
                "axis, say)", t=tt, method="deriv", dt=0.0, bound="float64 overflow")
        return dy

    # -- integration -----------------------------------------------------------------------
    def stable_dt(self, method: str = "rk4") -> float:
        """Estimated largest stable step (s) of ``method`` for this scene (see ``sim.stability``).

        ``inf`` when the method has no bound here; 0 when it is unstable at every step (explicit
        Euler or midpoint on an undamped spring).
        """
        _method_code(method)
        scene = self.packed()
        return stable_dt_from(scene.pp, scene.sp_ij, scene.sp_par, self.dim, method)

    def step(self, dt: float, method: str = "rk4", *, substeps: int | str = 1,
             rtol: float | None = None, atol: float | None = None,
             max_steps: int | None = None) -> None:
        """Advance by ``dt`` seconds in place; collisions are applied after every (sub)step.

        :param substeps: fixed-step methods only: split the step into this many equal steps (an
            integer in [1, 2**53]), or ``"auto"`` for the fewest that keep an explicit method
            within ``0.9 * stable_dt(method)`` (at most ``MAX_AUTO_SUBSTEPS``).
        :param rtol: relative tolerance of the adaptive methods ``"rk45"`` and ``"dop853"``
            (which take as many steps as they need), default 1e-6; adaptive methods only.
        :param atol: absolute tolerance of the adaptive methods, default 1e-9.
        :param max_steps: most steps an adaptive method may attempt in this call before it
            raises, default 1,000,000; adaptive methods only.

        A parameter the method does not use raises ``ValueError`` rather than being ignored, and
        so does a ``dt`` whose end time ``t + dt`` overflows float64 or, for an adaptive method,
        one not above its least step ``1e-14 * max(1, |t|)``.
        """
        dt = _check_dt(dt)
        code = _method_code(method)
        _check_method_args(method, code, substeps, rtol, atol, max_steps)
        t_end = self._t + dt
        if t_end == _INF:  # t + dt beyond float64
            ck.end_time("dt", self._t, dt)
        if code in ADAPTIVE_CODES:
            self._advance_adaptive(code, method, t_end, dt, rtol, atol, max_steps, ("dt", dt))
        elif _is_one(substeps):
            self._advance(dt, 1, code, method)
        else:
            k = self._substeps(dt, method, substeps)
            self._advance(dt / k, k, code, method)

    def run(self, duration: float, dt: float, method: str = "rk4", *, substeps: int | str = 1,
            rtol: float | None = None, atol: float | None = None,
            max_steps: int | None = None) -> None:
        """Advance by ``duration`` seconds in steps of ``dt`` (the last one shortened so the run
        ends exactly at ``t + duration``), the whole loop in one compiled call.

        For the adaptive methods (``"rk45"``, ``"dop853"``) ``dt`` is the first and the largest
        step; ``last_run_stats`` then counts
        accepted and rejected steps and derivative evaluations. ``substeps``, ``rtol``,
        ``atol`` and ``max_steps`` as in ``step``; a run takes at most 2**53 steps. A
        ``duration`` whose end time ``t + duration`` overflows float64 raises ``ValueError``, as
        does, for an adaptive method, a first step (``dt``, or ``duration`` if shorter) not above
        the least step ``1e-14 * max(1, |t|)``.
        """
        dt = _check_dt(dt)
        duration = ck.non_negative("duration", duration, "s")
        code = _method_code(method)
        _check_method_args(method, code, substeps, rtol, atol, max_steps)
        t_end = ck.end_time("duration", self._t, duration)
        if code in ADAPTIVE_CODES:
            self._advance_adaptive(code, method, t_end, dt, rtol, atol, max_steps,
                                   ("duration", duration))
            return
        k = 1 if _is_one(substeps) else self._substeps(dt, method, substeps)
        h = dt / k
        nsteps = _step_count(duration, h)
        if nsteps:
            self._advance(h, nsteps, code, method)
        rest = t_end - self.t
        if rest > 1e-9 * h:
            self._advance(rest, 1, code, method)
        self._t = t_end

    def _substeps(self, dt: float, method: str, substeps: int | str) -> int:
        if isinstance(substeps, str) and substeps == "auto":
            bound = self.stable_dt(method)
            if bound == 0.0:
                raise ValueError(f"method {method!r} is unstable on this scene at any dt "
                                 f"({BOUND_TEXT[method]}); use rk4, verlet, symplectic_euler "
                                 "or implicit_euler")
            with np.errstate(over="ignore"):
                need = dt / (0.9 * bound)
            if not need <= MAX_AUTO_SUBSTEPS:  # also inf, from a bound of 5e-324
                count = f"{math.ceil(need):,}" if need < 1e9 else f"{need:.3g}"
                raise ValueError(
                    f"substeps='auto' would take {count} substeps of {method!r} "
                    f"(its stable step here is about {bound:.3g} s, dt is {dt:g} s), more than "
                    f"the cap of {MAX_AUTO_SUBSTEPS:,}: the scene is too stiff for an explicit "
                    "method at this dt. Use method='implicit_euler' (stable at any dt), or pass "
                    "an integer substeps to ask for that many on purpose")
            return max(1, math.ceil(need))
        if isinstance(substeps, str):
            raise ValueError(f"substeps must be an integer in [1, 2**53] or 'auto', "
                             f"got {substeps!r}")
        return ck.integer("substeps", substeps, 1, ck.MAX_STEPS)

    def _advance(self, dt: float, nsteps: int, code: int, method: str) -> None:
        if self._scene is None:
            self.packed()
        if code == M_YOSHIDA4:
            check_friction(code, self._args[8])
        module = self._modules.get(code) or self._kernels(code)
        if use_streamed(code, self._Y.size, self._particle_run):
            if self._schedule is None:
                scene = self.packed()
                blocked = scene.field == 0 and scene.vort.shape[0] == 0
                self._schedule = stage_schedule(scene.n, scene.sp_ij, blocked)
            status, done = module.advance_streamed(self._Y, self._t, dt, nsteps,
                                                   self._max_abs, self._schedule, *self._args)
        else:
            ints = self._ints
            ints[2] = 0  # no chunk taken yet
            self._ts[0] = self._t
            module.advance_batch(*self._one, dt, nsteps, self._max_abs, *self._one_scene)
            status, done = self._status_done.tolist()
        self._t += done * dt
        if self._field is not None:
            self._check_field(self.t, self._Y, dt)
        if status:
            self._diverged(method, dt)

    def _kernels(self, code: int) -> types.ModuleType:
        """The kernels compiled for this scene's composition and integrator ``code``
        (``sim.kernels.specialise``): its forces are fixed once it is packed."""
        module = self._modules.get(code)
        if module is None:
            scene = self.packed()
            module = self._modules[code] = _composed_kernels(
                code, self.dim, scene.sp_ij.shape[0], scene.planes.shape[0] > 0,
                scene.vort.shape[0] > 0, scene.field != 0)
        return module

    def _check_field(self, t: float, Y: np.ndarray, dt: float = 0.0) -> None:
        """Raise ``ForceFieldError`` if the user field's function raised during the last call
        (in the step of ``dt`` seconds from the state ``Y`` at time ``t``)."""
        assert self._field is not None
        err = self._field.take_error(t, Y[:, 0], Y[:, 1], dt)
        if err is not None:
            raise err

    def _advance_adaptive(self, code: int, method: str, t_end: float, dt: float,
                          rtol: float | None, atol: float | None, max_steps: int | None,
                          span: tuple[str, float]) -> None:
        """Advance to ``t_end`` (finite) with the adaptive method ``code``, steps at most
        ``dt``; ``span`` is the argument that set ``t_end - t``, ``(name, value)``."""
        rtol = 1e-6 if rtol is None else ck.positive("rtol", rtol)
        atol = 1e-9 if atol is None else ck.positive("atol", atol)
        max_steps = 1_000_000 if max_steps is None else ck.integer("max_steps", max_steps, 1,
                                                                    ck.MAX_STEPS)
        self._check_first_step(method, t_end, dt, span)
        self.packed()
        stats = np.zeros(3, dtype=np.int64)
        h = min(dt, self._h_adaptive) if self._h_adaptive else dt
        module = self._kernels(code)
        stages = self._stages.get(code)
        if stages is None:  # the method's stage scratch, made on its first use
            stages = self._stages[code] = aligned.zeros((module.STAGE_ROWS, self.n, 2, self.dim))
        status, t, h_next = module.advance_adaptive(
            self._Y, self._t, t_end, h, dt, rtol, atol, self._max_abs, stats, int(max_steps),
            stages, *self._args)
        self._t = t
        self._h_adaptive = h_next if status == 0 else 0.0  # after a failure: start afresh
        self.last_run_stats = {"accepted": int(stats[0]), "rejected": int(stats[1]),
                               "nfev": int(stats[2])}
        if self._field is not None:
            self._check_field(t, self._Y, dt)
        if status == STEP_LIMIT:
            raise DivergenceError(
                f"{method} took its max_steps={max_steps} steps and reached only t={t:.6g} s of "
                f"{t_end:.6g} s (last step {h_next:.3g} s, rtol={rtol:g}, atol={atol:g}): the "
                "scene is stiff or discontinuous here. Use method='implicit_euler', looser "
                "tolerances or a larger max_steps.",
                t=t, method=method, dt=h_next, bound="step limit")
        if status == STEP_UNDERFLOW:
            raise DivergenceError(
                f"{method}'s step size fell below round-off ({h_next:.3g} s) at t={t:.6g} s with "
                f"rtol={rtol:g}, atol={atol:g}: the scene is too stiff for an explicit method "
                "here. Use method='implicit_euler' or looser tolerances.",
                t=t, method=method, dt=h_next, bound="step size underflow")
        if status:
            self._diverged(method, h_next)

    def _check_first_step(self, method: str, t_end: float, dt: float,
                          span: tuple[str, float]) -> None:
        """Refuse an adaptive advance whose first step (``dt``, or the whole span to ``t_end``
        when it is shorter; ``span`` names the argument that set it, ``(name, value)``) is below
        the least step the kernels take at this time: they would stop at once with a step-size
        underflow that blames a stiff scene for a tiny argument."""
        t = self._t
        rest = t_end - t
        if rest <= 0.0:
            return
        least = LEAST_STEP * max(1.0, abs(t))
        first, (name, given) = (rest, span) if rest <= dt else (dt, ("dt", dt))
        if first <= least:
            raise ValueError(
                f"{name} must be more than {least:.3g} s for method={method!r} at t = {t:.6g} s "
                f"(its least step, {LEAST_STEP:g} * max(1, |t|): a shorter one is lost "
                f"in the round-off of t), got {name} = {given:.3g} s; use a larger {name} or a "
                "fixed-step method")

    def _diverged(self, method: str, dt: float) -> None:
        bound = ""
        hint = "Use a smaller dt or a more stable method (implicit_euler for stiff springs)."
        if method == "implicit_euler":
            hint = ("implicit_euler takes only springs and drag implicitly; magnetic, vortex, "
                    "user-field and contact forces enter explicitly. Use a smaller dt, or check "
                    "those forces for a steep or overflowing one.")
        elif method in BOUND_TEXT:
            est = self.stable_dt(method)
            bound = BOUND_TEXT[method]
            if est == 0.0:
                hint = (f"{method} is unstable on this scene at any dt ({bound}); use rk4, "
                        "verlet, symplectic_euler or implicit_euler.")
            elif math.isfinite(est):
                hint = (f"The estimated stable step of {method} here is {est:.3g} s "
                        f"({bound}, omega from the stiffest spring/mass pair); use dt below "
                        f"it, substeps='auto', or method='implicit_euler'.")
        raise DivergenceError(
            f"the state diverged (non-finite or larger than max_abs={self.max_abs:g}) in the "
            f"step from t={self.t:.6g} s with method={method!r} and dt={dt:g} s; the system is "
            f"left at the last finite state. {hint}",
            t=self.t, method=method, dt=dt, bound=bound)

    # -- pickling and copying ------------------------------------------------------------
    def __getstate__(self) -> dict[str, object]:
        """The state without the views and packed arrays derived from it: ``_Y`` is a view of
        ``_y`` and the kernels' argument tuple shares the control and scene arrays, links a
        plain pickle would cut (a copy's ``get_state`` would then not see its own steps)."""
        state = self.__dict__.copy()
        for derived in ("_Y", "_scene", "_args", "_schedule", "_particle_run", "_ints",
                        "_ts", "_one", "_one_scene", "_status_done",
                        "_modules", "_stages"):
            state.pop(derived, None)
        state["_y"] = np.array(self._y)
        state["_control"] = np.array(self._control)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._y = aligned.copy(self._y)
        self._control = aligned.copy(self._control)
        self._Y = self._y.reshape(self.n, 2, self.dim)
        self._scene = None  # packed again from the forces and planes on first use
        self._args = ()
        self._modules = {}
        self._stages = {}

    def __repr__(self) -> str:
        names = ", ".join(type(f).__name__ for f in self._forces)
        return (f"ParticleSystem(n={self.n}, d={self.dim}, t={self.t:g}, forces=[{names}], "
                f"planes={len(self._planes)})")
