"""The packed scene: the plain arrays the compiled kernels read (see ``sim.kernels.layout``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import aligned
from .kernels.layout import N_FLAGS, PL_COLS, PP_M, PP_MINV, PP_ROWS, SP_ROWS, VX_COLS, WORK_ROWS


@dataclass
class PackedScene:
    """Arrays for one scene of ``n`` particles in ``d`` dimensions; built by ``ParticleSystem``."""

    n: int
    d: int
    pp: np.ndarray
    g: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    flags: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(N_FLAGS, dtype=np.int64))
    sp_ij: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    sp_par: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((SP_ROWS, 0)))
    vort: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, VX_COLS)))
    planes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, PL_COLS)))
    field: int = 0  # address of a user force field's C callback, 0 for none
    field_raised: np.ndarray | None = None  # the field's flag, 1 after its function raised
    keep_alive: list[Any] = dataclasses.field(default_factory=list)

    @classmethod
    def empty(cls, m: np.ndarray, d: int) -> PackedScene:
        n = m.shape[0]
        pp = aligned.zeros((PP_ROWS, n))
        pp[PP_M] = m
        with np.errstate(divide="ignore"):
            pp[PP_MINV] = np.where(np.isinf(m), 0.0, 1.0 / m)
        return cls(n=n, d=d, pp=pp)

    def add_rows(self, name: str, rows: np.ndarray) -> None:
        """Append rows to the array attribute ``name`` (spring ends, vortices, planes)."""
        setattr(self, name, np.ascontiguousarray(np.concatenate([getattr(self, name), rows])))

    def add_columns(self, name: str, columns: np.ndarray) -> None:
        """Append columns to the array attribute ``name`` (spring parameters)."""
        setattr(self, name, np.ascontiguousarray(np.concatenate([getattr(self, name), columns],
                                                                axis=1)))

    def work(self) -> tuple[np.ndarray, np.ndarray]:
        """Fresh scratch: ``work`` ``(WORK_ROWS, n, 2, d)`` and ``fxv`` ``(3, n, d)``."""
        return (aligned.zeros((WORK_ROWS, self.n, 2, self.d)),
                aligned.zeros((3, self.n, self.d)))
