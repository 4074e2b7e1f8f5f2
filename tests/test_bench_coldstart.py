"""``python -m sim.bench coldstart``: every row's snippet runs and prints its two times."""

from __future__ import annotations

import contextlib
import io

import pytest

import sim
from sim.bench import coldstart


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
