"""Cached kernels are dropped when any kernel source changes (numba alone would not notice)."""

from __future__ import annotations

from pathlib import Path

from sim.kernels._cache import STAMP, drop_stale_caches


def test_cache_dropped_only_when_a_source_changes(tmp_path: Path) -> None:
    a = tmp_path / "a.py"
    b = tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    entry = cache / "b.advance-10.py311.1.nbc"
    entry.write_bytes(b"stale")
    assert drop_stale_caches(cache, [a, b])  # no stamp yet: drop
    assert not entry.exists() and (cache / STAMP).exists()
    entry.write_bytes(b"fresh")
    assert not drop_stale_caches(cache, [a, b])  # unchanged sources: keep
    assert entry.exists()
    a.write_text("x = 3\n")  # another file than the cached kernel's own
    assert drop_stale_caches(cache, [a, b])
    assert not entry.exists()


def test_package_stamp_matches_current_sources() -> None:
    import sim.kernels
    from sim.kernels._cache import KERNEL_SOURCES, source_digest

    # wherever numba caches (in-tree here, unless NUMBA_CACHE_DIR is set)
    stamp = sim.kernels.KERNEL_CACHE / STAMP
    assert stamp.read_text() == source_digest(KERNEL_SOURCES)
