"""The decorator every simulator kernel uses, and its inlined and view-only forms.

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
# for the named views of the packed scene (``sim.kernels.record``), which only kernels call:
# compiled without the wrappers through which Python or C would call them, which for a
# function returning a NamedTuple of arrays doubled what it cost to compile. Python calling one
# would crash the interpreter (the views have plain Python functions for Python), as would
# calling one from code compiled with numba's reference counting (every kernel here has
# ``_nrt=False``)
view_kernel = njit(cache=True, _nrt=False, error_model="numpy", no_cpython_wrapper=True,
                   no_cfunc_wrapper=True)
