"""Springs in runs: ``add_spring_range`` against the plain loop over ``add_spring``, bitwise.

A run of at least ``RUN_MIN`` consecutive springs (i + k, j + k), a chain's for instance, is
evaluated in chunks whose forces are computed in a vectorised loop and then added particle by
particle in the springs' order. Every other spring goes through ``add_spring`` one at a time.
Both must give exactly what the springs one after the other give: for runs in either direction,
with offsets below, at and beyond the run's length, runs longer than a chunk, runs cut by a
range boundary, springs of zero length, and springs between runs.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba import njit

from sim.kernels.forces import RUN_CHUNK, RUN_MIN, add_spring, add_spring_range
from sim.kernels.layout import SP_KD, SP_KS, SP_REST, SP_ROWS
from sim.kernels.record import springs_of


@njit(error_model="numpy", _nrt=False)  # as the kernels: 1 / 0 is inf, not an exception
def _one_by_one(Y, sp_ij, sp_par, f):
    springs = springs_of(sp_ij, sp_par)
    for s in range(sp_ij.shape[0]):
        add_spring(Y, sp_ij[s, 0], sp_ij[s, 1], springs, s, f, Y.shape[2])


@njit(error_model="numpy", _nrt=False)  # as the kernels: 1 / 0 is inf, not an exception
def _ranges(Y, sp_ij, sp_par, cuts, f, g):
    springs = springs_of(sp_ij, sp_par)
    for c in range(cuts.shape[0] - 1):
        add_spring_range(Y, springs, cuts[c], cuts[c + 1], f, g, Y.shape[2])


def _springs_of(runs: list[tuple[int, int, int]]) -> np.ndarray:
    """Spring end points from runs (i, j, length): springs (i + k, j + k), k < length."""
    return np.concatenate([np.stack([i + np.arange(k), j + np.arange(k)], axis=1)
                           for i, j, k in runs]).astype(np.int64)


def _assert_same_forces(sp_ij: np.ndarray, n: int, d: int, seed: int,
                        cuts: list[int] | None = None, coincident: float = 0.1) -> None:
    rng = np.random.default_rng(seed)
    Y = rng.normal(size=(n, 2, d))
    for i, j in sp_ij[rng.random(len(sp_ij)) < coincident]:
        Y[j, 0] = Y[i, 0]  # zero length
    sp_par = np.empty((SP_ROWS, len(sp_ij)))
    sp_par[SP_KS] = rng.uniform(0.0, 1e3, len(sp_ij))
    sp_par[SP_KD] = rng.uniform(0.0, 5.0, len(sp_ij))
    sp_par[SP_REST] = rng.uniform(0.0, 2.0, len(sp_ij))
    f0 = np.where(rng.random((n, d)) < 0.2, 0.0, rng.normal(size=(n, d)))
    want, got = f0.copy(), f0.copy()
    _one_by_one(Y, sp_ij, sp_par, want)
    cuts = np.array([0, *(cuts or []), len(sp_ij)], dtype=np.int64)
    _ranges(Y, sp_ij, sp_par, cuts, got, np.full(2 * n * d, np.nan))
    assert np.isfinite(got).all()
    wrong = np.flatnonzero((got != want).any(axis=1))
    assert wrong.size == 0, f"particles {wrong[:5]} differ by {np.abs(got - want).max()}"
    if (Y[sp_ij[:, 0], 0] != Y[sp_ij[:, 1], 0]).any():
        assert not np.array_equal(got, f0)


def test_a_chain_longer_than_a_chunk_in_both_directions_and_cut_anywhere() -> None:
    n = 2 * RUN_CHUNK + 77
    for d in (2, 3):
        _assert_same_forces(_springs_of([(0, 1, n - 1)]), n, d, seed=1)
        _assert_same_forces(_springs_of([(1, 0, n - 1)]), n, d, seed=2, cuts=[5, 600])
        _assert_same_forces(_springs_of([(0, 1, n - 1)]), n, d, seed=3,
                            cuts=[RUN_MIN - 1, RUN_CHUNK, RUN_CHUNK + 3])


def test_grid_offsets_below_at_and_beyond_the_run_length() -> None:
    """A grid's vertical springs (i, i + w); offsets with no particle at both ends of a run."""
    for o in (2, 37, 40, 41, 200):
        runs = [(0, o, 40), (o + 50, 50, 40)]  # forwards, then backwards
        _assert_same_forces(_springs_of(runs), 300, 2, seed=o)


def test_short_runs_and_lone_springs_mix_with_runs() -> None:
    runs = [(0, 1, RUN_MIN - 1), (20, 3, 1), (30, 31, RUN_MIN), (5, 60, 1), (70, 71, 50),
            (200, 100, 30), (3, 4, 2)]
    _assert_same_forces(_springs_of(runs), 250, 3, seed=4, coincident=0.3)


@st.composite
def run_lists(draw: st.DrawFn) -> tuple[np.ndarray, int, int, list[int]]:
    n = draw(st.integers(2, 400))
    runs = []
    for _ in range(draw(st.integers(1, 6))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if i == j:
            continue
        length = draw(st.integers(1, n - max(i, j)))
        runs.append((i, j, length))
    if not runs:
        runs = [(0, 1, 1)]
    sp_ij = _springs_of(runs)
    cuts = sorted(draw(st.lists(st.integers(0, len(sp_ij)), max_size=3)))
    return sp_ij, n, draw(st.sampled_from([2, 3])), cuts


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(run_lists(), st.integers(0, 2**32 - 1))
def test_random_runs_give_the_forces_of_the_springs_one_by_one(case, seed) -> None:
    sp_ij, n, d, cuts = case
    _assert_same_forces(sp_ij, n, d, seed, cuts)
