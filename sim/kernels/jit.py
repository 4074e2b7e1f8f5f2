"""The one decorator every simulator kernel uses.

- ``cache=True``: compiled code is stored in ``__pycache__`` (a read-only install: in a per-user
  folder, see :mod:`sim.kernels._cache`), so later processes start fast.
- ``_nrt=False``: kernels never allocate, and without numba's reference counting a call passing
  arrays to a sub-kernel costs no atomic increments (this halved a small scene's step).
- ``error_model="numpy"``: a float division by zero gives inf or NaN instead of raising
  ``ZeroDivisionError`` from deep inside a kernel; the integrators' divergence check then reports
  it as ``DivergenceError``, and divisions need no zero test.
"""

from numba import njit

kernel = njit(cache=True, _nrt=False, error_model="numpy")
# for the few tiny per-particle helpers called inside hot loops: inlined by numba itself
inline_kernel = njit(cache=True, _nrt=False, error_model="numpy", inline="always")
