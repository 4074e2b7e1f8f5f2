"""The derivative evaluation loop and the explicit integrators, compiled together.

``deriv`` is the seed's loop: clear the force accumulators, sum every force the scene has, gather
``[v, f/m]``. The integrators see only that function and the flat state ``y``; the symplectic ones
also use the ``[x, v]`` split of each particle's block. Scenes too large for a core's cache take
the streamed form of the same integrators in :mod:`sim.kernels.fused`. A stage after the first
sums the forces again only if they can have changed (``deriv_again``). ``advance`` runs many
steps in one call, applying collisions after each step and stopping at the first non-finite or
absurdly large state (which it rolls back to the last good one).

Every kernel takes the packed scene described in :mod:`sim.kernels.layout`, plus ``field``: the
address of a user force field (0 for none, see :mod:`sim.kernels.field`).
"""

from .contact import add_listed_contacts, collide, contact_force, contact_list
from .forces import add_coupled_forces, fixed_force, set_particle_forces
from .fused import bounded, step_fused
from .implicit import implicit_euler_step
from .jit import inline_kernel, kernel
from .layout import (
    DIVERGED,
    M_EULER,
    M_IMPLICIT_EULER,
    M_MIDPOINT,
    M_RK4,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    OK,
    PP_MINV,
    W_CONTACTS,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_TMP,
    W_Y0,
)

#: state entries (2 n d) from which explicit steps are faster in the streamed kernels of
#: :mod:`sim.kernels.fused` (see ``use_streamed``): the crossover measured on this machine
#: (2 MB of L2 cache per core) is about n = 8,000 in 2-D, where RK4's six scratch states stop
#: fitting in the cache
FUSED_MIN_STATE = 32_768


@kernel
def deriv(t, Y, Yc, D, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work,
          fxv):
    """Write dY/dt = [v, f/m] at state ``Y`` ``(n, 2, d)`` and time ``t`` into ``D``.

    ``Yc`` is the state at the start of the step, which decides the resting contacts: the contact
    set is frozen over a step, so every stage sees the same smooth right-hand side (an adaptive
    method would otherwise chatter on particles at the edge of a contact band). With ``nc`` >= 0
    the particles in contact are the first ``nc`` in ``lst`` (``contact_list`` of ``Yc``); with
    -1 every particle is tested.
    ``h`` is the step length the derivative serves (it caps friction, see ``contact_force``);
    ``fxv`` ``(3, n, d)`` holds the force accumulator and the contiguous x, v a user field sees.
    """
    d = ctrl.shape[1]
    f = fxv[0]
    set_particle_forces(pp, g, flags, ctrl, Y, f)
    add_coupled_forces(t, Y, field, sp_ij, sp_par, vort, f, fxv)
    if nc > 0:
        add_listed_contacts(pp, Y, Yc, planes, h, f, lst, 0, nc)
    tested = nc < 0 and planes.shape[0] > 0
    if d == 2:
        _contact_and_gather(pp, Y, Yc, planes, h, f, D, tested, 2)
    else:
        _contact_and_gather(pp, Y, Yc, planes, h, f, D, tested, 3)


@inline_kernel
def deriv_again(t, Y, Yc, D, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
                planes, work, fxv):
    """``deriv`` at a later stage of a step, after the stage-1 ``deriv``. When the force is
    ``fixed`` over the step (``fixed_force``) the accumulator still holds it, so only
    [v, f/m] is gathered: the same numbers as summing it again, without the passes."""
    if fixed:
        gather(pp, Y, fxv[0], D)
    else:
        deriv(t, Y, Yc, D, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)


@kernel
def gather(pp, Y, f, D):
    """D = [v, f/m] at state ``Y`` with the force ``f`` (a kernel of its own: inlined at each
    stage of each method it would add seconds to the first compilation)."""
    if f.shape[1] == 2:
        for i in range(Y.shape[0]):
            _gather(pp, Y, f, D, i, 2)
    else:
        for i in range(Y.shape[0]):
            _gather(pp, Y, f, D, i, 3)


@inline_kernel
def _contact_and_gather(pp, Y, Yc, planes, h, f, D, tested, d):
    """Add each particle's contact forces if ``tested``, then gather [v, f/m] (``d`` a constant
    once inlined, so the component loops unroll; the test is outside the loop, which then
    runs faster)."""
    if tested:
        for i in range(Y.shape[0]):
            contact_force(pp, Y, Yc, planes, h, f, i, d)
            _gather(pp, Y, f, D, i, d)
    else:
        for i in range(Y.shape[0]):
            _gather(pp, Y, f, D, i, d)


@inline_kernel
def _gather(pp, Y, f, D, i, d):
    """D[i] = [v_i, f_i / m_i]."""
    minv = pp[PP_MINV, i]
    for a in range(d):
        D[i, 0, a] = Y[i, 1, a]
        D[i, 1, a] = f[i, a] * minv


@kernel
def _axpy(out, y, h, k):
    """out = y + h k on flat (1-D) views of states."""
    for s in range(y.shape[0]):
        out[s] = y[s] + h * k[s]


@kernel
def step_once(method, t, h, S, N, sf, nf, Wf, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
              planes, work, fxv):
    """One step of length ``h`` with integrator ``method`` from state ``S`` into ``N``
    (distinct arrays; of the rows of ``work`` only ``W_Y0`` may be one of them).

    ``sf``, ``nf`` and ``Wf`` are ``S``, ``N`` and ``work`` seen flat (``Wf`` is
    ``(WORK_ROWS, 2 n d)``; a reshape inside costs a small scene's step 10 ns each). Each
    stage's derivative is stored in a row of ``work`` and the states are combined in flat
    (vectorised) loops. Returns 0, or -1 when the implicit solve broke down.
    """
    n, _, d = S.shape
    lst = Wf[W_CONTACTS]
    nc = -1  # one-stage methods test the contacts in their single pass
    if planes.shape[0] > 0 and (method == M_MIDPOINT or method == M_RK4 or method == M_VERLET):
        nc = contact_list(pp, S, planes, lst)
    fixed = fixed_force(nc, field, flags, sp_ij, vort)  # for the later stages' deriv_again
    K1 = work[W_K1]
    K2 = work[W_K2]
    T = work[W_TMP]
    k1 = Wf[W_K1]
    k2 = Wf[W_K2]
    tmp = Wf[W_TMP]
    if method == M_EULER:
        deriv(t, S, S, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(nf, sf, h, k1)
    elif method == M_SYMPLECTIC_EULER:
        # v' = v + h a(x, v, t); x' = x + h v'
        deriv(t, S, S, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        if d == 2:
            _kick_drift(S, N, K1, h, 2)
        else:
            _kick_drift(S, N, K1, h, 3)
    elif method == M_MIDPOINT:
        deriv(t, S, S, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(tmp, sf, 0.5 * h, k1)
        deriv_again(t + 0.5 * h, T, S, K2, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij,
                    sp_par, vort, planes, work, fxv)
        _axpy(nf, sf, h, k2)
    elif method == M_RK4:
        K3 = work[W_K3]
        K4 = work[W_K4]
        deriv(t, S, S, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        _axpy(tmp, sf, 0.5 * h, k1)
        deriv_again(t + 0.5 * h, T, S, K2, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij,
                    sp_par, vort, planes, work, fxv)
        _axpy(tmp, sf, 0.5 * h, k2)
        deriv_again(t + 0.5 * h, T, S, K3, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij,
                    sp_par, vort, planes, work, fxv)
        _axpy(tmp, sf, h, Wf[W_K3])
        deriv_again(t + h, T, S, K4, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij, sp_par,
                    vort, planes, work, fxv)
        _rk4_combine(nf, sf, h, k1, k2, Wf[W_K3], Wf[W_K4])
    elif method == M_VERLET:
        # velocity Verlet; forces that depend on v see the predicted velocity v + h a0
        deriv(t, S, S, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
              work, fxv)
        hh = 0.5 * h * h
        for i in range(n):
            for a in range(d):
                T[i, 0, a] = S[i, 0, a] + h * S[i, 1, a] + hh * K1[i, 1, a]
                T[i, 1, a] = S[i, 1, a] + h * K1[i, 1, a]
        deriv_again(t + h, T, S, K2, h, lst, nc, fixed, field, pp, g, flags, ctrl, sp_ij, sp_par,
                    vort, planes, work, fxv)
        for i in range(n):
            for a in range(d):
                N[i, 0, a] = T[i, 0, a]
                N[i, 1, a] = S[i, 1, a] + 0.5 * h * (K1[i, 1, a] + K2[i, 1, a])
    elif method == M_IMPLICIT_EULER:
        # solved in place in N; the derivative leaves f0 in fxv[0], its output D is scratch
        _copy(nf, sf)
        deriv(t, N, S, work[W_K4], h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
              planes, work, fxv)
        if implicit_euler_step(h, N, pp, sp_ij, sp_par, work, fxv, fxv[1, 0]) < 0:
            return -1
    return 0


@inline_kernel
def _kick_drift(S, N, K, h, d):
    """v' = v + h a; x' = x + h v' (symplectic Euler), with ``d`` a constant once inlined."""
    for i in range(S.shape[0]):
        for a in range(d):
            N[i, 1, a] = S[i, 1, a] + h * K[i, 1, a]
            N[i, 0, a] = S[i, 0, a] + h * N[i, 1, a]


@kernel
def _rk4_combine(out, y0, h, k1, k2, k3, k4):
    """out = y0 + h (k1 + 2 k2 + 2 k3 + k4) / 6 on flat views."""
    c = h / 6.0
    for s in range(y0.shape[0]):
        out[s] = y0[s] + c * (k1[s] + 2.0 * k2[s] + 2.0 * k3[s] + k4[s])


@inline_kernel
def _copy(dst, src):
    """dst = src on flat views."""
    for s in range(src.shape[0]):
        dst[s] = src[s]


@kernel
def advance(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
            work, fxv, max_abs):
    """Run ``nsteps`` steps of length ``dt`` from time ``t0``; returns (status, steps done).

    ``field`` is the address of a user force field, 0 for none. On divergence ``Y`` holds the last
    finite state and the step count excludes the bad step. The steps alternate between ``Y``
    and ``work[W_Y0]`` (each reads one and writes the other), so the start of a step, which the
    collisions and the rollback need, is never copied; the final state is always left in ``Y``.
    (``advance_streamed`` is the same for the explicit methods on large scenes.)
    """
    size = Y.size
    Wf = work.reshape((work.shape[0], size))
    yf = Y.reshape(size)
    B = work[W_Y0]
    bf = Wf[W_Y0]
    in_b = False  # whether the current state is in B
    done = nsteps
    for k in range(nsteps):
        S, sf, N, nf = (B, bf, Y, yf) if in_b else (Y, yf, B, bf)
        failed = step_once(method, t0 + k * dt, dt, S, N, sf, nf, Wf, field, pp, g, flags, ctrl,
                           sp_ij, sp_par, vort, planes, work, fxv)
        if planes.shape[0] > 0:
            collide(pp, N, S, planes, fxv[0], dt)
        if failed or not bounded(nf, max_abs):
            done = k
            break
        in_b = not in_b
    if in_b:
        _copy(yf, bf)
    return (OK if done == nsteps else DIVERGED), done


@kernel
def _advance_streamed_2d(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
                         planes, work, fxv, max_abs, sched):
    return _advance_streamed(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par,
                             vort, planes, work, fxv, max_abs, sched, 2)


@kernel
def _advance_streamed_3d(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
                         planes, work, fxv, max_abs, sched):
    return _advance_streamed(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par,
                             vort, planes, work, fxv, max_abs, sched, 3)


#: ``advance`` for an explicit method with the streamed steps of :mod:`sim.kernels.fused`, by
#: dimension: bitwise the same result, faster once a scene's scratch states outgrow the cache
#: (``use_streamed``). Separate kernels with a literal d (the streamed loops unroll over the
#: components), so that small scenes never compile them and a 2-D scene compiles only its own.
advance_streamed = {2: _advance_streamed_2d, 3: _advance_streamed_3d}


def use_streamed(method: int, state_size: int) -> bool:
    """Whether ``advance_streamed`` is the faster kernel for integrator code ``method`` on a
    state of ``state_size`` (= 2 n d) entries (plain Python, for the callers)."""
    return method != M_IMPLICIT_EULER and state_size >= FUSED_MIN_STATE


@kernel
def _advance_streamed(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
                      planes, work, fxv, max_abs, sched, d):
    """``advance`` with streamed steps, ``d`` a literal 2 or 3. The steps alternate between
    ``Y`` and ``work[W_Y0]`` (each reads one and writes the other), so the start of a step,
    which the collisions and the rollback need, is never copied; the final state is always left
    in ``Y``."""
    size = Y.size
    B = work[W_Y0]
    in_b = False  # whether the current state is in B
    for k in range(nsteps):
        S = B if in_b else Y
        N = Y if in_b else B
        if not step_fused(method, t0 + k * dt, dt, S, N, field, pp, g, flags, ctrl, sp_ij, sp_par,
                          vort, planes, work, fxv, max_abs, sched, d):
            if in_b:
                _copy(Y.reshape(size), B.reshape(size))
            return DIVERGED, k
        in_b = not in_b
    if in_b:
        _copy(Y.reshape(size), B.reshape(size))
    return OK, nsteps


__all__ = ["advance", "advance_streamed", "deriv", "step_once", "use_streamed"]
