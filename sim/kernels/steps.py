"""The integrators of one scene composition: the source that :mod:`sim.kernels.specialise` copies.

Each copy sets the constants between the ``SPEC`` markers below (the integrator, the dimension,
whether the scene has planes, whether it has springs) and imports the copy of
:mod:`sim.kernels.derivative` made for the scene, and is compiled on its own. numba treats a
module's globals as compile-time constants and prunes the branches that test them before it
types a function, so a copy compiles one method in one dimension, with the contact handling
only if the scene has planes. Integrators are composed of the derivative and the flat loops of
:mod:`sim.kernels.integrate` (or, for large scenes, the stage passes of
:mod:`sim.kernels.fused`); RK4 on a scene without springs takes each particle through its
stages at once (``rk4_local``). This file itself is the copy of a 3-D ``rk4`` scene with
planes and springs.

The kernels take the state ``Y`` ``(n, 2, d)`` and the scene (:class:`sim.kernels.record.Scene`):

- ``advance_batch(chunks, taken, home, Y, t0, dt, nsteps, max_abs, status, done, *scene)``:
  ``nsteps`` fixed steps of ``dt`` seconds (not the adaptive methods) of the chunks of copies of
  a batch (``Y`` ``(B, n, 2, d)``, ``t0`` ``(B,)`` advanced in place, ``scene`` the batch's
  arrays) that the call takes, on as many threads as call it; returns how many diverged, each
  copy's status and steps done in ``status``, ``done``. A ``ParticleSystem`` steps as a batch
  of one copy (views of its arrays): one kernel serves both.
- ``advance_streamed(Y, t0, dt, nsteps, max_abs, sched, *scene)`` -> ``(status, steps done)``:
  the same for one scene too large for a core's cache and an explicit method, block by block
  (``sched``: ``stage_schedule``).
- ``advance_adaptive(Y, t0, t_end, h, h_max, rtol, atol, max_abs, stats, max_steps, K,
  *scene)``: ``rk45`` or ``dop853`` with error control, ``K`` its stage scratch.
- ``deriv``: the derivative, re-exported.

``*scene`` is the scene's arrays in the order of ``Scene``'s fields (``ParticleSystem.
kernel_args``): numba unboxes arrays passed one by one faster than a NamedTuple of them, and
the kernels build the record inside.

Status codes are those of :mod:`sim.kernels.layout` (``OK``, ``DIVERGED``, ...). On divergence a
kernel leaves the last finite state in ``Y`` and counts only the steps completed.
"""

import math

import numpy as np
from numba import njit

from . import dop853
from .adaptive import (
    A21,
    A31,
    A32,
    A41,
    A42,
    A43,
    A51,
    A52,
    A53,
    A54,
    A61,
    A62,
    A63,
    A64,
    A65,
    B1,
    B3,
    B4,
    B5,
    B6,
    C2,
    C3,
    C4,
    C5,
    dp_combine,
    dp_error_norm,
)
from .atomic import take
from .contact import collide_2d, collide_3d, list_contacts
from .forces import (
    fixed_force,
    particle_force,
)
from .fused import (
    block_coupled,
    block_views,
    bounded,
    collide_bounded,
    particle_flags,
    rk4_block,
    span,
    stage_axpy,
    stage_kick_drift,
    stage_verlet_correct,
    stage_verlet_predict,
)
from .implicit import implicit_euler_step
from .integrate import axpy, copy_flat, kick_drift, rk4_combine, rk4_fixed_particle
from .jit import inline_kernel, kernel
from .layout import (
    DIVERGED,
    F_CONTROL,
    F_GRAVITY,
    LEAST_STEP,
    M_BLANES_MOAN4,
    M_DOP853,
    M_EULER,
    M_IMPLICIT_EULER,
    M_MIDPOINT,
    M_RK4,
    M_RK45,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    M_YOSHIDA4,
    OK,
    STEP_LIMIT,
    STEP_UNDERFLOW,
    W_CONTACTS,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_TMP,
    W_Y0,
    W_YNEW,
)
from .record import (
    Scene,
    particles_block,
    particles_of,
    planes_of,
    spring_jacobians_of,
    springs_of,
    vortices_of,
)

# isort: split
# SPEC BEGIN
from .derivative import (  # a copy imports its own
    contacts_of,
    deriv,
    deriv_again,
    deriv_all,
    deriv_stage,
)

METHOD = M_RK4
DIM = 3
PLANES = True
SPRINGS = True
# SPEC END

#: RK4 on a scene without springs may step particle by particle (``takes_local``): a step at a
#: time where the scene has planes (``rk4_local``), the whole run in one call where it has none
#: (``rk4_local_run``); plain constants, so numba prunes the paths a copy cannot take
RK4_LOCAL_STEP = METHOD == M_RK4 and not SPRINGS and PLANES
RK4_LOCAL_RUN = METHOD == M_RK4 and not SPRINGS and not PLANES

#: methods that list the contacts once per step and add the listed ones at every stage
LISTS_CONTACTS = PLANES and (METHOD == M_MIDPOINT or METHOD == M_RK4 or METHOD == M_VERLET
                             or METHOD == M_YOSHIDA4 or METHOD == M_BLANES_MOAN4
                             or METHOD == M_RK45 or METHOD == M_DOP853)
#: shared by every copy of a dimension: compiled once per process
COLLIDE = collide_2d if DIM == 2 else collide_3d




# -- one fixed step ------------------------------------------------------------------------------

#: Yoshida (1990) / Forest & Ruth (1990): the 4th-order composition of a symmetric 2nd-order
#: step, w1 + w0 + w1 = 1, 2 w1^3 + w0^3 = 0
YOSHIDA_W1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
YOSHIDA_W0 = 1.0 - 2.0 * YOSHIDA_W1


#: Blanes & Moan (2002), SRKN_6^b: the kicks' and the drifts' fractions of the step, a kick
#: first and last (palindromic, 4th order; the kicks sum to 1, and so do the drifts)
BM_A1, BM_A2 = 0.245298957184271, 0.604872665711080
BM_A3 = 0.5 - (BM_A1 + BM_A2)
BM_B1, BM_B2, BM_B3 = 0.0829844064174052, 0.396309801498368, -0.0390563049223486
BM_B4 = 1.0 - 2.0 * (BM_B1 + BM_B2 + BM_B3)
BM_KICKS = np.array([BM_B1, BM_B2, BM_B3, BM_B4, BM_B3, BM_B2, BM_B1])
BM_DRIFTS = np.array([BM_A1, BM_A2, BM_A3, BM_A3, BM_A2, BM_A1])
#: the time of each kick, in fractions of the step from its start
BM_TIMES = np.concatenate((np.zeros(1), np.cumsum(BM_DRIFTS)))


@inline_kernel
def verlet(t, h, first, S, N, S0, work, lst, nc, sc):
    """One velocity Verlet step of ``h`` from ``S`` into ``N`` (distinct), using ``work``'s rows
    ``W_K1``, ``W_K2`` and ``W_TMP``; forces that depend on v see the predicted velocity
    v + h a0. ``S0`` is the state the step's contact list ``lst`` was made at, ``first``
    whether this is the step's first force evaluation (``deriv_again`` otherwise)."""
    K1 = work[W_K1]
    K2 = work[W_K2]
    T = work[W_TMP]
    if first:
        deriv(t, S, S0, K1, h, lst, nc, sc)
    else:
        deriv_again(t, S, S0, K1, h, lst, nc, sc)
    hh = 0.5 * h * h
    for i in range(S.shape[0]):
        for a in range(DIM):
            T[i, 0, a] = S[i, 0, a] + h * S[i, 1, a] + hh * K1[i, 1, a]
            T[i, 1, a] = S[i, 1, a] + h * K1[i, 1, a]
    deriv_again(t + h, T, S0, K2, h, lst, nc, sc)
    for i in range(S.shape[0]):
        for a in range(DIM):
            N[i, 0, a] = T[i, 0, a]
            N[i, 1, a] = S[i, 1, a] + 0.5 * h * (K1[i, 1, a] + K2[i, 1, a])

@inline_kernel
def fixed_own_force(sc):
    """Whether each particle's force is its own and, out of contact, the same at every stage:
    the scene has gravity and the control force at most, besides its planes (no springs,
    vortices, user field, drag or magnetic field; ``fixed_force`` without the contact test)."""
    return fixed_force(np.int64(-1), sc.field, sc.flags, sc.sp_ij, sc.vort)


@inline_kernel
def takes_local(sc):
    """Whether this scene's steps are ``rk4_local``'s: RK4 on a scene without springs (a
    constant of the copy) and of ``fixed_own_force`` (decided once per call: the forces a
    scene has do not change within one)."""
    return METHOD == M_RK4 and not SPRINGS and fixed_own_force(sc)


@kernel
def rk4_local(h, S, N, f, pp, g, grav, ctrl, control):
    """One RK4 step of ``h`` from ``S`` into ``N`` for a scene of ``fixed_own_force`` with
    planes and no particle in contact, each particle taken through its four stages at once in
    registers (``rk4_fixed_particle``): no stage arrays, the particle read and written once.
    Term for term the arithmetic of the stage-array step, so the result is bitwise the same;
    ``f`` is left holding each particle's force, for the collisions. A kernel of its own:
    inlined into the step it took numba about 1 s more to compile. A step with a particle in
    resting contact takes the stage arrays: a per-particle path for contacts took numba 10 s
    more to compile per scene, and per particle the stages of a force that depends on the
    velocity (drag, magnetic) ran slower than the stage arrays' vectorised loops, so those
    scenes keep them. ``pp`` packed."""
    particles = particles_of(pp)
    for i in range(S.shape[0]):
        rk4_fixed_particle(S, N, f, particles, g, grav, ctrl, control, h, i, True, DIM)


@inline_kernel
def _local_block(S, N, nf, f, particles, g, grav, ctrl, control, h, max_abs):
    """``rk4_fixed_particle`` over the particles of ``S`` (a block's views); whether their new
    state ``N`` (``nf`` seen flat) is bounded (finite, at most ``max_abs``)."""
    for i in range(S.shape[0]):
        rk4_fixed_particle(S, N, f, particles, g, grav, ctrl, control, h, i, False, DIM)
    return bounded(nf, max_abs)


#: particles per block of ``rk4_local_run``: a block's new state is checked against max_abs
#: while it is in the L1 cache, not read again from memory after the whole step
LOCAL_BLOCK = 512


@kernel
def rk4_local_run(Y, B, dt, nsteps, max_abs, f, pp, g, grav, ctrl, control):
    """``run_steps`` for a scene of ``fixed_own_force`` without planes: ``nsteps`` steps of
    ``rk4_local``'s arithmetic in one call (a call per step cost a small scene a third of its
    time), alternating between ``Y`` and ``B`` as ``run_steps`` does, in blocks of
    ``LOCAL_BLOCK`` particles; (status, steps done), the final state, or the last finite one,
    left in ``Y``; ``pp`` packed."""
    particles = particles_of(pp)
    size = Y.size
    n = Y.shape[0]
    row = 2 * DIM  # state entries per particle
    yf = Y.reshape(size)
    bf = B.reshape(size)
    in_b = False
    done = nsteps
    for k in range(nsteps):
        S, N, nf = (B, Y, yf) if in_b else (Y, B, bf)
        if n <= LOCAL_BLOCK:  # one block: no views to make (they cost n = 8 a tenth)
            ok = _local_block(S, N, nf, f, particles, g, grav, ctrl, control, dt, max_abs)
        else:
            ok = True
            for lo in range(0, n, LOCAL_BLOCK):  # each block's bound checked in the cache
                hi = min(lo + LOCAL_BLOCK, n)
                ok &= _local_block(S[lo:hi], N[lo:hi], nf[lo * row:hi * row], f[lo:hi],
                                   particles_block(particles, lo, hi), g, grav, ctrl[lo:hi],
                                   control, dt, max_abs)
        if not ok:
            done = k
            break
        in_b = not in_b
    if in_b:
        copy_flat(yf, bf)
    return (OK if done == nsteps else DIVERGED), done


@inline_kernel
def step(t, h, S, N, sf, nf, Wf, sc, local):
    """One step of ``METHOD`` from ``S`` into ``N`` (distinct; ``sf``, ``nf`` and ``Wf`` are
    ``S``, ``N`` and ``sc.work`` seen flat): each stage's derivative goes into a row of
    ``work``, and the states are combined in flat loops; with ``local`` (``takes_local``)
    and no particle in contact, each particle goes through RK4's stages at once instead.
    Returns -1 when the implicit solve broke down, else 0."""
    work = sc.work
    lst = Wf[W_CONTACTS]
    nc = contacts_of(S, sc, lst)
    K1 = work[W_K1]
    if METHOD == M_EULER:
        deriv(t, S, S, K1, h, lst, nc, sc)
        axpy(nf, sf, h, Wf[W_K1])
    elif METHOD == M_SYMPLECTIC_EULER:
        # v' = v + h a(x, v, t); x' = x + h v'
        deriv(t, S, S, K1, h, lst, nc, sc)
        kick_drift(S, N, K1, h, DIM)
    elif METHOD == M_MIDPOINT:
        deriv(t, S, S, K1, h, lst, nc, sc)
        axpy(Wf[W_TMP], sf, 0.5 * h, Wf[W_K1])
        deriv_again(t + 0.5 * h, work[W_TMP], S, work[W_K2], h, lst, nc, sc)
        axpy(nf, sf, h, Wf[W_K2])
    elif METHOD == M_RK4:
        if RK4_LOCAL_STEP:
            if local and nc == 0:  # no particle in contact in this step
                rk4_local(h, S, N, sc.fxv[0], sc.pp, sc.g, sc.flags[F_GRAVITY] != 0, sc.ctrl,
                          sc.flags[F_CONTROL] != 0)
                return 0
        T = work[W_TMP]
        tmp = Wf[W_TMP]
        deriv(t, S, S, K1, h, lst, nc, sc)
        axpy(tmp, sf, 0.5 * h, Wf[W_K1])
        deriv_again(t + 0.5 * h, T, S, work[W_K2], h, lst, nc, sc)
        axpy(tmp, sf, 0.5 * h, Wf[W_K2])
        deriv_again(t + 0.5 * h, T, S, work[W_K3], h, lst, nc, sc)
        axpy(tmp, sf, h, Wf[W_K3])
        deriv_again(t + h, T, S, work[W_K4], h, lst, nc, sc)
        rk4_combine(nf, sf, h, Wf[W_K1], Wf[W_K2], Wf[W_K3], Wf[W_K4])
    elif METHOD == M_VERLET:
        verlet(t, h, True, S, N, S, work, lst, nc, sc)
    elif METHOD == M_YOSHIDA4:
        # Yoshida's triple jump: Verlet steps of w1 h, w0 h, w1 h (w0 < 0) through two
        # intermediate states; the contacts are those listed at the step's start. The three
        # steps run from one call site, so numba inlines the Verlet step once
        A = work[W_K3]
        B = work[W_K4]
        for k in range(3):
            start = S if k == 0 else (A if k == 1 else B)
            end = A if k == 0 else (B if k == 1 else N)
            tk = t if k == 0 else (t + YOSHIDA_W1 * h if k == 1 else
                                   t + (YOSHIDA_W1 + YOSHIDA_W0) * h)
            w = YOSHIDA_W0 if k == 1 else YOSHIDA_W1
            verlet(tk, w * h, k == 0, start, end, S, work, lst, nc, sc)
    elif METHOD == M_BLANES_MOAN4:
        # kicks v += b h a(x, v) and drifts x += a h v in place on N, one loop (one compiled
        # copy of the derivative); a force that depends on v sees the velocity of the moment
        copy_flat(nf, sf)
        for k in range(BM_KICKS.shape[0]):
            if k == 0:
                deriv(t, N, S, K1, h, lst, nc, sc)
            else:
                deriv_again(t + BM_TIMES[k] * h, N, S, K1, h, lst, nc, sc)
            b = BM_KICKS[k] * h
            for i in range(N.shape[0]):
                for a in range(DIM):
                    N[i, 1, a] += b * K1[i, 1, a]
            if k < BM_DRIFTS.shape[0]:
                c = BM_DRIFTS[k] * h
                for i in range(N.shape[0]):
                    for a in range(DIM):
                        N[i, 0, a] += c * N[i, 1, a]
    elif METHOD == M_IMPLICIT_EULER:
        # solved in place in N; the derivative leaves f0 in fxv[0], its output is scratch
        copy_flat(nf, sf)
        deriv(t, N, S, work[W_K4], h, lst, nc, sc)
        if implicit_euler_step(h, N, particles_of(sc.pp), springs_of(sc.sp_ij, sc.sp_par),
                               spring_jacobians_of(sc.sp_par), work, sc.fxv) < 0:
            return -1
    return 0


@inline_kernel
def run_steps(Y, t0, dt, nsteps, sc, max_abs):
    """``nsteps`` steps of ``dt`` from time ``t0``: (status, steps done). The steps alternate
    between ``Y`` and ``work[W_Y0]`` (each reads one and writes the other), so the start of a
    step, which the collisions and the rollback need, is never copied; the final state is
    always left in ``Y``, and on divergence it is the last finite one."""
    size = Y.size
    Wf = sc.work.reshape((sc.work.shape[0], size))
    yf = Y.reshape(size)
    B = sc.work[W_Y0]
    bf = Wf[W_Y0]
    local = takes_local(sc)
    if RK4_LOCAL_RUN:
        if local:
            return rk4_local_run(Y, B, dt, nsteps, max_abs, sc.fxv[0], sc.pp, sc.g,
                                 sc.flags[F_GRAVITY] != 0, sc.ctrl, sc.flags[F_CONTROL] != 0)
    in_b = False  # whether the current state is in B
    done = nsteps
    for k in range(nsteps):
        S, sf, N, nf = (B, bf, Y, yf) if in_b else (Y, yf, B, bf)
        failed = step(t0 + k * dt, dt, S, N, sf, nf, Wf, sc, local)
        if PLANES:
            COLLIDE(sc.pp, N, S, sc.planes, sc.fxv[0], dt)
        if failed or not bounded(nf, max_abs):
            done = k
            break
        in_b = not in_b
    if in_b:
        copy_flat(yf, bf)
    return (OK if done == nsteps else DIVERGED), done


# -- a batch of copies ---------------------------------------------------------------------------

@inline_kernel
def copy_of(sc, b):
    """Copy ``b``'s record in a batch record: its slices of the per-copy arrays."""
    return Scene(sc.field, sc.pp[b], sc.g[b], sc.flags, sc.ctrl[b], sc.sp_ij, sc.sp_par[b],
                 sc.vort[b], sc.planes[b], sc.work[b], sc.fxv[b])


@inline_kernel
def advance_copies(lo, hi, Y, t0, dt, nsteps, sc, max_abs, status, done):
    """Copies lo..hi-1, each on its own slices: a copy's result is bitwise that of stepping it
    alone, whatever the batch size, its place in the batch or the thread count."""
    for b in range(lo, hi):
        s, k = run_steps(Y[b], t0[b], dt, nsteps, copy_of(sc, b), max_abs)
        status[b] = s
        done[b] = k
        t0[b] += k * dt


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def advance_batch(chunks, taken, home, Y, t0, dt, nsteps, max_abs, status, done, *scene):
    """The chunks of copies of a batch that this call takes; returns how many of its copies
    diverged. Several threads may run it at once on the same arrays (it releases the GIL):
    row ``t`` of ``chunks`` ``(T, K + 1)`` holds the bounds of thread ``t``'s own K chunks
    (copies ``chunks[t, k]`` to ``chunks[t, k + 1] - 1``), and ``taken[t]`` counts those taken
    (``atomic.take``). A call takes the chunks of row ``home`` first, then those left in the
    other rows: each thread steps the same copies from one call to the next while it keeps
    up (their data stays in its core's cache), and none waits for one that fell behind. One
    thread with one chunk ``[[0, B]]`` steps the whole batch."""
    sc = Scene(*scene)
    bad = 0
    rows, cols = chunks.shape
    for r in range(rows):
        t = (home + r) % rows
        counter = taken[t:t + 1]
        c = take(counter)
        while c < cols - 1:
            lo = chunks[t, c]
            hi = chunks[t, c + 1]
            advance_copies(lo, hi, Y, t0, dt, nsteps, sc, max_abs, status, done)
            for b in range(lo, hi):
                if status[b] != 0:
                    bad += 1
            c = take(counter)
    return bad


# -- adaptive Dormand-Prince: 5(4) (rk45) and 8(5,3) (dop853) -----------------------------------

#: the adaptive method's stage scratch rows (``advance_adaptive``'s ``K``; the last row is the
#: derivative at the trial state, the next step's first stage), the exponent, the largest
#: factor and the integral gain of its step-size control (see :mod:`sim.kernels.dop853`), and
#: its derivative evaluations per attempted step
if METHOD == M_DOP853:
    STAGE_ROWS = dop853.STAGE_ROWS
    ERROR_EXPONENT = -1.0 / 8.0
    MAX_FACTOR = 6.0
    STAGE_EVALS = dop853.N_STAGES
    PI_BETA = 0.04
else:
    PI_BETA = 0.0
    STAGE_ROWS = 7
    ERROR_EXPONENT = -0.2
    MAX_FACTOR = 5.0
    STAGE_EVALS = 6


@inline_kernel
def rk45_trial(t, h, Y, Yn, T, K, lst, nc, sc, rtol, atol):
    """Stages 2-7 of a Dormand-Prince 5(4) step of ``h`` from ``Y`` at ``t`` (``K[0]`` holds the
    derivative there): the 5th-order solution into ``Yn``, its derivative into ``K[6]``;
    returns the error norm (:mod:`sim.kernels.adaptive`)."""
    K1, K2, K3, K4, K5, K6, K7 = K[0], K[1], K[2], K[3], K[4], K[5], K[6]
    dp_combine(T, Y, h, A21, K1, 0.0, K1, 0.0, K1, 0.0, K1, 0.0, K1)
    deriv_again(t + C2 * h, T, Y, K2, h, lst, nc, sc)
    dp_combine(T, Y, h, A31, K1, A32, K2, 0.0, K1, 0.0, K1, 0.0, K1)
    deriv_again(t + C3 * h, T, Y, K3, h, lst, nc, sc)
    dp_combine(T, Y, h, A41, K1, A42, K2, A43, K3, 0.0, K1, 0.0, K1)
    deriv_again(t + C4 * h, T, Y, K4, h, lst, nc, sc)
    dp_combine(T, Y, h, A51, K1, A52, K2, A53, K3, A54, K4, 0.0, K1)
    deriv_again(t + C5 * h, T, Y, K5, h, lst, nc, sc)
    dp_combine(T, Y, h, A61, K1, A62, K2, A63, K3, A64, K4, A65, K5)
    deriv_again(t + h, T, Y, K6, h, lst, nc, sc)
    dp_combine(Yn, Y, h, B1, K1, B3, K3, B4, K4, B5, K5, B6, K6)
    deriv_again(t + h, Yn, Y, K7, h, lst, nc, sc)
    return dp_error_norm(Y, Yn, h, K1, K3, K4, K5, K6, K7, rtol, atol)


@inline_kernel
def dop853_trial(t, h, Y, Yn, T, K, lst, nc, sc, rtol, atol):
    """Stages 2-12 of a Dormand-Prince 8(5,3) step of ``h`` from ``Y`` at ``t`` (``K[0]`` holds
    the derivative there), then the 8th-order solution into ``Yn`` and its derivative into
    ``K[12]``; returns the error estimate (:mod:`sim.kernels.dop853`). One loop over the
    thirteen states, so the derivative is compiled into it once, inlined (``deriv_stage``:
    1.4x faster a stage on a two-particle scene, 2 s more to compile)."""
    size = Y.size
    y = Y.reshape(size)
    Kf = K.reshape((K.shape[0], size))
    tf = T.reshape(size)
    for s in range(1, dop853.STAGE_ROWS):
        dop853.stage_state(tf, y, h, Kf, s)
        deriv_stage(t + dop853.TIMES[s] * h, T, Y, K[s], h, lst, nc, sc)
    copy_flat(Yn.reshape(size), tf)
    return dop853.error_norm(y, tf, h, Kf, rtol, atol)


@kernel
def advance_adaptive(Y, t0, t_end, h, h_max, rtol, atol, max_abs, stats, max_steps, K, *scene):
    """From ``t0`` to ``t_end`` starting with step ``h``: (status, t reached, next h), with the
    error control of ``METHOD`` (``rk45`` or ``dop853``). ``K`` ``(STAGE_ROWS, n, 2, d)`` is the
    stage scratch. ``stats`` (int64, 3) accumulates accepted steps, rejected steps and
    derivative evaluations; after ``max_steps`` attempted steps it stops with
    ``STEP_LIMIT``. On divergence, step-size underflow or the step limit ``Y`` holds the last
    accepted state. Collisions apply at accepted step boundaries, after which the first
    stage's derivative is evaluated again (the collision changed the state)."""
    sc = Scene(*scene)
    work = sc.work
    size = Y.size
    y = Y.reshape(size)
    Wf = work.reshape((work.shape[0], size))
    Kf = K.reshape((K.shape[0], size))
    Y0 = work[W_Y0]
    T = work[W_TMP]
    Yn = work[W_YNEW]
    lst = Wf[W_CONTACTS]
    nc = contacts_of(Y, sc, lst)
    t = t0
    deriv(t, Y, Y, K[0], h, lst, nc, sc)
    stats[2] += 1
    rejected_last = False
    err_old = 1e-4
    attempts = 0
    while t < t_end:
        if attempts >= max_steps:
            return STEP_LIMIT, t, h
        attempts += 1
        last = t + h * (1.0 + 1e-9) >= t_end  # no sliver of a step left over by round-off
        hs = t_end - t if last else h
        if hs <= LEAST_STEP * max(1.0, abs(t)):
            return STEP_UNDERFLOW, t, h
        if METHOD == M_DOP853:
            err = dop853_trial(t, hs, Y, Yn, T, K, lst, nc, sc, rtol, atol)
        else:
            err = rk45_trial(t, hs, Y, Yn, T, K, lst, nc, sc, rtol, atol)
        stats[2] += STAGE_EVALS
        if not err <= 1.0:  # also rejects a NaN error
            stats[1] += 1
            fac = 0.2 if not err < math.inf else max(0.2, 0.9 * err ** ERROR_EXPONENT)
            h = hs * min(1.0, fac)
            rejected_last = True
            continue
        stats[0] += 1
        copy_flat(Wf[W_Y0], y)
        copy_flat(y, Wf[W_YNEW])
        t = t_end if last else t + hs
        if PLANES:
            COLLIDE(sc.pp, Y, Y0, sc.planes, sc.fxv[0], hs)
        if not bounded(y, max_abs):
            copy_flat(y, Wf[W_Y0])
            return DIVERGED, t - hs, hs
        if PI_BETA > 0.0:
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, max(
                0.2, 0.9 * err ** (ERROR_EXPONENT + 0.75 * PI_BETA) * err_old ** PI_BETA))
            err_old = max(err, 1e-4)
        else:
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR,
                                                    max(0.2, 0.9 * err ** ERROR_EXPONENT))
        if rejected_last:
            fac = min(1.0, fac)
        rejected_last = False
        if not last or hs >= h:
            h = min(h_max, hs * fac)
        if PLANES:
            nc = contacts_of(Y, sc, lst)  # the collisions changed the state
            deriv(t, Y, Y, K[0], h, lst, nc, sc)
            stats[2] += 1
        else:
            copy_flat(Kf[0], Kf[STAGE_ROWS - 1])
    return OK, t, h


# -- large scenes: the same steps streamed, a block of particles at a time ----------------------

@inline_kernel
def step_streamed(t, h, S, N, sc, max_abs, sched):
    """One explicit step of ``METHOD`` from ``S`` into ``N`` for a scene too large for a core's
    cache, streamed (:mod:`sim.kernels.fused`): each stage sums the forces at its state, adds
    the contact forces, then one ``_stage_*`` pass takes k = [v, f/m] straight into the stage's
    combination. ``sched`` (``stage_schedule``) cuts the step into blocks of particles, in each
    of which every stage goes as far as the springs allow; the last pass applies the collisions
    and checks each particle against ``max_abs``. Returns whether the new state is finite and
    bounded; bitwise the flat ``step``'s result."""
    field = sc.field
    particles = particles_of(sc.pp)
    g = sc.g
    flags = sc.flags
    ctrl = sc.ctrl
    springs = springs_of(sc.sp_ij, sc.sp_par)
    vortices = vortices_of(sc.vort)
    planes = planes_of(sc.planes)
    work = sc.work
    fxv = sc.fxv
    f = fxv[0]
    T = work[W_TMP]
    lst = work[W_CONTACTS].reshape(S.size)
    K = work[W_K1]  # a block's derivative, from its first particle (RK4)
    grav, drag, control, magnetic = particle_flags(flags)
    # the stages as typed integers: numba compiles a kernel once per literal argument
    k1, k2, k3, k4 = np.int64(1), np.int64(2), np.int64(3), np.int64(4)
    nc = np.int64(0)  # the contact list so far, then each stage's place in it
    c1 = c2 = c3 = c4 = np.int64(0)
    steady = fixed_force(0, field, flags, sc.sp_ij, sc.vort)
    for b in range(sched.shape[0]):
        lo, hi = span(sched, b, 0)
        Sb, Tb, Nb, fb, pb, cb = block_views(sched, b, 0, S, T, N, f, particles, ctrl)
        for i in range(Sb.shape[0]):
            particle_force(pb, g, grav, drag, control, magnetic, cb, Sb, fb, i, DIM)
        before = nc
        if LISTS_CONTACTS:
            nc = list_contacts(particles, S, planes, lst, lo, hi, nc, DIM)
        refresh = not (steady and nc == before)  # no contact in the block: its force is fixed
        c1 = block_coupled(b, k1, sched, t, S, S, field, particles, springs, vortices, planes, h, f,
                           fxv, lst, c1, nc, DIM)
        Sb, Tb, Nb, fb, pb, cb = block_views(sched, b, 2, S, T, N, f, particles, ctrl)
        if METHOD == M_EULER:
            if not stage_axpy(h, False, True, Sb, Sb, Nb, fb, pb, g, flags, cb, planes, h,
                               max_abs, DIM):
                return False
        elif METHOD == M_SYMPLECTIC_EULER:
            if not stage_kick_drift(h, Sb, Nb, fb, pb, planes, h, max_abs, DIM):
                return False
        elif METHOD == M_MIDPOINT:
            stage_axpy(0.5 * h, True, False, Sb, Sb, Tb, fb, pb, g, flags, cb, planes, h,
                        max_abs, DIM)
            c2 = block_coupled(b, k2, sched, t + 0.5 * h, T, S, field, particles, springs, vortices,
                               planes, h, f, fxv, lst, c2, nc, DIM)
            Sb, Tb, Nb, fb, pb, cb = block_views(sched, b, 4, S, T, N, f, particles, ctrl)
            if not stage_axpy(h, False, False, Tb, Sb, Nb, fb, pb, g, flags, cb, planes, h,
                               max_abs, DIM):
                return False
        elif METHOD == M_RK4:
            rk4_block(k1, 0.5 * h, refresh, sched, b, S, S, T, N, K, f, particles, g, flags, ctrl,
                      DIM)
            c2 = block_coupled(b, k2, sched, t + 0.5 * h, T, S, field, particles, springs, vortices,
                               planes, h, f, fxv, lst, c2, nc, DIM)
            rk4_block(k2, 0.5 * h, refresh, sched, b, T, S, T, N, K, f, particles, g, flags, ctrl,
                      DIM)
            c3 = block_coupled(b, k3, sched, t + 0.5 * h, T, S, field, particles, springs, vortices,
                               planes, h, f, fxv, lst, c3, nc, DIM)
            rk4_block(k3, h, refresh, sched, b, T, S, T, N, K, f, particles, g, flags, ctrl, DIM)
            c4 = block_coupled(b, k4, sched, t + h, T, S, field, particles, springs, vortices,
                               planes, h, f, fxv, lst, c4, nc, DIM)
            rk4_block(k4, h / 6.0, refresh, sched, b, T, S, N, N, K, f, particles, g, flags, ctrl,
                      DIM)
            Sb, Tb, Nb, fb, pb, cb = block_views(sched, b, 8, S, T, N, f, particles, ctrl)
            if not collide_bounded(pb, Nb, Sb, planes, fb, h, max_abs, DIM):
                return False
        elif METHOD == M_VERLET:
            # velocity Verlet; forces that depend on v see the predicted velocity v + h a0
            stage_verlet_predict(h, Sb, Tb, Nb, fb, pb, g, flags, cb, DIM)
            c2 = block_coupled(b, k2, sched, t + h, T, S, field, particles, springs, vortices,
                               planes, h, f, fxv, lst, c2, nc, DIM)
            Sb, Tb, Nb, fb, pb, cb = block_views(sched, b, 4, S, T, N, f, particles, ctrl)
            if not stage_verlet_correct(h, Tb, Sb, Nb, Nb, fb, pb, planes, max_abs, DIM):
                return False
    return True


@kernel
def advance_streamed(Y, t0, dt, nsteps, max_abs, sched, *scene):
    """``nsteps`` steps of one scene as ``advance_batch`` takes them, streamed (explicit methods
    only): bitwise the same result, faster once a scene's scratch states outgrow the cache
    (``sim.kernels.fused.use_streamed``)."""
    sc = Scene(*scene)
    size = Y.size
    B = sc.work[W_Y0]
    in_b = False  # whether the current state is in B
    for k in range(nsteps):
        S = B if in_b else Y
        N = Y if in_b else B
        if not step_streamed(t0 + k * dt, dt, S, N, sc, max_abs, sched):
            if in_b:
                copy_flat(Y.reshape(size), B.reshape(size))
            return DIVERGED, k
        in_b = not in_b
    if in_b:
        copy_flat(Y.reshape(size), B.reshape(size))
    return OK, nsteps


__all__ = ["advance_adaptive", "advance_batch", "advance_streamed", "deriv",
           "deriv_all"]
