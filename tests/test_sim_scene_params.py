"""Scene parameters changed between steps (springs, vortices and tornadoes, the magnetic field)
act as if the scene had been built with them: closed forms, bitwise equality with a freshly
built scene, per copy in a batch, and no recompilation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import compiled_kernels

import sim
from sim.batch import BatchSystem

G = 9.81


def hanging(ks: float = 50.0, rest: float = 1.0, m: float = 2.0) -> sim.ParticleSystem:
    """A mass on a damped spring under an anchor at the origin, 2-D."""
    ps = sim.ParticleSystem([[0.0, 0.0], [0.0, -rest]], m=[np.inf, m])
    return ps.add(sim.Gravity((0.0, -G)), sim.DampedSprings([[0, 1]], ks, kd=2.0, rest=rest))


def test_new_rest_length_moves_the_equilibrium_to_its_closed_form() -> None:
    ps = hanging()
    ps.set_springs(0, rest=1.5)
    ps.run(40.0, 1e-3, "rk4")
    assert ps.x[1, 1] == pytest.approx(-(1.5 + 2.0 * G / 50.0), abs=1e-7)


def test_new_stiffness_sets_the_period() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.2, 0.0]], m=[np.inf, 0.5])
    ps.add(sim.DampedSprings([[0, 1]], ks=1.0, rest=1.0))
    ps.set_springs(ks=80.0)  # omega = sqrt(ks / m) = sqrt(160)
    ps.run(2 * math.pi / math.sqrt(160.0), 1e-4, "rk4")
    assert ps.x[1, 0] == pytest.approx(1.2, abs=1e-9)


def test_changed_springs_match_a_scene_built_with_them_and_survive_a_repack() -> None:
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.1], [3.0, 0.0]])
    a = sim.ParticleSystem(x).add(sim.DampedSprings([[0, 1]], 10.0, 0.1, 1.0),
                                  sim.DampedSprings([[1, 2], [2, 3]], 20.0, 0.2, 1.0))
    b = sim.ParticleSystem(x).add(sim.DampedSprings([[0, 1]], 10.0, 0.1, 1.0),
                                  sim.DampedSprings([[1, 2], [2, 3]], [20.0, 7.0], 0.2,
                                                    [1.0, 0.8]))
    a.run(0.1, 1e-3)
    a.set_springs([2], ks=7.0, rest=0.8)  # the second object's second spring
    b.set_state(a.get_state(), t=a.t)
    assert sim.total_energy(a) == sim.total_energy(b)  # the force objects were updated too
    for ps in (a, b):
        ps.run(0.5, 1e-3)
    np.testing.assert_array_equal(a.get_state(), b.get_state())
    a.add(sim.Gravity((0.0, -1.0)))  # a repack from the force objects keeps the change
    b.add(sim.Gravity((0.0, -1.0)))
    for ps in (a, b):
        ps.run(0.5, 1e-3)
    np.testing.assert_array_equal(a.get_state(), b.get_state())


@pytest.mark.parametrize("d", [2, 3])
def test_moved_vortex_matches_a_fresh_one(d: int) -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(5, d))
    axis = (0.0, 0.0, -1.0) if d == 2 else (0.3, -0.2, 0.9)
    kind = sim.Vortex if d == 2 else sim.Tornado
    moved = sim.ParticleSystem(x).add(kind(np.zeros(d), 1.0, axis=(0.0, 0.0, 1.0)))
    changes = {"center": np.full(d, 0.3), "magnitude": -2.5, "axis": axis, "core": 0.2}
    if d == 3:
        changes["pull"] = 0.7
    moved.set_vortex(0, **changes)
    fresh = sim.ParticleSystem(x).add(kind(tightness=1.0, **changes))  # type: ignore[arg-type]
    np.testing.assert_array_equal(moved.deriv(), fresh.deriv())
    moved.run(0.2, 1e-3)
    fresh.run(0.2, 1e-3)
    np.testing.assert_array_equal(moved.get_state(), fresh.get_state())


def test_new_magnetic_field_gives_the_cyclotron_radius() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], [[2.0, 0.0]], m=0.5).add(sim.MagneticField(1.0, 2.0))
    ps.set_magnetic_field(4.0)  # radius m |v| / (|q| B) = 0.125 m, clockwise
    ps.run(math.pi / 16.0, 1e-5, "rk4")  # half a period 2 pi m / (q B)
    assert ps.x[0, 1] == pytest.approx(-0.25, abs=1e-9)
    three = sim.ParticleSystem([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    three.add(sim.MagneticField((0.0, 0.0, 1.0)))
    three.set_magnetic_field((0.0, 0.0, -1.0))
    assert three.deriv()[4] == pytest.approx(1.0)  # f = q v x B = +y


def test_batch_copies_take_their_own_parameters_and_match_single_systems() -> None:
    def scene() -> sim.ParticleSystem:
        x = np.array([[0.0, 0.0, 0.5], [0.5, 0.0, 0.5], [1.0, 0.0, 0.5]])
        ps = sim.ParticleSystem(x, m=[np.inf, 1.0, 1.0])
        return ps.add(sim.DampedSprings([[0, 1], [1, 2]], 30.0, 0.5, 0.5),
                      sim.Tornado((0.0, 0.0, 0.0), 1.0, pull=-0.5),
                      sim.MagneticField((0.0, 0.0, 0.2)))

    batch = BatchSystem(scene(), 3)
    singles = [scene() for _ in range(3)]
    batch.set_springs([0, 1, 2], [1, 1, 0], rest=[0.6, 0.7, 0.4])
    batch.set_vortex([0, 2], 0, center=[[0.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    batch.set_vortex(2, 0, magnitude=3.0)  # copy 2 keeps its own centre
    batch.set_magnetic_field([1, 2], [[0.0, 0.0, 0.5], [0.1, 0.0, 0.0]])
    singles[0].set_springs(1, rest=0.6)
    singles[1].set_springs(1, rest=0.7)
    singles[2].set_springs(0, rest=0.4)
    singles[0].set_vortex(0, center=(0.1, 0.0, 0.0))
    singles[2].set_vortex(0, center=(0.2, 0.0, 0.0), magnitude=3.0)
    singles[1].set_magnetic_field((0.0, 0.0, 0.5))
    singles[2].set_magnetic_field((0.1, 0.0, 0.0))
    batch.advance(1e-3, 300, "rk4")
    for b, ps in enumerate(singles):
        ps.run(0.3, 1e-3, "rk4")
        np.testing.assert_array_equal(batch.Y[b], ps.state_view)


@pytest.mark.parametrize("d", [2, 3])
def test_whole_batch_changes_write_what_the_constructors_would(d: int) -> None:
    """A steered tornado's centre, magnitude and pull, or a field per copy, are written for the
    whole batch at once, column by column: bitwise the rows a freshly built scene packs."""
    rng = np.random.default_rng(d)
    num = 5
    centers = rng.normal(size=(num, d))
    mags, pulls = rng.normal(size=num), rng.normal(size=num)
    fields = rng.normal(size=(num,) if d == 2 else (num, 3))
    axis = (0.0, 0.0, -1.0) if d == 2 else (0.6, 0.0, 0.8)  # a 2-D swirl clockwise (sign)
    x = rng.normal(size=(4, d))
    q = np.array([1.5, -0.5, 2.0, 0.3])  # charges (C)

    def scene(center: np.ndarray, mag: float, pull: float, B: object) -> sim.ParticleSystem:
        ps = sim.ParticleSystem(x)
        vortex = (sim.Vortex(center, mag, axis=axis) if d == 2
                  else sim.Tornado(center, mag, pull, axis=axis))
        return ps.add(vortex, sim.MagneticField(B, q))

    batch = BatchSystem(scene(np.zeros(d), 1.0, -1.0, fields[0] * 0.0), num)
    copies = np.arange(num)
    if d == 2:
        batch.set_vortex(copies, 0, center=centers, magnitude=mags)
    else:
        batch.set_vortex(copies, 0, center=centers, magnitude=mags, pull=pulls)
    batch.set_magnetic_field(copies, fields)
    for b in range(num):
        fresh = scene(centers[b], mags[b], pulls[b] if d == 3 else 0.0, fields[b]).packed()
        np.testing.assert_array_equal(batch.vort[b], fresh.vort)
        np.testing.assert_array_equal(batch.pp[b], fresh.pp)
    batch.set_vortex(copies, 0, center=centers[0], magnitude=2.0)  # one value for all
    assert (batch.vort[:, 0, :d] == centers[0]).all()
    with pytest.raises(ValueError, match=r"magnitude must be finite, got NaN at index 2"):
        batch.set_vortex(copies, 0, magnitude=np.where(copies == 2, np.nan, 1.0))
    with pytest.raises(ValueError, match=r"q \* B must be finite"):
        batch.set_magnetic_field(copies, np.full_like(fields, 1e308))  # q B beyond float64


def test_changing_parameters_compiles_nothing_new() -> None:
    """Rest lengths, fields, a tornado's axis and strength, planes and drag change between
    steps without a new compiled signature."""
    ps = hanging()
    ps.add(sim.MagneticField(0.5))
    batch = BatchSystem(hanging().add(sim.MagneticField(0.5)), 2)
    x3 = np.array([[0.5, 0.0, 0.0]])
    storm = BatchSystem(sim.ParticleSystem(x3).add(
        sim.Tornado((0.0, 0.0, 0.0)), sim.ViscousDrag(0.1),
        sim.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))), 2)
    storm.advance(1e-3, 10, "rk4")
    ps.run(0.01, 1e-3)
    batch.advance(1e-3, 10, "rk4")
    before = compiled_kernels()
    for k in range(4):
        ps.set_springs(rest=1.0 + 0.1 * k, ks=40.0 + k)
        ps.set_magnetic_field(0.1 * k)
        batch.set_springs([0, 1], [0, 0], rest=1.0 + 0.1 * k)
        batch.set_magnetic_field(1, 0.2 * k)
        batch.set_magnetic_field([0, 1], [0.3 * k, -0.1 * k])
        storm.set_vortex([0, 1], 0, center=[[0.1 * k, 0.0, 0.0], [0.0, 0.1 * k, 0.0]],
                         magnitude=[1.0 + k, 2.0])
        storm.set_planes(1, friction=0.1 * k)
        storm.set_drag(0, 0.1 + k)
        ps.run(0.01, 1e-3)
        batch.advance(1e-3, 10, "rk4")
        storm.advance(1e-3, 10, "rk4")
    assert compiled_kernels() == before


@pytest.mark.parametrize("call, pattern", [
    (lambda ps: ps.set_springs(5, ks=1.0), r"indices\[0\] = 5 is out of range"),
    (lambda ps: ps.set_springs(0, ks=-1.0), r"ks must be >= 0"),
    (lambda ps: ps.set_springs(0, rest=np.nan), r"\brest\b must be finite"),
    (lambda ps: ps.set_springs(0), r"at least one of ks"),
    (lambda ps: ps.set_springs([0], kd=[1.0, 2.0]), r"kd must be a scalar or one value per"),
    (lambda ps: ps.set_vortex(0, magnitude=1.0), r"no Vortex or Tornado"),
    (lambda ps: ps.set_magnetic_field(1.0), r"exactly one MagneticField"),
])
def test_bad_parameter_changes_are_refused_and_change_nothing(call, pattern: str) -> None:
    ps = hanging()
    before = ps.get_state(), ps.deriv()
    with pytest.raises(ValueError, match=pattern):
        call(ps)
    np.testing.assert_array_equal(ps.deriv(), before[1])
    np.testing.assert_array_equal(ps.get_state(), before[0])


@pytest.mark.parametrize("changes, pattern", [
    ({"pull": 1.0}, r"unknown Vortex parameters \['pull'\]"),
    ({"core": 0.0}, r"\bcore\b"),
    ({"axis": (1.0, 0.0, 0.0)}, r"\baxis\b"),  # a 2-D vortex turns about +-z
    ({"center": (0.0, 0.0, 0.0)}, r"\bcenter\b"),
    ({}, r"at least one parameter"),
])
def test_bad_vortex_changes_are_refused(changes: dict[str, object], pattern: str) -> None:
    ps = sim.ParticleSystem([[1.0, 0.0]]).add(sim.Vortex((0.0, 0.0)))
    f = ps.deriv()
    with pytest.raises(ValueError, match=pattern):
        ps.set_vortex(0, **changes)  # type: ignore[arg-type]
    np.testing.assert_array_equal(ps.deriv(), f)
    with pytest.raises(ValueError, match=r"k must be an integer in \[0, 0\]"):
        ps.set_vortex(1, magnitude=2.0)


def test_batch_refuses_per_copy_values_of_the_wrong_count() -> None:
    batch = BatchSystem(sim.ParticleSystem([[1.0, 0.0]]).add(sim.MagneticField(1.0)), 3)
    with pytest.raises(ValueError, match=r"B must be one field for every copy or one per copy"):
        batch.set_magnetic_field([0, 1], [1.0, 2.0, 3.0])
    vb = BatchSystem(sim.ParticleSystem([[1.0, 0.0]]).add(sim.Vortex((0.0, 0.0))), 3)
    with pytest.raises(ValueError, match=r"center must be one value for every copy"):
        vb.set_vortex([0, 1], 0, center=np.zeros((3, 2)))


def test_new_drag_decays_a_velocity_at_its_closed_form_rate() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]], m=2.0).add(sim.ViscousDrag(0.1))
    ps.set_drag(0.5)  # v(t) = v0 exp(-k t / m)
    ps.run(1.0, 1e-3, "rk4")
    assert ps.v[0, 0] == pytest.approx(math.exp(-0.25), rel=1e-10)
    assert float(ps.forces[0].k[0]) == 0.5  # the force object follows (energies, repacks)


def test_new_friction_and_restitution_act_at_their_closed_forms() -> None:
    def floor_scene(v0: tuple[float, float], y0: float) -> sim.ParticleSystem:
        ps = sim.ParticleSystem([[0.0, y0]], [v0])
        return ps.add(sim.Gravity((0.0, -G)), sim.Plane((0.0, 0.0), (0.0, 1.0), 0.0, 0.0))

    slide = floor_scene((1.0, 0.0), 0.0)
    slide.set_planes(friction=0.5)  # sliding stops after v0^2 / (2 mu g)
    slide.run(1.0, 1e-4, "symplectic_euler")
    assert slide.x[0, 0] == pytest.approx(1.0 / (2 * 0.5 * G), rel=2e-3)
    assert slide.v[0, 0] == 0.0
    drop = floor_scene((0.0, 0.0), 1.0)
    drop.set_planes(0, restitution=0.5)  # the rebound reaches e^2 of the drop height
    fall = math.sqrt(2.0 / G)
    drop.run(fall + 1e-3, 1e-5, "rk4")  # 1 ms after the bounce: e v_impact - g (1 ms)
    assert drop.v[0, 1] == pytest.approx(0.5 * math.sqrt(2.0 * G) - G * 1e-3, rel=1e-4)
    assert drop.planes[0].restitution == 0.5 and drop.planes[0].friction == 0.0


def test_batch_planes_and_drag_per_copy_match_systems_built_with_them() -> None:
    def scene(mu: float, kr: float, k: float | list[float]) -> sim.ParticleSystem:
        ps = sim.ParticleSystem([[0.0, 0.0], [0.3, 0.5]], [[1.0, 0.0], [0.0, -1.0]])
        return ps.add(sim.Gravity((0.0, -G)), sim.ViscousDrag(k),
                      sim.Plane((0.0, 0.0), (0.0, 1.0), kr, mu))

    batch = BatchSystem(scene(0.0, 0.5, 0.1), 3)
    batch.set_planes([1, 2], friction=0.4)
    batch.set_planes(2, 0, restitution=0.9)
    batch.set_drag(0, [0.3, 0.2])  # one value per particle
    batch.advance(1e-3, 500, "symplectic_euler")
    params = [(0.0, 0.5, [0.3, 0.2]), (0.4, 0.5, 0.1), (0.4, 0.9, 0.1)]
    for b, (mu, kr, k) in enumerate(params):
        ps = scene(mu, kr, k)
        ps.run(0.5, 1e-3, "symplectic_euler")
        np.testing.assert_array_equal(batch.Y[b], ps.state_view)


def test_batch_spring_views_read_what_set_springs_wrote() -> None:
    batch = BatchSystem(hanging(), 2)
    batch.set_springs(1, 0, ks=70.0, rest=1.4)
    assert batch.spring_stiffness.tolist() == [[50.0], [70.0]]
    assert batch.spring_rest.tolist() == [[1.0], [1.4]]
    assert batch.spring_damping.tolist() == [[2.0], [2.0]]
    with pytest.raises(ValueError, match="read-only"):
        batch.spring_rest[0, 0] = 2.0


@pytest.mark.parametrize("call, pattern", [
    (lambda ps: ps.set_planes(friction=1.0), r"no planes to change"),
    (lambda ps: ps.set_drag(0.1), r"exactly one ViscousDrag, this one has 0"),
])
def test_planes_and_drag_need_the_scene_to_have_them(call, pattern: str) -> None:
    ps = hanging()
    with pytest.raises(ValueError, match=pattern):
        call(ps)


@pytest.mark.parametrize("kwargs, pattern", [
    ({"restitution": 1.5}, r"restitution must be in \[0, 1\]"),
    ({"friction": -0.1}, r"friction must be >= 0"),
    ({"friction": np.nan}, r"friction must be finite"),
    ({}, r"needs restitution \(in \[0, 1\]\) or friction"),
    ({"indices": 3, "friction": 0.1}, r"indices must lie in \[0, 0\]"),
])
def test_bad_plane_changes_are_refused_and_change_nothing(kwargs: dict[str, object],
                                                          pattern: str) -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]]).add(sim.Plane((0.0, 0.0), (0.0, 1.0), 0.5, 0.2))
    before = ps.packed().planes.copy()
    with pytest.raises(ValueError, match=pattern):
        ps.set_planes(**kwargs)  # type: ignore[arg-type]
    np.testing.assert_array_equal(ps.packed().planes, before)
    with pytest.raises(ValueError, match=r"k must be >= 0"):
        sim.ParticleSystem([[0.0, 0.0]]).add(sim.ViscousDrag(0.1)).set_drag(-1.0)
