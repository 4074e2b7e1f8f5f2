"""Force objects: validated parameters that a ``ParticleSystem`` packs for the kernels.

Units are SI throughout: positions in m, velocities in m/s, masses in kg, forces in N.
A force is bound to one system by ``ParticleSystem.add``, which checks it against the system's
particle count ``n`` and dimension ``d``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import ArrayLike

from . import validate as ck
from .errors import ForceFieldError
from .kernels.layout import (
    F_CONTROL,
    F_DRAG,
    F_GRAVITY,
    F_MAGNETIC,
    PP_DRAG,
    PP_QB,
    SP_KD,
    SP_KS,
    SP_PARAMS,
    SP_REST,
    SP_ROWS,
    VX_AXIS,
    VX_C,
    VX_COLS,
    VX_CORE,
    VX_MAG,
    VX_PULL,
    VX_TIGHT,
)
from .scene import PackedScene


def _frozen(arr: np.ndarray) -> np.ndarray:
    """``arr`` (a copy the force owns) made read-only, so that a force's parameters can only
    change through a new force object, never behind the system's back."""
    arr.setflags(False)  # write=False, positional: a sixth of ``arr.flags.writeable = False``
    return arr


_T = TypeVar("_T")


def _shallow_copy(obj: _T) -> _T:
    """A new object of ``obj``'s class sharing its attributes (``copy.copy`` without the
    pickling protocol's detour, a fifth of its cost)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    return new


class Force:
    """Base class. Subclasses validate in ``__init__`` and ``bind`` and write arrays in ``pack``."""

    def bind(self, x: np.ndarray) -> None:
        """Check the force against the system's positions ``x`` of shape ``(n, d)``."""

    def bound_to(self, x: np.ndarray) -> Force:
        """The object a system stores once ``bind`` accepted it (self unless state is filled in
        from the positions ``x``)."""
        return self

    def pack(self, scene: PackedScene) -> None:
        raise NotImplementedError

    def potential_energy(self, x: np.ndarray, m: np.ndarray) -> float:
        """Potential energy (J) at positions ``x``; 0 for forces that have none."""
        return 0.0


class Gravity(Force):
    """Uniform gravity, f = m g, with ``g`` the acceleration (m/s^2), a vector of length d."""

    def __init__(self, g: ArrayLike = (0.0, -9.81)) -> None:
        self.g = _frozen(ck.vector("g", g))

    def bind(self, x: np.ndarray) -> None:
        if self.g.shape[0] != x.shape[1]:
            raise ValueError(f"Gravity g must have length d={x.shape[1]}, got {self.g.shape[0]}")

    def pack(self, scene: PackedScene) -> None:
        scene.g[: scene.d] += self.g
        scene.flags[F_GRAVITY] = 1

    def potential_energy(self, x: np.ndarray, m: np.ndarray) -> float:
        free = np.isfinite(m)
        return float(-np.sum(m[free] * (x[free] @ self.g)))


class ViscousDrag(Force):
    """Linear drag f = -k v, k (kg/s) >= 0: a scalar or one value per particle."""

    def __init__(self, k: ArrayLike = 0.1) -> None:
        if type(k) is float and 0.0 <= k < math.inf:  # the common case, without the checks' calls
            self.k = _frozen(np.array(k))
        else:
            self.k = _frozen(ck.non_negative_array("k", ck.as_array("k", k)))

    def bind(self, x: np.ndarray) -> None:
        if self.k.ndim and self.k.shape != (x.shape[0],):  # k is finite: only its length can fail
            ck.per_item("k", self.k, x.shape[0])

    def pack(self, scene: PackedScene) -> None:
        scene.pp[PP_DRAG] += self.k  # a scalar or one value per particle (checked by bind)
        scene.flags[F_DRAG] = 1


#: whether ``ks``, ``kd`` and ``rest`` are all of ``sp_par``'s parameter rows (then a
#: ``DampedSprings`` of scalar parameters keeps its packed ``sp_par`` as one block: those rows,
#: then the implicit solve's, zeros until it writes them)
_SPRING_BLOCK = (SP_KS, SP_KD, SP_REST) == tuple(range(SP_PARAMS))
_NO_JACOBIANS = (0.0,) * (SP_ROWS - SP_PARAMS)


def _links_itself(ij: np.ndarray) -> bool:
    """Whether a pair of the few ``ij`` ``(k, 2)`` joins a particle to itself (in Python:
    cheaper than a NumPy call for a few pairs)."""
    for i, j in ij.tolist():
        if i == j:
            return True
    return False


class DampedSprings(Force):
    """Damped springs between particle pairs (Witkin & Baraff's law), f_j = -f_i.

    f_i = -[ks (|dx| - r) + kd (dv . dx) / |dx|] dx / |dx| with dx = x_i - x_j, dv = v_i - v_j.

    :param pairs: ``(n_springs, 2)`` particle indices.
    :param ks: stiffness (N/m) >= 0, scalar or one per spring.
    :param kd: damping (kg/s) >= 0, scalar or one per spring.
    :param rest: rest length (m) >= 0, scalar or one per spring; ``None`` takes the lengths at the
        time the springs are added to a system.
    """

    def __init__(self, pairs: ArrayLike, ks: ArrayLike = 100.0, kd: ArrayLike = 0.0,
                 rest: ArrayLike | None = None) -> None:
        ij = ck.index_array("pairs", pairs, (None, 2))  # a copy: the caller's array may change
        ns = ij.shape[0]
        linked = _links_itself(ij) if ns <= ck.SMALL else bool((ij[:, 0] == ij[:, 1]).any())
        if linked:
            s = int(np.flatnonzero(ij[:, 0] == ij[:, 1])[0])
            raise ValueError(f"pairs[{s}] links particle {ij[s, 0]} to itself; a spring must "
                             "join two different particles")
        self.pairs = _frozen(ij)
        #: ``ks``, ``kd`` and ``rest`` as the rows of ``sp_par`` (``None`` once one changes):
        #: packed with one copy
        self._par: np.ndarray | None = None
        if (_SPRING_BLOCK and type(ks) is float and type(kd) is float and type(rest) is float
                and 0.0 <= ks < math.inf and 0.0 <= kd < math.inf and 0.0 <= rest < math.inf):
            # the common case, three scalars: one array, whose rows are the parameters
            par = np.empty((SP_ROWS, ns))
            # every spring's column: rows SP_KS, SP_KD, SP_REST, then zeros
            par.T[...] = (ks, kd, rest, *_NO_JACOBIANS)
            self._par = _frozen(par)
            self.ks, self.kd, self.rest = par[SP_KS], par[SP_KD], par[SP_REST]
            return
        self.ks = _frozen(ck.non_negative_per_item("ks", ks, ns, what="spring"))
        self.kd = _frozen(ck.non_negative_per_item("kd", kd, ns, what="spring"))
        self.rest = None if rest is None else _frozen(ck.non_negative_per_item(
            "rest", rest, ns, what="spring"))

    def __getstate__(self) -> dict[str, object]:
        """Pickled (and copied) without the block ``_par``: a copy's parameter arrays are its
        own, and it packs them row by row."""
        state = self.__dict__.copy()
        state.pop("_par", None)
        return state

    def bind(self, x: np.ndarray) -> None:
        n = x.shape[0]
        if 0 < self.pairs.size <= ck.SMALL:  # in Python: fewer NumPy calls
            flat = self.pairs.ravel().tolist()
            if min(flat) >= 0 and max(flat) < n:
                return
        bad = (self.pairs < 0) | (self.pairs >= n)
        if bad.any():
            s = int(np.flatnonzero(bad.any(axis=1))[0])
            raise ValueError(f"pairs[{s}] = {self.pairs[s].tolist()} is out of range: particle "
                             f"indices must lie in [0, {n - 1}]")

    def bound_to(self, x: np.ndarray) -> DampedSprings:
        """With ``rest=None``, a copy holding the lengths at positions ``x``, so one object can
        be added to several systems; otherwise self."""
        if self.rest is not None:
            return self
        bound = _shallow_copy(self)
        bound._par = None
        dx = x[self.pairs[:, 0]] - x[self.pairs[:, 1]]
        # np.linalg.norm(dx, axis=1)'s own sum, without its dispatch (a third of the cost)
        bound.rest = _frozen(np.sqrt(np.add.reduce(dx * dx, axis=1)))
        return bound

    def _rest(self) -> np.ndarray:
        if self.rest is None:
            raise RuntimeError("rest=None springs get their lengths when added to a system")
        return self.rest

    def replaced(self, local: np.ndarray, ks: ArrayLike | None, kd: ArrayLike | None,
                 rest: ArrayLike | None) -> DampedSprings:
        """A copy with the stiffness, damping and/or rest length of springs ``local`` (indices
        into this object's pairs) changed; each a scalar or one value per index, >= 0."""
        new = _shallow_copy(self)
        new._par = None
        k = local.shape[0]
        for name, value in (("ks", ks), ("kd", kd), ("rest", rest)):
            if value is None:
                continue
            taken = ck.non_negative_per_item(name, value, k, what="index")
            arr = np.array(getattr(self, name) if name != "rest" else self._rest())
            arr[local] = taken
            setattr(new, name, _frozen(arr))
        return new

    def pack(self, scene: PackedScene) -> None:
        block = getattr(self, "_par", None)  # absent in an object pickled before it existed
        if block is not None:
            par = block.copy()
        else:  # the parameter rows, then the implicit solve's (zeros until it writes them)
            par = np.zeros((SP_ROWS, self.pairs.shape[0]))
            par[SP_KS] = self.ks
            par[SP_KD] = self.kd
            par[SP_REST] = self._rest()
        scene.add_springs(self.pairs, par)  # par is this scene's own

    def potential_energy(self, x: np.ndarray, m: np.ndarray) -> float:
        length = np.linalg.norm(x[self.pairs[:, 0]] - x[self.pairs[:, 1]], axis=1)
        return float(0.5 * np.sum(self.ks * (length - self._rest()) ** 2))


def field_vector(B: np.ndarray) -> tuple[np.ndarray, bool]:
    """A magnetic field (T) given as a scalar (out of a 2-D plane) or a 3-vector: the 3-vector
    and whether it was given as the planar scalar."""
    if B.ndim == 0:
        return np.array([0.0, 0.0, float(B)]), True
    if B.shape == (3,):
        return B, False
    raise ValueError(f"B must be a scalar (2-D, out of plane) or a 3-vector, got shape "
                     f"{B.shape}")


def check_field_dim(B: np.ndarray, planar: bool, d: int) -> None:
    """Refuse a field ``B`` (3-vector, T) that a ``d``-dimensional scene cannot take."""
    if d == 2 and not planar and np.any(B[:2] != 0.0):
        raise ValueError("B in a 2-D scene must be the out-of-plane scalar (or a 3-vector "
                         f"along z), got {B.tolist()}")
    if d == 3 and planar:
        raise ValueError("B in a 3-D scene must be a 3-vector, got a scalar")


class MagneticField(Force):
    """Uniform magnetic field, f = q v x B.

    :param B: field (T); in 2-D a scalar, the component out of the plane (+z), in 3-D a 3-vector.
    :param q: charge (C), a scalar or one value per particle.

    A positive charge in 2-D with B > 0 circles clockwise, with radius m|v|/(|q|B) and period
    2 pi m / (|q| B).
    """

    def __init__(self, B: ArrayLike, q: ArrayLike = 1.0) -> None:
        B_vec, self.planar = field_vector(ck.as_array("B", B))
        self.B = _frozen(B_vec)
        self.q = _frozen(ck.as_array("q", q))

    def bind(self, x: np.ndarray) -> None:
        check_field_dim(self.B, self.planar, x.shape[1])
        q = ck.per_item("q", self.q, x.shape[0])
        with np.errstate(over="ignore"):
            qB = self.B[:, None] * q[None, :]
        if not np.isfinite(qB).all():
            raise ValueError(f"q * B must be finite in float64 (|q B| <= 1.8e308 C T), got "
                             f"B = {self.B.tolist()} and q up to {float(np.abs(q).max()):g}")

    def pack(self, scene: PackedScene) -> None:
        q = ck.per_item("q", self.q, scene.n)
        scene.pp[PP_QB:PP_QB + 3] += self.B[:, None] * q[None, :]
        scene.flags[F_MAGNETIC] = 1


class Vortex(Force):
    """A swirl about an axis (the seed's vortex approximation), softened near the axis.

    f = magnitude (axis x r) / R_c^(tightness + 1), with r the offset from the axis and
    R_c = sqrt(|r|^2 + core^2): strength magnitude / R^tightness for R >> core, zero on the axis.
    Positive magnitude turns counter-clockwise seen from the tip of the axis (in 2-D the axis is
    +z, out of the plane).

    :param center: a point on the axis (m), length d.
    :param magnitude: strength (N m^tightness); its sign sets the sense of rotation.
    :param tightness: falloff exponent >= 0.
    :param axis: axis direction (3-D only; normalised).
    :param core: softening radius (m) > 0.
    """

    pull = 0.0

    def __init__(self, center: ArrayLike, magnitude: float = 1.0, tightness: float = 1.0,
                 axis: ArrayLike = (0.0, 0.0, 1.0), core: float = 0.05) -> None:
        self.center = _frozen(ck.vector("center", center))
        self.magnitude = ck.real("magnitude", magnitude)
        self.tightness = ck.non_negative("tightness", tightness)
        self.axis = _frozen(ck.unit_vector("axis", axis, dims=(3,)))
        self.core = ck.positive("core", core)

    def bind(self, x: np.ndarray) -> None:
        d = x.shape[1]
        if self.center.shape[0] != d:
            raise ValueError(f"center must have length d={d}, got {self.center.shape[0]}")
        if d == 2 and abs(abs(self.axis[2]) - 1.0) > 1e-12:
            raise ValueError("in a 2-D scene the vortex axis is out of the plane: axis must be "
                             f"(0, 0, +-1), got {self.axis.tolist()}")

    def row(self, d: int) -> np.ndarray:
        """The packed row ``(VX_COLS,)`` of this vortex in a ``d``-dimensional scene (in 2-D the
        axis is +-z and its sign goes into the magnitude)."""
        row = np.zeros(VX_COLS)
        row[VX_C:VX_C + d] = self.center
        row[VX_AXIS:VX_AXIS + 3] = self.axis
        sense = 1.0 if d == 3 else float(np.sign(self.axis[2]))
        row[VX_MAG] = self.magnitude * sense
        row[VX_TIGHT] = self.tightness
        row[VX_PULL] = self.pull
        row[VX_CORE] = self.core
        return row

    def pack(self, scene: PackedScene) -> None:
        scene.add_rows("vort", self.row(scene.d)[None])

    @classmethod
    def from_row(cls, row: np.ndarray, d: int) -> Vortex:
        """The vortex (of this class) whose packed row in a ``d``-dimensional scene is ``row``
        (the inverse of ``row``; a batch copy's vortex may differ from its template's)."""
        self = cls.__new__(cls)
        self.center = _frozen(np.array(row[VX_C:VX_C + d]))
        self.axis = _frozen(np.array(row[VX_AXIS:VX_AXIS + 3]))
        sense = 1.0 if d == 3 else float(np.sign(self.axis[2]))
        self.magnitude = float(row[VX_MAG]) * sense
        self.tightness = float(row[VX_TIGHT])
        self.core = float(row[VX_CORE])
        if cls is not Vortex:
            self.pull = float(row[VX_PULL])
        return self

    def replaced(self, **changes: object) -> Vortex:
        """A new vortex (or tornado) with the given parameters changed, validated as by the
        constructor: ``center``, ``magnitude``, ``tightness``, ``axis``, ``core`` (and
        ``pull`` for a ``Tornado``)."""
        params = {"center": self.center, "magnitude": self.magnitude,
                  "tightness": self.tightness, "axis": self.axis, "core": self.core}
        if isinstance(self, Tornado):
            params["pull"] = self.pull
        unknown = set(changes) - set(params)
        if unknown:
            raise ValueError(f"unknown {type(self).__name__} parameters {sorted(unknown)}; "
                             f"it takes {', '.join(params)}")
        params.update(changes)
        return type(self)(**params)  # type: ignore[arg-type]


class Tornado(Vortex):
    """A vortex plus a pull along its axis that grows near it (3-D only).

    f = vortex swirl + pull axis / R_c, after the seed's T(0, -1/sqrt(R^2), 0) for a y axis:
    ``pull`` (N m) < 0 drags particles down the axis, > 0 lifts them.
    """

    def __init__(self, center: ArrayLike, magnitude: float = 1.0, pull: float = -1.0,
                 tightness: float = 1.0, axis: ArrayLike = (0.0, 0.0, 1.0),
                 core: float = 0.05) -> None:
        super().__init__(center, magnitude, tightness, axis, core)
        self.pull = ck.real("pull", pull)

    def bind(self, x: np.ndarray) -> None:
        if x.shape[1] != 3:
            raise ValueError("a Tornado must be in a 3-D scene (its pull is along the axis, out "
                             "of a 2-D plane); use Vortex in 2-D")
        super().bind(x)


FieldFunction = Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]


class ForceField(Force):
    """A user force field f(x, v, t): ``fn(t, x, v, f)`` adds forces (N) into ``f``.

    ``t`` is the time (s); ``x``, ``v`` and ``f`` are C-contiguous ``(n, d)`` float64 arrays.
    ``fn`` is a Python function in the numba subset (or an ``@numba.njit`` function); it is
    compiled once into a C callback whose address the kernels take, so the simulator's kernels are
    not recompiled for it. An exception cannot cross a C callback, so the callback catches it,
    sets every force to NaN (which stops the step at the last finite state) and raises a flag:
    the run that called it then raises ``sim.ForceFieldError``, chained to the exception ``fn``
    raises when called again at that state, where it does. A system takes one ``ForceField``.
    """

    def __init__(self, fn: FieldFunction) -> None:
        import inspect

        from numba import carray, cfunc, njit
        from numba.core.errors import NumbaError
        from numba.core.registry import CPUDispatcher

        from .kernels.field import C_SIGNATURE

        if not (inspect.isfunction(fn) or isinstance(fn, CPUDispatcher)):
            raise ValueError(f"fn must be a Python function fn(t, x, v, f) (or an @numba.njit "
                             f"one), got {fn!r}")
        user = fn if isinstance(fn, CPUDispatcher) else njit(fn)
        self.raised = np.zeros(1, dtype=np.int64)  # set to 1 by the callback when fn raised
        flag_address = self.raised.ctypes.data

        def trampoline(t, xp, vp, fp, n, d):  # pragma: no cover - runs compiled
            f = carray(fp, (n, d))
            try:
                user(t, carray(xp, (n, d)), carray(vp, (n, d)), f)
            except Exception:
                _raise_flag(flag_address)
                for i in range(n):
                    for a in range(d):
                        f[i, a] = np.nan

        self.fn = fn
        self.user = user
        try:
            self.cfunc = cfunc(C_SIGNATURE)(trampoline)
        except NumbaError as exc:  # the user's code, not the simulator's: say so, briefly
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            why = next((ln for ln in lines if not ln.startswith("Failed in")), str(exc))
            raise ValueError(
                f"fn must be a function fn(t, x, v, f) that numba compiles in nopython mode "
                f"(t a float in s; x, v, f (n, d) float64 arrays, forces added into f); "
                f"compiling {getattr(fn, '__name__', fn)!r} failed: {why.strip()}") from exc
        self.address = int(self.cfunc.address)

    def __reduce__(self) -> tuple[type[ForceField], tuple[FieldFunction]]:
        """Pickled as its function (by reference, as pickle stores functions); unpickling
        compiles the callback again (about half a second)."""
        return (ForceField, (self.fn,))

    def pack(self, scene: PackedScene) -> None:
        if scene.field:
            raise ValueError("a system takes one ForceField; sum several fields in one function")
        scene.field = self.address
        scene.field_raised = self.raised
        scene.keep_alive.append(self)

    def take_error(self, t: float, x: np.ndarray, v: np.ndarray,
                   dt: float = 0.0) -> ForceFieldError | None:
        """If ``fn`` raised since the last call, clear the flag and return the error to raise.

        It is chained to ``fn``'s own exception where calling ``fn`` again at the last finite
        state (positions ``x``, velocities ``v`` ``(n, d)``) at time ``t`` or ``t + dt`` (s),
        the ends of the step that failed, raises it.
        """
        if not self.raised[0]:
            return None
        self.raised[0] = 0
        cause: BaseException | None = None
        for when in (t, t + dt) if dt else (t,):
            try:
                self.user(when, np.ascontiguousarray(x), np.ascontiguousarray(v),
                          np.zeros(x.shape))
            except Exception as exc:  # any exception of the user's function
                cause = exc
                break
        where = (f": {type(cause).__name__}: {cause}" if cause is not None else
                 " at an intermediate stage (calling it again at the step's ends does not "
                 "raise)")
        err = ForceFieldError(
            f"the ForceField function {getattr(self.fn, '__name__', self.fn)!r} raised an "
            f"exception in the step from t={t:.6g} s{where}; the system is left at the last "
            "finite state", t=t)
        err.__cause__ = cause
        return err


@intrinsic
def _raise_flag(typingctx, address):  # pragma: no cover - compiled
    """Store the int64 1 at ``address`` (a ``ForceField``'s ``raised`` flag)."""
    sig = types.void(address)

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], ir.IntType(64).as_pointer())
        builder.store(ir.Constant(ir.IntType(64), 1), ptr)
        return context.get_dummy_value()

    return sig, codegen


class ControlForce(Force):
    """A force per particle set from outside between steps (``ParticleSystem.control``), in N.

    It is held constant during a step; the Gymnasium environments drive particles through it.
    """

    def pack(self, scene: PackedScene) -> None:
        scene.flags[F_CONTROL] = 1


__all__ = [
    "ControlForce",
    "DampedSprings",
    "Force",
    "ForceField",
    "Gravity",
    "MagneticField",
    "Tornado",
    "ViscousDrag",
    "Vortex",
]
