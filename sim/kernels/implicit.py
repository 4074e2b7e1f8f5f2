"""Backward Euler after Baraff & Witkin, *Large Steps in Cloth Simulation* (SIGGRAPH 1998).

One Newton step per time step on the linearised system

    (M - h dF/dv - h^2 dF/dx) dv = h (f0 + h dF/dx v0),   v1 = v0 + dv,   x1 = x0 + h v1,

solved matrix-free by conjugate gradients with a Jacobi preconditioner; pinned particles are held
by filtering their rows out (Baraff & Witkin's filtered CG with S = 0 on pinned particles).

Jacobians used: damped springs (dF/dx and dF/dv) and viscous drag (dF/dv = -k I). A spring's
dF/dx is -ks [u u^T + max(0, 1 - r/L) (I - u u^T)], the transverse term clamped at 0 when the
spring is compressed and the damping term's position derivative dropped, so the system matrix
stays symmetric positive definite; at L = 0 the block is 0. Gravity, control, magnetic, vortex,
user fields and contact forces enter explicitly through f0. ``particles`` and ``springs`` are the
scene's named views (``Particles``, ``Springs`` of :mod:`sim.kernels.record`); each spring's
Jacobian blocks are computed once per step into ``jac`` (``SpringJacobians``), and the CG
iterations, the stiffness product and the preconditioner read them.
"""

import math

from .jit import kernel
from .layout import W_K1, W_K2, W_K3, W_K4, W_TMP

CG_RTOL = 1e-10  # relative residual at which CG stops
CG_MIN_ITER = 50


@kernel
def _spring_jacobians(Y, h, springs, jac):
    """Each spring's Jacobian blocks at the state ``Y`` into ``jac`` (``SpringJacobians``), once
    per step: the stiffness along and across its unit direction (0 for coincident ends, whose
    direction is undefined) and the system matrix's blocks for step ``h``."""
    d = Y.shape[2]
    h2 = h * h
    for s in range(springs.ends.shape[0]):
        i = springs.ends[s, 0]
        j = springs.ends[s, 1]
        ll = 0.0
        for a in range(d):
            dxa = Y[i, 0, a] - Y[j, 0, a]
            jac.u[a, s] = dxa
            ll += dxa * dxa
        ll = math.sqrt(ll)
        if ll == 0.0:
            for a in range(d):
                jac.u[a, s] = 0.0
            kax = ktr = kd = 0.0
        else:
            for a in range(d):
                jac.u[a, s] /= ll
            kax = springs.stiffness[s]
            ktr = kax * max(0.0, 1.0 - springs.rest[s] / ll)
            kd = springs.damping[s]
        jac.k_axial[s] = kax
        jac.k_transverse[s] = ktr
        jac.axial[s] = h * kd + h2 * kax
        jac.transverse[s] = h2 * ktr


@kernel
def _apply(h, particles, springs, jac, P, out):
    """out = A P with A = M - h dF/dv - h^2 dF/dx, rows of pinned particles zeroed."""
    n, d = P.shape
    for i in range(n):
        if particles.inv_mass[i] == 0.0:
            for a in range(d):
                out[i, a] = 0.0
        else:
            c = particles.mass[i] + h * particles.drag[i]
            for a in range(d):
                out[i, a] = c * P[i, a]
    u = jac.u
    for s in range(springs.ends.shape[0]):
        if jac.k_axial[s] == 0.0 and jac.axial[s] == 0.0:  # no stiffness, no damping
            continue
        i = springs.ends[s, 0]
        j = springs.ends[s, 1]
        # -(h kd + h^2 kax) u u^T - h^2 ktr (I - u u^T), applied to P_i - P_j
        udp = 0.0
        for a in range(d):
            udp += u[a, s] * (P[i, a] - P[j, a])
        ca = jac.axial[s]
        cb = jac.transverse[s]
        for a in range(d):
            dpa = P[i, a] - P[j, a]
            val = ca * udp * u[a, s] + cb * (dpa - udp * u[a, s])
            if particles.inv_mass[i] != 0.0:
                out[i, a] += val
            if particles.inv_mass[j] != 0.0:
                out[j, a] -= val


@kernel
def _stiffness_times(springs, jac, V, out):
    """out += dF/dx V (springs only)."""
    d = V.shape[1]
    u = jac.u
    for s in range(springs.ends.shape[0]):
        kax = jac.k_axial[s]
        if kax == 0.0:
            continue
        ktr = jac.k_transverse[s]
        i = springs.ends[s, 0]
        j = springs.ends[s, 1]
        udv = 0.0
        for a in range(d):
            udv += u[a, s] * (V[i, a] - V[j, a])
        for a in range(d):
            dva = V[i, a] - V[j, a]
            val = -(kax * udv * u[a, s] + ktr * (dva - udv * u[a, s]))
            out[i, a] += val
            out[j, a] -= val


@kernel
def _diagonal(h, particles, springs, jac, diag):
    """Jacobi preconditioner: the diagonal of A (1 on pinned rows)."""
    n, d = diag.shape
    for i in range(n):
        c = particles.mass[i] + h * particles.drag[i] if particles.inv_mass[i] != 0.0 else 1.0
        for a in range(d):
            diag[i, a] = c
    u = jac.u
    for s in range(springs.ends.shape[0]):
        for a in range(d):
            val = (jac.axial[s] * u[a, s] * u[a, s]
                   + jac.transverse[s] * (1.0 - u[a, s] * u[a, s]))
            for e in (springs.ends[s, 0], springs.ends[s, 1]):
                if particles.inv_mass[e] != 0.0:
                    diag[e, a] += val


@kernel
def _dot(A, B):
    n, d = A.shape
    s = 0.0
    for i in range(n):
        for a in range(d):
            s += A[i, a] * B[i, a]
    return s


@kernel
def implicit_euler_step(h, Y, particles, springs, jac, work, fxv):
    """One backward-Euler step, given the force f0 at ``Y`` already in ``fxv[0]``; ``jac``
    (``SpringJacobians``) is written here and read by the CG iterations.

    Returns the number of CG iterations, or -1 if CG broke down.
    """
    n, _, d = Y.shape
    f0 = fxv[0]
    r = work[W_K1][:, 0, :]
    p = work[W_K1][:, 1, :]
    ap = work[W_K2][:, 0, :]
    z = work[W_K2][:, 1, :]
    dv = work[W_K3][:, 0, :]
    b = work[W_K3][:, 1, :]
    diag = work[W_K4][:, 0, :]
    v0 = work[W_TMP][:, 1, :]
    for i in range(n):
        for a in range(d):
            v0[i, a] = Y[i, 1, a]
            b[i, a] = 0.0
    _spring_jacobians(Y, h, springs, jac)
    # b = h (f0 + h dF/dx v0), filtered
    _stiffness_times(springs, jac, v0, b)
    for i in range(n):
        free = particles.inv_mass[i] != 0.0
        for a in range(d):
            b[i, a] = h * (f0[i, a] + h * b[i, a]) if free else 0.0
    _diagonal(h, particles, springs, jac, diag)
    # CG from dv = explicit guess h f0 / m
    for i in range(n):
        for a in range(d):
            dv[i, a] = b[i, a] / diag[i, a]
    _apply(h, particles, springs, jac, dv, ap)
    for i in range(n):
        for a in range(d):
            r[i, a] = b[i, a] - ap[i, a]
            z[i, a] = r[i, a] / diag[i, a]
            p[i, a] = z[i, a]
    bnorm = math.sqrt(_dot(b, b))
    rz = _dot(r, z)
    maxiter = max(CG_MIN_ITER, 4 * n * d)
    it = 0
    while it < maxiter and math.sqrt(_dot(r, r)) > CG_RTOL * bnorm:
        _apply(h, particles, springs, jac, p, ap)
        pap = _dot(p, ap)
        if not pap > 0.0:
            return -1
        alpha = rz / pap
        for i in range(n):
            for a in range(d):
                dv[i, a] += alpha * p[i, a]
                r[i, a] -= alpha * ap[i, a]
                z[i, a] = r[i, a] / diag[i, a]
        rz_new = _dot(r, z)
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            for a in range(d):
                p[i, a] = z[i, a] + beta * p[i, a]
        it += 1
    for i in range(n):
        if particles.inv_mass[i] == 0.0:
            continue
        for a in range(d):
            Y[i, 1, a] += dv[i, a]
    for i in range(n):
        for a in range(d):
            Y[i, 0, a] += h * Y[i, 1, a]
    return it
