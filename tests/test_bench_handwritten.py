"""The hand-written kernels of ``sim.bench.handwritten`` compute the project's physics.

Each composition's hand-written RK4 must end where ``ps.run(T, dt, "rk4")`` ends (the states
agree to 1e-12: the kernels follow the project's operation order, so they are usually bitwise
equal), and the hand-written DOP853 must take the project's ``dop853`` steps on accuracy
problem 1. Small n and dt = 10 ms, so that in 100 steps the falling particles of the floor
scenes hit the floor, bounce and come to rest, and the chains' springs swing.
"""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.bench import accuracy as acc
from sim.bench import handwritten as hw

DT = 1e-2   # s: 100 steps are 1 s, long enough for bounces on the floor
STEPS = 100
#: the cases the default suite checks (every hand kernel compiles on its own: all of them take
#: ~40 s cold); the others run with ``-m slow``
DEFAULT_RK4 = {("gravity+drag+springs+floor", 2), ("gravity+drag+springs+floor", 3)}
DEFAULT_FUSED = {("gravity", 2)}


def cases(keys: list[str], default: set[tuple[str, int]]) -> list[object]:
    """(key, d) for every composition and dimension, the ones outside ``default`` slow."""
    return [(key, d) if (key, d) in default else pytest.param(key, d, marks=pytest.mark.slow)
            for key in keys for d in (2, 3)]


def assert_same_state(x: np.ndarray, v: np.ndarray, ps: sim.ParticleSystem) -> None:
    """Positions ``x`` and velocities ``v`` ``(n, d)`` equal the system's to 1e-12, relative to
    each array's largest entry (entries may cross zero)."""
    for mine, theirs in ((x, ps.x), (v, ps.v)):
        scale = float(np.max(np.abs(theirs)))
        np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12 * scale)


def run_both(key: str, n: int, d: int, fused: bool = False
             ) -> tuple[hw.HandScene, sim.ParticleSystem]:
    """Composition ``key`` at ``n`` particles in ``d`` dimensions, ``STEPS`` steps by hand (the
    ``fused`` kernel or not) and by the project from the same state."""
    x, v = hw.initial_state(n, d)
    ps = hw.project_scene(key, x, v)
    ps.run(STEPS * DT, DT, "rk4")
    hs = hw.HandScene.of(key, x, v, fused=fused)
    hs.run(DT, STEPS)
    return hs, ps


@pytest.mark.parametrize(("key", "d"), cases(list(hw.COMPOSITIONS), DEFAULT_RK4))
def test_hand_written_rk4_matches_the_project(key: str, d: int) -> None:
    hs, ps = run_both(key, 8, d)
    assert_same_state(hs.x, hs.v, ps)
    x0, v0 = hw.initial_state(8, d)
    assert not np.allclose(hs.x, x0) and not np.allclose(hs.v, v0)  # something moved


@pytest.mark.parametrize(("key", "d"), cases(list(hw.PARTICLE_LOCAL), DEFAULT_FUSED))
def test_fused_rk4_matches_the_project(key: str, d: int) -> None:
    hs, ps = run_both(key, 8, d, fused=True)
    assert_same_state(hs.x, hs.v, ps)


def test_floor_scene_bounces_and_rests() -> None:
    """The floor scene exercises the whole rule: the even particles start resting, the odd ones
    fall from 0.5-1 m, hit the floor within 0.45 s and bounce (restitution 0.5); after 1 s
    every particle is on or above the floor and some have come to rest there."""
    hs, ps = run_both("gravity+floor", 8, 2)
    assert_same_state(hs.x, hs.v, ps)
    height = hs.x[:, hw.FLOOR_AXIS]
    assert (height >= 0.0).all()
    odd = np.arange(8) % 2 == 1
    assert (height[~odd] == 0.0).all() and (hs.v[~odd, hw.FLOOR_AXIS] == 0.0).all()
    x0, _ = hw.initial_state(8, 2)
    assert (height[odd] < 0.5 * x0[odd, hw.FLOOR_AXIS]).all()  # fell, bounced, lost energy


def test_many_springs_path_matches() -> None:
    """At 80 particles the project takes its vectorised spring runs (``CALL_MIN`` = 64 springs);
    the hand-written chain still matches, on and off the floor."""
    hs, ps = run_both("gravity+drag+springs+floor", 80, 2)
    assert_same_state(hs.x, hs.v, ps)


def test_hand_written_dop853_takes_the_projects_steps() -> None:
    prob = acc.problems()[0]
    assert prob.key == "1"
    for rtol in (1e-6, 1e-9):
        atol = rtol * prob.atol_scale
        ps = hw.sim_dop853(prob, rtol, atol)
        solve, stats = hw.hand_dop853(prob, rtol, atol)
        y = solve()
        ref = ps.get_state()
        np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(ref))))
        st = ps.last_run_stats
        assert (st["accepted"], st["rejected"], st["nfev"]) == tuple(int(s) for s in stats)
        # and it solved the problem: the closed form at T to the tolerance's order
        assert acc.state_error(y, prob.answer()) < 1e3 * rtol


@pytest.mark.slow  # compiles every 2-D hand kernel
def test_report_runs_quick(capsys: pytest.CaptureFixture[str]) -> None:
    """The report's table code on a tiny measurement (one size, one round)."""
    res, _ = hw.measure_compositions([2], [8], 1, 1e-3)
    hw.composition_tables(res, [2], [8])
    hw.sum_table(res, [2], [8])
    out = capsys.readouterr().out
    for key in hw.COMPOSITIONS:
        assert f"| {key} |" in out
    assert "Issue 16's target" in out
