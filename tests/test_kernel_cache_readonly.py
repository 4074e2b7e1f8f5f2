"""Compiled kernels of a read-only install: cached per user, and never stale after an upgrade.

numba caches in the package's ``__pycache__`` only if it can write there; otherwise it falls back
to ``$NUMBA_CACHE_DIR`` (checked first) or the user-wide ``~/.cache/numba/<folder>_<hash>``. The
stale-kernel check (``sim.kernels._cache``) must guard the folder numba actually uses.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numba
import pytest

from sim.kernels._cache import STAMP, drop_stale_caches, guard_caches, numba_cache_dir

REPO = Path(__file__).resolve().parents[1]


# --- which folder: numba's choice, asked in-process -------------------------------------------

def _package(tmp_path: Path) -> tuple[Path, list[Path]]:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    src = pkg / "kern.py"
    src.write_text("x = 1\n")
    return pkg, [src]


@pytest.fixture
def no_user_cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """No NUMBA_CACHE_DIR, and the user-wide cache under tmp_path."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg"


def test_writable_package_caches_in_tree(tmp_path: Path, no_user_cache_dir: Path) -> None:
    pkg, _ = _package(tmp_path)
    assert numba_cache_dir(pkg) == pkg / "__pycache__"
    assert not no_user_cache_dir.exists()


def test_unwritable_package_caches_per_user(tmp_path: Path, no_user_cache_dir: Path) -> None:
    pkg, _ = _package(tmp_path)
    # a file where __pycache__ would go: no folder can be made there, even by root
    (pkg / "__pycache__").write_text("")
    cache = numba_cache_dir(pkg)
    assert cache.parent == no_user_cache_dir / "numba"
    assert cache.name.startswith("pkg_")


def test_numba_cache_dir_is_honoured(tmp_path: Path, no_user_cache_dir: Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    pkg, _ = _package(tmp_path)
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "mine"))
    assert numba_cache_dir(pkg).parent == tmp_path / "mine"


def test_stale_kernels_dropped_from_the_user_folder(tmp_path: Path,
                                                    no_user_cache_dir: Path) -> None:
    pkg, sources = _package(tmp_path)
    (pkg / "__pycache__").write_text("")
    cache = guard_caches(pkg, sources)
    assert cache.parent == no_user_cache_dir / "numba"
    assert (cache / STAMP).exists()
    ours = cache / "kern.step-10.py311.1.nbc"
    other = cache / "other.step-10.py311.nbi"  # not one of the sources: not ours to delete
    ours.write_bytes(b"compiled")
    other.write_bytes(b"compiled")
    assert guard_caches(pkg, sources) == cache and ours.exists()  # unchanged: kept
    sources[0].write_text("x = 2\n")  # the upgrade
    guard_caches(pkg, sources)
    assert not ours.exists() and other.exists()
    assert not drop_stale_caches(cache, sources)


# --- end to end: fresh processes of an unprivileged user on a read-only copy ------------------

# an upgrade that edits one file: outer() inlines inner() of another file into its cached code
INNER = "from .jit import kernel\n\n\n@kernel\ndef inner():\n    return {value}\n"
OUTER = ("from .jit import kernel\nfrom .zz_probe_inner import inner\n\n\n"
         "@kernel\ndef outer():\n    return inner()\n")

REPORT = """
import json, os, sys, tempfile
import sim, sim.kernels
{body}
kernels = os.path.dirname(sim.kernels.__file__)
try:
    tempfile.TemporaryFile(dir=kernels).close()
    writable = True
except OSError:
    writable = False
guarded = getattr(sim.kernels, "KERNEL_CACHE", None)
print(json.dumps(dict(sim=sim.__file__, kernel_cache=str(guarded), writable=writable, **out)))
"""

PROBE = REPORT.format(body="""
from sim.kernels.zz_probe_outer import outer
value = outer()
s = outer.stats
out = dict(value=value, hits=sum(s.cache_hits.values()), misses=sum(s.cache_misses.values()),
           path=s.cache_path)
import particle_env._kernels as pk
out["env_kernel_cache"] = str(getattr(pk, "KERNEL_CACHE", None))
""")

STEP = REPORT.format(body="""
import numpy as np
from numba.core.registry import CPUDispatcher
ps = sim.ParticleSystem(x=[[0.0, 1.0], [1.0, 1.0]], v=np.zeros((2, 2)), m=[np.inf, 1.0])
ps.add(sim.Gravity([0.0, -9.81]))
ps.add(sim.DampedSprings([(0, 1)], ks=100.0, kd=1.0, rest=1.0))
ps.step(1e-3, method="rk4")
hits = misses = 0
paths = set()
for name, mod in list(sys.modules.items()):
    if name.startswith("sim.kernels"):
        for f in vars(mod).values():
            if isinstance(f, CPUDispatcher) and f.__module__ == name:
                hits += sum(f.stats.cache_hits.values())
                misses += sum(f.stats.cache_misses.values())
                if f.stats.cache_hits or f.stats.cache_misses:
                    paths.add(f.stats.cache_path)
out = dict(hits=hits, misses=misses, paths=sorted(paths))
""")


class ReadOnlyInstall:
    """A copy of ``sim`` and ``particle_env`` no user can write, run by an unprivileged user."""

    def __init__(self, base: Path, prefix: list[str]) -> None:
        self.base, self.prefix = base, prefix
        self.root = base / "install"
        self.home = base / "home"
        self.kernels = self.root / "sim" / "kernels"

    def run(self, code: str) -> dict:
        env = {"HOME": str(self.home), "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
               "PYTHONPATH": str(self.root), "PYTHONDONTWRITEBYTECODE": "1",
               "PYTHONNOUSERSITE": "1"}
        cmd = [*self.prefix, "env", "-i", *(f"{k}={v}" for k, v in env.items()),
               sys.executable, "-c", code]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=self.base, timeout=600)
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout.strip().splitlines()[-1])
        assert out["sim"].startswith(str(self.root)), out  # the copy, not the editable install
        assert not out["writable"], "the copy's kernel folder is writable: not a read-only test"
        return out

    def upgrade(self, name: str, text: str) -> None:
        """Replace one source file in place, as a package upgrade would."""
        path = self.kernels / name
        self.kernels.chmod(0o755)
        path.unlink()
        path.write_text(text)
        path.chmod(0o444)
        self.kernels.chmod(0o555)


def _runner_prefix() -> list[str] | None:
    """How to run a process that honours file modes: as is (non-root), as ``nobody`` (root, if
    nobody can run this interpreter), or as root without capabilities (setpriv). None if none."""
    if os.geteuid() != 0:
        return []
    check = [sys.executable, "-c", "import numba"]
    if shutil.which("runuser"):
        prefix = ["runuser", "-u", "nobody", "--"]
        if subprocess.run([*prefix, *check], capture_output=True).returncode == 0:
            return prefix
    if shutil.which("setpriv"):
        # uid 0 without CAP_DAC_OVERRIDE is held to the mode bits like any user
        prefix = ["setpriv", "--inh-caps=-all", "--bounding-set=-all", "--"]
        if subprocess.run([*prefix, *check], capture_output=True).returncode == 0:
            return prefix
    return None


@pytest.fixture
def read_only_install() -> Iterator[ReadOnlyInstall]:
    prefix = _runner_prefix()
    if prefix is None:
        pytest.skip("running as root, and neither `runuser -u nobody` (able to run this "
                    "interpreter) nor `setpriv` is available to drop the privilege")
    # under /tmp, not pytest's tmp_path: that is private to the user running pytest
    base = Path(tempfile.mkdtemp(prefix="ro-install-"))
    base.chmod(0o755)
    inst = ReadOnlyInstall(base, prefix)
    try:
        for pkg in ("sim", "particle_env"):
            shutil.copytree(REPO / pkg, inst.root / pkg,
                            ignore=shutil.ignore_patterns("__pycache__"))
        (inst.kernels / "zz_probe_inner.py").write_text(INNER.format(value="1.0"))
        (inst.kernels / "zz_probe_outer.py").write_text(OUTER)
        inst.home.mkdir()
        if prefix[:1] == ["runuser"]:
            shutil.chown(inst.home, "nobody")
        for d, _, files in os.walk(inst.root):
            os.chmod(d, 0o555)
            for f in files:
                os.chmod(os.path.join(d, f), 0o444)
        yield inst
    finally:
        for d, _, _ in os.walk(base):
            os.chmod(d, 0o755)
        shutil.rmtree(base, ignore_errors=True)


def test_read_only_install_caches_per_user_and_drops_stale(
        read_only_install: ReadOnlyInstall) -> None:
    inst = read_only_install
    user_cache = inst.home / ".cache" / "numba"
    first = inst.run(PROBE)
    assert first["value"] == 1.0 and first["misses"] >= 1
    assert Path(first["path"]).parent == user_cache
    second = inst.run(PROBE)  # a fresh process loads the compiled kernel
    assert (second["value"], second["hits"], second["misses"]) == (1.0, 1, 0)
    inst.upgrade("zz_probe_inner.py", INNER.format(value="2.0"))
    third = inst.run(PROBE)  # outer.py did not change, yet its cached code is stale
    assert third["value"] == 2.0 and third["misses"] >= 1
    # the folders guarded for stale kernels are the ones numba uses, for particle_env too
    assert first["kernel_cache"] == first["path"]
    assert Path(first["env_kernel_cache"]).parent == user_cache


@pytest.mark.slow
def test_read_only_install_second_process_loads_rk4_from_cache(
        read_only_install: ReadOnlyInstall) -> None:
    """The real thing: a ParticleSystem rk4 step (~20 s to compile) in two fresh processes."""
    inst = read_only_install
    first = inst.run(STEP)
    assert first["misses"] >= 1
    second = inst.run(STEP)
    assert second["hits"] >= 1 and second["misses"] == 0
    assert second["paths"] == [first["kernel_cache"]]
    assert Path(first["kernel_cache"]).parent == inst.home / ".cache" / "numba"
