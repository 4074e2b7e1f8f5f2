"""Adaptive Dormand-Prince 8(5,3) (``"dop853"``): the tableau and its two loops over the state.

Hairer, Norsett & Wanner, *Solving Ordinary Differential Equations I* (2nd ed., 1993), II.10,
and their Fortran code DOP853: twelve stages of an 8th-order method, the first same as last
(the derivative at the accepted state starts the next step). The local error is estimated from
two embedded solutions, of 5th and 3rd order, combined so the estimate has the 8th-order
method's behaviour without its cost (their eq. 10.16): with ``e5`` and ``e3`` the two
differences in units of ``atol + rtol max(|y0|, |y1|)``,

    err = |h| ||e5||^2 / sqrt(N (||e5||^2 + 0.01 ||e3||^2)),

the norm over the ``N`` state entries; a step is accepted when ``err <= 1`` and the next is
``h * clip(0.9 err^(-1/8 + 0.75 beta) err_prev^beta, 0.2, 6)`` with ``beta = 0.04``, the
proportional-integral control of their DOPRI5 (no growth right after a rejection; a rejected
step shrinks by ``clip(0.9 err^(-1/8), 0.2, 1)``); :func:`sim.kernels.steps.advance_adaptive`
runs it. On the accuracy report's damped spring at rtol 1e-7 it rejected 0 of 128 steps where
the plain control (beta = 0) rejected 39 of 160, for a smaller error.

The coefficients are Hairer's, to the digits of his ``dop853.f`` (the values scipy's ``DOP853``
uses too). The stepping loop is ``advance_adaptive`` in :mod:`sim.kernels.steps`, compiled per
scene; this module holds what only this method needs: stage ``s``'s state
``Y + h sum_{j<s} A[s, j] K[j]`` and the error norm.
"""

import math

import numpy as np

from .jit import inline_kernel, kernel

#: stages of one step, and rows of its stage scratch: K[0..11] the stages, K[12] the derivative
#: at the new state (the next step's K[0])
N_STAGES = 12
STAGE_ROWS = N_STAGES + 1

C = np.array([
    0.0,
    0.526001519587677318785587544488e-01,
    0.789002279381515978178381316732e-01,
    0.118350341907227396726757197510,
    0.281649658092772603273242802490,
    0.333333333333333333333333333333,
    0.25,
    0.307692307692307692307692307692,
    0.651282051282051282051282051282,
    0.6,
    0.857142857142857142857142857142,
    1.0,
])

A = np.zeros((N_STAGES, N_STAGES))
A[1, 0] = 5.26001519587677318785587544488e-2
A[2, :2] = 1.97250569845378994544595329183e-2, 5.91751709536136983633785987549e-2
A[3, 0] = 2.95875854768068491816892993775e-2
A[3, 2] = 8.87627564304205475450678981324e-2
A[4, 0] = 2.41365134159266685502369798665e-1
A[4, 2:4] = -8.84549479328286085344864962717e-1, 9.24834003261792003115737966543e-1
A[5, 0] = 3.7037037037037037037037037037e-2
A[5, 3:5] = 1.70828608729473871279604482173e-1, 1.25467687566822425016691814123e-1
A[6, 0] = 3.7109375e-2
A[6, 3:6] = (1.70252211019544039314978060272e-1, 6.02165389804559606850219397283e-2,
             -1.7578125e-2)
A[7, 0] = 3.70920001185047927108779319836e-2
A[7, 3:7] = (1.70383925712239993810214054705e-1, 1.07262030446373284651809199168e-1,
             -1.53194377486244017527936158236e-2, 8.27378916381402288758473766002e-3)
A[8, 0] = 6.24110958716075717114429577812e-1
A[8, 3:8] = (-3.36089262944694129406857109825, -8.68219346841726006818189891453e-1,
             2.75920996994467083049415600797e1, 2.01540675504778934086186788979e1,
             -4.34898841810699588477366255144e1)
A[9, 0] = 4.77662536438264365890433908527e-1
A[9, 3:9] = (-2.48811461997166764192642586468, -5.90290826836842996371446475743e-1,
             2.12300514481811942347288949897e1, 1.52792336328824235832596922938e1,
             -3.32882109689848629194453265587e1, -2.03312017085086261358222928593e-2)
A[10, 0] = -9.3714243008598732571704021658e-1
A[10, 3:10] = (5.18637242884406370830023853209, 1.09143734899672957818500254654,
               -8.14978701074692612513997267357, -1.85200656599969598641566180701e1,
               2.27394870993505042818970056734e1, 2.49360555267965238987089396762,
               -3.0467644718982195003823669022)
A[11, 0] = 2.27331014751653820792359768449
A[11, 3:11] = (-1.05344954667372501984066689879e1, -2.00087205822486249909675718444,
               -1.79589318631187989172765950534e1, 2.79488845294199600508499808837e1,
               -2.85899827713502369474065508674, -8.87285693353062954433549289258,
               1.23605671757943030647266201528e1, 6.43392746015763530355970484046e-1)

#: weights of the 8th-order solution
B = np.zeros(N_STAGES)
B[0] = 5.42937341165687622380535766363e-2
B[5:12] = (4.45031289275240888144113950566, 1.89151789931450038304281599044,
           -5.8012039600105847814672114227, 3.1116436695781989440891606237e-1,
           -1.52160949662516078556178806805e-1, 2.01365400804030348374776537501e-1,
           4.47106157277725905176885569043e-2)

#: the 8th-order solution minus the embedded 3rd-order one, per stage
E3 = B.copy()
E3[0] -= 0.244094488188976377952755905512
E3[8] -= 0.733846688281611857341361741547
E3[11] -= 0.220588235294117647058823529412e-1

#: the 8th-order solution minus the embedded 5th-order one, per stage
E5 = np.zeros(N_STAGES)
E5[0] = 0.1312004499419488073250102996e-1
E5[5:12] = (-0.1225156446376204440720569753e+1, -0.4957589496572501915214079952,
            0.1664377182454986536961530415e+1, -0.3503288487499736816886487290,
            0.3341791187130174790297318841, 0.8192320648511571246570742613e-1,
            -0.2235530786388629525884427845e-1)

#: the weights of stage ``s``'s state, a row per stage; the last row (``N_STAGES``) is ``B``,
#: the 8th-order solution, at which the next step's first stage is evaluated
WEIGHTS = np.zeros((STAGE_ROWS, N_STAGES))
WEIGHTS[:N_STAGES] = A
WEIGHTS[N_STAGES] = B
#: the time of each row's state, in steps from the step's start
TIMES = np.append(C, 1.0)


@inline_kernel
def stage_state(out, y, h, K, s):
    """out = y + h sum_{j<s} WEIGHTS[s, j] K[j], the state stage ``s`` is evaluated at (the
    solution for ``s`` = ``N_STAGES``), on flat views: ``out``, ``y`` ``(N,)``, ``K``
    ``(STAGE_ROWS, N)`` holding the stages so far. The loop over the stages is the outer one,
    so the inner loop vectorises over the state (the sum per entry in the same order)."""
    w = WEIGHTS[s]
    n = y.shape[0]
    for i in range(n):
        out[i] = 0.0
    for j in range(s):
        wj = w[j]
        if wj != 0.0:
            for i in range(n):
                out[i] += wj * K[j, i]
    for i in range(n):
        out[i] = y[i] + h * out[i]


@kernel
def error_norm(y, ynew, h, K, rtol, atol):
    """The combined error estimate ``err`` of the module docstring (flat views)."""
    n = y.shape[0]
    acc5 = 0.0
    acc3 = 0.0
    for i in range(n):
        e5 = 0.0
        e3 = 0.0
        for j in range(N_STAGES):
            e5 += E5[j] * K[j, i]
            e3 += E3[j] * K[j, i]
        scale = atol + rtol * max(abs(y[i]), abs(ynew[i]))
        acc5 += (e5 / scale) ** 2
        acc3 += (e3 / scale) ** 2
    if acc5 == 0.0 and acc3 == 0.0:
        return 0.0
    return abs(h) * acc5 / math.sqrt((acc5 + 0.01 * acc3) * n)


__all__ = ["A", "B", "C", "E3", "E5", "N_STAGES", "STAGE_ROWS", "TIMES",  # noqa: RUF022
           "WEIGHTS", "error_norm", "stage_state"]
