"""Force objects: validated parameters that a ``ParticleSystem`` packs for the kernels.

Units are SI throughout: positions in m, velocities in m/s, masses in kg, forces in N.
A force is bound to one system by ``ParticleSystem.add``, which checks it against the system's
particle count ``n`` and dimension ``d``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from . import validate as ck
from .kernels.layout import (
    F_CONTROL,
    F_DRAG,
    F_GRAVITY,
    F_MAGNETIC,
    PP_DRAG,
    PP_QB,
    SP_KD,
    SP_KS,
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
        self.g = ck.vector("g", g)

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
        self.k = ck.non_negative_array("k", ck.as_array("k", k))

    def bind(self, x: np.ndarray) -> None:
        ck.per_item("k", self.k, x.shape[0])

    def pack(self, scene: PackedScene) -> None:
        scene.pp[PP_DRAG] += ck.per_item("k", self.k, scene.n)
        scene.flags[F_DRAG] = 1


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
        ij = np.asarray(pairs)
        if ij.size == 0:
            ij = ij.reshape(0, 2)
        if ij.ndim != 2 or ij.shape[1] != 2:
            raise ValueError(f"pairs must have shape (n_springs, 2), got {ij.shape}")
        if not np.issubdtype(ij.dtype, np.integer):
            raise ValueError(f"pairs must hold integer particle indices, got dtype {ij.dtype}")
        if (ij[:, 0] == ij[:, 1]).any():
            s = int(np.flatnonzero(ij[:, 0] == ij[:, 1])[0])
            raise ValueError(f"pairs[{s}] links particle {ij[s, 0]} to itself; a spring must "
                             "join two different particles")
        self.pairs = np.ascontiguousarray(ij, dtype=np.int64)
        ns = self.pairs.shape[0]
        self.ks = ck.non_negative_array("ks", ck.per_item("ks", ks, ns, what="spring"))
        self.kd = ck.non_negative_array("kd", ck.per_item("kd", kd, ns, what="spring"))
        self.rest = None if rest is None else ck.non_negative_array(
            "rest", ck.per_item("rest", rest, ns, what="spring"))

    def bind(self, x: np.ndarray) -> None:
        n = x.shape[0]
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
        bound = copy.copy(self)
        bound.rest = np.linalg.norm(x[self.pairs[:, 0]] - x[self.pairs[:, 1]], axis=1)
        return bound

    def _rest(self) -> np.ndarray:
        if self.rest is None:
            raise RuntimeError("rest=None springs get their lengths when added to a system")
        return self.rest

    def pack(self, scene: PackedScene) -> None:
        par = np.zeros((SP_ROWS, self.pairs.shape[0]))
        par[SP_KS] = self.ks
        par[SP_KD] = self.kd
        par[SP_REST] = self._rest()
        scene.add_rows("sp_ij", self.pairs)
        scene.add_columns("sp_par", par)

    def potential_energy(self, x: np.ndarray, m: np.ndarray) -> float:
        length = np.linalg.norm(x[self.pairs[:, 0]] - x[self.pairs[:, 1]], axis=1)
        return float(0.5 * np.sum(self.ks * (length - self._rest()) ** 2))


class MagneticField(Force):
    """Uniform magnetic field, f = q v x B.

    :param B: field (T); in 2-D a scalar, the component out of the plane (+z), in 3-D a 3-vector.
    :param q: charge (C), a scalar or one value per particle.

    A positive charge in 2-D with B > 0 circles clockwise, with radius m|v|/(|q|B) and period
    2 pi m / (|q| B).
    """

    def __init__(self, B: ArrayLike, q: ArrayLike = 1.0) -> None:
        self.B = ck.as_array("B", B)
        if self.B.ndim == 0:
            self.B = np.array([0.0, 0.0, float(self.B)])
            self.planar = True
        elif self.B.shape == (3,):
            self.planar = False
        else:
            raise ValueError(f"B must be a scalar (2-D, out of plane) or a 3-vector, "
                             f"got shape {self.B.shape}")
        self.q = ck.as_array("q", q)

    def bind(self, x: np.ndarray) -> None:
        d = x.shape[1]
        if d == 2 and not self.planar and np.any(self.B[:2] != 0.0):
            raise ValueError("B in a 2-D scene must be the out-of-plane scalar (or a 3-vector "
                             f"along z), got {self.B.tolist()}")
        if d == 3 and self.planar:
            raise ValueError("B in a 3-D scene must be a 3-vector, got a scalar")
        ck.per_item("q", self.q, x.shape[0])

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
        self.center = ck.vector("center", center)
        self.magnitude = ck.real("magnitude", magnitude)
        self.tightness = ck.non_negative("tightness", tightness)
        self.axis = ck.vector("axis", axis, dims=(3,))
        norm = float(np.linalg.norm(self.axis))
        if norm == 0.0:
            raise ValueError("axis must be a non-zero vector")
        self.axis = self.axis / norm
        self.core = ck.positive("core", core)

    def bind(self, x: np.ndarray) -> None:
        d = x.shape[1]
        if self.center.shape[0] != d:
            raise ValueError(f"center must have length d={d}, got {self.center.shape[0]}")
        if d == 2 and abs(abs(self.axis[2]) - 1.0) > 1e-12:
            raise ValueError("in a 2-D scene the vortex axis is out of the plane: axis must be "
                             f"(0, 0, +-1), got {self.axis.tolist()}")

    def pack(self, scene: PackedScene) -> None:
        row = np.zeros((1, VX_COLS))
        row[0, VX_C:VX_C + scene.d] = self.center
        row[0, VX_AXIS:VX_AXIS + 3] = self.axis
        sense = 1.0 if scene.d == 3 else float(np.sign(self.axis[2]))
        row[0, VX_MAG] = self.magnitude * sense
        row[0, VX_TIGHT] = self.tightness
        row[0, VX_PULL] = self.pull
        row[0, VX_CORE] = self.core
        scene.add_rows("vort", row)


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
    not recompiled for it. It must not raise: an exception inside a callback cannot propagate.
    """

    def __init__(self, fn: FieldFunction) -> None:
        from numba import carray, cfunc, njit
        from numba.core.registry import CPUDispatcher

        from .kernels.field import C_SIGNATURE

        if not callable(fn):
            raise ValueError(f"fn must be a function fn(t, x, v, f), got {fn!r}")
        user = fn if isinstance(fn, CPUDispatcher) else njit(fn)

        def trampoline(t, xp, vp, fp, n, d):  # pragma: no cover - runs compiled
            user(t, carray(xp, (n, d)), carray(vp, (n, d)), carray(fp, (n, d)))

        self.fn = fn
        self.cfunc = cfunc(C_SIGNATURE)(trampoline)
        self.address = int(self.cfunc.address)

    def pack(self, scene: PackedScene) -> None:
        if scene.field:
            raise ValueError("a system takes one ForceField; sum several fields in one function")
        scene.field = self.address
        scene.keep_alive.append(self.cfunc)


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
