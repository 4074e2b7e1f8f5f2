"""``python -m sim.bench coldstart``: every row's snippet runs and prints its two times."""

from __future__ import annotations

import contextlib
import io

import pytest

import sim
from sim.bench import coldstart, timing


def test_there_is_a_row_per_method_and_the_scenes_the_readme_shows() -> None:
    labels = [label for label, _ in coldstart.scene_rows(quick=False)]
    assert [label.split()[2] for label in labels[:len(sim.METHODS)]] == list(sim.METHODS)
    assert labels[len(sim.METHODS):] == [
        "chain n=100000 rk4 (streamed)", "chain n=100000 symplectic_euler (streamed)",
        "3-D chain n=1024 rk4", "gravity only n=1024 rk4"]


@pytest.mark.slow
def test_every_scene_row_runs_its_first_step() -> None:
    # in this process rather than a fresh one, so the kernels compile once for the suite; a row
    # whose scene its method refuses (yoshida4 and a floor with friction) raised here
    for label, snippet in coldstart.scene_rows(quick=False):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(snippet, {})
        first, total = map(float, out.getvalue().split())
        assert 0.0 <= first <= total, label


def test_the_floor_rows_time_numba_alone_without_and_with_gymnasium(tmp_path) -> None:
    labels = [label for label, _ in coldstart.floor_rows()]
    assert labels == ["numba floor: one-line kernel", "numba floor + import gymnasium"]
    # run as --hide-scipy runs it: numba's first call then never imports scipy.linalg
    snippet = (coldstart._HIDE_SCIPY + coldstart.floor_rows()[0][1]
               + "assert 'scipy.linalg' not in sys.modules and 'gymnasium' not in sys.modules\n")
    cold = coldstart.fresh_process(snippet, str(tmp_path))
    warm = coldstart.fresh_process(snippet, str(tmp_path))  # the kernel loaded from the cache
    assert 0.0 < cold[0] <= cold[1] and 0.0 < warm[0] <= warm[1]
    assert list((tmp_path / "floor").glob("floor_kernel.py"))
    assert list(tmp_path.rglob("floor_kernel.total-*.nbi"))  # numba cached it


def test_precompile_writes_the_bytecode_python_would_read() -> None:
    import importlib.util
    import os

    assert timing.precompile()
    source = os.path.join(os.path.dirname(sim.__file__), "system.py")
    assert os.path.exists(importlib.util.cache_from_source(source))
