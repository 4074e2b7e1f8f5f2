"""Invariants: momentum, pinned particles, the state round trip, bounded energy, no NaN ever."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (
    DEFAULT_METHODS,
    DIMS,
    EXPLICIT_ORDERS,
    HIGH_ORDER,
    assert_finite_state,
    random_scene,
    refuses_friction,
    swept,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sim


def spring_web(rng: np.random.Generator, d: int, n: int = 8) -> sim.ParticleSystem:
    x = rng.normal(size=(n, d))
    v = rng.normal(size=(n, d))
    ps = sim.ParticleSystem(x, v, rng.uniform(0.5, 3.0, size=n))
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5])
    ns = len(pairs)
    return ps.add(sim.DampedSprings(pairs, rng.uniform(1, 50, ns), rng.uniform(0, 1, ns),
                                    rng.uniform(0.5, 1.5, ns)))


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("method", sorted(EXPLICIT_ORDERS))
def test_momentum_conserved_under_springs(d: int, method: str) -> None:
    rng = np.random.default_rng(d)
    ps = spring_web(rng, d)
    p0 = sim.momentum(ps)
    v0 = ps.v.copy()
    scale = float(np.sum(ps.m[:, None] * np.abs(ps.v)))
    ps.run(5.0, 0.005, method)
    # f_j = -f_i exactly, so only the round-off of m_i * (f_i / m_i) over 1000 steps remains:
    # ~1e-16 relative per step and term, observed ~1e-15 of the momentum scale; 1e-12 allows
    # for accumulation while any real force imbalance (a missing f_j) gives O(1)
    np.testing.assert_allclose(sim.momentum(ps), p0, rtol=0, atol=1e-12 * scale)
    assert np.abs(ps.v - v0).max() > 0.1  # the springs did act


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("method", swept())
def test_pinned_particles_never_move(d: int, method: str) -> None:
    rng = np.random.default_rng(10 + d)
    ps = random_scene(rng, d, n=8)  # particle 0 pinned, every force acts on it
    m = ps.m
    m[3] = np.inf
    x = ps.x.copy()
    v = ps.v.copy()
    v[3] = 0.0
    ps2 = sim.ParticleSystem(x, v, m)
    for f in ps.forces:
        ps2.add(f)
    ps2.add(list(ps.planes))
    ps2.set_control(ps.control)
    ps2.add(sim.Plane(x[3], np.eye(d)[0]))  # a plane through a pinned particle
    if refuses_friction(ps2, method):
        ps2.set_planes(friction=0.0)  # yoshida4 takes no friction
    pinned = ~np.isfinite(ps2.m)
    x_pinned = ps2.x[pinned].copy()
    moved = False
    for _ in range(50):
        try:
            ps2.step(0.002, method)
        except sim.DivergenceError:
            break
        np.testing.assert_array_equal(ps2.x[pinned], x_pinned)
        np.testing.assert_array_equal(ps2.v[pinned], 0.0)
        moved = moved or not np.allclose(ps2.x[~pinned], x[~pinned])
    assert moved
    # and their derivative is exactly [v, 0] = 0
    dy = ps2.deriv().reshape(ps2.n, 2, d)
    np.testing.assert_array_equal(dy[pinned], 0.0)


@pytest.mark.parametrize("d", DIMS)
def test_get_set_state_round_trip(d: int) -> None:
    rng = np.random.default_rng(d)
    ps = random_scene(rng, d, n=8)
    y = ps.get_state()
    assert y.shape == (ps.state_dim,) == (2 * 8 * d,)
    # the layout is [x1, v1, x2, v2, ...]
    Y = y.reshape(8, 2, d)
    np.testing.assert_array_equal(Y[:, 0], ps.x)
    np.testing.assert_array_equal(Y[:, 1], ps.v)
    # get_state is a copy
    y[0] += 1.0
    assert ps.get_state()[0] != y[0]
    y2 = rng.normal(size=ps.state_dim)
    ps.set_state(y2, t=3.5)
    np.testing.assert_array_equal(ps.get_state(), y2)
    assert ps.t == 3.5
    np.testing.assert_array_equal(ps.x, y2.reshape(8, 2, d)[:, 0])
    # set_state keeps no reference to the caller's array
    y2[:] = 0.0
    assert ps.get_state().any()
    # stepping from a restored state reproduces a run bit for bit
    ps.set_state(y, t=0.0)
    saved = ps.get_state()
    ps.run(0.1, 0.01, "rk4")
    after = ps.get_state()
    ps.set_state(saved, t=0.0)
    ps.run(0.1, 0.01, "rk4")
    np.testing.assert_array_equal(ps.get_state(), after)


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("method, bound", [("verlet", 0.02), ("symplectic_euler", 0.15)])
def test_energy_of_undamped_spring_chain_bounded(d: int, method: str, bound: float) -> None:
    """A symplectic method's energy error oscillates without drift: with w_max dt = 0.2
    (w_max = 2 sqrt(ks/m) = 20), Verlet's is O((w dt)^2 / 8) ~ 0.005 and symplectic Euler's
    O(w dt / 2) ~ 0.1 of the energy; over 200 s (~600 periods) neither may grow."""
    rng = np.random.default_rng(d)
    n = 6
    x = np.zeros((n, d))
    x[:, 0] = np.arange(n)
    ps = sim.ParticleSystem(x + rng.normal(scale=0.1, size=(n, d)))
    ps.add(sim.DampedSprings([(i, i + 1) for i in range(n - 1)], ks=100.0, kd=0.0, rest=1.0))
    e0 = sim.total_energy(ps)
    assert e0 > 0
    energies = []
    for _ in range(200):
        ps.run(1.0, 0.01, method)
        energies.append(sim.total_energy(ps))
    dev = np.abs(np.array(energies) - e0) / e0
    assert dev.max() < bound
    # no drift: the late deviations are no larger than the early ones (within a factor 2)
    assert dev[150:].max() < 2.0 * dev[:50].max() + 1e-12


def test_energy_conserved_by_rk4_at_small_dt() -> None:
    """The energy functions agree with the dynamics: a conservative spring + gravity scene keeps
    its total energy under accurate integration (RK4 at w dt = 0.02: drift ~ 1e-9)."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.2, 0.3], [2.0, -0.4]], m=[np.inf, 1.0, 2.0])
    ps.add(sim.Gravity((0.0, -9.81)), sim.DampedSprings([[0, 1], [1, 2]], ks=[50.0, 80.0],
                                                         rest=1.0))
    e0 = sim.total_energy(ps)
    ps.run(5.0, 0.002, "rk4")
    assert sim.total_energy(ps) == pytest.approx(e0, rel=1e-7)
    assert sim.kinetic_energy(ps) > 0.1


# -- hypothesis: random scenes never produce NaN --------------------------------------------

finite = st.floats(-3.0, 3.0, allow_nan=False)


@st.composite
def scenes(draw: st.DrawFn, methods: tuple[str, ...] = DEFAULT_METHODS
           ) -> tuple[sim.ParticleSystem, str, float, int]:
    d = draw(st.sampled_from(DIMS))
    n = draw(st.integers(1, 6))
    x = np.array(draw(st.lists(st.lists(finite, min_size=d, max_size=d), min_size=n,
                               max_size=n)))
    for i in range(1, n):  # coincident particles
        if draw(st.booleans()):
            x[i] = x[draw(st.integers(0, i - 1))]
    v = np.array(draw(st.lists(st.lists(st.floats(-20, 20), min_size=d, max_size=d),
                               min_size=n, max_size=n)))
    m = np.array(draw(st.lists(st.sampled_from([0.1, 1.0, 5.0, np.inf]), min_size=n,
                               max_size=n)))
    ps = sim.ParticleSystem(x, v, m)
    if n >= 2 and draw(st.booleans()):
        pairs = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(
            lambda p: p[0] != p[1]), min_size=1, max_size=8))
        k = len(pairs)
        ks = draw(st.lists(st.floats(0.0, 1e4), min_size=k, max_size=k))
        kd = draw(st.lists(st.floats(0.0, 10.0), min_size=k, max_size=k))
        rest = draw(st.one_of(st.none(), st.lists(st.floats(0.0, 2.0), min_size=k,
                                                  max_size=k)))
        ps.add(sim.DampedSprings(np.array(pairs), ks, kd, rest))
    if draw(st.booleans()):
        ps.add(sim.Gravity(np.array(draw(st.lists(st.floats(-20, 20), min_size=d,
                                                  max_size=d)))))
    if draw(st.booleans()):
        ps.add(sim.ViscousDrag(draw(st.floats(0.0, 5.0))))
    if draw(st.booleans()):
        ps.add(sim.MagneticField(draw(finite) if d == 2 else np.array(
            draw(st.lists(finite, min_size=3, max_size=3))), draw(finite)))
    if draw(st.booleans()):
        centre = x[0] if draw(st.booleans()) else np.zeros(d)  # maybe a particle on the axis
        ps.add(sim.Vortex(centre, draw(finite), draw(st.floats(0.0, 3.0)),
                          core=draw(st.floats(0.01, 1.0))))
    if d == 3 and draw(st.booleans()):
        ps.add(sim.Tornado(x[0], draw(finite), draw(finite), draw(st.floats(0.0, 3.0)),
                           axis=(0.0, 1.0, 0.0), core=draw(st.floats(0.01, 1.0))))
    for _ in range(draw(st.integers(0, 3))):
        normal = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
        if np.linalg.norm(normal) < 1e-3:
            normal = np.eye(d)[-1]
        ps.add(sim.Plane(np.array(draw(st.lists(finite, min_size=d, max_size=d))), normal,
                         restitution=draw(st.floats(0.0, 1.0)),
                         friction=draw(st.floats(0.0, 2.0))))
    if draw(st.booleans()):
        ps.add(sim.box(-4.0 * np.ones(d), 4.0 * np.ones(d), restitution=0.7))
    method = draw(st.sampled_from(methods))
    dt = draw(st.sampled_from([1e-4, 1e-3, 0.01, 0.05, 0.2]))
    nsteps = draw(st.integers(1, 40))
    return ps, method, dt, nsteps


@settings(deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes_never_produce_nan(case: tuple[sim.ParticleSystem, str, float, int]
                                         ) -> None:
    check_random_scene(case)


@pytest.mark.slow  # compiles the high-order methods for every composition the scenes draw
@settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(HIGH_ORDER))
def test_random_scenes_never_produce_nan_high_order(
        case: tuple[sim.ParticleSystem, str, float, int]) -> None:
    check_random_scene(case)


def check_random_scene(case: tuple[sim.ParticleSystem, str, float, int]) -> None:
    """A random scene run with a method ends finite (or raises ``DivergenceError`` at a finite
    state, or refuses it), and its pinned particles move at their own constant velocity."""
    ps, method, dt, nsteps = case
    assert np.isfinite(ps.deriv()).all()
    before = ps.get_state()
    # a random scene can be too stiff or discontinuous for rk45: keep its step budget small
    budget = {"max_steps": 20_000} if method in sim.ADAPTIVE_METHODS else {}
    if refuses_friction(ps, method):
        with pytest.raises(ValueError, match="friction"):
            ps.run(nsteps * dt, dt, method, **budget)
        np.testing.assert_array_equal(ps.get_state(), before)
        return
    try:
        ps.run(nsteps * dt, dt, method, **budget)
    except sim.DivergenceError as err:
        assert err.method == method
        assert_finite_state(ps)
        assert np.abs(ps.get_state()).max() <= ps.max_abs
        return
    assert_finite_state(ps)
    pinned = ~np.isfinite(ps.m)
    # pinned particles keep moving at their own constant velocity, nothing else
    Y0 = before.reshape(ps.n, 2, ps.dim)
    # round-off accumulates over the steps taken (rk45 may take many more than nsteps)
    steps = ps.last_run_stats["accepted"] if method in sim.ADAPTIVE_METHODS else nsteps + 1
    np.testing.assert_allclose(ps.x[pinned], Y0[pinned, 0] + Y0[pinned, 1] * ps.t,
                               rtol=max(1e-12, 1e-15 * steps), atol=1e-10)
    np.testing.assert_array_equal(ps.v[pinned], Y0[pinned, 1])
