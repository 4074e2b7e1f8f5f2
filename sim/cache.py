"""Stale-kernel hygiene for packages with numba ``cache=True`` kernels, ``sim``'s own and those
of packages built on it (``particle_env``): ``guard_caches(package_dir, sources)`` drops the
package's cached kernels from the folder numba uses for it when any of ``sources`` changed
(see ``sim.kernels._cache`` for why numba's own check is not enough)."""

from .kernels._cache import guard_caches

__all__ = ["guard_caches"]
