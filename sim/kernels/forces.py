"""Force kernels: each adds one force law into the accumulator ``f`` of shape ``(n, d)``.

The state ``Y`` has shape ``(n, 2, d)``: ``Y[i, 0]`` is x_i (m), ``Y[i, 1]`` is v_i (m/s).
Pinned particles (inverse mass 0) receive no force; their derivative is ``[v, 0]``. The laws
read the scene through its named views (:mod:`sim.kernels.record`): ``particles``
(``Particles``), ``springs`` (``Springs``), ``vortices`` (``Vortices``).
"""

import math

from .jit import inline_kernel, kernel
from .layout import F_CONTROL, F_DRAG, F_GRAVITY, F_MAGNETIC
from .record import vortices_of


@inline_kernel
def particle_forces_by_row(particles, g, flags, ctrl, Y, f, d):
    """Set ``f`` to the forces on each particle alone: the sum of ``particle_force``, bitwise
    (the same terms in the same order), but one loop per force the scene has, which runs
    faster than asking each particle which forces exist; its loops read the contiguous
    ``(n,)`` rows of ``particles`` (a block of a large scene passes a block's views)."""
    n = f.shape[0]
    m = particles.mass
    minv = particles.inv_mass
    drag = particles.drag
    if flags[F_GRAVITY] != 0:
        for i in range(n):
            mi = m[i] if minv[i] > 0.0 else 0.0  # see _gravity_mass
            for a in range(d):
                f[i, a] = 0.0 + mi * g[a]
    else:
        for i in range(n):
            for a in range(d):
                f[i, a] = 0.0
    if flags[F_DRAG] != 0:
        for i in range(n):
            k = drag[i]
            for a in range(d):
                f[i, a] -= k * Y[i, 1, a]
    if flags[F_CONTROL] != 0:
        for i in range(n):
            for a in range(d):
                f[i, a] += ctrl[i, a]
    if flags[F_MAGNETIC] != 0:
        for i in range(n):
            _add_magnetic(particles, Y, f, i, d)


@inline_kernel
def fixed_force(nc, field, flags, sp_ij, vort):
    """Whether every particle's force stays the same over a step: the scene has no force that
    depends on the state or the time (only gravity and the control force, which the caller
    sets between steps) and no particle is in contact (``nc``, the step's contact count, is 0;
    -1 means the scene has no planes)."""
    if nc > 0 or field != 0 or sp_ij.shape[0] > 0 or vort.shape[0] > 0:
        return False
    for k in range(flags.shape[0]):
        if flags[k] != 0 and k != F_GRAVITY and k != F_CONTROL:
            return False
    return True


@inline_kernel
def particle_force(particles, g, grav, drag, control, magnetic, ctrl, Y, f, i, d):
    """Set ``f[i]`` to the forces on particle i alone: gravity m g (free particles only), drag
    -k v, the control force u and the Lorentz force q v x B (``_add_magnetic``). The flags say
    which forces the scene has: an absent force costs nothing. ``d`` is a constant (2 or 3)
    once inlined, so the component loop unrolls."""
    m = _gravity_mass(particles, i)
    k = particles.drag[i]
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
        _add_magnetic(particles, Y, f, i, d)


@inline_kernel
def _gravity_mass(particles, i):
    """The mass gravity pulls on: 0 for a pinned particle (whose mass is inf)."""
    return particles.mass[i] if particles.inv_mass[i] > 0.0 else 0.0


@inline_kernel
def _add_magnetic(particles, Y, f, i, d):
    """Add the Lorentz force q v x B on particle i (``particles.qb`` holds q B; in 2-D B is
    the out-of-plane scalar)."""
    qb = particles.qb
    if d == 2:
        qbz = qb[2, i]
        f[i, 0] += qbz * Y[i, 1, 1]
        f[i, 1] -= qbz * Y[i, 1, 0]
    else:
        bx = qb[0, i]
        by = qb[1, i]
        bz = qb[2, i]
        vx = Y[i, 1, 0]
        vy = Y[i, 1, 1]
        vz = Y[i, 1, 2]
        f[i, 0] += vy * bz - vz * by
        f[i, 1] += vz * bx - vx * bz
        f[i, 2] += vx * by - vy * bx


#: consecutive springs (i + k, j + k) that ``add_spring_range`` evaluates as a run
RUN_MIN = 8
#: springs per chunk of a run (``add_spring_run``): its forces stay in the L1 cache
RUN_CHUNK = 512
#: fewer springs than this are added inline: a kernel call (about 40 ns) would cost a small
#: scene more than its springs
CALL_MIN = 64


@inline_kernel
def add_spring_span(Y, springs, lo, hi, f, fxv, d):
    """Springs ``lo`` to ``hi - 1`` in order: ``add_spring_range``, or for a few springs the
    same one by one, inline (bitwise the same)."""
    if hi - lo < CALL_MIN:
        ends = springs.ends
        for s in range(lo, hi):
            add_spring(Y, ends[s, 0], ends[s, 1], springs, s, f, d)
    else:
        add_spring_range(Y, springs, lo, hi, f, fxv[1:].reshape(fxv[1:].size), d)


@kernel
def add_spring_range(Y, springs, lo, hi, f, g, d):
    """Springs ``lo`` to ``hi - 1`` in order (``d`` a literal 2 or 3): each run of at least
    ``RUN_MIN`` springs (i + k, j + k), such as a chain's, goes to ``add_spring_run``, any
    other spring to ``add_spring``. Not inlined: its loops are slow to compile, and a call per
    derivative costs nothing next to them."""
    ij = springs.ends[lo:hi]
    m = ij.shape[0]
    s = 0
    while s < m:
        i = ij[s, 0]
        j = ij[s, 1]
        e = s + 1
        while e < m and ij[e, 0] == i + (e - s) and ij[e, 1] == j + (e - s):
            e += 1
        if e - s >= RUN_MIN:
            for k in range(0, e - s, RUN_CHUNK):
                c = min(RUN_CHUNK, e - s - k)
                add_spring_run(Y, springs, lo + s + k, c, f, g[:c * d].reshape((d, c)), i + k,
                               j + k, d)
        else:
            for r in range(s, e):
                add_spring(Y, ij[r, 0], ij[r, 1], springs, lo + r, f, d)
        s = e


@inline_kernel
def add_spring(Y, i, j, springs, s, f, d):
    """Spring s, from particle i to particle j: a damped spring (Witkin & Baraff). With
    dx = x_i - x_j, dv = v_i - v_j, L = |dx|,

    f_i = -[ks (L - r) + kd (dv . dx) / L] dx / L,   f_j = -f_i.

    At L = 0 the direction is undefined and the force is zero (an unstable equilibrium), so
    coincident end points give a finite force."""
    ll = 0.0
    for a in range(d):
        dxa = Y[i, 0, a] - Y[j, 0, a]
        ll += dxa * dxa
    ll = math.sqrt(ll)
    if ll == 0.0:
        return
    inv = 1.0 / ll
    vdot = 0.0
    for a in range(d):
        vdot += (Y[i, 1, a] - Y[j, 1, a]) * (Y[i, 0, a] - Y[j, 0, a])
    mag = springs.stiffness[s] * (ll - springs.rest[s]) + springs.damping[s] * vdot * inv
    for a in range(d):
        fa = -mag * (Y[i, 0, a] - Y[j, 0, a]) * inv
        f[i, a] += fa
        f[j, a] -= fa


@inline_kernel
def add_spring_run(Y, springs, s, n, f, G, i, j, d):
    """Springs s + k, k < n, from particle i + k to j + k: bitwise ``add_spring`` one after
    the other. The forces are computed first, into the rows of ``G`` ``(d, n)``, in a loop
    over contiguous slices that vectorises (several square roots and divisions per
    instruction); then each particle adds its terms in the springs' order (one at either end
    of the run, two in between). A zero-length spring adds a zero instead of nothing, which is
    the same: ``f`` starts from +0.0 and never holds -0.0."""
    xi = Y[i:i + n]
    xj = Y[j:j + n]
    ks = springs.stiffness[s:s + n]
    kd = springs.damping[s:s + n]
    rest = springs.rest[s:s + n]
    for k in range(n):
        ll = 0.0
        for a in range(d):
            dxa = xi[k, 0, a] - xj[k, 0, a]
            ll += dxa * dxa
        ll = math.sqrt(ll)
        inv = 1.0 / ll
        vdot = 0.0
        for a in range(d):
            vdot += (xi[k, 1, a] - xj[k, 1, a]) * (xi[k, 0, a] - xj[k, 0, a])
        mag = ks[k] * (ll - rest[k]) + kd[k] * vdot * inv
        zero = ll == 0.0  # tested once, after the arithmetic: the loop then vectorises
        for a in range(d):
            fa = -mag * (xi[k, 0, a] - xj[k, 0, a]) * inv
            G[a, k] = 0.0 if zero else fa
    # the run's ends p + k and q + k with q = p + w: the particle q + k = p + k + w at both
    # ends takes the term of spring k (its end q) before that of spring k + w (its end p)
    if j > i:
        p, q, sp, sq, w = i, j, 1.0, -1.0, j - i
    else:
        p, q, sp, sq, w = j, i, -1.0, 1.0, i - j
    both = max(n - w, 0)
    for a in range(d):
        ga = G[a]
        _seg_add(f[p:p + n - both], ga[:n - both], sp, a)
        _seg_add_add(f[q:q + both], ga[:both], sq, ga[w:n], sp, a)
        _seg_add(f[q + both:q + n], ga[both:n], sq, a)


@inline_kernel
def _seg_add(F, g, c, a):
    """F[:, a] += c g (c = 1 or -1, so c g is exact)."""
    for k in range(F.shape[0]):
        F[k, a] += c * g[k]


@inline_kernel
def _seg_add_add(F, g0, c0, g1, c1, a):
    """F[:, a] = (F[:, a] + c0 g0) + c1 g1, in that order."""
    for k in range(F.shape[0]):
        F[k, a] = (F[k, a] + c0 * g0[k]) + c1 * g1[k]


@kernel
def add_vortices_2d(Y, vort, f):
    """``add_vortex_fields`` for a 2-D scene (a kernel shared by every 2-D composition), from
    the packed ``vort``."""
    add_vortex_fields(Y, vortices_of(vort), f, 2)


@kernel
def add_vortices_3d(Y, vort, f):
    """``add_vortex_fields`` for a 3-D scene."""
    add_vortex_fields(Y, vortices_of(vort), f, 3)


@inline_kernel
def add_vortex_fields(Y, vortices, f, d):
    """Vortex and tornado fields (the seed's approximation, softened on the axis), ``d`` a
    constant once inlined.

    With r the offset of x from the axis and R_c = sqrt(|r|^2 + core^2):
    f = magnitude (axis x r) / R_c^(tightness + 1) + pull axis / R_c.
    Far from the axis the swirl has strength magnitude / R^tightness; on the axis it is 0 and
    the pull is finite. In 2-D the axis is out of the plane and the pull does not apply.
    """
    n = f.shape[0]
    centre = vortices.centre
    for k in range(centre.shape[0]):
        mag = vortices.magnitude[k]
        tight = vortices.tightness[k]
        pull = vortices.pull[k]
        core = vortices.core[k]
        core2 = core * core
        ax = vortices.axis[k, 0]
        ay = vortices.axis[k, 1]
        az = vortices.axis[k, 2]
        for i in range(n):
            rx = Y[i, 0, 0] - centre[k, 0]
            ry = Y[i, 0, 1] - centre[k, 1]
            if d == 2:
                if rx == 0.0 and ry == 0.0:
                    continue  # on the axis: no swirl (and no 0 * inf)
                rc = _core_distance(math.sqrt(rx * rx + ry * ry + core2), rx, ry, 0.0, core)
                s = mag / rc ** (tight + 1.0)
                f[i, 0] -= s * ry
                f[i, 1] += s * rx
            else:
                rz = Y[i, 0, 2] - centre[k, 2]
                along = rx * ax + ry * ay + rz * az
                rx -= along * ax
                ry -= along * ay
                rz -= along * az
                r2 = rx * rx + ry * ry + rz * rz
                rc = _core_distance(math.sqrt(r2 + core2), rx, ry, rz, core)
                s = mag / rc ** (tight + 1.0) if r2 > 0.0 else 0.0
                p = pull / rc
                f[i, 0] += s * (ay * rz - az * ry) + p * ax
                f[i, 1] += s * (az * rx - ax * rz) + p * ay
                f[i, 2] += s * (ax * ry - ay * rx) + p * az


@inline_kernel
def _core_distance(rc, rx, ry, rz, core):
    """R_c = sqrt(|r|^2 + core^2) as computed (``rc``), or, where the squares underflowed to 0
    (core and |r| below about 1e-162), without squaring: the pull stays pull / core, finite."""
    if rc > 0.0:
        return rc
    return math.hypot(math.hypot(math.hypot(rx, ry), rz), core)


@kernel
def copy_xv(Y, fxv):
    """Copy positions and velocities into ``fxv[1]`` and ``fxv[2]``, contiguous ``(n, d)``."""
    n = Y.shape[0]
    d = Y.shape[2]
    for i in range(n):
        for a in range(d):
            fxv[1, i, a] = Y[i, 0, a]
            fxv[2, i, a] = Y[i, 1, a]
