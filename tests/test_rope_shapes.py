"""RopeShape's pieces (``particle_env.rope_shapes``): goal shapes have the rope's arc length,
the shape metric is 0 on the goal in either ordering and positive elsewhere, and a rope laid on
a goal rests there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from particle_env import rope_shapes as rs
from sim.batch import BatchSystem

ROPE_LENGTH = (rs.N_PARTICLES - 1) * rs.SPACING
SHIFT_X = np.array([0.03, 0.0, 0.0])  # m
SHIFT_Y = np.array([0.0, 0.01, 0.0])  # m


@pytest.mark.parametrize("shape", rs.SHAPES)
def test_goal_shapes_have_the_ropes_length_and_lie_on_the_floor(shape: str) -> None:
    for seed in range(5):
        g = rs.goal_shape(shape, np.random.default_rng(seed), offset=0.1, floor=0.25)
        assert g.shape == (rs.N_PARTICLES, 3)
        seg = np.linalg.norm(np.diff(g, axis=0), axis=1)
        np.testing.assert_allclose(seg, rs.SPACING, rtol=1e-13)
        assert seg.sum() == pytest.approx(ROPE_LENGTH, rel=1e-14)
        assert (g[:, 2] == 0.25).all()
        assert np.abs(g[:, :2].mean(axis=0)).max() <= 0.1 + 1e-12  # centred near the origin
        # no two points closer than a spacing: the shape never folds onto itself
        d = np.linalg.norm(g[:, None] - g[None], axis=-1) + np.eye(rs.N_PARTICLES)
        assert d.min() > 0.5 * rs.SPACING


def test_the_shapes_look_as_named() -> None:
    rng = np.random.default_rng(0)
    g = {s: rs.goal_shape(s, rng, offset=0.0) for s in rs.SHAPES}
    span = {s: np.linalg.norm(g[s][-1] - g[s][0]) for s in rs.SHAPES}
    assert span["straight"] == pytest.approx(ROPE_LENGTH, rel=1e-13)
    assert span["U"] < 0.6 * ROPE_LENGTH  # the arms come back side by side
    total = {s: rs.turning(s, rs.N_PARTICLES).sum() for s in rs.SHAPES}
    assert total["U"] == pytest.approx(math.pi) and total["S"] == pytest.approx(0.0, abs=1e-12)
    assert total["arc"] == pytest.approx(0.75 * 2 * math.pi * 22 / 23)
    assert (rs.turning("S", rs.N_PARTICLES)[:11] > 0).all()
    # seeded: the same generator state gives the same goal
    a = rs.sample_goal(np.random.default_rng(5))
    b = rs.sample_goal(np.random.default_rng(5))
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    names = {rs.sample_goal(np.random.default_rng(s), shapes=("U", "S"))[0] for s in range(20)}
    assert names == {"U", "S"}


def test_the_metric_is_zero_on_the_goal_either_way_and_positive_elsewhere() -> None:
    rng = np.random.default_rng(1)
    goals = np.stack([rs.goal_shape(s, rng) for s in rs.SHAPES])  # (4, n, 3)
    np.testing.assert_array_equal(rs.shape_distance(goals, goals), 0.0)
    np.testing.assert_array_equal(rs.shape_distance(goals[:, ::-1], goals), 0.0)
    x = goals + rng.normal(scale=0.01, size=goals.shape)
    d = rs.shape_distance(x, goals)
    assert (d > 0).all()
    np.testing.assert_array_equal(rs.shape_distance(x[:, ::-1], goals), d)  # symmetric
    np.testing.assert_array_equal(rs.shape_distance(goals, x), d)
    # the better ordering is taken: a shifted goal reads the shift in either ordering
    np.testing.assert_allclose(rs.shape_distance(goals[:, ::-1] + SHIFT_X, goals),
                               0.03, rtol=1e-12)
    # a copy's value does not depend on the batch around it, bitwise
    for b in range(4):
        np.testing.assert_array_equal(rs.shape_distance(x[b:b + 1], goals[b:b + 1]), d[b:b + 1])
    # another shape of the family is well beyond the success threshold, a 1 cm shift within it
    other = np.roll(goals, 1, axis=0)
    assert (rs.shape_distance(other, goals) > rs.SUCCESS_THRESHOLD).all()
    assert (rs.shape_distance(goals + SHIFT_Y, goals) < rs.SUCCESS_THRESHOLD).all()


def test_the_rope_scene_is_stable_at_the_chosen_step() -> None:
    ps = rs.rope_system()
    assert ps.n == rs.N_PARTICLES and ps.dim == 3
    h = rs.DT / rs.SUBSTEPS
    assert h < 0.9 * ps.stable_dt(rs.INTEGRATOR)
    np.testing.assert_allclose(np.linalg.norm(np.diff(ps.x, axis=0), axis=1), rs.SPACING)


@pytest.mark.parametrize("shape", rs.SHAPES)
def test_a_rope_laid_on_a_goal_rests_there(shape: str) -> None:
    """2 s of simulation (40 env steps) from rest on the goal: friction holds the curved
    shapes against the bending springs, the drift stays far below the success threshold."""
    ps = rs.rope_system()
    goal = rs.goal_shape(shape, np.random.default_rng(3))
    batch = BatchSystem.over(ps)
    batch.reset_copy(0, goal, np.zeros_like(goal))
    for _ in range(40):
        assert not batch.advance(rs.DT / rs.SUBSTEPS, rs.SUBSTEPS, rs.INTEGRATOR).any()
    drift = rs.shape_distance(ps.x[None], goal[None])[0]
    assert drift < 1e-3  # m, 5% of the threshold
    assert np.abs(ps.x[:, 2]).max() < 1e-5  # still on the floor
    assert np.abs(ps.v).max() < 1e-3


def test_a_straight_rope_dropped_on_the_floor_settles_straight() -> None:
    ps = rs.rope_system(floor=0.0)
    x = ps.x.copy()
    x[:, 2] += 0.1
    ps.x = x
    ps.run(2.0, rs.DT / rs.SUBSTEPS, rs.INTEGRATOR)
    np.testing.assert_allclose(ps.x[:, 2], 0.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(np.diff(ps.x, axis=0), axis=1), rs.SPACING,
                               rtol=1e-2)


@pytest.mark.parametrize("call, pattern", [
    (lambda: rs.goal_shape("circle", np.random.default_rng(0)), r"shape must be one of"),
    (lambda: rs.goal_shape("U", np.random.default_rng(0), 2),
     r"n must be an integer in \[3, 2\*\*20\]"),
    (lambda: rs.goal_shape("U", np.random.default_rng(0), spacing=0.0), r"spacing"),
    (lambda: rs.goal_shape("U", np.random.default_rng(0), offset=-1.0), r"offset"),
    (lambda: rs.sample_goal(np.random.default_rng(0), shapes=()), r"at least one shape"),
    (lambda: rs.sample_goal(np.random.default_rng(0), shapes=("U", "U")), r"each once"),
    (lambda: rs.sample_goal(np.random.default_rng(0), shapes=("U", "O")), r"shapes must be one"),
    (lambda: rs.sample_goal(np.random.default_rng(0), shapes=3), r"shapes must be a sequence"),
    (lambda: rs.rope_system(2), r"n_particles must be an integer in \[3, 2\*\*20\]"),
    (lambda: rs.rope_system(mass=0.0), r"mass"),
    (lambda: rs.rope_system(stiffness=-1.0), r"stiffness must be finite and >= 0"),
    (lambda: rs.rope_system(friction=np.nan), r"friction"),
])
def test_bad_arguments_are_refused(call, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        call()
