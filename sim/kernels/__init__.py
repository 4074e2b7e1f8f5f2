"""numba kernels over plain arrays; the packed-array layout is in :mod:`sim.kernels.layout`."""

from ._cache import KERNEL_DIR, KERNEL_SOURCES, drop_stale_caches

drop_stale_caches(KERNEL_DIR, KERNEL_SOURCES)
