"""The streamed kernels of large scenes against the flat kernels of small ones; the contact list.

Explicit steps of a scene with at least ``FUSED_MIN_STATE`` state entries run in
``sim.kernels.fused``, which streams each stage's derivative straight into the stage's
combination; smaller scenes store each derivative and combine whole states. Both do the same
operations in the same order, so a large scene made of identical copies of a small one must move
every copy exactly, bitwise, as the small scene moves: through contacts made and broken, bounces,
pinned particles and divergence.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DIMS, EXPLICIT_ORDERS, random_scene

import sim
from sim.kernels import integrate as kint
from sim.kernels.contact import contact_list
from sim.kernels.integrate import FUSED_MIN_STATE
from sim.kernels.layout import PL_EPS, PL_N, PL_P, PL_REST, PP_MINV

N = 7


def _small_and_big(d: int, seed: int) -> tuple[sim.ParticleSystem, sim.ParticleSystem, int]:
    copies = FUSED_MIN_STATE // (2 * N * d) + 1
    small = random_scene(np.random.default_rng(seed), d, n=N)
    big = random_scene(np.random.default_rng(seed), d, n=N, copies=copies)
    assert small.state_dim < FUSED_MIN_STATE <= big.state_dim
    return small, big, copies


def _assert_copies_equal(big: sim.ParticleSystem, small: sim.ParticleSystem, copies: int) -> None:
    got = big.get_state().reshape(copies, small.state_dim)
    want = np.broadcast_to(small.get_state(), got.shape)
    mismatched = np.flatnonzero((got != want).any(axis=1))
    assert mismatched.size == 0, f"copies {mismatched[:5]} differ by {np.abs(got - want).max()}"


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("method", list(EXPLICIT_ORDERS))
def test_streamed_steps_equal_flat_steps_bitwise(d: int, method: str) -> None:
    small, big, copies = _small_and_big(d, seed=3)
    for ps in (small, big):
        ps.run(0.05, 1e-3, method)  # an even number of steps, then an odd one
        ps.step(1e-3, method)
    assert big.t == small.t
    _assert_copies_equal(big, small, copies)
    assert not np.allclose(small.get_state(), random_scene(np.random.default_rng(3), d,
                                                           n=N).get_state())  # it moved


@pytest.mark.parametrize("d", DIMS)
def test_streamed_divergence_stops_at_the_same_step_with_the_last_finite_state(d: int) -> None:
    """Euler on these springs diverges at dt = 0.2 s; the streamed path alternates between two
    state buffers, so stopping after an odd and after an even number of steps are both checked."""
    parities = set()
    for seed in (3, 4, 5, 6):
        small, big, copies = _small_and_big(d, seed)
        for ps in (small, big):
            with pytest.raises(sim.DivergenceError):
                ps.run(100.0, 0.2, "euler")
        assert big.t == small.t
        _assert_copies_equal(big, small, copies)
        assert np.isfinite(big.get_state()).all()
        parities.add(round(small.t / 0.2) % 2)
    assert parities == {0, 1}


def _in_contact(ps: sim.ParticleSystem) -> list[int]:
    """NumPy statement of the contact test: free, within eps of a plane and slower than its rest
    speed along the normal."""
    _, pp, *_, planes, _, _ = ps.kernel_args
    found = []
    for i in range(ps.n):
        for p in planes:
            normal, point = p[PL_N:PL_N + ps.dim], p[PL_P:PL_P + ps.dim]
            dist, vn = (ps.x[i] - point) @ normal, ps.v[i] @ normal
            if pp[PP_MINV, i] > 0 and abs(dist) < p[PL_EPS] and abs(vn) < p[PL_REST]:
                found.append(i)
                break
    return found


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("seed", range(4))
def test_contact_list_names_the_particles_in_contact_and_gives_the_same_derivative(
        d: int, seed: int) -> None:
    ps = random_scene(np.random.default_rng(seed), d, n=12)
    args = ps.kernel_args
    _, pp, *_, planes, _, _ = args
    Y = ps.get_state().reshape(ps.n, 2, d)
    lst = np.full(ps.n, -1.0)
    count = contact_list(pp, Y, planes, lst)
    want = _in_contact(ps)
    assert len(want) >= 2  # the scene puts particles on its planes
    assert sorted(lst[:count].astype(int).tolist()) == want
    listed, tested = np.empty_like(Y), np.empty_like(Y)
    kint.deriv(0.3, Y, Y, listed, 1e-3, lst, count, *args)
    kint.deriv(0.3, Y, Y, tested, 1e-3, np.empty(0), -1, *args)
    np.testing.assert_array_equal(listed, tested)
