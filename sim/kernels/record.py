"""The packed scene as one record, and the named views the kernels read it through.

``Scene`` holds the arrays of :mod:`sim.kernels.layout`: what crosses a kernel call (numba passes
a NamedTuple of arrays as one typed argument, and eleven arrays cost a call little). The
arithmetic reads them through named sub-records, views made where a kernel starts (free: a view
is a few integers), so a force law reads ``springs.rest[s]``, not ``sp_par[SP_REST, s]``:

- ``Particles``: each particle's mass, inverse mass, drag coefficient and q B (rows of ``pp``);
- ``Springs``: each spring's end points, stiffness, damping and rest length (``sp_ij``,
  rows of ``sp_par``);
- ``SpringJacobians``: each spring's force Jacobian blocks at a step's start, which the implicit
  solve writes once and its CG iterations read (the further rows of ``sp_par``);
- ``Vortices``: each vortex's centre, axis, magnitude, tightness, pull and core (columns of
  ``vort``);
- ``Planes``: each plane's point, normal, restitution, friction, contact tolerance and rest
  speed (columns of ``planes``).

gravity (``g``), the control force (``ctrl``), the user field (``field``) and the scratch
(``work``, ``fxv``) are single arrays and keep their record fields. A ``BatchSystem`` passes the
same record with a leading batch axis ``B`` on every per-copy array (``pp``, ``g``, ``ctrl``,
``sp_par``, ``vort``, ``planes``, ``work``, ``fxv``); ``field``, ``flags`` and ``sp_ij`` are
shared by the copies, and ``copy_of`` (in the kernels) takes one copy's slices.
"""

from typing import NamedTuple

import numpy as np

from .jit import view_kernel
from .layout import (
    PL_EPS,
    PL_KF,
    PL_KR,
    PL_N,
    PL_P,
    PL_REST,
    PP_DRAG,
    PP_M,
    PP_MINV,
    PP_QB,
    SP_A_AXIAL,
    SP_A_TRANSVERSE,
    SP_K_AXIAL,
    SP_K_TRANSVERSE,
    SP_KD,
    SP_KS,
    SP_REST,
    SP_U,
    VX_AXIS,
    VX_C,
    VX_CORE,
    VX_MAG,
    VX_PULL,
    VX_TIGHT,
)


class Scene(NamedTuple):
    """One scene's packed arrays (numba passes a NamedTuple of arrays as one typed argument)."""

    field: int  # address of the user force field's C callback, 0 for none
    pp: np.ndarray  # (PP_ROWS, n) per-particle parameters: mass, inverse mass, drag, q B
    g: np.ndarray  # (3,) gravitational acceleration (m/s^2)
    flags: np.ndarray  # (N_FLAGS,) int64: which per-particle forces the scene has
    ctrl: np.ndarray  # (n, d) control force (N)
    sp_ij: np.ndarray  # (n_springs, 2) int64 spring ends
    sp_par: np.ndarray  # (SP_ROWS, n_springs) stiffness (N/m), damping (kg/s), rest length (m),
    # then the implicit solve's spring Jacobians
    vort: np.ndarray  # (n_vortices, VX_COLS) vortex and tornado rows
    planes: np.ndarray  # (n_planes, PL_COLS) collision planes
    work: np.ndarray  # (WORK_ROWS, n, 2, d) scratch states
    fxv: np.ndarray  # (3, n, d) force accumulator (N), then contiguous x and v for a user field


class Particles(NamedTuple):
    """Each particle's parameters: views of the rows of ``pp`` (or of a block's columns)."""

    mass: np.ndarray  # (n,) kg, inf for a pinned particle
    inv_mass: np.ndarray  # (n,) 1/kg, 0 for a pinned particle
    drag: np.ndarray  # (n,) viscous drag coefficient k (kg/s), f = -k v
    qb: np.ndarray  # (3, n) charge times magnetic field q B (C T); in 2-D only row 2 is used


class Springs(NamedTuple):
    """Each spring's ends and parameters: ``sp_ij`` and views of the rows of ``sp_par``."""

    ends: np.ndarray  # (m, 2) int64 particle indices i, j
    stiffness: np.ndarray  # (m,) ks (N/m)
    damping: np.ndarray  # (m,) kd (kg/s)
    rest: np.ndarray  # (m,) rest length (m)


class SpringJacobians(NamedTuple):
    """Each spring's Jacobian blocks at the state a backward-Euler step starts from, written
    there by :mod:`sim.kernels.implicit` and read by every CG iteration of that step (so each
    iteration applies the blocks instead of recomputing a square root and four divisions per
    spring): views of the rows of ``sp_par`` after its parameters. With a spring's unit
    direction u, -dF/dx = k_axial u u^T + k_transverse (I - u u^T); the system matrix's block
    is axial u u^T + transverse (I - u u^T)."""

    u: np.ndarray  # (3, m) unit direction of x_i - x_j (0 for coincident ends); d rows used
    k_axial: np.ndarray  # (m,) ks (N/m), 0 for coincident ends
    k_transverse: np.ndarray  # (m,) ks max(0, 1 - rest / length) (N/m)
    axial: np.ndarray  # (m,) h kd + h^2 k_axial (kg)
    transverse: np.ndarray  # (m,) h^2 k_transverse (kg)


class Vortices(NamedTuple):
    """Each vortex or tornado: views of the columns of ``vort``."""

    centre: np.ndarray  # (k, 3) a point on the axis (m)
    axis: np.ndarray  # (k, 3) unit axis
    magnitude: np.ndarray  # (k,) swirl strength, signed by the sense of rotation
    tightness: np.ndarray  # (k,) fall-off exponent of the swirl
    pull: np.ndarray  # (k,) pull along the axis (tornado)
    core: np.ndarray  # (k,) core radius (m) softening the axis


class Planes(NamedTuple):
    """Each collision plane: views of the columns of ``planes``."""

    point: np.ndarray  # (p, 3) a point on the plane (m)
    normal: np.ndarray  # (p, 3) unit normal, pointing to the free side
    restitution: np.ndarray  # (p,) kr in [0, 1]
    friction: np.ndarray  # (p,) Coulomb coefficient kf >= 0
    eps: np.ndarray  # (p,) contact tolerance (m)
    rest_speed: np.ndarray  # (p,) normal speed below which a contact rests (m/s)


# Each view is one plain function, called as it is from Python (the tests) and compiled for the
# kernels (the ``*_of`` names): one definition of which packed row or column holds what. The
# Python side that packs the arrays (``PackedScene``, the forces' ``pack``, the setters) still
# writes through the layout constants.

def particles_view(pp):
    """The named rows of ``pp`` ``(PP_ROWS, n)``."""
    return Particles(pp[PP_M], pp[PP_MINV], pp[PP_DRAG], pp[PP_QB:PP_QB + 3])


def springs_view(sp_ij, sp_par):
    """The named springs of ``sp_ij`` ``(m, 2)`` and ``sp_par`` ``(SP_ROWS, m)``."""
    return Springs(sp_ij, sp_par[SP_KS], sp_par[SP_KD], sp_par[SP_REST])


def spring_jacobians_view(sp_par):
    """The implicit solve's named rows of ``sp_par`` ``(SP_ROWS, m)``."""
    return SpringJacobians(sp_par[SP_U:SP_U + 3], sp_par[SP_K_AXIAL], sp_par[SP_K_TRANSVERSE],
                           sp_par[SP_A_AXIAL], sp_par[SP_A_TRANSVERSE])


def vortices_view(vort):
    """The named columns of ``vort`` ``(k, VX_COLS)``."""
    return Vortices(vort[:, VX_C:VX_C + 3], vort[:, VX_AXIS:VX_AXIS + 3], vort[:, VX_MAG],
                    vort[:, VX_TIGHT], vort[:, VX_PULL], vort[:, VX_CORE])


def planes_view(planes):
    """The named columns of ``planes`` ``(p, PL_COLS)``."""
    return Planes(planes[:, PL_P:PL_P + 3], planes[:, PL_N:PL_N + 3], planes[:, PL_KR],
                  planes[:, PL_KF], planes[:, PL_EPS], planes[:, PL_REST])


#: the views as kernels, for kernels only (``view_kernel``: Python has the functions above)
particles_of = view_kernel(particles_view)
springs_of = view_kernel(springs_view)
spring_jacobians_of = view_kernel(spring_jacobians_view)
vortices_of = view_kernel(vortices_view)
planes_of = view_kernel(planes_view)


@view_kernel
def particles_block(particles, lo, hi):
    """The views of particles ``lo`` to ``hi - 1`` of ``particles``."""
    return Particles(particles.mass[lo:hi], particles.inv_mass[lo:hi], particles.drag[lo:hi],
                     particles.qb[:, lo:hi])


__all__ = ["Particles", "Planes", "Scene", "SpringJacobians", "Springs", "Vortices",
           "particles_block", "particles_of", "particles_view", "planes_of", "planes_view",
           "spring_jacobians_of", "spring_jacobians_view", "springs_of", "springs_view",
           "vortices_of", "vortices_view"]
