"""Point-plane collision and contact kernels (Witkin & Baraff, "Collision and Response").

A plane is a point P and a unit normal N; the free side is (x - P) . N > 0. The kernels read the
particles and planes through their named views (``Particles``, ``Planes`` of
:mod:`sim.kernels.record`): ``particles`` and ``planes`` below. The passes over many particles
(``add_contact_forces``, the collision kernels) go plane by plane, the plane's numbers taken
into scalars (``PlaneParams``) before the particle loop; the laws for one particle and one
plane are ``contact_at`` and ``collide_at``.
"""

import math
from typing import NamedTuple

from .jit import inline_kernel, kernel
from .record import particles_of, planes_of

STICK_FRACTION = 1e-3  # a contact slides when |v_t| > STICK_FRACTION * rest speed


class PlaneParams(NamedTuple):
    """One plane's numbers as scalars, read before a loop over the particles: read from the
    ``Planes`` arrays inside it, they are loaded again for every particle (a store to a
    particle's state or force might alias them, as far as the compiler knows)."""

    point: tuple  # (3,) floats, m
    normal: tuple  # (3,) floats, unit
    restitution: float
    friction: float
    eps: float
    rest_speed: float


@inline_kernel
def plane_params(planes, p):
    """Plane p of the ``Planes`` views as ``PlaneParams``."""
    return PlaneParams((planes.point[p, 0], planes.point[p, 1], planes.point[p, 2]),
                       (planes.normal[p, 0], planes.normal[p, 1], planes.normal[p, 2]),
                       planes.restitution[p], planes.friction[p], planes.eps[p],
                       planes.rest_speed[p])


@inline_kernel
def _dist_vn_at(Y, i, pl, d):
    """Particle i's signed distance (m) from the plane ``pl`` (``PlaneParams``) and its normal
    velocity (m/s)."""
    dist = 0.0
    vn = 0.0
    for a in range(d):
        na = pl.normal[a]
        dist += (Y[i, 0, a] - pl.point[a]) * na
        vn += Y[i, 1, a] * na
    return dist, vn


@inline_kernel
def contact_force(particles, Y, Yc, planes, h, f, i, d):
    """Add to ``f[i]`` the constraint and friction forces of particle i's resting contacts.

    Called after every other force is in ``f``. Particle i is in contact with a plane when, in
    the step's starting state ``Yc``, |(x - P) . N| < eps and |v . N| < rest speed. If the
    accumulated force F pushes into the plane (F . N < 0) the plane cancels that normal component
    (F_c = -(N . F) N) and friction of magnitude kf (-N . F) opposes the tangential velocity.
    The friction is capped at m |v_t| / h so that over a step of length h it can stop a sliding
    particle but never reverse it (h = 0 means no cap). A particle at rest along the plane stays
    at rest while |F_T| <= kf (-N . F) (static friction).
    """
    if particles.inv_mass[i] == 0.0:
        return
    for p in range(planes.eps.shape[0]):
        contact_at(particles, Y, Yc, plane_params(planes, p), h, f, i, d)


@inline_kernel
def contact_at(particles, Y, Yc, pl, h, f, i, d):
    """``contact_force`` for the one plane ``pl`` (``PlaneParams``) and a free particle i."""
    normal = pl.normal
    vrest = pl.rest_speed
    dist, vn = _dist_vn_at(Yc, i, pl, d)
    if abs(dist) >= pl.eps or abs(vn) >= vrest:
        return
    vn = 0.0
    for a in range(d):
        vn += Y[i, 1, a] * normal[a]
    fn = 0.0
    for a in range(d):
        fn += f[i, a] * normal[a]
    if fn >= 0.0:
        return
    for a in range(d):
        f[i, a] -= fn * normal[a]
    kf = pl.friction
    if kf == 0.0:
        return
    fmax = -kf * fn
    vt2 = 0.0
    for a in range(d):
        vta = Y[i, 1, a] - vn * normal[a]
        vt2 += vta * vta
    vt = math.sqrt(vt2)
    if vt > STICK_FRACTION * vrest:
        mag = fmax
        if h > 0.0:
            mag = min(fmax, particles.mass[i] * vt / h)
        for a in range(d):
            f[i, a] -= mag * (Y[i, 1, a] - vn * normal[a]) / vt
    else:
        ft2 = 0.0
        for a in range(d):
            ft2 += f[i, a] * f[i, a]
        ft = math.sqrt(ft2)
        scale = 1.0 if ft <= fmax else fmax / ft
        for a in range(d):
            f[i, a] -= scale * f[i, a]


@inline_kernel
def add_contact_forces(particles, Y, Yc, planes, h, f, d):
    """``contact_force`` for every particle, plane by plane: each plane's numbers are read once
    per pass, not once per particle (loaded inside the particle loop, they were 20-23% of a
    symplectic Euler step of a 1,024-particle chain with a floor). A particle meets the planes
    in their order either way, and its forces are its own, so the result is bitwise that of
    ``contact_force`` particle by particle."""
    for p in range(planes.eps.shape[0]):
        pl = plane_params(planes, p)
        for i in range(Y.shape[0]):
            if particles.inv_mass[i] != 0.0:
                contact_at(particles, Y, Yc, pl, h, f, i, d)


@inline_kernel
def add_listed_contact_forces(particles, Y, Yc, planes, h, f, lst, nc, d):
    """``add_contact_forces`` for the ``nc`` particles listed in ``lst`` only."""
    for p in range(planes.eps.shape[0]):
        pl = plane_params(planes, p)
        for k in range(nc):
            i = int(lst[k])
            if particles.inv_mass[i] != 0.0:
                contact_at(particles, Y, Yc, pl, h, f, i, d)


@inline_kernel
def list_contacts(particles, Yc, planes, out, lo, hi, count, d):
    """Write into ``out`` the indices of particles ``lo`` to ``hi - 1`` in resting contact with
    some plane in state ``Yc`` (the test of ``contact_force``), appended to the ``count`` already
    in ``out``; returns the new count (``d`` a constant once inlined).

    The contact set is frozen over a step, so a step with several stages tests it once and each
    stage adds the forces of the listed particles only: a scene with planes but few contacts
    then pays for its planes once per step, not once per stage."""
    for i in range(lo, hi):
        if particles.inv_mass[i] == 0.0:
            continue
        for p in range(planes.eps.shape[0]):
            pl = plane_params(planes, p)
            dist, vn = _dist_vn_at(Yc, i, pl, d)
            if not (abs(dist) >= pl.eps or abs(vn) >= pl.rest_speed):
                out[count] = i
                count += 1
                break
    return count


@kernel
def collide_2d(pp, Y, Y0, planes, f, h):
    """Collision response after a step of length ``h`` for every particle of a 2-D scene;
    ``Y0`` is the state at the start of the step and ``f`` the force (N) of the step's last
    derivative evaluation (see ``collide_particle``); ``pp`` and ``planes`` packed."""
    particles = particles_of(pp)
    named = planes_of(planes)
    for p in range(named.eps.shape[0]):  # plane by plane, as ``add_contact_forces``
        pl = plane_params(named, p)
        for i in range(Y.shape[0]):
            if particles.inv_mass[i] != 0.0:
                collide_at(particles, Y, Y0, pl, f, h, i, 2)


@kernel
def collide_3d(pp, Y, Y0, planes, f, h):
    """``collide_2d`` for a 3-D scene."""
    particles = particles_of(pp)
    named = planes_of(planes)
    for p in range(named.eps.shape[0]):  # plane by plane, as ``add_contact_forces``
        pl = plane_params(named, p)
        for i in range(Y.shape[0]):
            if particles.inv_mass[i] != 0.0:
                collide_at(particles, Y, Y0, pl, f, h, i, 3)


@inline_kernel
def collide_particle(particles, Y, Y0, planes, f, h, i, d):
    """Collision response of particle i after a step of length ``h``, the planes in order
    (``d`` a constant once inlined); ``Y0`` is the state at the start of the step and ``f`` the
    force (N) of the step's last derivative evaluation.

    A free particle within eps of a plane and heading in is moved to the surface and its
    velocity becomes V_T - kr V_N. A rebound slower than the rest speed plus 2 a h, with a the
    acceleration pushing it back into the plane, is set to 0: its flight would last under four
    steps, too short for the step to resolve (and an explicit method's energy error could
    otherwise sustain it forever), so bounces settle into resting contact.

    A particle found behind a plane (it tunnelled in one step) is projected back to the surface,
    and reflected if still heading in. Moving a particle up by the depth D against a normal
    force would create energy, so the incoming normal speed is first reduced to
    sqrt(V_N^2 + 2 (f . N / m) D): with kr = 1 a bounce then conserves energy.

    A particle in resting contact on a plane with friction whose tangential velocity reversed
    during the step, or fell below the stick speed (4 STICK_FRACTION * rest speed, above the
    speed at which ``contact_force`` switches to static friction), stops sliding: its tangential
    velocity is set to 0.
    """
    if particles.inv_mass[i] == 0.0:
        return
    for p in range(planes.eps.shape[0]):
        collide_at(particles, Y, Y0, plane_params(planes, p), f, h, i, d)


@inline_kernel
def collide_at(particles, Y, Y0, pl, f, h, i, d):
    """``collide_particle`` for the one plane ``pl`` (``PlaneParams``) and a free particle i."""
    normal = pl.normal
    eps = pl.eps
    vrest = pl.rest_speed
    kr = pl.restitution
    kf = pl.friction
    dist, vn = _dist_vn_at(Y, i, pl, d)
    if dist >= eps:
        return
    if vn < 0.0:
        an = 0.0  # normal acceleration from the forces
        for a in range(d):
            an += f[i, a] * normal[a]
        an *= particles.inv_mass[i]
        vin2 = vn * vn
        if dist < 0.0:
            vin2 = max(0.0, vin2 - 2.0 * an * dist)
        vnew = kr * math.sqrt(vin2)
        if vnew < vrest + 2.0 * max(0.0, -an) * h:
            vnew = 0.0
        for a in range(d):
            na = normal[a]
            Y[i, 0, a] -= dist * na
            Y[i, 1, a] += (vnew - vn) * na
        vn = vnew
    elif dist < 0.0:
        for a in range(d):
            Y[i, 0, a] -= dist * normal[a]
    if kf == 0.0 or abs(vn) >= vrest:
        return
    dist0, vn0 = _dist_vn_at(Y0, i, pl, d)
    if abs(dist0) >= eps:
        return
    dot = 0.0
    vt2 = 0.0
    for a in range(d):
        na = normal[a]
        vta = Y[i, 1, a] - vn * na
        dot += vta * (Y0[i, 1, a] - vn0 * na)
        vt2 += vta * vta
    if dot < 0.0 or vt2 < (4.0 * STICK_FRACTION * vrest) ** 2:
        for a in range(d):
            Y[i, 1, a] = vn * normal[a]
