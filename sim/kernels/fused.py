"""The explicit integrators streamed: a stage's derivative goes straight into its combination.

The flat kernels of :mod:`sim.kernels.integrate` store each stage's derivative ``[v, f/m]`` and
combine whole states in vectorised flat loops: fastest while a scene's scratch states fit in a
core's cache. Past that memory traffic dominates, so ``step_fused`` evaluates the same derivative
(the seed's loop: particle forces, coupled forces, contact) but never stores it: one pass per
stage takes each particle's ``[v, f/m]``, streams it into the stage's combination (the next
stage state, the RK4 sum) and starts the next stage's force sum with that particle's own forces.
An RK4 stage then makes two passes over all particles (the coupled forces, the stage pass) plus
one over those in contact, instead of four, and a step touches three states (two alternating
state buffers and the stage state) instead of seven. The results are bitwise those of the flat
kernels (the same operations in the same order), which the tests check.

Called through ``sim.kernels.integrate.advance_streamed``.
"""

from .contact import add_listed_contacts, collide_particle, contact_force, contact_list
from .forces import add_coupled_forces, particle_force
from .jit import inline_kernel, kernel
from .layout import (
    F_CONTROL,
    F_DRAG,
    F_GRAVITY,
    F_MAGNETIC,
    M_EULER,
    M_MIDPOINT,
    M_RK4,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    PP_MINV,
    W_CONTACTS,
    W_TMP,
)


@kernel
def step_fused(method, t, h, S, N, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work,
               fxv, max_abs, d):
    """One explicit step of length ``h`` from ``S`` into ``N`` (distinct; ``d`` a literal 2 or
    3), streamed. Each stage sums the forces at its state, adds the contact forces, then one
    ``_stage_*`` pass takes k = [v, f/m] and combines it (its docstring names the formula with
    S the start state, T the stage state, c the stage coefficient and A an accumulator).
    One-stage methods test the contacts inside their single pass; the others list them once
    (``contact_list``) and add the listed ones at every stage. The last pass also applies the
    collisions to each particle (``collide_particle``) and checks it against ``max_abs``:
    returns whether the new state is finite and bounded."""
    f = fxv[0]
    T = work[W_TMP]
    A = N  # the accumulator: N is written element by element only after A is read
    lst = work[W_CONTACTS].reshape(S.size)
    grav, drag, control, magnetic = _particle_flags(flags)
    for i in range(S.shape[0]):  # one pass, see set_particle_forces
        particle_force(pp, g, grav, drag, control, magnetic, ctrl, S, f, i, d)
    add_coupled_forces(t, S, field, sp_ij, sp_par, vort, f, fxv)
    if method == M_EULER:
        return _stage_axpy(h, False, True, S, S, N, f, pp, g, flags, ctrl, planes, h, max_abs, d)
    if method == M_SYMPLECTIC_EULER:
        return _stage_kick_drift(h, S, N, f, pp, planes, h, max_abs, d)
    nc = contact_list(pp, S, planes, lst) if planes.shape[0] > 0 else 0
    add_listed_contacts(pp, S, S, planes, h, f, lst, nc)
    if method == M_MIDPOINT:
        _stage_axpy(0.5 * h, True, False, S, S, T, f, pp, g, flags, ctrl, planes, h, max_abs, d)
        add_coupled_forces(t + 0.5 * h, T, field, sp_ij, sp_par, vort, f, fxv)
        add_listed_contacts(pp, T, S, planes, h, f, lst, nc)
        return _stage_axpy(h, False, False, T, S, N, f, pp, g, flags, ctrl, planes, h, max_abs,
                           d)
    elif method == M_RK4:
        _stage_rk4(True, 0.5 * h, S, S, T, A, f, pp, g, flags, ctrl, d)
        add_coupled_forces(t + 0.5 * h, T, field, sp_ij, sp_par, vort, f, fxv)
        add_listed_contacts(pp, T, S, planes, h, f, lst, nc)
        _stage_rk4(False, 0.5 * h, T, S, T, A, f, pp, g, flags, ctrl, d)
        add_coupled_forces(t + 0.5 * h, T, field, sp_ij, sp_par, vort, f, fxv)
        add_listed_contacts(pp, T, S, planes, h, f, lst, nc)
        _stage_rk4(False, h, T, S, T, A, f, pp, g, flags, ctrl, d)
        add_coupled_forces(t + h, T, field, sp_ij, sp_par, vort, f, fxv)
        add_listed_contacts(pp, T, S, planes, h, f, lst, nc)
        return _stage_rk4_last(h / 6.0, T, S, N, A, f, pp, planes, h, max_abs, d)
    elif method == M_VERLET:
        # velocity Verlet; forces that depend on v see the predicted velocity v + h a0
        _stage_verlet_predict(h, S, T, A, f, pp, g, flags, ctrl, d)
        add_coupled_forces(t + h, T, field, sp_ij, sp_par, vort, f, fxv)
        add_listed_contacts(pp, T, S, planes, h, f, lst, nc)
        return _stage_verlet_correct(h, T, S, N, A, f, pp, planes, max_abs, d)
    return False  # not an explicit method (the callers never pass one)


# The stage passes: f holds the full force at the stage state T (a pass that ``test``s adds
# each particle's contact forces itself, contact set of the start state S, friction capped for
# a step h), and particle i's derivative is k = [T_v, f/m]. A pass that ``refresh``es then sets
# f[i] to particle i's own forces at out[i], starting the next stage's force sum in the same
# pass. ``out`` may be ``T`` itself: each particle's k is read before its out is written.

@kernel
def _stage_axpy(c, refresh, test, T, S, out, f, pp, g, flags, ctrl, planes, h, max_abs, d):
    """out = S + c k (Euler; the midpoint stages); the last pass if not ``refresh``."""
    grav, drag, control, magnetic = _particle_flags(flags)
    contacts = test and planes.shape[0] > 0
    for i in range(T.shape[0]):
        if contacts:
            contact_force(pp, T, S, planes, h, f, i, d)
        minv = pp[PP_MINV, i]
        for a in range(d):
            kx = T[i, 1, a]
            out[i, 0, a] = S[i, 0, a] + c * kx
            out[i, 1, a] = S[i, 1, a] + c * (f[i, a] * minv)
        if refresh:
            particle_force(pp, g, grav, drag, control, magnetic, ctrl, out, f, i, d)
        elif not _finish(pp, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@kernel
def _stage_kick_drift(c, S, out, f, pp, planes, h, max_abs, d):
    """v' = v + c a; x' = x + c v' (symplectic Euler, T = S); tests the contacts; last pass."""
    contacts = planes.shape[0] > 0
    for i in range(S.shape[0]):
        if contacts:
            contact_force(pp, S, S, planes, h, f, i, d)
        minv = pp[PP_MINV, i]
        for a in range(d):
            v = S[i, 1, a] + c * (f[i, a] * minv)
            out[i, 1, a] = v
            out[i, 0, a] = S[i, 0, a] + c * v
        if not _finish(pp, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@kernel
def _stage_rk4(first, c, T, S, out, A, f, pp, g, flags, ctrl, d):
    """RK4 stages 1-3: A = k (the first) or A + 2 k; out = S + c k; refresh."""
    grav, drag, control, magnetic = _particle_flags(flags)
    for i in range(T.shape[0]):
        minv = pp[PP_MINV, i]
        for a in range(d):
            kx = T[i, 1, a]
            kv = f[i, a] * minv
            if first:
                A[i, 0, a] = kx
                A[i, 1, a] = kv
            else:
                A[i, 0, a] = A[i, 0, a] + 2.0 * kx
                A[i, 1, a] = A[i, 1, a] + 2.0 * kv
            out[i, 0, a] = S[i, 0, a] + c * kx
            out[i, 1, a] = S[i, 1, a] + c * kv
        particle_force(pp, g, grav, drag, control, magnetic, ctrl, out, f, i, d)


@kernel
def _stage_rk4_last(c, T, S, out, A, f, pp, planes, h, max_abs, d):
    """RK4 stage 4: out = S + c (A + k) with c = h / 6, i.e. S + h (k1 + 2 k2 + 2 k3 + k4) / 6;
    last pass."""
    for i in range(T.shape[0]):
        minv = pp[PP_MINV, i]
        for a in range(d):
            out[i, 0, a] = S[i, 0, a] + c * (A[i, 0, a] + T[i, 1, a])
            out[i, 1, a] = S[i, 1, a] + c * (A[i, 1, a] + f[i, a] * minv)
        if not _finish(pp, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@kernel
def _stage_verlet_predict(h, S, out, A, f, pp, g, flags, ctrl, d):
    """A_v = a0; out = [x + h v + h^2/2 a0, v + h a0]; refresh."""
    grav, drag, control, magnetic = _particle_flags(flags)
    hh = 0.5 * h * h
    for i in range(S.shape[0]):
        minv = pp[PP_MINV, i]
        for a in range(d):
            kv = f[i, a] * minv
            A[i, 1, a] = kv
            out[i, 0, a] = S[i, 0, a] + h * S[i, 1, a] + hh * kv
            out[i, 1, a] = S[i, 1, a] + h * kv
        particle_force(pp, g, grav, drag, control, magnetic, ctrl, out, f, i, d)


@kernel
def _stage_verlet_correct(h, T, S, out, A, f, pp, planes, max_abs, d):
    """out = [T_x, v + h/2 (a0 + a1)]; last pass."""
    for i in range(T.shape[0]):
        minv = pp[PP_MINV, i]
        for a in range(d):
            out[i, 0, a] = T[i, 0, a]
            out[i, 1, a] = S[i, 1, a] + 0.5 * h * (A[i, 1, a] + f[i, a] * minv)
        if not _finish(pp, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@inline_kernel
def _finish(pp, out, S, planes, f, h, max_abs, i, d):
    """The end of a step for particle i of the last pass: its collisions (start state ``S``,
    force ``f`` complete), then whether it is finite and within ``max_abs``."""
    if planes.shape[0] > 0:
        collide_particle(pp, out, S, planes, f, h, i, d)
    for c in range(2):
        for a in range(d):
            if not abs(out[i, c, a]) <= max_abs:  # also catches NaN
                return False
    return True


@inline_kernel
def _particle_flags(flags):
    return (flags[F_GRAVITY] != 0, flags[F_DRAG] != 0, flags[F_CONTROL] != 0,
            flags[F_MAGNETIC] != 0)


__all__ = ["step_fused"]
