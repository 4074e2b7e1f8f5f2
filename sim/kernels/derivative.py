"""The derivative of one scene composition: the source that :mod:`sim.kernels.specialise` copies.

Each copy sets the constants between the ``SPEC`` markers below and is compiled on its own:
the dimension, whether the scene has springs (and how many), whether it has planes, whether
the integrator that calls it lists the step's contacts once (``LISTED``: midpoint, RK4, Verlet,
rk45) or tests every particle in its single pass, whether it has vortices and whether it has a
user field. numba treats a module's globals as compile-time constants and prunes the branches
that test them before it types a function, so a copy compiles the spring, contact, vortex and
field code only for scenes that have them, and its loops unroll over the ``DIM`` components.
The forces on each particle alone (gravity, drag, control, magnetic) are switched by ``flags``
instead, once per derivative and outside the particle loops: compiling them costs little, and
a copy per combination of them would multiply the kernels a process compiles. The vortex
fields and the field's copy of the state are kernels of their own, which compile in about
0.45 and 0.27 s (a slow day) and are optimised again in each kernel that links them. The
integrators that call it (:mod:`sim.kernels.steps`) share one copy.

``deriv(t, Y, Yc, D, h, lst, nc, sc)`` writes dY/dt at the state ``Y`` ``(n, 2, d)`` into
``D``, for the scene record ``sc`` (:class:`sim.kernels.record.Scene`); ``deriv_all(t, Y, D,
*scene)`` is the same with every contact tested, for a caller in Python.
"""

import numpy as np

from .contact import add_contact_forces, add_listed_contact_forces, list_contacts
from .field import call_field
from .forces import (
    add_spring,
    add_spring_range,
    add_vortices_2d,
    add_vortices_3d,
    copy_xv,
    fixed_force,
    particle_forces_by_row,
)
from .integrate import gather_particle
from .jit import inline_kernel, kernel
from .record import Scene, particles_of, planes_of, springs_of

#: values of ``SPRINGS``: none; fewer than ``sim.kernels.forces.CALL_MIN`` (added inline, one
#: by one); more (``add_spring_range``: chains' runs vectorised)
NO_SPRINGS, FEW_SPRINGS, MANY_SPRINGS = 0, 1, 2

# SPEC BEGIN
DIM = 3
SPRINGS = MANY_SPRINGS
PLANES = True
LISTED = True
VORTICES = True
FIELD = True
# SPEC END

#: shared by every copy of a dimension: compiled once per process
ADD_VORTICES = add_vortices_2d if DIM == 2 else add_vortices_3d


# -- the derivative ------------------------------------------------------------------------------

@inline_kernel
def coupled_forces(t, Y, sc, f):
    """Add the springs, vortices and user field the scene has into ``f``."""
    springs = springs_of(sc.sp_ij, sc.sp_par)
    ends = springs.ends
    if SPRINGS == FEW_SPRINGS:
        for s in range(ends.shape[0]):
            add_spring(Y, ends[s, 0], ends[s, 1], springs, s, f, DIM)
    elif SPRINGS == MANY_SPRINGS:  # as add_spring_span does for so many
        scratch = sc.fxv[1:]
        add_spring_range(Y, springs, np.int64(0), ends.shape[0], f, scratch.reshape(scratch.size),
                         DIM)
    if VORTICES:  # a scene without vortices does not compile their kernel
        if sc.vort.shape[0] > 0:
            ADD_VORTICES(Y, sc.vort, f)
    if FIELD:
        if sc.field != 0:
            copy_xv(Y, sc.fxv)
            call_field(sc.field, t, sc.fxv[1], sc.fxv[2], f)


@kernel
def deriv(t, Y, Yc, D, h, lst, nc, sc):
    """dY/dt = [v, f/m] at ``Y`` and time ``t`` into ``D`` (the seed's loop: clear the
    accumulator, sum every force, gather), the force left in ``sc.fxv[0]``.

    The contacts are decided by the step's start state ``Yc``: with ``nc`` >= 0 the particles
    in contact are the first ``nc`` of ``lst`` (``contacts_of``), with -1 every particle is
    tested; ``h`` is the step the derivative serves (it caps friction).

    A kernel of its own, for the stages that call it. Inlined at every stage it would take
    numba longer to compile than the call costs; the call costs about 20 ns, the price of
    passing the scene record's arrays, which only matters for scenes of a few particles. The
    one stage loop that inlines it (``derivative``) is ``deriv_stage``'s caller."""
    particles = particles_of(sc.pp)
    planes = planes_of(sc.planes)
    f = sc.fxv[0]
    particle_forces_by_row(particles, sc.g, sc.flags, sc.ctrl, Y, f, DIM)
    coupled_forces(t, Y, sc, f)
    if LISTED:
        add_listed_contact_forces(particles, Y, Yc, planes, h, f, lst, nc, DIM)
    elif PLANES:
        add_contact_forces(particles, Y, Yc, planes, h, f, DIM)
    for i in range(Y.shape[0]):
        gather_particle(particles, Y, f, D, i, DIM)


#: ``deriv`` inlined, for ``deriv_stage``; only ever inlined into a kernel, never compiled on its
#: own (it would share ``deriv``'s cache entry). ``deriv`` is compiled from the function itself
#: rather than as a kernel that inlines this: numba deep-copies an inlined function's IR twice
#: at each call site, and for this IR, with the force and contact laws inlined into it, that
#: took about 4 s of a cold scene's compile
derivative = inline_kernel(deriv.py_func)


@kernel
def deriv_all(t, Y, D, *scene):
    """``deriv`` at ``Y`` with every particle's contacts tested and friction uncapped, for a
    caller in Python (``ParticleSystem.deriv``); the arrays of ``Scene`` one by one."""
    deriv(t, Y, Y, D, 0.0, D[0, 0], np.int64(-1), Scene(*scene))


@kernel
def gather(pp, Y, f, D):
    """D = [v, f/m] at ``Y`` with the force ``f`` (``pp`` packed)."""
    particles = particles_of(pp)
    for i in range(Y.shape[0]):
        gather_particle(particles, Y, f, D, i, DIM)


@inline_kernel
def deriv_again(t, Y, Yc, D, h, lst, nc, sc):
    """``deriv`` at a later stage of a step; where the force cannot have changed since the
    first stage (``fixed_force``) only the gather, the accumulator still holding it."""
    if fixed_force(nc, sc.field, sc.flags, sc.sp_ij, sc.vort):
        gather(sc.pp, Y, sc.fxv[0], D)
    else:
        deriv(t, Y, Yc, D, h, lst, nc, sc)


@inline_kernel
def deriv_stage(t, Y, Yc, D, h, lst, nc, sc):
    """``deriv_again`` with the derivative inlined, for a stage loop that has one call site
    for all its stages (``dop853``'s): the call's cost saved where it is paid most often."""
    if fixed_force(nc, sc.field, sc.flags, sc.sp_ij, sc.vort):
        gather(sc.pp, Y, sc.fxv[0], D)
    else:
        derivative(t, Y, Yc, D, h, lst, nc, sc)


@inline_kernel
def contacts_of(S, sc, lst):
    """The step's contact count at its start state ``S``, the particles listed in ``lst``, or
    -1 for a method that tests the contacts in its single pass or a scene without planes."""
    if LISTED:
        return np.int64(list_contacts(particles_of(sc.pp), S, planes_of(sc.planes), lst, 0,
                                      S.shape[0], 0, DIM))
    return np.int64(-1)  # typed, not a literal: ``deriv`` compiles for one type of ``nc``
