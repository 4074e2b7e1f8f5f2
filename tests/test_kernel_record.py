"""The named views of the packed scene (``sim.kernels.record``): each name reads what the force
or plane that packed it was given, for a single system and for every copy of a batch."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.kernels.record import (
    Scene,
    particles_view,
    planes_view,
    spring_jacobians_view,
    springs_view,
    vortices_view,
)


def _scene() -> sim.ParticleSystem:
    """Four particles in 3-D (one pinned) with every force that packs parameters of its own."""
    x = np.array([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [2.0, 1.5, 0.0], [3.0, 1.0, 0.5]])
    ps = sim.ParticleSystem(x, m=[2.0, 0.5, np.inf, 4.0])
    ps.add(sim.ViscousDrag([0.1, 0.2, 0.3, 0.4]))
    ps.add(sim.MagneticField([0.0, 0.5, 2.0], q=[1.0, -1.0, 0.0, 3.0]))
    ps.add(sim.DampedSprings([(0, 1), (1, 2), (2, 3)], ks=[10.0, 20.0, 30.0],
                             kd=[0.1, 0.2, 0.3], rest=[0.9, 1.1, 1.2]))
    ps.add(sim.Tornado([0.5, 0.0, 0.25], magnitude=2.0, pull=-0.7, tightness=1.5,
                       axis=[0.0, 1.0, 0.0], core=0.2))
    ps.add(sim.Plane([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], restitution=0.4, friction=0.6))
    ps.add(sim.Plane([5.0, 0.0, 0.0], [-1.0, 0.0, 0.0], restitution=0.9, friction=0.0))
    return ps


def _assert_views_name_the_inputs(scene: Scene) -> None:
    particles = particles_view(scene.pp)
    np.testing.assert_array_equal(particles.mass, [2.0, 0.5, np.inf, 4.0])
    np.testing.assert_array_equal(particles.inv_mass, [0.5, 2.0, 0.0, 0.25])
    np.testing.assert_array_equal(particles.drag, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(particles.qb, np.outer([0.0, 0.5, 2.0], [1.0, -1.0, 0.0, 3.0]))
    springs = springs_view(scene.sp_ij, scene.sp_par)
    np.testing.assert_array_equal(springs.ends, [[0, 1], [1, 2], [2, 3]])
    np.testing.assert_array_equal(springs.stiffness, [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(springs.damping, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(springs.rest, [0.9, 1.1, 1.2])
    vortices = vortices_view(scene.vort)
    np.testing.assert_array_equal(vortices.centre, [[0.5, 0.0, 0.25]])
    np.testing.assert_array_equal(vortices.axis, [[0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(vortices.magnitude, [2.0])
    np.testing.assert_array_equal(vortices.tightness, [1.5])
    np.testing.assert_array_equal(vortices.pull, [-0.7])
    np.testing.assert_array_equal(vortices.core, [0.2])
    planes = planes_view(scene.planes)
    np.testing.assert_array_equal(planes.point, [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    np.testing.assert_array_equal(planes.normal, [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(planes.restitution, [0.4, 0.9])
    np.testing.assert_array_equal(planes.friction, [0.6, 0.0])
    assert (planes.eps > 0).all() and (planes.rest_speed > 0).all()


def test_each_view_names_what_its_force_packed() -> None:
    _assert_views_name_the_inputs(Scene(*_scene().kernel_args))


def _copy(batch: sim.BatchSystem, c: int) -> Scene:
    """Copy ``c``'s record, sliced as the kernels' ``copy_of`` slices it."""
    return Scene(batch.field, batch.pp[c], batch.g[c], batch.flags, batch.ctrl[c], batch.sp_ij,
                 batch.sp_par[c], batch.vort[c], batch.planes[c], batch.work[c], batch.fxv[c])


@pytest.mark.parametrize("copy", [0, 2])
def test_a_batch_copy_views_as_the_single_system(copy: int) -> None:
    batch = sim.BatchSystem(_scene(), 3)
    _assert_views_name_the_inputs(_copy(batch, copy))
    batch.set_drag([1], 0.9)  # another copy's drag: this copy's view is unchanged
    _assert_views_name_the_inputs(_copy(batch, copy))
    np.testing.assert_array_equal(particles_view(_copy(batch, 1).pp).drag, 0.9)


def test_views_are_views() -> None:
    """Writing through a view writes the packed array the kernels read (no copies)."""
    scene = Scene(*_scene().kernel_args)
    particles_view(scene.pp).drag[1] = 7.0
    springs_view(scene.sp_ij, scene.sp_par).rest[2] = 3.0
    planes_view(scene.planes).friction[0] = 0.25
    assert 7.0 in scene.pp and 3.0 in scene.sp_par and 0.25 in scene.planes


def test_an_implicit_step_leaves_each_springs_jacobian_blocks_at_its_start() -> None:
    """The rows the implicit solve writes once per step (``SpringJacobians``) hold each spring's
    blocks at the state the step starts from: a stretched spring has both stiffnesses, a
    compressed one no transverse stiffness, and coincident ends (direction undefined) nothing."""
    x = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 1.0]])
    ks, kd, h = np.array([10.0, 20.0, 30.0]), np.array([0.5, 0.25, 2.0]), 0.01
    ps = sim.ParticleSystem(x, m=[1.0, 2.0, 3.0, 4.0])
    ps.add(sim.DampedSprings([(0, 1), (1, 2), (2, 3)], ks=ks, kd=kd, rest=[2.0, 1.0, 2.0]))
    ps.step(h, "implicit_euler")
    jac = spring_jacobians_view(ps.kernel_args[6])
    np.testing.assert_allclose(jac.u.T, [[-0.6, -0.8, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
                               rtol=1e-15)
    np.testing.assert_allclose(jac.k_axial, [10.0, 0.0, 30.0], rtol=1e-15)
    np.testing.assert_allclose(jac.k_transverse, [10.0 * (1 - 2 / 5), 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(jac.axial, [h * 0.5 + h * h * 10.0, 0.0, h * 2.0 + h * h * 30.0],
                               rtol=1e-15)
    np.testing.assert_allclose(jac.transverse, h * h * jac.k_transverse, rtol=1e-15)
    # the parameters are untouched by the rows after them
    np.testing.assert_array_equal(springs_view(ps.kernel_args[5], ps.kernel_args[6]).stiffness,
                                  ks)
