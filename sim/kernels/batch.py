"""Batched stepping: B independent copies of one scene topology advanced in one compiled call.

Every per-copy array carries a leading batch axis ``B`` in front of the single-system layout of
:mod:`sim.kernels.layout`: ``Y`` ``(B, n, 2, d)``, ``t0`` ``(B,)``, ``pp`` ``(B, PP_ROWS, n)``,
``g`` ``(B, 3)``, ``ctrl`` ``(B, n, d)``, ``sp_par`` ``(B, SP_ROWS, n_springs)``, ``vort``
``(B, n_vortices, VX_COLS)``, ``planes`` ``(B, n_planes, PL_COLS)``, ``work``
``(B, WORK_ROWS, n, 2, d)``, ``fxv`` ``(B, 3, n, d)``. The topology (``flags``, ``sp_ij``, the
user field address) is shared. Each copy is advanced by the single-system kernel
:func:`sim.kernels.integrate.advance` on its own slices, so a copy's result is bitwise identical
to stepping it alone, whatever the batch size, the copy's position in it or the thread count.

``t0`` is advanced in place by the steps each copy completed (``t += done * dt``, as
``ParticleSystem`` does); ``status`` and ``done`` ``(B,)`` int64 receive each copy's status
(``OK``/``DIVERGED``) and number of steps completed. Both kernels return the number of copies
that diverged.
"""

from numba import njit, prange

from .integrate import advance


@njit(cache=True, _nrt=False, error_model="numpy")
def _advance_copies(lo, hi, Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par,
                    vort, planes, work, fxv, max_abs, status, done):
    """Advance copies lo..hi-1 with the single-system kernel, each on its own slices."""
    for b in range(lo, hi):
        s, k = advance(Y[b], t0[b], dt, nsteps, method, field, pp[b], g[b], flags, ctrl[b],
                       sp_ij, sp_par[b], vort[b], planes[b], work[b], fxv[b], max_abs)
        status[b] = s
        done[b] = k
        t0[b] += k * dt


@njit(cache=True, _nrt=False, error_model="numpy")
def advance_batch(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par, vort,
                  planes, work, fxv, max_abs, status, done):
    """Advance every copy by ``nsteps`` steps of ``dt`` seconds, one after the other."""
    _advance_copies(0, Y.shape[0], Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij,
                    sp_par, vort, planes, work, fxv, max_abs, status, done)
    return _count(status)


@njit(cache=True, _nrt=False, error_model="numpy")
def _count(status):
    bad = 0
    for b in range(status.shape[0]):
        if status[b] != 0:
            bad += 1
    return bad


@njit(cache=True, parallel=True, _nrt=False, error_model="numpy")
def advance_batch_parallel(Y, t0, dt, nsteps, method, field, pp, g, flags, ctrl, sp_ij, sp_par,
                           vort, planes, work, fxv, max_abs, status, done, nchunks):
    """As :func:`advance_batch`, the copies split into ``nchunks`` contiguous chunks that run on
    numba's thread pool (``nchunks`` is normally the thread count, passed in by the caller)."""
    B = Y.shape[0]
    for c in prange(nchunks):
        _advance_copies((c * B) // nchunks, ((c + 1) * B) // nchunks, Y, t0, dt, nsteps, method,
                        field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv,
                        max_abs, status, done)
    return _count(status)


__all__ = ["advance_batch", "advance_batch_parallel"]
