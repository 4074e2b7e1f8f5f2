"""Kernels compiled for the scene at hand (``sim.kernels.specialise``).

A scene compiles the copy of the kernel templates made for its composition (integrator,
dimension, springs, planes, vortices, user field) and nothing else; the copies' files are
written once and reused by later processes, whose kernels load from numba's cache. Their results
are those of the NumPy reference (``tests/test_sim_reference.py``) and bitwise the same
whichever path a scene takes (``tests/test_sim_streamed.py``,
``tests/test_sim_fixed_force.py``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.kernels import derivative, specialise
from sim.kernels.layout import M_EULER, M_IMPLICIT_EULER, M_RK4, M_RK45, M_SYMPLECTIC_EULER
from sim.kernels.specialise import Spec

_PROBE = """
import json, os, sys
import numpy as np
import sim
from sim.kernels import forces, specialise
ps = sim.ParticleSystem(np.array([[0.0, 1.0], [1.0, 1.0]]))
ps.add(sim.Gravity([0.0, -9.81]), sim.Plane([0.0, 0.0], [0.0, 1.0]))
ps.run(0.01, 1e-3, "rk4")
mods = list(specialise._MODULES.items())
print(json.dumps({
    "specs": [list(spec) for spec, _ in mods],
    "files": sorted(os.listdir(specialise.generated_dir())),
    "compiled": {spec.name: {name: len(getattr(m, name).signatures) for name in
                 ("advance_batch", "advance_streamed", "advance_adaptive", "deriv")}
                 for spec, m in mods},
    "hits": sum(sum(m.advance_batch.stats.cache_hits.values()) for _, m in mods),
    "vortex and field kernels": sum(len(k.signatures) for k in (
        forces.add_vortices_2d, forces.add_vortices_3d, forces.copy_xv)),
    "y": ps.get_state().tolist(),
}))
"""


def _probe(cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(_PROBE)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_scene_compiles_only_its_own_composition_and_a_later_process_loads_it(
        tmp_path: Path) -> None:
    cold = _probe(tmp_path)
    assert cold["specs"] == [list(Spec(M_RK4, 2, derivative.NO_SPRINGS, True))]
    assert cold["files"] == ["derivative_2d_planes_listed.py", "rk4_2d_planes.py"]
    # the batch kernel, which steps a system as a batch of one copy, and its derivative
    assert cold["compiled"] == {"rk4_2d_planes": {"advance_batch": 1, "advance_streamed": 0,
                                                  "advance_adaptive": 0, "deriv": 1}}
    # a scene without vortices or a user field does not compile their kernels
    assert cold["vortex and field kernels"] == 0
    folder = next(tmp_path.glob("sim-specialised/*"))
    stamps = {f.name: f.stat().st_mtime_ns for f in folder.glob("*.py")}
    warm = _probe(tmp_path)
    assert warm["hits"] == 1 and warm["y"] == cold["y"]
    assert {f.name: f.stat().st_mtime_ns for f in folder.glob("*.py")} == stamps  # not rewritten


@pytest.mark.parametrize("method", [M_EULER, M_SYMPLECTIC_EULER, M_RK4, M_IMPLICIT_EULER,
                                    M_RK45])
@pytest.mark.parametrize("dim", [2, 3])
def test_a_copy_sets_the_constants_of_its_composition_and_nothing_else(method: int,
                                                                      dim: int) -> None:
    spec = Spec.of(method, dim, n_springs=100, n_planes=1)
    assert spec.springs == derivative.MANY_SPRINGS and spec.planes
    text = spec.source()
    block = text[text.index("# SPEC BEGIN"):text.index("# SPEC END")]
    assert f"DIM = {dim}\n" in block and "PLANES = True\n" in block
    assert "import (contacts_of, deriv, deriv_again, deriv_all, deriv_stage)" in block
    assert specialise._module_name(spec.derivative_name) in block
    # the rest of the file is the template's, unchanged
    template = specialise._TEMPLATES["steps"]
    assert text.replace(block, "") == template.replace(
        template[template.index("# SPEC BEGIN"):template.index("# SPEC END")], "")
    listed = method in (M_RK4, M_RK45)
    assert spec.listed == listed
    assert f"LISTED = {listed}\n" in spec.derivative_source()


def test_spring_counts_and_planes_choose_the_composition() -> None:
    assert Spec.of(M_RK4, 2, 0, 0) == Spec(M_RK4, 2, derivative.NO_SPRINGS, False)
    assert Spec.of(M_RK4, 2, 1, 0).springs == derivative.FEW_SPRINGS
    assert Spec.of(M_RK4, 2, 63, 2).springs == derivative.FEW_SPRINGS
    assert Spec.of(M_RK4, 2, 64, 2).springs == derivative.MANY_SPRINGS
    assert Spec.of(M_RK4, 3, 64, 2).name == "rk4_3d_springs2_planes"
    assert Spec.of(M_EULER, 3, 64, 2).derivative_name == "derivative_3d_springs2_planes"
    assert Spec.of(M_RK4, 2, 0, 0, n_vortices=2).name == "rk4_2d_vortices"
    assert Spec.of(M_RK4, 2, 0, 1, n_vortices=1).derivative_name == (
        "derivative_2d_planes_listed_vortices")
    assert "VORTICES = False\nFIELD = False\n" in Spec.of(M_RK4, 2, 0, 0).derivative_source()
    assert Spec.of(M_RK4, 3, 0, 0, field=True).name == "rk4_3d_field"


def _names(modules: dict) -> list[str]:
    """The composition names of a system's or a batch's kernel modules."""
    return [m.__name__.rsplit("_generated_", 1)[1] for m in modules.values()]


@pytest.mark.parametrize("batched", [False, True])
def test_a_scene_with_vortices_compiles_the_copy_that_adds_them(batched: bool) -> None:
    ps = sim.ParticleSystem(np.array([[0.5, 0.0], [0.0, 1.0]]))
    ps.add(sim.Vortex([0.0, 0.0], 2.0))
    if batched:
        system = sim.BatchSystem(ps, 2)
        system.advance(1e-3, 1, "euler")
        modules = system._modules
    else:
        ps.step(1e-3, "euler")
        modules = ps._modules
    assert _names(modules) == ["euler_2d_vortices"]
    # the swirl turned the particle on the x axis towards +y (counter-clockwise)
    v = system.v[0] if batched else ps.v
    assert v[0, 1] > 0.0


def test_methods_that_handle_contacts_alike_share_a_derivative() -> None:
    ps = sim.ParticleSystem(np.array([[0.0, 0.5, 0.0], [0.3, 0.5, 0.0]]))
    ps.add(sim.Gravity([0.0, -9.81, 0.0]), sim.DampedSprings([(0, 1)], 50.0),
           sim.Plane([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    for method in ("midpoint", "rk4", "verlet", "rk45"):
        ps.run(0.01, 1e-3, method)
    derivs = {module.deriv for module in ps._modules.values()}
    assert len(ps._modules) == 4 and len(derivs) == 1
    assert derivs.pop().py_func.__module__.endswith("derivative_3d_springs1_planes_listed")


def test_a_generated_file_is_written_once_and_replaced_only_if_it_differs(
        tmp_path: Path) -> None:
    path = tmp_path / "k.py"
    specialise._write_once(path, "A = 1\n")
    stamp = path.stat().st_mtime_ns
    specialise._write_once(path, "A = 1\n")
    assert path.stat().st_mtime_ns == stamp
    specialise._write_once(path, "A = 2\n")
    assert path.read_text() == "A = 2\n"
    assert [p.name for p in tmp_path.iterdir()] == ["k.py"]  # no temporary file left


def test_generated_files_follow_numba_cache_dir(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert specialise.generated_dir() == tmp_path / "sim-specialised" / specialise.DIGEST
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file where the folder should be: the next candidate is taken
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocked))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert specialise.generated_dir() == (tmp_path / "xdg" / "particle-sim" / "specialised"
                                          / specialise.DIGEST)


def test_a_new_version_deletes_folders_of_versions_unused_for_a_month(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    base = tmp_path / "sim-specialised"
    old, recent = base / "0000000000000000", base / "1111111111111111"
    for folder in (old, recent):
        folder.mkdir(parents=True)
        (folder / "rk4_2d.py").write_text("")
    month_ago = time.time() - specialise.STALE_SECONDS - 60
    os.utime(old, (month_ago, month_ago))
    assert specialise.generated_dir() == base / specialise.DIGEST
    assert not old.exists() and recent.exists()


def _pushes_with_time(t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
    """f = t (N) along x on every particle."""
    for i in range(x.shape[0]):
        f[i, 0] += t


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_a_force_that_depends_on_time_sees_each_system_s_own_time(method: str) -> None:
    """A system or a batch copy at t0 steps with the field at t0 (and, for RK4, at the stage
    times), not at 0: one step of h from t0 under f = t on a unit mass gives
    v = h t0 (Euler) or h t0 + h^2 / 2 (RK4, exact for a linear force in t)."""
    h, t0 = 0.125, 5.0
    ps = sim.ParticleSystem(np.zeros((1, 2)), t=t0).add(sim.ForceField(_pushes_with_time))
    ps.step(h, method)
    want = h * t0 + (0.5 * h * h if method == "rk4" else 0.0)
    assert ps.v[0, 0] == pytest.approx(want, rel=1e-15) and ps.t == t0 + h
    assert _names(ps._modules) == [f"{method}_2d_field"]  # the copy that calls a field
    batch = sim.BatchSystem(sim.ParticleSystem(np.zeros((1, 2))).add(
        sim.ForceField(_pushes_with_time)), 3)
    for b in range(3):
        batch.reset_copy(b, np.zeros((1, 2)), np.zeros((1, 2)), t=t0 * b)
    batch.advance(h, 1, method)
    for b in range(3):
        extra = 0.5 * h * h if method == "rk4" else 0.0
        assert batch.v[b, 0, 0] == pytest.approx(h * t0 * b + extra, rel=1e-15, abs=1e-300)
    assert _names(batch._modules) == [f"{method}_2d_field"]
