"""The loops the integrators of :mod:`sim.kernels.steps` are composed of.

The flat integrators store each stage's derivative ``[v, f/m]`` in a row of ``work`` and combine
whole states in flat (1-D, vectorised) loops over views of ``(n, 2, d)`` states; the symplectic
ones use the ``[x, v]`` split of each particle's block. The small loops called at several
stages are kernels of their own, compiled once per process and shared by every scene's kernels.
"""

from .jit import inline_kernel, kernel
from .layout import PP_MINV


@inline_kernel
def gather_particle(pp, Y, f, D, i, d):
    """D[i] = [v_i, f_i / m_i]."""
    minv = pp[PP_MINV, i]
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
def copy_flat(dst, src):
    """dst = src on flat views."""
    for s in range(src.shape[0]):
        dst[s] = src[s]


__all__ = ["axpy", "copy_flat", "gather_particle", "kick_drift", "rk4_combine"]
