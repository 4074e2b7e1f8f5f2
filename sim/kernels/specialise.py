"""Kernels compiled for the scene at hand: a copy of the kernel templates per composition.

A composition (``Spec``) is what a scene's kernels need to know before they are compiled: the
integrator, the dimension, whether the scene has springs (a few are added inline, many take the
vectorised runs), whether it has planes, vortices and a user field. ``kernels(spec)`` writes
the source of the two templates with the constants of ``spec``, :mod:`sim.kernels.derivative`
(shared by the integrators that handle contacts alike) and :mod:`sim.kernels.steps`, each to a
file of its own, and imports them; numba compiles each function of such a module on its first
call and caches it next to the file, so a scene compiles only its own code, once, and later
processes load it.

The files live in ``$NUMBA_CACHE_DIR/sim-specialised/<digest>`` if that variable is set, else in
``$XDG_CACHE_HOME/particle-sim/specialised/<digest>`` (``~/.cache``), else in the temporary
folder; ``<digest>`` is that of every kernel source (``sim.kernels._cache``), so an edit or an
upgrade of any kernel gets a new folder and no stale machine code. A file is written once,
atomically, and never rewritten (numba keys its cache by the file's modification time), so
processes that start together share it.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import sys
import tempfile
import time
import types
from pathlib import Path
from typing import NamedTuple

from . import derivative, steps
from ._cache import KERNEL_SOURCES, source_digest
from .forces import CALL_MIN
from .layout import (
    M_BLANES_MOAN4,
    M_DOP853,
    M_EULER,
    M_IMPLICIT_EULER,
    M_MIDPOINT,
    M_RK4,
    M_RK45,
    M_SYMPLECTIC_EULER,
    M_VERLET,
    M_YOSHIDA4,
)

METHOD_NAMES = {M_EULER: "euler", M_SYMPLECTIC_EULER: "symplectic_euler", M_MIDPOINT: "midpoint",
                M_RK4: "rk4", M_VERLET: "verlet", M_IMPLICIT_EULER: "implicit_euler",
                M_RK45: "rk45", M_DOP853: "dop853", M_YOSHIDA4: "yoshida4",
                M_BLANES_MOAN4: "blanes_moan4"}
METHOD_CONSTANTS = {M_EULER: "M_EULER", M_SYMPLECTIC_EULER: "M_SYMPLECTIC_EULER",
                    M_MIDPOINT: "M_MIDPOINT", M_RK4: "M_RK4", M_VERLET: "M_VERLET",
                    M_IMPLICIT_EULER: "M_IMPLICIT_EULER", M_RK45: "M_RK45",
                    M_DOP853: "M_DOP853", M_YOSHIDA4: "M_YOSHIDA4",
                    M_BLANES_MOAN4: "M_BLANES_MOAN4"}
SPRING_CONSTANTS = ("NO_SPRINGS", "FEW_SPRINGS", "MANY_SPRINGS")
_SPEC_BLOCK = re.compile(r"# SPEC BEGIN\n.*?# SPEC END\n", re.S)


class Spec(NamedTuple):
    """A scene composition: what its compiled kernels depend on besides array sizes and the
    run-time switches of :mod:`sim.kernels.derivative` (a tuple: cheap to hash, and pickled
    with the systems that keep one)."""

    method: int  # an integrator code of sim.kernels.layout
    dim: int  # 2 or 3
    springs: int = derivative.NO_SPRINGS  # NO_SPRINGS, FEW_SPRINGS or MANY_SPRINGS
    planes: bool = False
    vortices: bool = False
    field: bool = False  # a user ForceField

    @classmethod
    def of(cls, method: int, dim: int, n_springs: int, n_planes: int, n_vortices: int = 0,
           field: bool = False) -> Spec:
        """The composition of a scene with ``n_springs`` springs, ``n_planes`` planes,
        ``n_vortices`` vortices and tornadoes and a user field or not, stepped with integrator
        code ``method``."""
        springs = (derivative.NO_SPRINGS if n_springs == 0 else
                   derivative.FEW_SPRINGS if n_springs < CALL_MIN else derivative.MANY_SPRINGS)
        return cls(int(method), int(dim), springs, n_planes > 0, n_vortices > 0, bool(field))

    @property
    def listed(self) -> bool:
        """Whether the integrator lists the step's contacts once (see ``steps.LISTS_CONTACTS``)."""
        return self.planes and self.method in (M_MIDPOINT, M_RK4, M_VERLET, M_YOSHIDA4,
                                               M_BLANES_MOAN4, M_RK45, M_DOP853)

    @property
    def derivative_name(self) -> str:
        """The module name of its derivative, e.g. ``derivative_2d_springs1_planes_listed``."""
        parts = ["derivative", f"{self.dim}d"]
        if self.springs:
            parts.append(f"springs{self.springs}")
        if self.planes:
            parts.append("planes")
        if self.listed:
            parts.append("listed")
        if self.vortices:
            parts.append("vortices")
        if self.field:
            parts.append("field")
        return "_".join(parts)

    @property
    def name(self) -> str:
        """The module name of its integrator, e.g. ``rk4_2d_springs1_planes``."""
        parts = [METHOD_NAMES[self.method], f"{self.dim}d"]
        if self.springs:
            parts.append(f"springs{self.springs}")
        if self.planes:
            parts.append("planes")
        if self.vortices:
            parts.append("vortices")
        if self.field:
            parts.append("field")
        return "_".join(parts)

    def derivative_source(self) -> str:
        """The derivative template's source with this composition's constants."""
        return _with_spec(_TEMPLATES["derivative"], [
            f"DIM = {self.dim}",
            f"SPRINGS = {SPRING_CONSTANTS[self.springs]}",
            f"PLANES = {self.planes}",
            f"LISTED = {self.listed}",
            f"VORTICES = {self.vortices}",
            f"FIELD = {self.field}",
        ], self)

    def source(self) -> str:
        """The integrator template's source with this composition's constants."""
        return _with_spec(_TEMPLATES["steps"], [
            f"from {_module_name(self.derivative_name)} import (contacts_of, deriv, deriv_again,"
            " deriv_all, deriv_stage)",
            "",
            f"METHOD = {METHOD_CONSTANTS[self.method]}",
            f"DIM = {self.dim}",
            f"PLANES = {self.planes}",
            f"SPRINGS = {self.springs != derivative.NO_SPRINGS}",
        ], self)


def _with_spec(text: str, lines: list[str], spec: Spec) -> str:
    block = "\n".join(["# SPEC BEGIN", f"# generated by sim.kernels.specialise for {spec!r}",
                       *lines, "# SPEC END", ""])
    out, count = _SPEC_BLOCK.subn(lambda _: block, text)
    assert count == 1, "a kernel template lost its SPEC markers"
    return out


#: the templates' text and the digest of every kernel source, read once: a process generates
#: every module from the sources it imported
_TEMPLATES = {m.__name__.rsplit(".", 1)[1]: Path(m.__file__).read_text()
              for m in (derivative, steps)}
DIGEST = source_digest(KERNEL_SOURCES)[:16]
_MODULES: dict[Spec, types.ModuleType] = {}


def kernels(spec: Spec) -> types.ModuleType:
    """The module of kernels compiled for ``spec`` (imported once per process)."""
    module = _MODULES.get(spec)
    if module is None:
        _load(spec.derivative_name, spec.derivative_source())
        module = _MODULES[spec] = _load(spec.name, spec.source())
    return module


def _module_name(name: str) -> str:
    return f"{__package__}._generated_{name}"


def generated_dir() -> Path:
    """The folder of this version's generated kernel sources (created if missing, and marked
    used: see ``_prune``)."""
    candidates = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        candidates.append(Path(os.environ["NUMBA_CACHE_DIR"]) / "sim-specialised")
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    candidates.append(Path(xdg) / "particle-sim" / "specialised")
    candidates.append(Path(tempfile.gettempdir()) / f"particle-sim-{os.getuid()}" / "specialised")
    for base in candidates:
        folder = base / DIGEST
        try:
            if not folder.is_dir():
                folder.mkdir(parents=True, exist_ok=True)
                _prune(base, keep=folder)
            if os.access(folder, os.W_OK):
                os.utime(folder)
                return folder
        except OSError:
            continue
    raise OSError(f"no writable folder for the compiled kernels among {candidates}; "
                  "set NUMBA_CACHE_DIR to one")


#: a folder of another version's kernels unused this long is deleted when a new one is made
STALE_SECONDS = 30 * 24 * 3600


def _prune(base: Path, keep: Path) -> None:
    """Delete the folders of other versions' kernels in ``base`` left untouched for
    ``STALE_SECONDS`` (each holds its sources and, unless ``NUMBA_CACHE_DIR`` is set, numba's
    cache of them)."""
    cutoff = time.time() - STALE_SECONDS
    for folder in base.iterdir():
        try:
            if folder != keep and folder.is_dir() and folder.stat().st_mtime < cutoff:
                shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            continue


def _load(name: str, source: str) -> types.ModuleType:
    """Module ``name`` of the generated ``source``: imported already, or from its file."""
    qualified = _module_name(name)
    module = sys.modules.get(qualified)
    if module is not None:
        return module
    path = generated_dir() / f"{name}.py"
    if not path.exists() or path.read_text() != source:
        _write_once(path, source)
    module_spec = importlib.util.spec_from_file_location(qualified, path)
    assert module_spec is not None and module_spec.loader is not None
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[qualified] = module
    try:
        module_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[qualified]
        raise
    return module


def _write_once(path: Path, source: str) -> None:
    """Write ``source`` to ``path`` atomically; a file another process wrote first is kept if
    it has the same text (rewriting it would invalidate numba's cache of it)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as out:
            out.write(source)
        try:
            os.link(tmp, path)  # fails if the file exists: never replaces one in use
        except FileExistsError:
            if path.read_text() != source:
                os.replace(tmp, path)
                tmp = ""
        except OSError:  # a file system without hard links
            os.replace(tmp, path)
            tmp = ""
    finally:
        if tmp:
            os.unlink(tmp)


__all__ = ["Spec", "generated_dir", "kernels"]
