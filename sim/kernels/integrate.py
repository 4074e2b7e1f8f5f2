"""The loops the integrators of :mod:`sim.kernels.steps` are composed of.

The flat integrators store each stage's derivative ``[v, f/m]`` in a row of ``work`` and combine
whole states in flat (1-D, vectorised) loops over views of ``(n, 2, d)`` states; the symplectic
ones use the ``[x, v]`` split of each particle's block. The small loops called at several
stages are kernels of their own, compiled once per process and shared by every scene's kernels.
"""

from .jit import inline_kernel, kernel


@inline_kernel
def gather_particle(particles, Y, f, D, i, d):
    """D[i] = [v_i, f_i / m_i] (``particles``: the scene's ``Particles``)."""
    minv = particles.inv_mass[i]
    for a in range(d):
        D[i, 0, a] = Y[i, 1, a]
        D[i, 1, a] = f[i, a] * minv


@kernel
def axpy(out, y, h, k):
    """out = y + h k on flat (1-D) views of states."""
    for s in range(y.shape[0]):
        out[s] = y[s] + h * k[s]


@inline_kernel
def kick_drift(S, N, K, h, d):
    """v' = v + h a; x' = x + h v' (symplectic Euler), with ``d`` a constant once inlined."""
    for i in range(S.shape[0]):
        for a in range(d):
            N[i, 1, a] = S[i, 1, a] + h * K[i, 1, a]
            N[i, 0, a] = S[i, 0, a] + h * N[i, 1, a]


@kernel
def rk4_combine(out, y0, h, k1, k2, k3, k4):
    """out = y0 + h (k1 + 2 k2 + 2 k3 + k4) / 6 on flat views."""
    c = h / 6.0
    for s in range(y0.shape[0]):
        out[s] = y0[s] + c * (k1[s] + 2.0 * k2[s] + 2.0 * k3[s] + k4[s])


@inline_kernel
def rk4_fixed_particle(S, N, f, particles, g, grav, ctrl, control, h, i, keep_force, d):
    """One RK4 step of ``h`` from ``S`` into ``N`` of particle i, whose force is the same at
    every stage (gravity m g and the control force ``ctrl`` only, no contact), its four stages
    at once in registers: the force summed as ``particle_forces_by_row`` sums it (and left in
    ``f[i]`` with ``keep_force``), k = [v, f/m] and the combinations of ``axpy`` and
    ``rk4_combine``, term for term, so the result is bitwise the stage-array step's. ``g``
    ``(d,)`` m/s^2, ``ctrl`` ``(n, d)`` N; ``grav``, ``control``: the scene's flags."""
    hh = 0.5 * h
    c = h / 6.0
    minv = particles.inv_mass[i]
    mi = particles.mass[i] if minv > 0.0 else 0.0  # see particle_forces_by_row
    for a in range(d):
        fa = 0.0 + mi * g[a] if grav else 0.0
        if control:
            fa += ctrl[i, a]
        if keep_force:
            f[i, a] = fa
        acc = fa * minv
        x0 = S[i, 0, a]
        v0 = S[i, 1, a]
        v2 = v0 + hh * acc  # the velocity of the stage states 2 and 3 (k2, k3's position rate)
        v4 = v0 + h * acc
        N[i, 0, a] = x0 + c * (v0 + 2.0 * v2 + 2.0 * v2 + v4)
        N[i, 1, a] = v0 + c * (acc + 2.0 * acc + 2.0 * acc + acc)


@inline_kernel
def copy_flat(dst, src):
    """dst = src on flat views."""
    for s in range(src.shape[0]):
        dst[s] = src[s]


__all__ = ["axpy", "copy_flat", "gather_particle", "kick_drift", "rk4_combine",
           "rk4_fixed_particle"]
