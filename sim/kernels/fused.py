"""The stage passes of explicit steps for scenes too large for a core's cache, block by block.

The flat steps (``step`` in :mod:`sim.kernels.steps`) store each stage's derivative
``[v, f/m]`` and combine whole states in vectorised flat loops: fastest while a scene's scratch
states fit in a core's cache. Past that memory traffic dominates, so the streamed steps
(``step_streamed`` there) evaluate the same derivative
(the seed's loop: particle forces, coupled forces, contact) and takes it straight into the
stage's combination (the next stage state, the RK4 sum), starting the next stage's force sum
with each particle's own forces; a step touches three states (two alternating state buffers
and the stage state) instead of seven.

It goes through the particles in blocks (``stage_schedule``): in each block every stage goes as
far as the springs allow, so for a chain or a grid a block's data stays in the cache from the
first stage to the last. RK4's stages run over a block in the flat kernels' loops (measured
faster); the other methods take one pass per stage that combines particle by particle. The
results are bitwise those of the flat kernels (the same operations in the same order), which
the tests check.

This module holds the passes and the schedule; the steps that call them, one method each, are
compiled per scene from :mod:`sim.kernels.steps`.
"""

import numpy as np

from .contact import collide_particle, contact_force
from .field import call_field
from .forces import (
    add_spring_span,
    add_vortex_fields,
    copy_xv,
    particle_force,
    particle_forces_by_row,
)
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
)
from .record import particles_block


@inline_kernel
def block_views(sched, b, col, S, T, N, f, particles, ctrl):
    """The particles that row ``b`` of ``sched`` adds in column ``col``, of the arrays a stage
    pass reads and writes, as views."""
    lo, hi = span(sched, b, col)
    return (S[lo:hi], T[lo:hi], N[lo:hi], f[lo:hi], particles_block(particles, lo, hi),
            ctrl[lo:hi])


@kernel
def rk4_block(k, c, refresh, sched, b, X, S, out, A, K, f, particles, g, flags, ctrl, d):
    """RK4 stage k on the particles that row ``b`` of ``sched`` adds in column 2 k, in the
    flat kernels' loops (a few arrays each, so they vectorise): K = [X_v, f/m] into the
    scratch ``K``; then A = K (k = 1) or A + 2 K (k = 2, 3) and out = S + c K; or
    out = S + c (A + K) (k = 4). With ``refresh`` the particles' own forces at out then start
    the next stage's force sum; without it (a block whose force is fixed over the step) and
    after the last stage ``f`` is left as it is. A kernel of its own, called with a typed
    ``k`` (not a literal: numba would compile it once per stage)."""
    lo, hi = span(sched, b, 2 * k)
    block = particles_block(particles, lo, hi)
    Xb = X[lo:hi]
    fb = f[lo:hi]
    Kb = K[:hi - lo]
    _gather_block(Xb, fb, block.inv_mass, Kb, d)
    kf = Kb.reshape(Kb.size)
    sf = S[lo:hi].reshape(kf.size)
    of = out[lo:hi].reshape(kf.size)
    af = A[lo:hi].reshape(kf.size)
    if k == 1:
        for s in range(kf.size):
            af[s] = kf[s]
        for s in range(kf.size):
            of[s] = sf[s] + c * kf[s]
    elif k < 4:
        for s in range(kf.size):
            af[s] = af[s] + 2.0 * kf[s]
        for s in range(kf.size):
            of[s] = sf[s] + c * kf[s]
    else:
        for s in range(kf.size):
            of[s] = sf[s] + c * (af[s] + kf[s])
    if refresh and k < 4:
        _own_forces_block(block, g, flags, ctrl[lo:hi], out[lo:hi], fb, d)


# called by every RK4 stage: kernels of their own, compiled once rather than once per stage

@kernel
def _gather_block(X, f, minv, K, d):
    """K = [X_v, f/m] for a block."""
    for i in range(X.shape[0]):
        for a in range(d):
            K[i, 0, a] = X[i, 1, a]
            K[i, 1, a] = f[i, a] * minv[i]


@kernel
def _own_forces_block(particles, g, flags, ctrl, Y, f, d):
    """``particle_forces_by_row`` for a block."""
    particle_forces_by_row(particles, g, flags, ctrl, Y, f, d)


@inline_kernel
def collide_bounded(particles, N, S, planes, f, h, max_abs, d):
    """The end of a step for a block: the collisions of its particles (start state ``S``),
    then whether every entry of ``N`` is finite and within ``max_abs``."""
    if planes.eps.shape[0] > 0:
        for i in range(N.shape[0]):
            collide_particle(particles, N, S, planes, f, h, i, d)
    return bounded(N.reshape(N.size), max_abs)


@inline_kernel
def bounded(y, max_abs):
    """Whether every entry of the flat state ``y`` is finite and at most ``max_abs``."""
    bad = 0
    for s in range(y.shape[0]):
        bad |= not abs(y[s]) <= max_abs  # also catches NaN; no early exit, so it vectorises
    return bad == 0


@inline_kernel
def span(sched, b, col):
    """The range that row ``b`` of ``sched`` adds in column ``col``: from the previous row's
    frontier to its own."""
    return (sched[b - 1, col] if b > 0 else 0), sched[b, col]


@kernel
def block_coupled(b, k, sched, t, T, S, field, particles, springs, vortices, planes, h, f, fxv,
                  lst, c, nc, d):
    """Stage k's forces at state ``T`` (time ``t``) in block ``b``, after the particles' own:
    the springs of the block, the vortices and the user field (which only one-row schedules
    have), then the contact forces of the listed particles the stage's pass now reaches, from
    place ``c`` of the list; returns the place reached. A kernel of its own, compiled once per
    dimension ``d``: the callers pass ``k``, ``c`` and ``nc`` typed, not as literals."""
    lo, hi = span(sched, b, 2 * k - 1)
    add_spring_span(T, springs, lo, hi, f, fxv, d)
    if vortices.core.shape[0] > 0:
        add_vortex_fields(T, vortices, f, d)
    if field != 0:
        copy_xv(T, fxv)
        call_field(field, t, fxv[1], fxv[2], f)
    reach = sched[b, 2 * k]
    end = c
    while end < nc and lst[end] < reach:
        end += 1
    for q in range(c, end):
        contact_force(particles, T, S, planes, h, f, int(lst[q]), d)
    return end


# The stage passes: f holds the full force at the stage state T (a pass that ``test``s adds
# each particle's contact forces itself, contact set of the start state S, friction capped for
# a step h), and particle i's derivative is k = [T_v, f/m]. A pass that ``refresh``es then sets
# f[i] to particle i's own forces at out[i], starting the next stage's force sum in the same
# pass. ``out`` may be ``T`` itself: each particle's k is read before its out is written.

@kernel
def stage_axpy(c, refresh, test, T, S, out, f, particles, g, flags, ctrl, planes, h, max_abs, d):
    """out = S + c k (Euler; the midpoint stages); the last pass if not ``refresh``."""
    grav, drag, control, magnetic = particle_flags(flags)
    contacts = test and planes.eps.shape[0] > 0
    for i in range(S.shape[0]):
        if contacts:
            contact_force(particles, T, S, planes, h, f, i, d)
        minv = particles.inv_mass[i]
        for a in range(d):
            kx = T[i, 1, a]
            out[i, 0, a] = S[i, 0, a] + c * kx
            out[i, 1, a] = S[i, 1, a] + c * (f[i, a] * minv)
        if refresh:
            particle_force(particles, g, grav, drag, control, magnetic, ctrl, out, f, i, d)
        elif not _finish(particles, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@kernel
def stage_kick_drift(c, S, out, f, particles, planes, h, max_abs, d):
    """v' = v + c a; x' = x + c v' (symplectic Euler, T = S); tests the contacts; last pass."""
    contacts = planes.eps.shape[0] > 0
    for i in range(S.shape[0]):
        if contacts:
            contact_force(particles, S, S, planes, h, f, i, d)
        minv = particles.inv_mass[i]
        for a in range(d):
            v = S[i, 1, a] + c * (f[i, a] * minv)
            out[i, 1, a] = v
            out[i, 0, a] = S[i, 0, a] + c * v
        if not _finish(particles, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@kernel
def stage_verlet_predict(h, S, out, A, f, particles, g, flags, ctrl, d):
    """A_v = a0; out = [x + h v + h^2/2 a0, v + h a0]; refresh."""
    grav, drag, control, magnetic = particle_flags(flags)
    hh = 0.5 * h * h
    for i in range(S.shape[0]):
        minv = particles.inv_mass[i]
        for a in range(d):
            kv = f[i, a] * minv
            A[i, 1, a] = kv
            out[i, 0, a] = S[i, 0, a] + h * S[i, 1, a] + hh * kv
            out[i, 1, a] = S[i, 1, a] + h * kv
        particle_force(particles, g, grav, drag, control, magnetic, ctrl, out, f, i, d)


@kernel
def stage_verlet_correct(h, T, S, out, A, f, particles, planes, max_abs, d):
    """out = [T_x, v + h/2 (a0 + a1)]; last pass."""
    for i in range(S.shape[0]):
        minv = particles.inv_mass[i]
        for a in range(d):
            out[i, 0, a] = T[i, 0, a]
            out[i, 1, a] = S[i, 1, a] + 0.5 * h * (A[i, 1, a] + f[i, a] * minv)
        if not _finish(particles, out, S, planes, f, h, max_abs, i, d):
            return False
    return True


@inline_kernel
def _finish(particles, out, S, planes, f, h, max_abs, i, d):
    """The end of a step for particle i of the last pass: its collisions (start state ``S``,
    force ``f`` complete), then whether it is finite and within ``max_abs``."""
    if planes.eps.shape[0] > 0:
        collide_particle(particles, out, S, planes, f, h, i, d)
    for c in range(2):
        for a in range(d):
            if not abs(out[i, c, a]) <= max_abs:  # also catches NaN
                return False
    return True


@inline_kernel
def particle_flags(flags):
    return (flags[F_GRAVITY] != 0, flags[F_DRAG] != 0, flags[F_CONTROL] != 0,
            flags[F_MAGNETIC] != 0)


#: state entries (2 n d) from which explicit steps are faster streamed (``use_streamed``): the
#: crossover measured on this machine (2 MB of L2 cache per core) is about n = 8,000 in 2-D,
#: where RK4's six scratch states stop fitting in the cache
FUSED_MIN_STATE = 32_768


def use_streamed(method: int, state_size: int, particle_run: bool = False) -> bool:
    """Whether the streamed kernels (``advance_streamed`` of :mod:`sim.kernels.steps`) are
    the faster ones for integrator code ``method`` on a state of ``state_size`` (= 2 n d)
    entries (plain Python, for the callers). Not for RK4 on a scene of gravity and control
    forces without planes (``particle_run``): its flat kernel takes each particle through the
    four stages at once (``rk4_local_run``), reading and writing it once, which no blocking
    beats."""
    if particle_run and method == M_RK4:
        return False
    return method in STREAMED_METHODS and state_size >= FUSED_MIN_STATE


#: the integrators with a streamed step (``step_streamed``)
STREAMED_METHODS = (M_EULER, M_SYMPLECTIC_EULER, M_MIDPOINT, M_RK4, M_VERLET)


#: particles per block of a ``stage_schedule``: a block's states, forces and parameters, about
#: 180 bytes per 2-D particle, stay in the L2 cache from the first stage to the last
BLOCK = 512


def stage_schedule(n: int, sp_ij: np.ndarray, blocked: bool = True,
                   block: int = BLOCK) -> np.ndarray:
    """The schedule the streamed steps follow, ``(n_blocks, 9)`` int64 (plain Python, for the
    callers): row b holds how many particles have their own forces summed (column 0) and, for
    each stage k = 1..4, how many springs have been added (column 2k - 1) and how many particles
    have been through the stage's pass (column 2k), once block b is done.

    A stage adds springs in their order and may add spring s once both its ends have been
    through the previous stage; it may pass particle i once every spring at i is added. Adding
    each particle's forces in the same order keeps the step bitwise that of a pass over all
    particles per stage, while a block's data stays in the cache for all of its stages: for a
    chain, whose springs join neighbours in order, each stage lags the one before by a particle.
    A scene whose springs jump far ahead gains nothing (the frontiers wait for the last block),
    and one with vortices or a user field, which need every particle at the stage state,
    takes a single row (``blocked=False``).
    """
    m = sp_ij.shape[0]
    if not blocked or n <= block:
        return np.array([[n] + [m, n] * 4], dtype=np.int64)
    ends = sp_ij.max(axis=1) + 1 if m else np.zeros(0, dtype=np.int64)
    spring_needs = np.maximum.accumulate(ends)  # particles through stage k-1 for springs[:s+1]
    last = np.full(n, -1, dtype=np.int64)  # the last spring at each particle
    order = np.arange(m, dtype=np.int64)
    np.maximum.at(last, sp_ij[:, 0], order)
    np.maximum.at(last, sp_ij[:, 1], order)
    particle_needs = np.maximum.accumulate(last + 1)  # springs added for particles[:i+1]
    p = np.minimum(np.arange(1, -(-n // block) + 1, dtype=np.int64) * block, n)
    columns = [p]
    for _ in range(4):
        s = np.searchsorted(spring_needs, p, side="right")
        p = np.minimum(p, np.searchsorted(particle_needs, s, side="right"))
        columns += [s, p]
    return np.stack(columns, axis=1).astype(np.int64)


__all__ = ["BLOCK", "FUSED_MIN_STATE", "stage_schedule", "use_streamed"]
