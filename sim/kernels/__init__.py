"""numba kernels over plain arrays; the packed-array layout is in :mod:`sim.kernels.layout`."""

from ._cache import KERNEL_DIR, KERNEL_SOURCES, guard_caches

# before any kernel module is imported: in the cache folder numba uses (in-tree, NUMBA_CACHE_DIR
# or, for a read-only install, the user-wide one), drop kernels compiled from other sources
KERNEL_CACHE = guard_caches(KERNEL_DIR, KERNEL_SOURCES)
