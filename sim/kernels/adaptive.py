"""Adaptive Dormand-Prince 5(4) (``"rk45"``) with error control, FSAL and step rejection.

The local error estimate is the difference of the embedded 5th and 4th order solutions, measured
in the RMS norm of err / (atol + rtol max(|y0|, |y1|)); a step is accepted when that norm <= 1 and
the next step is h * clip(0.9 norm^(-1/5), 0.2, 5) (no growth right after a rejection), never
longer than ``h_max``. Collisions are applied at accepted step boundaries (after which the FSAL
derivative is re-evaluated, since the collision changed the state).

This module holds the tableau and the two loops over the state; the stepping itself is
``advance_adaptive`` in :mod:`sim.kernels.steps`, compiled per scene.
"""

import math

from .jit import kernel

# Dormand & Prince (1980) tableau
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
E1, E3, E4, E5, E6, E7 = (71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525,
                          -1 / 40)


@kernel
def dp_combine(out, Y, h, c1, K1, c2, K2, c3, K3, c4, K4, c5, K5):
    """out = Y + h (c1 K1 + ... + c5 K5)."""
    n, _, d = Y.shape
    for i in range(n):
        for c in range(2):
            for a in range(d):
                out[i, c, a] = Y[i, c, a] + h * (c1 * K1[i, c, a] + c2 * K2[i, c, a]
                                                 + c3 * K3[i, c, a] + c4 * K4[i, c, a]
                                                 + c5 * K5[i, c, a])


@kernel
def dp_error_norm(Y, Ynew, h, K1, K3, K4, K5, K6, K7, rtol, atol):
    n, _, d = Y.shape
    acc = 0.0
    for i in range(n):
        for c in range(2):
            for a in range(d):
                err = h * (E1 * K1[i, c, a] + E3 * K3[i, c, a] + E4 * K4[i, c, a]
                           + E5 * K5[i, c, a] + E6 * K6[i, c, a] + E7 * K7[i, c, a])
                scale = atol + rtol * max(abs(Y[i, c, a]), abs(Ynew[i, c, a]))
                acc += (err / scale) ** 2
    return math.sqrt(acc / (2 * n * d))
