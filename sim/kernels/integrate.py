"""The derivative evaluation loop and the explicit integrators, compiled together.

``deriv`` is the seed's loop: clear the force accumulators, sum every force the scene has, gather
``[v, f/m]``. The integrators see only that function and the flat state ``y``; the symplectic ones
also use the ``[x, v]`` split of each particle's block. ``advance`` runs many steps in one call,
applying collisions after each step and stopping at the first non-finite or absurdly large state
(which it rolls back to the last good one).

Every kernel takes the packed scene described in :mod:`sim.kernels.layout`, plus ``field``: the
address of a user force field (0 for none, see :mod:`sim.kernels.field`).
"""

from numba import njit

from .contact import add_contact, collide
from .field import call_field
from .forces import (
    add_control,
    add_drag,
    add_gravity,
    add_magnetic,
    add_springs,
    add_vortices,
    copy_xv,
)
from .implicit import implicit_euler_step
from .layout import (
    DIVERGED,
    F_CONTROL,
    F_DRAG,
    F_GRAVITY,
    F_MAGNETIC,
    M_EULER,
    M_IMPLICIT_EULER,
    M_MIDPOINT,
    M_RK4,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    OK,
    PP_MINV,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_TMP,
    W_Y0,
)


@njit(cache=True, _nrt=False)
def deriv(t, Y, D, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv):
    """Write dY/dt = [v, f/m] at state ``Y`` ``(n, 2, d)`` and time ``t`` into ``D``.

    ``h`` is the step length the derivative serves (it caps friction, see ``add_contact``);
    ``fxv`` ``(3, n, d)`` holds the force accumulator and the contiguous x, v a user field sees.
    """
    n, d = ctrl.shape
    f = fxv[0]
    f[:] = 0.0
    if flags[F_GRAVITY]:
        add_gravity(pp, g, f)
    if flags[F_DRAG]:
        add_drag(pp, Y, f)
    if flags[F_MAGNETIC]:
        add_magnetic(pp, Y, f)
    if flags[F_CONTROL]:
        add_control(ctrl, f)
    if sp_ij.shape[0] > 0:
        add_springs(Y, sp_ij, sp_par, f)
    if vort.shape[0] > 0:
        add_vortices(Y, vort, f)
    if field != 0:
        copy_xv(Y, fxv)
        call_field(field, t, fxv[1], fxv[2], f)
    if planes.shape[0] > 0:
        add_contact(pp, Y, planes, h, f)
    for i in range(n):
        minv = pp[i, PP_MINV]
        for a in range(d):
            D[i, 0, a] = Y[i, 1, a]
            D[i, 1, a] = f[i, a] * minv


@njit(cache=True, _nrt=False)
def _axpy(out, Y, h, K):
    """out = Y + h K over the whole state."""
    n, _, d = Y.shape
    for i in range(n):
        for c in range(2):
            for a in range(d):
                out[i, c, a] = Y[i, c, a] + h * K[i, c, a]


@njit(cache=True, _nrt=False)
def step_once(method, t, h, Y, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv):
    """Advance ``Y`` in place by one step of length ``h`` with integrator ``method``.

    Returns 0, or -1 when the implicit solve broke down.
    """
    n, _, d = Y.shape
    K1 = work[W_K1]
    K2 = work[W_K2]
    T = work[W_TMP]
    if method == M_EULER:
        deriv(t, Y, K1, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        _axpy(Y, Y, h, K1)
    elif method == M_SYMPLECTIC_EULER:
        # v' = v + h a(x, v, t); x' = x + h v'
        deriv(t, Y, K1, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        for i in range(n):
            for a in range(d):
                Y[i, 1, a] += h * K1[i, 1, a]
                Y[i, 0, a] += h * Y[i, 1, a]
    elif method == M_MIDPOINT:
        deriv(t, Y, K1, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        _axpy(T, Y, 0.5 * h, K1)
        deriv(t + 0.5 * h, T, K2, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(Y, Y, h, K2)
    elif method == M_RK4:
        K3 = work[W_K3]
        K4 = work[W_K4]
        deriv(t, Y, K1, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        _axpy(T, Y, 0.5 * h, K1)
        deriv(t + 0.5 * h, T, K2, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(T, Y, 0.5 * h, K2)
        deriv(t + 0.5 * h, T, K3, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(T, Y, h, K3)
        deriv(t + h, T, K4, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        c = h / 6.0
        for i in range(n):
            for k in range(2):
                for a in range(d):
                    Y[i, k, a] += c * (K1[i, k, a] + 2.0 * K2[i, k, a] + 2.0 * K3[i, k, a]
                                       + K4[i, k, a])
    elif method == M_VERLET:
        # velocity Verlet; forces that depend on v see the predicted velocity v + h a0
        deriv(t, Y, K1, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        hh = 0.5 * h * h
        for i in range(n):
            for a in range(d):
                T[i, 0, a] = Y[i, 0, a] + h * Y[i, 1, a] + hh * K1[i, 1, a]
                T[i, 1, a] = Y[i, 1, a] + h * K1[i, 1, a]
        deriv(t + h, T, K2, h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv)
        for i in range(n):
            for a in range(d):
                Y[i, 0, a] = T[i, 0, a]
                Y[i, 1, a] += 0.5 * h * (K1[i, 1, a] + K2[i, 1, a])
    elif method == M_IMPLICIT_EULER:
        # the derivative leaves f0 in fxv[0]; its output D is scratch (work[W_K4])
        deriv(t, Y, work[W_K4], h, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work,
              fxv)
        if implicit_euler_step(h, Y, pp, sp_ij, sp_par, work, fxv, fxv[1, 0]) < 0:
            return -1
    return 0


@njit(cache=True, _nrt=False)
def _copy(dst, src):
    n, _, d = src.shape
    for i in range(n):
        for c in range(2):
            for a in range(d):
                dst[i, c, a] = src[i, c, a]


@njit(cache=True, _nrt=False)
def _bounded(Y, max_abs):
    n, _, d = Y.shape
    for i in range(n):
        for c in range(2):
            for a in range(d):
                if not abs(Y[i, c, a]) <= max_abs:  # also catches NaN
                    return False
    return True


@njit(cache=True, _nrt=False)
def advance(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
            work, fxv, max_abs):
    """Run ``nsteps`` steps of length ``dt`` from time ``t0``; returns (status, steps done).

    ``field`` is the address of a user force field, 0 for none. On divergence ``Y`` holds the last
    finite state and the step count excludes the bad step.
    """
    Y0 = work[W_Y0]
    for k in range(nsteps):
        _copy(Y0, Y)
        failed = step_once(method, t0 + k * dt, dt, Y, field, pp, g, flags, ctrl, sp_ij, sp_par,
                           vort, planes, work, fxv)
        if planes.shape[0] > 0:
            collide(pp, Y, Y0, planes, fxv[0])
        if failed or not _bounded(Y, max_abs):
            _copy(Y, Y0)
            return DIVERGED, k
    return OK, nsteps


__all__ = ["advance", "deriv", "step_once"]
