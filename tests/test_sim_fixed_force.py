"""Scenes whose force cannot change within a step do not sum it again at every stage.

With only gravity and the control force (held over a step) and no particle in contact, the
force a multi-stage method sums at its first stage is the force of every later stage, so the
kernels keep it (``sim.kernels.forces.fixed_force``). A zero drag coefficient changes no
number but makes the force depend on the velocity, so the same scene with ``ViscousDrag(0.0)``
added sums the force at every stage: both must move bitwise alike, with contacts made and
broken, bounces and pinned particles, in the flat kernels and in the streamed ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DIMS, flat_advance
from hypothesis import given, settings
from hypothesis import strategies as st

import sim
from sim.kernels.fused import FUSED_MIN_STATE, use_streamed
from sim.system import METHOD_CODES

MULTI_STAGE = ("midpoint", "rk4", "verlet", "rk45")


def _fixed_force_scene(d: int, n: int, seed: int, *, resummed: bool, floor: bool = True,
                       resting_upto: float = 1.0) -> sim.ParticleSystem:
    """Particles under gravity and a random control force; with ``floor`` every third one of
    the first ``resting_upto`` of them rests on it (pushed into it), the others fall onto it
    and bounce; one is pinned (at rest)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, size=(n, d))
    x[:, 1] = rng.uniform(0.0, 0.3, size=n)
    v = rng.normal(size=(n, d))
    resting = (np.arange(n) % 3 == 0) & (np.arange(n) < resting_upto * n)
    if floor:
        x[resting, 1] = 0.0
        v[resting, 1] = 0.0
    m = rng.uniform(0.5, 2.0, n)
    m[1] = np.inf
    v[1] = 0.0
    ps = sim.ParticleSystem(x, v, m)
    g = rng.normal(size=d)
    g[1] = -9.81
    u = rng.normal(size=(n, d))
    u[:, 1] = -np.abs(u[:, 1])
    ps.add(sim.Gravity(g), sim.ControlForce())
    if resummed:
        ps.add(sim.ViscousDrag(0.0))
    if floor:
        normal = np.zeros(d)
        normal[1] = 1.0
        ps.add(sim.Plane(np.zeros(d), normal, restitution=0.6, friction=0.4))
    ps.set_control(u)
    return ps


def _pair(d: int, n: int, seed: int, floor: bool = True, resting_upto: float = 1.0
          ) -> tuple[sim.ParticleSystem, sim.ParticleSystem]:
    """The scene as it is, and with ``ViscousDrag(0.0)``."""
    kept = _fixed_force_scene(d, n, seed, resummed=False, floor=floor, resting_upto=resting_upto)
    summed = _fixed_force_scene(d, n, seed, resummed=True, floor=floor, resting_upto=resting_upto)
    return kept, summed


@settings(max_examples=20, deadline=None)
@given(d=st.sampled_from(DIMS), method=st.sampled_from(MULTI_STAGE),
       seed=st.integers(0, 2**31 - 1), floor=st.booleans(), dt=st.sampled_from([1e-3, 2e-2]))
def test_a_fixed_force_kept_over_a_step_moves_bitwise_as_one_summed_at_every_stage(
        d: int, method: str, seed: int, floor: bool, dt: float) -> None:
    kept, summed = _pair(d, 12, seed, floor)
    for ps in (kept, summed):
        ps.run(0.3, dt, method)
    assert kept.t == summed.t
    np.testing.assert_array_equal(kept.get_state(), summed.get_state())
    assert np.isfinite(kept.get_state()).all()


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("method", ["midpoint", "rk4", "verlet"])
def test_the_contacts_and_bounces_of_a_fixed_force_scene_are_those_of_a_summed_one(
        d: int, method: str) -> None:
    kept, summed = _pair(d, 30, seed=4)
    resting = np.arange(30) % 3 == 0
    for _ in range(50):  # step by step, so the control force can change between steps
        for ps in (kept, summed):
            ps.set_control(ps.control * 0.95)
            ps.step(5e-3, method)
    np.testing.assert_array_equal(kept.get_state(), summed.get_state())
    assert np.abs(kept.x[resting, 1]).max() < 1e-9  # the resting ones stayed on the floor
    assert (kept.x[:, 1] > -1e-9).all()  # the falling ones bounced, none went through


@pytest.mark.parametrize("floor", [False, True])
@pytest.mark.parametrize("method", [pytest.param("midpoint", marks=pytest.mark.slow), "rk4",
                                    pytest.param("verlet", marks=pytest.mark.slow)])
def test_a_large_fixed_force_scene_moves_bitwise_as_in_the_flat_kernels(method: str,
                                                                        floor: bool) -> None:
    """The streamed kernels go in blocks: with the floor, the blocks of the first half of the
    particles have contacts from the start, those of the second half as the particles land.
    Without the floor RK4 keeps to the flat kernels at this size too, taking each particle
    through its four stages at once (``rk4_local_run``), while midpoint and Verlet stream, as
    RK4 does for the summed scene (its zero drag)."""
    d = 2
    n = FUSED_MIN_STATE // (2 * d) + 100
    kept, summed = _pair(d, n, seed=9, floor=floor, resting_upto=0.5)
    flat = _fixed_force_scene(d, n, seed=9, resummed=False, floor=floor, resting_upto=0.5)
    code = METHOD_CODES[method]
    assert kept.packed().fixed_own_force() and not summed.packed().fixed_own_force()
    assert use_streamed(code, kept.state_dim, not floor) == (floor or method != "rk4")
    assert use_streamed(code, summed.state_dim, False)
    for ps in (kept, summed):
        ps.run(0.2, 1e-3, method)
    status, _ = flat_advance(flat, 1e-3, 200, method)
    assert status == 0
    np.testing.assert_array_equal(kept.get_state(), summed.get_state())
    np.testing.assert_array_equal(kept.get_state(), flat.get_state())


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("floor", [False, True])
def test_a_fixed_force_scene_diverges_where_a_summed_one_does(d: int, floor: bool) -> None:
    """A control force that carries particles past ``max_abs``: the scene stepped particle by
    particle (``rk4_local``; in one kernel call without planes) stops at the same step as its
    summed twin, with the same last finite state, time and error."""
    errors = []
    for ps in _pair(d, 9, seed=2, floor=floor):
        ps.max_abs = 50.0
        ps.set_control(np.full((9, d), 1e4))
        with pytest.raises(sim.DivergenceError) as info:
            ps.run(1.0, 1e-3, "rk4")
        errors.append((ps.t, ps.get_state(), str(info.value)))
    (t_kept, y_kept, msg_kept), (t_summed, y_summed, msg_summed) = errors
    assert t_kept == t_summed and 0.0 < t_kept < 1.0
    np.testing.assert_array_equal(y_kept, y_summed)
    assert np.isfinite(y_kept).all() and np.abs(y_kept).max() <= 50.0
    assert msg_kept == msg_summed
