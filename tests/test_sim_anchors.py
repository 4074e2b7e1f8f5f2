"""Moving anchors between steps: ``set_mass`` pins and releases particles, ``set_particles``
moves them, on a ``ParticleSystem`` and per copy of a ``BatchSystem``, without a rebuild or a
recompile. A pinned particle keeps its velocity, so it travels in a straight line."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import compiled_kernels

import sim
from sim.batch import BatchSystem

G = 9.81


def falling(n: int = 1) -> sim.ParticleSystem:
    x = np.zeros((n, 2))
    x[:, 0] = np.arange(n)
    ps = sim.ParticleSystem(x, m=2.0)
    return ps.add(sim.Gravity((0.0, -G)))


def test_pinned_particle_keeps_its_velocity_and_released_one_falls_again() -> None:
    ps = falling()
    ps.run(1.0, 1e-3, "rk4")  # free fall: v = -g t
    assert ps.v[0, 1] == pytest.approx(-G, rel=1e-12)
    ps.set_mass(0, np.inf)  # pinned in mid-air: no force, constant velocity
    x1 = ps.x[0, 1]
    ps.run(0.5, 1e-3, "rk4")
    assert ps.v[0, 1] == pytest.approx(-G, rel=1e-12)
    assert ps.x[0, 1] == pytest.approx(x1 - 0.5 * G, rel=1e-12)
    ps.set_particles([0], v=[[0.0, 0.0]])  # a held anchor
    x2 = ps.x[0].copy()
    ps.run(0.5, 1e-3, "rk4")
    np.testing.assert_array_equal(ps.x[0], x2)
    ps.set_mass([0], 2.0)  # released at rest: falls from there, y = y2 - g t^2 / 2
    ps.run(0.5, 1e-3, "rk4")
    assert ps.x[0, 1] == pytest.approx(x2[1] - 0.5 * G * 0.25, rel=1e-12)
    assert ps.m[0] == 2.0


@pytest.mark.parametrize("method", ["symplectic_euler", "rk4", "verlet", "implicit_euler"])
def test_an_anchor_moved_at_a_set_speed_drags_a_spring_chain(method: str) -> None:
    """A pinned head given a velocity pulls a chain on a frictionless floor; once the chain has
    settled behind it, the whole chain moves at the anchor's speed."""
    n = 4
    x = np.zeros((n, 2))
    x[:, 0] = -0.2 * np.arange(n)
    ps = sim.ParticleSystem(x, m=0.1)
    ps.add(sim.DampedSprings(np.stack([np.arange(n - 1), np.arange(1, n)], 1), 200.0, 2.0,
                             rest=0.2))
    ps.set_mass(0, np.inf)
    ps.set_particles([0], v=[[0.5, 0.0]])
    ps.run(10.0, 1e-3, method)
    assert ps.x[0, 0] == pytest.approx(5.0, rel=1e-9)  # straight line at 0.5 m/s
    np.testing.assert_allclose(ps.v[:, 0], 0.5, atol=1e-3)
    assert np.all(np.diff(ps.x[:, 0]) < 0)  # still in order behind the head


def test_set_particles_moves_only_the_given_rows() -> None:
    ps = falling(3)
    y = ps.get_state()
    ps.set_particles([2, 0], x=[[5.0, 6.0], [7.0, 8.0]])
    assert ps.x.tolist() == [[7.0, 8.0], [1.0, 0.0], [5.0, 6.0]]
    np.testing.assert_array_equal(ps.v, y.reshape(3, 2, 2)[:, 1])


def test_batch_copies_take_their_own_masses_and_match_single_systems() -> None:
    template = falling(2)
    batch = BatchSystem(template, 3)
    singles = [falling(2) for _ in range(3)]
    for b, ps in enumerate(singles):
        m = [np.inf, 1.0 + b]
        batch.set_mass(b, [0, 1], m)
        ps.set_mass([0, 1], m)
        batch.set_particles(b, [0], v=[[0.1 * b, 0.0]])
        ps.set_particles([0], v=[[0.1 * b, 0.0]])
    for _ in range(3):
        batch.advance(1e-3, 100, "rk4")
        for ps in singles:
            ps.run(0.1, 1e-3, "rk4")
    for b, ps in enumerate(singles):
        np.testing.assert_array_equal(batch.Y[b], ps.state_view)
    assert batch.x[2, 0, 0] == pytest.approx(0.2 * 0.3, rel=1e-12)  # anchor at 0.2 m/s
    assert template.m.tolist() == [2.0, 2.0]  # the template keeps its masses


def test_changes_between_steps_compile_nothing_new() -> None:
    ps = falling(2)
    batch = BatchSystem(falling(2), 2)
    ps.run(0.01, 1e-3, "rk4")
    batch.advance(1e-3, 10, "rk4")
    before = compiled_kernels()
    for k in range(5):
        ps.set_mass(0, np.inf if k % 2 == 0 else 1.0)
        ps.set_particles([0], x=[[0.0, k]], v=[[k, 0.0]])
        batch.set_mass(1, [1], np.inf if k % 2 else 3.0)
        batch.set_particles(0, [0, 1], v=np.full((2, 2), k))
        ps.run(0.01, 1e-3, "rk4")
        batch.advance(1e-3, 10, "rk4")
    assert compiled_kernels() == before


@pytest.mark.parametrize("call, pattern", [
    (lambda ps: ps.set_mass(2, 1.0), r"indices\[0\] = 2 is out of range"),
    (lambda ps: ps.set_mass(0, 0.0), r"m must be >= 5\.56e-309 kg"),
    (lambda ps: ps.set_mass(0, np.nan), r"\bm\b"),
    (lambda ps: ps.set_mass([0, 1], [1.0, 2.0, 3.0]), r"m must be a scalar or one mass"),
    (lambda ps: ps.set_mass(0.5, 1.0), r"indices must hold integer indices"),
    (lambda ps: ps.set_particles([0], x=[[np.nan, 0.0]]), r"x must be finite"),
    (lambda ps: ps.set_particles([0, 1], v=[[0.0, 0.0]]), r"v must have shape \(2, 2\)"),
    (lambda ps: ps.set_particles([-1], x=[[0.0, 0.0]]), r"out of range"),
])
def test_bad_anchor_arguments_are_refused_and_change_nothing(call, pattern: str) -> None:
    ps = falling(2)
    ps.run(0.01, 1e-3)
    y, m = ps.get_state(), ps.m
    with pytest.raises(ValueError, match=pattern):
        call(ps)
    np.testing.assert_array_equal(ps.get_state(), y)
    np.testing.assert_array_equal(ps.m, m)


def test_batch_refuses_a_copy_out_of_range() -> None:
    batch = BatchSystem(falling(2), 2)
    with pytest.raises(ValueError, match=r"b\[0\] = 2 is out of range"):
        batch.set_mass(2, 0, np.inf)
    with pytest.raises(ValueError, match=r"\bb\b"):
        batch.set_particles(-1, [0], x=[[0.0, 0.0]])
    with pytest.raises(ValueError, match=r"b must be one copy index or one per index"):
        batch.set_mass([0, 1, 1], [0, 1], 1.0)


def test_one_call_sets_pairs_across_copies() -> None:
    batch = BatchSystem(falling(3), 4)
    batch.set_mass([0, 2, 3], [1, 0, 2], [np.inf, np.inf, 5.0])
    batch.set_particles([3, 1], [0, 2], x=[[9.0, 9.0], [8.0, 8.0]])
    m = batch.m
    assert m[0].tolist() == [2.0, np.inf, 2.0] and m[1].tolist() == [2.0, 2.0, 2.0]
    assert m[2].tolist() == [np.inf, 2.0, 2.0] and m[3].tolist() == [2.0, 2.0, 5.0]
    assert batch.x[3, 0].tolist() == [9.0, 9.0] and batch.x[1, 2].tolist() == [8.0, 8.0]
    assert batch.x[0, 0].tolist() == [0.0, 0.0]
