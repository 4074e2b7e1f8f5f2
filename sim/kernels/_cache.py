"""Drop numba's cached kernels when any kernel source changed.

numba keys a cached function by its own source file only, yet the compiled code of ``advance_batch``
contains the force, contact and integrator kernels of the other files it calls. After an edit or
an upgrade that touches one file, the cache would keep serving stale machine code. So each
package with kernels records a digest of every kernel source it depends on next to its cache and
deletes its cached kernels when the digest changes, before anything is compiled or loaded.

Where that cache is, numba decides, per source folder: ``$NUMBA_CACHE_DIR/<folder>_<hash>`` if
that variable is set, else the package's own ``__pycache__`` if it is writable, else (a read-only
install) the user-wide ``$XDG_CACHE_HOME/numba/<folder>_<hash>`` (``~/.cache/numba/...``). The
check is applied to the folder numba reports for the package, so it guards whichever is in use.
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Iterable
from pathlib import Path

from numba import njit

STAMP = "kernel-sources.sha256"


def source_digest(sources: Iterable[Path]) -> str:
    h = hashlib.sha256()
    for path in sorted(sources):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def drop_stale_caches(cache_dir: Path, sources: Iterable[Path]) -> bool:
    """Delete the cached kernels of ``sources`` in ``cache_dir`` if any of ``sources`` changed
    since the digest stamped there; True if it did.

    Only numba's files of these sources (``<module>.*.nbi|nbc``) are deleted, as a cache folder
    may hold others. A folder that cannot be written is left alone (numba does not use one).
    """
    sources = sorted(sources)
    cache_dir = Path(cache_dir)
    stamp = cache_dir / STAMP
    digest = source_digest(sources)
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for src in sources:
            for ext in ("nbi", "nbc"):
                for f in cache_dir.glob(f"{src.stem}.*.{ext}"):
                    f.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        return False
    return True


def _cache_probe():  # pragma: no cover - never called, only decorated
    pass


def numba_cache_dir(package_dir: Path) -> Path:
    """The folder numba caches the ``cache=True`` kernels of the modules in ``package_dir`` in.

    Asks numba itself (a never-compiled probe function placed in ``package_dir/__init__.py``
    and decorated like a kernel), so the answer follows numba's own choice of locator: the
    ``NUMBA_CACHE_DIR``, in-tree and user-wide folders, in numba's order, for the installed
    numba. Decorating writes nothing but the (empty) folder itself. Should numba refuse (no
    folder it can write: it will say so when it decorates a real kernel), the in-tree folder.
    """
    package_dir = Path(package_dir)
    code = _cache_probe.__code__.replace(co_filename=str(package_dir / "__init__.py"))
    try:
        probe = njit(cache=True)(types.FunctionType(code, {"__name__": "_cache_probe"}))
        return Path(probe.stats.cache_path)
    except Exception:
        return package_dir / "__pycache__"


def guard_caches(package_dir: Path, sources: Iterable[Path]) -> Path:
    """Drop stale cached kernels of ``package_dir`` in the folder numba uses for it; that folder."""
    cache = numba_cache_dir(package_dir)
    drop_stale_caches(cache, sources)
    return cache


KERNEL_DIR = Path(__file__).resolve().parent
KERNEL_SOURCES = tuple(sorted(KERNEL_DIR.glob("*.py")))
