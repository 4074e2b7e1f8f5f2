"""Adaptive Dormand-Prince 5(4) (``"rk45"``) with error control, FSAL and step rejection.

The local error estimate is the difference of the embedded 5th and 4th order solutions, measured
in the RMS norm of err / (atol + rtol max(|y0|, |y1|)); a step is accepted when that norm <= 1 and
the next step is h * clip(0.9 norm^(-1/5), 0.2, 5) (no growth right after a rejection), never
longer than ``h_max``. Collisions are applied at accepted step boundaries (after which the FSAL
derivative is re-evaluated, since the collision changed the state).
"""

import math

from .contact import collide, contact_list
from .forces import fixed_force
from .fused import bounded
from .integrate import _copy, deriv, deriv_again
from .jit import kernel
from .layout import (
    DIVERGED,
    OK,
    STEP_LIMIT,
    STEP_UNDERFLOW,
    W_CONTACTS,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_K5,
    W_K6,
    W_K7,
    W_TMP,
    W_Y0,
    W_YNEW,
)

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
def _combine(out, Y, h, c1, K1, c2, K2, c3, K3, c4, K4, c5, K5):
    """out = Y + h (c1 K1 + ... + c5 K5)."""
    n, _, d = Y.shape
    for i in range(n):
        for c in range(2):
            for a in range(d):
                out[i, c, a] = Y[i, c, a] + h * (c1 * K1[i, c, a] + c2 * K2[i, c, a]
                                                 + c3 * K3[i, c, a] + c4 * K4[i, c, a]
                                                 + c5 * K5[i, c, a])


@kernel
def _error_norm(Y, Ynew, h, K1, K3, K4, K5, K6, K7, rtol, atol):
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


@kernel
def advance_adaptive(Y, t0, t_end, h, h_max, rtol, atol, field, pp, g, flags, ctrl, sp_ij,
                     sp_par, vort, planes, work, fxv, max_abs, stats, max_steps):
    """Integrate from t0 to t_end starting with step h; returns (status, t reached, next h).

    ``stats`` (int64, 3) accumulates accepted steps, rejected steps, derivative evaluations.
    After ``max_steps`` attempted steps it stops with ``STEP_LIMIT``. On divergence, step-size
    underflow or the step limit ``Y`` holds the last accepted state.
    """
    size = Y.size
    y = Y.reshape(size)
    Wf = work.reshape((work.shape[0], size))
    Y0 = work[W_Y0]
    K1 = work[W_K1]
    K2 = work[W_K2]
    K3 = work[W_K3]
    K4 = work[W_K4]
    K5 = work[W_K5]
    K6 = work[W_K6]
    K7 = work[W_K7]
    T = work[W_TMP]
    Yn = work[W_YNEW]
    lst = Wf[W_CONTACTS]
    nc = contact_list(pp, Y, planes, lst) if planes.shape[0] > 0 else 0
    fixed = fixed_force(nc, field, flags, sp_ij, vort)
    t = t0
    deriv(t, Y, Y, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work,
          fxv)
    stats[2] += 1
    rejected_last = False
    attempts = 0
    while t < t_end:
        if attempts >= max_steps:
            return STEP_LIMIT, t, h
        attempts += 1
        last = t + h * (1.0 + 1e-9) >= t_end  # no sliver of a step left over by round-off
        hs = t_end - t if last else h
        if hs <= 1e-14 * max(1.0, abs(t)):
            return STEP_UNDERFLOW, t, h
        _combine(T, Y, hs, A21, K1, 0.0, K1, 0.0, K1, 0.0, K1, 0.0, K1)
        deriv_again(t + C2 * hs, T, Y, K2, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        _combine(T, Y, hs, A31, K1, A32, K2, 0.0, K1, 0.0, K1, 0.0, K1)
        deriv_again(t + C3 * hs, T, Y, K3, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        _combine(T, Y, hs, A41, K1, A42, K2, A43, K3, 0.0, K1, 0.0, K1)
        deriv_again(t + C4 * hs, T, Y, K4, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        _combine(T, Y, hs, A51, K1, A52, K2, A53, K3, A54, K4, 0.0, K1)
        deriv_again(t + C5 * hs, T, Y, K5, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        _combine(T, Y, hs, A61, K1, A62, K2, A63, K3, A64, K4, A65, K5)
        deriv_again(t + hs, T, Y, K6, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        _combine(Yn, Y, hs, B1, K1, B3, K3, B4, K4, B5, K5, B6, K6)
        deriv_again(t + hs, Yn, Y, K7, hs, lst, nc, fixed, field, pp, g, flags, ctrl,
                    sp_ij, sp_par, vort, planes, work, fxv)
        stats[2] += 6
        err = _error_norm(Y, Yn, hs, K1, K3, K4, K5, K6, K7, rtol, atol)
        if not err <= 1.0:  # also rejects a NaN error
            stats[1] += 1
            fac = 0.2 if not err < math.inf else max(0.2, 0.9 * err ** -0.2)
            h = hs * min(1.0, fac)
            rejected_last = True
            continue
        stats[0] += 1
        _copy(Wf[W_Y0], y)
        _copy(y, Wf[W_YNEW])
        t = t_end if last else t + hs
        if planes.shape[0] > 0:
            collide(pp, Y, Y0, planes, fxv[0], hs)
        if not bounded(y, max_abs):
            _copy(y, Wf[W_Y0])
            return DIVERGED, t - hs, hs
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
        if rejected_last:
            fac = min(1.0, fac)
        rejected_last = False
        if not last or hs >= h:
            h = min(h_max, hs * fac)
        if planes.shape[0] > 0:
            nc = contact_list(pp, Y, planes, lst)  # the collisions changed the state
            fixed = fixed_force(nc, field, flags, sp_ij, vort)
            deriv(t, Y, Y, K1, h, lst, nc, field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes,
                  work, fxv)
            stats[2] += 1
        else:
            _copy(Wf[W_K1], Wf[W_K7])
    return OK, t, h
