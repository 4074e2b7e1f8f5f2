"""Force kernels: each adds one force law into the accumulator ``f`` of shape ``(n, d)``.

The state ``Y`` has shape ``(n, 2, d)``: ``Y[i, 0]`` is x_i (m), ``Y[i, 1]`` is v_i (m/s).
Pinned particles (inverse mass 0) receive no force; their derivative is ``[v, 0]``.
"""

import math

from .field import call_field
from .jit import inline_kernel, kernel
from .layout import (
    F_CONTROL,
    F_DRAG,
    F_GRAVITY,
    F_MAGNETIC,
    PP_DRAG,
    PP_M,
    PP_MINV,
    PP_QB,
    SP_KD,
    SP_KS,
    SP_REST,
    VX_AXIS,
    VX_C,
    VX_CORE,
    VX_MAG,
    VX_PULL,
    VX_TIGHT,
)


@inline_kernel
def set_particle_forces(pp, g, flags, ctrl, Y, f):
    """Set ``f`` to the forces that act on each particle alone, for every particle: the sum of
    ``particle_force``, bitwise (the same terms in the same order), but one loop per force the
    scene has. A loop free of tests runs faster than one that asks each particle which forces
    exist while the scene fits in the cache (a gravity-only derivative took 1.4x as long); a
    scene too large for it streams ``f`` once per loop, so the streamed kernels of
    :mod:`sim.kernels.fused` call ``particle_force`` in one pass instead."""
    if f.shape[1] == 2:
        _set_particle_forces(pp, g, flags, ctrl, Y, f, 2)
    else:
        _set_particle_forces(pp, g, flags, ctrl, Y, f, 3)


@inline_kernel
def _set_particle_forces(pp, g, flags, ctrl, Y, f, d):
    n = f.shape[0]
    if flags[F_GRAVITY] != 0:
        for i in range(n):
            m = _gravity_mass(pp, i)
            for a in range(d):
                f[i, a] = 0.0 + m * g[a]
    else:
        for i in range(n):
            for a in range(d):
                f[i, a] = 0.0
    if flags[F_DRAG] != 0:
        for i in range(n):
            k = pp[PP_DRAG, i]
            for a in range(d):
                f[i, a] -= k * Y[i, 1, a]
    if flags[F_CONTROL] != 0:
        for i in range(n):
            for a in range(d):
                f[i, a] += ctrl[i, a]
    if flags[F_MAGNETIC] != 0:
        for i in range(n):
            _add_magnetic(pp, Y, f, i, d)


@inline_kernel
def particle_force(pp, g, grav, drag, control, magnetic, ctrl, Y, f, i, d):
    """Set ``f[i]`` to the forces on particle i alone: gravity m g (free particles only), drag
    -k v, the control force u and the Lorentz force q v x B (``_add_magnetic``). The flags say
    which forces the scene has: an absent force costs nothing. ``d`` is a constant (2 or 3)
    once inlined, so the component loop unrolls."""
    m = _gravity_mass(pp, i)
    k = pp[PP_DRAG, i]
    for a in range(d):
        fa = 0.0
        if grav:
            fa += m * g[a]
        if drag:
            fa -= k * Y[i, 1, a]
        if control:
            fa += ctrl[i, a]
        f[i, a] = fa
    if magnetic:
        _add_magnetic(pp, Y, f, i, d)


@inline_kernel
def _gravity_mass(pp, i):
    """The mass gravity pulls on: 0 for a pinned particle (whose mass is inf)."""
    return pp[PP_M, i] if pp[PP_MINV, i] > 0.0 else 0.0


@inline_kernel
def _add_magnetic(pp, Y, f, i, d):
    """Add the Lorentz force q v x B on particle i (``pp`` holds q B; in 2-D B is the
    out-of-plane scalar)."""
    if d == 2:
        qbz = pp[PP_QB + 2, i]
        f[i, 0] += qbz * Y[i, 1, 1]
        f[i, 1] -= qbz * Y[i, 1, 0]
    else:
        bx = pp[PP_QB, i]
        by = pp[PP_QB + 1, i]
        bz = pp[PP_QB + 2, i]
        vx = Y[i, 1, 0]
        vy = Y[i, 1, 1]
        vz = Y[i, 1, 2]
        f[i, 0] += vy * bz - vz * by
        f[i, 1] += vz * bx - vx * bz
        f[i, 2] += vx * by - vy * bx


@inline_kernel
def add_springs(Y, sp_ij, sp_par, f):
    """Damped springs (Witkin & Baraff): with dx = x_i - x_j, dv = v_i - v_j, L = |dx|,

    f_i = -[ks (L - r) + kd (dv . dx) / L] dx / L,   f_j = -f_i.

    At L = 0 the direction is undefined and the force is zero (an unstable equilibrium), so
    coincident end points give a finite force.
    """
    if f.shape[1] == 2:
        _add_springs(Y, sp_ij, sp_par, f, 2)
    else:
        _add_springs(Y, sp_ij, sp_par, f, 3)


@inline_kernel
def _add_springs(Y, sp_ij, sp_par, f, d):
    for s in range(sp_ij.shape[0]):
        i = sp_ij[s, 0]
        j = sp_ij[s, 1]
        ll = 0.0
        for a in range(d):
            dxa = Y[i, 0, a] - Y[j, 0, a]
            ll += dxa * dxa
        ll = math.sqrt(ll)
        if ll == 0.0:
            continue
        inv = 1.0 / ll
        vdot = 0.0
        for a in range(d):
            vdot += (Y[i, 1, a] - Y[j, 1, a]) * (Y[i, 0, a] - Y[j, 0, a])
        mag = sp_par[s, SP_KS] * (ll - sp_par[s, SP_REST]) + sp_par[s, SP_KD] * vdot * inv
        for a in range(d):
            fa = -mag * (Y[i, 0, a] - Y[j, 0, a]) * inv
            f[i, a] += fa
            f[j, a] -= fa


@kernel
def add_vortices(Y, vort, f):
    """Vortex and tornado fields (the seed's approximation, softened on the axis).

    With r the offset of x from the axis and R_c = sqrt(|r|^2 + core^2):
    f = magnitude (axis x r) / R_c^(tightness + 1) + pull axis / R_c.
    Far from the axis the swirl has strength magnitude / R^tightness; on the axis it is 0 and
    the pull is finite. In 2-D the axis is out of the plane and the pull does not apply.
    """
    n, d = f.shape
    for k in range(vort.shape[0]):
        mag = vort[k, VX_MAG]
        tight = vort[k, VX_TIGHT]
        pull = vort[k, VX_PULL]
        core2 = vort[k, VX_CORE] * vort[k, VX_CORE]
        ax = vort[k, VX_AXIS]
        ay = vort[k, VX_AXIS + 1]
        az = vort[k, VX_AXIS + 2]
        for i in range(n):
            rx = Y[i, 0, 0] - vort[k, VX_C]
            ry = Y[i, 0, 1] - vort[k, VX_C + 1]
            if d == 2:
                if rx == 0.0 and ry == 0.0:
                    continue  # on the axis: no swirl (and no 0 * inf)
                rc = math.sqrt(rx * rx + ry * ry + core2)
                s = mag / rc ** (tight + 1.0)
                f[i, 0] -= s * ry
                f[i, 1] += s * rx
            else:
                rz = Y[i, 0, 2] - vort[k, VX_C + 2]
                along = rx * ax + ry * ay + rz * az
                rx -= along * ax
                ry -= along * ay
                rz -= along * az
                r2 = rx * rx + ry * ry + rz * rz
                rc = math.sqrt(r2 + core2)
                s = mag / rc ** (tight + 1.0) if r2 > 0.0 else 0.0
                p = pull / rc
                f[i, 0] += s * (ay * rz - az * ry) + p * ax
                f[i, 1] += s * (az * rx - ax * rz) + p * ay
                f[i, 2] += s * (ax * ry - ay * rx) + p * az


@kernel
def copy_xv(Y, fxv):
    """Copy positions and velocities into ``fxv[1]`` and ``fxv[2]``, contiguous ``(n, d)``."""
    n = Y.shape[0]
    d = Y.shape[2]
    for i in range(n):
        for a in range(d):
            fxv[1, i, a] = Y[i, 0, a]
            fxv[2, i, a] = Y[i, 1, a]


@inline_kernel
def add_coupled_forces(t, Y, field, sp_ij, sp_par, vort, f, fxv):
    """Add the forces that are not one particle's alone into ``f``: springs, vortex fields and
    the user field (which sees the whole state). Each is skipped when the scene has none.
    Inlined: a call per derivative would cost a small scene more than the checks."""
    if sp_ij.shape[0] > 0:
        add_springs(Y, sp_ij, sp_par, f)
    if vort.shape[0] > 0:
        add_vortices(Y, vort, f)
    if field != 0:
        copy_xv(Y, fxv)
        call_field(field, t, fxv[1], fxv[2], f)
