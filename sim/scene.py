"""The packed scene: the plain arrays the compiled kernels read (see ``sim.kernels.layout``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import aligned
from .kernels.layout import (
    F_CONTROL,
    F_GRAVITY,
    N_FLAGS,
    PL_COLS,
    PP_M,
    PP_MINV,
    PP_ROWS,
    SP_ROWS,
    VX_COLS,
    WORK_ROWS,
)

_I64 = np.dtype(np.int64)

# the arrays of a scene without springs, vortices or planes: empty, so nothing can write into
# them (``add_rows`` and ``add_columns`` replace them), and shared by every such scene
_NO_SPRINGS = np.zeros((0, 2), dtype=_I64)
_NO_SPRING_PARAMETERS = np.zeros((SP_ROWS, 0))
_NO_VORTICES = np.zeros((0, VX_COLS))
_NO_PLANES = np.zeros((0, PL_COLS))


@dataclass
class PackedScene:
    """Arrays for one scene of ``n`` particles in ``d`` dimensions; built by ``ParticleSystem``.

    ``pp``, ``work`` and ``fxv`` are carved out of one aligned allocation (``empty``); the
    scratch ``work`` ``(WORK_ROWS, n, 2, d)`` and ``fxv`` ``(3, n, d)`` belong to the system the
    scene is packed for (see ``sim.kernels.layout``).
    """

    n: int
    d: int
    pp: np.ndarray
    work: np.ndarray
    fxv: np.ndarray
    g: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    flags: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(N_FLAGS, dtype=_I64))
    sp_ij: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), dtype=_I64))
    sp_par: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((SP_ROWS, 0)))
    vort: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, VX_COLS)))
    planes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, PL_COLS)))
    field: int = 0  # address of a user force field's C callback, 0 for none
    field_raised: np.ndarray | None = None  # the field's flag, 1 after its function raised
    keep_alive: list[Any] = dataclasses.field(default_factory=list)

    @staticmethod
    def block_shapes(n: int, d: int) -> tuple[tuple[int, ...], ...]:
        """The shapes of ``pp``, ``work`` and ``fxv`` for ``n`` particles in ``d`` dimensions."""
        return (PP_ROWS, n), (WORK_ROWS, n, 2, d), (3, n, d)

    @classmethod
    def empty(cls, m: np.ndarray, d: int,
              blocks: list[np.ndarray] | None = None) -> PackedScene:
        """The scene of particles of masses ``m`` (kg, ``(n,)``, inf for a pinned one) in ``d``
        dimensions, with no forces yet; ``blocks`` are zeroed aligned arrays of
        ``block_shapes(n, d)`` for ``pp``, ``work`` and ``fxv`` (by default allocated here, in
        one piece: see ``aligned.blocks``)."""
        n = m.shape[0]
        pp, work, fxv = aligned.blocks(*cls.block_shapes(n, d)) if blocks is None else blocks
        pp[PP_M] = m
        np.divide(1.0, m, pp[PP_MINV])  # 1 / inf = 0 for a pinned particle; every m > 0
        return cls(n, d, pp, work, fxv, np.zeros(3), np.zeros(N_FLAGS, _I64),
                   _NO_SPRINGS, _NO_SPRING_PARAMETERS, _NO_VORTICES, _NO_PLANES)

    def fixed_own_force(self) -> bool:
        """Whether each particle's force is its own and, out of contact, the same at every
        stage of a step: the scene has gravity and the control force at most, besides its
        planes (no springs, vortices, user field, drag or magnetic field; the kernels'
        ``fixed_own_force``)."""
        others = [k for k in range(N_FLAGS) if k not in (F_GRAVITY, F_CONTROL)]
        return (self.field == 0 and self.sp_ij.shape[0] == 0 and self.vort.shape[0] == 0
                and not self.flags[others].any())

    def add_springs(self, ij: np.ndarray, par: np.ndarray) -> None:
        """Append springs: their ends ``ij`` ``(k, 2)`` (copied) and parameters ``par``
        ``(SP_ROWS, k)`` (a fresh array, taken as it is when these are the scene's first)."""
        if self.sp_ij.shape[0] == 0:
            # a writable C-ordered copy, as the kernels take (a force's own is read-only)
            self.sp_ij = ij.copy() if ij.dtype is _I64 else ij.astype(_I64, order="C")
            self.sp_par = par
        else:
            self.add_rows("sp_ij", ij)
            self.add_columns("sp_par", par)

    def add_rows(self, name: str, rows: np.ndarray) -> None:
        """Append rows to the array attribute ``name`` (spring ends, vortices, planes): a fresh
        C-contiguous array of the attribute's dtype (the first rows copied, not concatenated)."""
        current = getattr(self, name)
        if current.shape[0] == 0 and rows.ndim == current.ndim \
                and rows.shape[1:] == current.shape[1:]:
            setattr(self, name, np.array(rows, dtype=current.dtype, order="C"))
        else:
            setattr(self, name, np.ascontiguousarray(np.concatenate([current, rows])))

    def add_columns(self, name: str, columns: np.ndarray) -> None:
        """Append columns to the array attribute ``name`` (spring parameters)."""
        current = getattr(self, name)
        if current.shape[1] == 0 and columns.shape[0] == current.shape[0]:
            setattr(self, name, np.array(columns, dtype=current.dtype, order="C"))
        else:
            setattr(self, name, np.ascontiguousarray(np.concatenate([current, columns],
                                                                    axis=1)))
