"""``python -m sim.bench speed``: its timing helpers, and (slow) the whole report."""

from __future__ import annotations

import re

import numpy as np
import pytest

import sim
from sim.bench import speed


def test_chain_scene_has_what_it_is_asked_for() -> None:
    full = speed.chain_scene(5)
    kinds = sorted(type(f).__name__ for f in full.forces)
    assert kinds == ["DampedSprings", "Gravity", "ViscousDrag"] and len(full.planes) == 1
    bare = speed.chain_scene(5, 3, springs=False, drag=False, floor=False)
    assert [type(f).__name__ for f in bare.forces] == ["Gravity"] and not bare.planes
    assert bare.dim == 3


def test_interleaved_timing_gives_every_scene_every_repeat_and_restores_the_start() -> None:
    scenes = {"a": speed.chain_scene(16), "b": speed.chain_scene(16, floor=False)}
    start = scenes["a"].get_state()
    out = speed.interleaved_ns_per_particle_step(scenes, "rk4", 10, 3)
    assert set(out) == {"a", "b"}
    assert all(len(v) == 3 and all(t > 0 for t in v) for v in out.values())
    fresh = speed.chain_scene(16)
    fresh.run(10e-4, 1e-4, "rk4")
    np.testing.assert_array_equal(scenes["a"].get_state(), fresh.get_state())  # one run's worth
    assert not np.array_equal(start, fresh.get_state())


@pytest.mark.slow
def test_quick_report_prints_every_method_and_each_scene_ratio(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert speed.main(["--quick"]) == 0
    text = capsys.readouterr().out
    for method in (m for m in sim.METHODS if m not in sim.ADAPTIVE_METHODS):
        row = re.search(rf"^{method}\s+([\d.]+)\s+([\d.]+)(?:  \(frictionless floor\))?$",
                        text, flags=re.M)
        assert row and all(float(v) > 0 for v in row.groups()), method
    ratios = dict(re.findall(r"^  (.+?)\s+[\d.]+\s+([\d.]+) x full$", text, flags=re.M))
    assert float(ratios["full chain scene"]) == 1.0
    assert 0 < float(ratios["gravity only"]) < 1
    assert re.search(r"warm numba cache\s+[\d.]+", text)
    assert re.search(r"in-cache triad took [\d.]+ ns per element \(median; fastest round [\d.]+\)",
                     text)
    assert re.search(r"memory bandwidth before / after the table [\d.]+ / [\d.]+ GB/s", text)


def test_machine_check_measures_a_plausible_core_and_memory_speed() -> None:
    core, memory = speed.core_timer()(), speed.memory_gbs()
    assert 0.01 < core < 20.0  # ns per element: 0.05-4 cycles at 0.2-5 GHz
    assert 0.1 < memory < 1000.0  # GB/s
