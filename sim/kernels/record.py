"""The packed scene as one record: what the specialised kernels take instead of a positional tuple.

The arrays are those of :mod:`sim.kernels.layout`. A ``BatchSystem`` passes the same record with
a leading batch axis ``B`` on every per-copy array (``pp``, ``g``, ``ctrl``, ``sp_par``, ``vort``,
``planes``, ``work``, ``fxv``); ``field``, ``flags`` and ``sp_ij`` are shared by the copies, and
``copy_of`` (in the kernels) takes one copy's slices.
"""

from typing import NamedTuple

import numpy as np


class Scene(NamedTuple):
    """One scene's packed arrays (numba passes a NamedTuple of arrays as one typed argument)."""

    field: int  # address of the user force field's C callback, 0 for none
    pp: np.ndarray  # (PP_ROWS, n) per-particle parameters: mass, inverse mass, drag, q B
    g: np.ndarray  # (3,) gravitational acceleration (m/s^2)
    flags: np.ndarray  # (N_FLAGS,) int64: which per-particle forces the scene has
    ctrl: np.ndarray  # (n, d) control force (N)
    sp_ij: np.ndarray  # (n_springs, 2) int64 spring ends
    sp_par: np.ndarray  # (SP_ROWS, n_springs) stiffness (N/m), damping (kg/s), rest length (m)
    vort: np.ndarray  # (n_vortices, VX_COLS) vortex and tornado rows
    planes: np.ndarray  # (n_planes, PL_COLS) collision planes
    work: np.ndarray  # (WORK_ROWS, n, 2, d) scratch states
    fxv: np.ndarray  # (3, n, d) force accumulator (N), then contiguous x and v for a user field


__all__ = ["Scene"]
