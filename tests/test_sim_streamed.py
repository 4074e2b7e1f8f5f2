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
from conftest import DIMS, EXPLICIT_ORDERS, flat_advance, random_scene
from hypothesis import given, settings
from hypothesis import strategies as st

import sim
from sim.kernels.contact import list_contacts
from sim.kernels.fused import FUSED_MIN_STATE, stage_schedule, use_streamed
from sim.kernels.layout import PL_EPS, PL_N, PL_P, PL_REST, PP_MINV, SP_KS
from sim.kernels.record import Scene, particles_view, planes_view
from sim.system import METHOD_CODES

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


#: (method, d) cases of the default suite: every method in 3-D, two in 2-D; each case compiles
#: a composition's flat and streamed kernels, so the rest run with ``-m slow``
STREAMED_CASES = [
    pytest.param(method, d, marks=() if d == 3 or method in ("rk4", "symplectic_euler")
                 else pytest.mark.slow)
    for d in DIMS for method in EXPLICIT_ORDERS]


@pytest.mark.parametrize("method, d", STREAMED_CASES)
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
    count = list_contacts(particles_view(pp), Y, planes_view(planes), lst, 0, ps.n, 0, d)
    want = _in_contact(ps)
    assert len(want) >= 2  # the scene puts particles on its planes
    assert sorted(lst[:count].astype(int).tolist()) == want
    listed, tested = np.empty_like(Y), np.empty_like(Y)
    sc = Scene(*args)
    ps._kernels(METHOD_CODES["rk4"]).deriv(0.3, Y, Y, listed, 1e-3, lst, count, sc)
    ps._kernels(METHOD_CODES["euler"]).deriv(0.3, Y, Y, tested, 1e-3, np.empty(0), -1, sc)
    np.testing.assert_array_equal(listed, tested)


# -- blocks: the streamed step cut into blocks of particles (sim.kernels.fused.stage_schedule) --

@st.composite
def spring_graphs(draw: st.DrawFn) -> tuple[int, np.ndarray, int]:
    """A chain, possibly reversed or with a grid's offset, and some springs anywhere."""
    n = draw(st.integers(2, 300))
    o = draw(st.integers(1, max(1, min(n - 1, 20))))
    pairs = [(i, i + o) for i in range(n - o)]
    if draw(st.booleans()):
        pairs = [(j, i) for i, j in pairs]
    others = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(
        lambda p: p[0] != p[1]), max_size=4))
    for pair in others:
        pairs.insert(draw(st.integers(0, len(pairs))), pair)
    return n, np.array(pairs, dtype=np.int64).reshape(-1, 2), draw(st.integers(1, 64))


@settings(max_examples=100, deadline=None)
@given(spring_graphs())
def test_schedule_keeps_every_stage_behind_the_one_before(graph) -> None:
    """Stage k adds a spring only once both its ends went through stage k - 1, and passes a
    particle only once every spring at it is added; the last row completes every stage."""
    n, sp_ij, block = graph
    sched = stage_schedule(n, sp_ij, block=block)
    m = len(sp_ij)
    assert sched.shape == ((-(-n // block), 9) if n > block else (1, 9))
    assert (np.diff(sched, axis=0) >= 0).all()
    assert sched[-1].tolist() == [n] + [m, n] * 4
    last = np.full(n, -1)
    for s, (i, j) in enumerate(sp_ij):
        last[i] = last[j] = s
    for row in sched:
        for k in range(1, 5):
            springs, before, passed = row[2 * k - 1], row[2 * k - 2], row[2 * k]
            assert (sp_ij[:springs].max(axis=1, initial=-1) < before).all()
            assert (last[:passed] < springs).all()
            assert passed <= before


def test_a_chain_schedule_lags_one_particle_per_stage() -> None:
    n, block = 10_000, 512
    chain = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    sched = stage_schedule(n, chain, block=block)
    p0 = sched[:-1, 0]
    for k in range(1, 5):
        np.testing.assert_array_equal(sched[:-1, 2 * k], p0 - k)
    assert stage_schedule(n, chain, blocked=False).shape == (1, 9)


def _floor_chains(d: int, n: int, seed: int) -> sim.ParticleSystem:
    """Chains in both directions and a grid's springs, partly resting on a floor with friction,
    a pinned particle, a coincident pair and a few springs far apart: no vortex and no user
    field, so its streamed steps run in blocks."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.05, 0.05, size=(n, d))
    x[:, 0] += 0.02 * np.arange(n)
    x[: n // 3, 1] = 0.0  # on the floor
    x[n // 3:, 1] += 0.5
    x[7] = x[6]
    v = rng.normal(scale=0.3, size=(n, d))
    v[: n // 3, 1] = 0.0
    m = rng.uniform(0.5, 2.0, n)
    m[n // 2] = np.inf
    half = n // 2
    pairs = np.concatenate([
        np.stack([np.arange(half - 1), np.arange(1, half)], axis=1),
        np.stack([np.arange(half + 1, n), np.arange(half, n - 1)], axis=1),  # reversed
        np.stack([np.arange(n - 40), np.arange(40, n)], axis=1),  # a grid's offset
        rng.integers(0, n, size=(5, 2)),
    ])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    ps = sim.ParticleSystem(x, v, m)
    g = np.zeros(d)
    g[1] = -9.81
    normal = np.zeros(d)
    normal[1] = 1.0
    ps.add(sim.Gravity(g), sim.ViscousDrag(0.1),
           sim.DampedSprings(pairs, ks=rng.uniform(50.0, 500.0, len(pairs)), kd=0.5, rest=0.02),
           sim.Plane(np.zeros(d), normal, restitution=0.5, friction=0.4))
    return ps


@pytest.mark.parametrize("method, d", STREAMED_CASES)
def test_blocked_steps_equal_flat_steps_and_one_block_bitwise(d: int, method: str) -> None:
    n = FUSED_MIN_STATE // (2 * d) + 1000
    blocked, flat, one = (_floor_chains(d, n, seed=5) for _ in range(3))
    assert use_streamed(METHOD_CODES[method], blocked.state_dim)
    blocked.run(0.02, 1e-3, method)
    status, _ = flat_advance(flat, 1e-3, 20, method)
    assert status == 0
    sched = stage_schedule(n, one.packed().sp_ij, blocked=False)
    status, _ = one._kernels(METHOD_CODES[method]).advance_streamed(
        one.state_view, 0.0, 1e-3, 20, one.max_abs, sched, *one.kernel_args)
    assert status == 0
    assert stage_schedule(n, blocked.packed().sp_ij).shape[0] > 10
    for other in (flat, one):
        wrong = np.flatnonzero((blocked.state_view != other.state_view).any(axis=(1, 2)))
        assert wrong.size == 0, f"particles {wrong[:5]} differ"
    on_floor = np.abs(blocked.x[: n // 3, 1]) < 1e-9
    assert on_floor.mean() > 0.5  # the contacts held


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_blocked_divergence_stops_where_the_flat_steps_stop_with_the_last_finite_state(
        method: str) -> None:
    """Stiff springs at a step far beyond their stable one: the blocked kernels give up at the
    same step as the flat ones, with the same last finite state, and say so."""
    d = 2
    n = FUSED_MIN_STATE // (2 * d) + 1000
    blocked, flat = (_floor_chains(d, n, seed=6) for _ in range(2))
    for ps in (blocked, flat):
        ps.packed().sp_par[SP_KS] *= 1e4
    with pytest.raises(sim.DivergenceError, match=method):
        blocked.run(1.0, 0.01, method)
    status, done = flat_advance(flat, 0.01, 100, method)
    assert status != 0
    assert blocked.t == pytest.approx(done * 0.01)
    assert np.isfinite(blocked.state_view).all()
    np.testing.assert_array_equal(blocked.state_view, flat.state_view)
