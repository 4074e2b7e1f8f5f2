"""Drop numba's cached kernels when any kernel source changed.

numba keys a cached function by its own source file only, yet the compiled code of ``advance``
contains the force, contact and integrator kernels of the other files it calls. After an edit or
an upgrade that touches one file, the cache would keep serving stale machine code. So each
package with kernels records a digest of every kernel source it depends on next to its cache and
deletes its cached kernels when the digest changes, before anything is compiled or loaded.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

STAMP = "kernel-sources.sha256"


def source_digest(sources: Iterable[Path]) -> str:
    h = hashlib.sha256()
    for path in sorted(sources):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def drop_stale_caches(package_dir: Path, sources: Iterable[Path]) -> bool:
    """Delete ``package_dir/__pycache__/*.nbi|*.nbc`` if ``sources`` changed; True if it did.

    A cache that cannot be written (a read-only install) is left alone.
    """
    cache = package_dir / "__pycache__"
    stamp = cache / STAMP
    digest = source_digest(sources)
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for pattern in ("*.nbi", "*.nbc"):
            for f in cache.glob(pattern):
                f.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        return False
    return True


KERNEL_DIR = Path(__file__).resolve().parent
KERNEL_SOURCES = tuple(sorted(KERNEL_DIR.glob("*.py")))
