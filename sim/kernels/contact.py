"""Point-plane collision and contact kernels (Witkin & Baraff, "Collision and Response").

A plane is a point P and a unit normal N; the free side is (x - P) . N > 0.
"""

import math

from numba import njit

from .layout import PL_EPS, PL_KF, PL_KR, PL_N, PL_P, PL_REST, PP_M, PP_MINV

STICK_FRACTION = 1e-3  # a contact slides when |v_t| > STICK_FRACTION * rest speed


@njit(cache=True, _nrt=False)
def _dist_vn(Y, i, planes, p, d):
    dist = 0.0
    vn = 0.0
    for a in range(d):
        na = planes[p, PL_N + a]
        dist += (Y[i, 0, a] - planes[p, PL_P + a]) * na
        vn += Y[i, 1, a] * na
    return dist, vn


@njit(cache=True, _nrt=False)
def add_contact(pp, Y, planes, h, f):
    """Constraint and friction forces of resting contact, added after every other force.

    A free particle is in contact when |(x - P) . N| < eps and |v . N| < rest speed. If the
    accumulated force F pushes into the plane (F . N < 0) the plane cancels that normal component
    (F_c = -(N . F) N) and friction of magnitude kf (-N . F) opposes the tangential velocity. The
    friction is capped at m |v_t| / h so that over a step of length h it can stop a sliding
    particle but never reverse it (h = 0 means no cap). A particle at rest along the plane stays
    at rest while |F_T| <= kf (-N . F) (static friction).
    """
    n, d = f.shape
    for p in range(planes.shape[0]):
        eps = planes[p, PL_EPS]
        vrest = planes[p, PL_REST]
        kf = planes[p, PL_KF]
        for i in range(n):
            if pp[i, PP_MINV] == 0.0:
                continue
            dist, vn = _dist_vn(Y, i, planes, p, d)
            if abs(dist) >= eps or abs(vn) >= vrest:
                continue
            fn = 0.0
            for a in range(d):
                fn += f[i, a] * planes[p, PL_N + a]
            if fn >= 0.0:
                continue
            for a in range(d):
                f[i, a] -= fn * planes[p, PL_N + a]
            if kf == 0.0:
                continue
            fmax = -kf * fn
            vt2 = 0.0
            for a in range(d):
                vta = Y[i, 1, a] - vn * planes[p, PL_N + a]
                vt2 += vta * vta
            vt = math.sqrt(vt2)
            if vt > STICK_FRACTION * vrest:
                mag = fmax
                if h > 0.0:
                    mag = min(fmax, pp[i, PP_M] * vt / h)
                for a in range(d):
                    f[i, a] -= mag * (Y[i, 1, a] - vn * planes[p, PL_N + a]) / vt
            else:
                ft2 = 0.0
                for a in range(d):
                    ft2 += f[i, a] * f[i, a]
                ft = math.sqrt(ft2)
                scale = 1.0 if ft <= fmax else fmax / ft
                for a in range(d):
                    f[i, a] -= scale * f[i, a]


@njit(cache=True, _nrt=False)
def collide(pp, Y, Y0, planes, f):
    """Collision response after a step; ``Y0`` is the state at the start of the step and ``f``
    the force (N) of the step's last derivative evaluation.

    A free particle within eps of a plane and heading in is moved to the surface and its
    velocity becomes V_T - kr V_N (a rebound slower than the rest speed is set to 0, so bounces
    settle into resting contact). A particle found behind a plane (it tunnelled in one step) is
    projected back to the surface, and reflected if still heading in. Moving a particle up by
    the depth D against a normal force would create energy, so the incoming normal speed is first
    reduced to sqrt(V_N^2 + 2 (f . N / m) D): with kr = 1 a bounce then conserves energy.
    A particle in resting contact on a plane with friction whose tangential velocity reversed
    during the step, or fell below the stick speed (4 STICK_FRACTION * rest speed, above the
    speed at which ``add_contact`` switches to static friction), stops sliding: its tangential
    velocity is set to 0.
    """
    n = Y.shape[0]
    d = Y.shape[2]
    for p in range(planes.shape[0]):
        eps = planes[p, PL_EPS]
        vrest = planes[p, PL_REST]
        kr = planes[p, PL_KR]
        kf = planes[p, PL_KF]
        for i in range(n):
            if pp[i, PP_MINV] == 0.0:
                continue
            dist, vn = _dist_vn(Y, i, planes, p, d)
            if dist >= eps:
                continue
            if vn < 0.0:
                vin2 = vn * vn
                if dist < 0.0:
                    fn = 0.0
                    for a in range(d):
                        fn += f[i, a] * planes[p, PL_N + a]
                    vin2 = max(0.0, vin2 - 2.0 * fn * pp[i, PP_MINV] * dist)
                vnew = kr * math.sqrt(vin2)
                if vnew < vrest:
                    vnew = 0.0
                for a in range(d):
                    na = planes[p, PL_N + a]
                    Y[i, 0, a] -= dist * na
                    Y[i, 1, a] += (vnew - vn) * na
                vn = vnew
            elif dist < 0.0:
                for a in range(d):
                    Y[i, 0, a] -= dist * planes[p, PL_N + a]
            if kf == 0.0 or abs(vn) >= vrest:
                continue
            dist0, vn0 = _dist_vn(Y0, i, planes, p, d)
            if abs(dist0) >= eps:
                continue
            dot = 0.0
            vt2 = 0.0
            for a in range(d):
                na = planes[p, PL_N + a]
                vta = Y[i, 1, a] - vn * na
                dot += vta * (Y0[i, 1, a] - vn0 * na)
                vt2 += vta * vta
            if dot < 0.0 or vt2 < (4.0 * STICK_FRACTION * vrest) ** 2:
                for a in range(d):
                    Y[i, 1, a] = vn * planes[p, PL_N + a]
