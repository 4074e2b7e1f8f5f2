"""``ParticleSystem.deriv`` against the independent NumPy reference ``sim.reference``.

Tolerance: both sides evaluate the same closed-form laws in float64 with a different order of
operations, so they agree to a few ulps of the largest force term; rtol=1e-12 with an absolute
floor of 1e-12 times the derivative's scale (for entries that cancel to ~0) is ~1e4 ulps of slack
and still catches any wrong sign, factor, missing term or misapplied contact branch.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DIMS, random_scene, random_unit

import sim
from sim.reference import reference_deriv, reference_forces

RTOL = 1e-12


def assert_matches_reference(ps: sim.ParticleSystem, y: np.ndarray | None = None,
                             t: float | None = None) -> None:
    got = ps.deriv(y, t)
    want = reference_deriv(ps, y, t)
    scale = max(1.0, float(np.max(np.abs(want))))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * scale)


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("seed", range(6))
def test_deriv_matches_reference_on_random_scenes(d: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ps = random_scene(rng, d, n=8)
    assert_matches_reference(ps)
    # an explicit state and time, different from the system's own
    y = ps.get_state() + rng.normal(scale=0.3, size=ps.state_dim)
    assert_matches_reference(ps, y, t=1.7)


@pytest.mark.parametrize("d", DIMS)
def test_random_scenes_exercise_contact_forces(d: int) -> None:
    """The random scenes must hold active contacts, or the comparison above would not test the
    contact law: the contact forces must change the derivative in every scene."""
    for seed in range(6):
        ps = random_scene(np.random.default_rng(seed), d, n=8)
        x, v = ps.x.copy(), ps.v.copy()
        with_contact = reference_forces(ps, x, v, ps.t)
        without = reference_forces(ps, x, v, ps.t, contact=False)
        assert np.abs(with_contact - without).max() > 1e-3, seed


def _contact_scene(d: int, friction: float) -> tuple[sim.ParticleSystem, dict[str, int]]:
    """Particles on a tilted plane covering every branch of the contact rule."""
    rng = np.random.default_rng(7)
    normal = random_unit(rng, d)
    normal = normal if normal[-1] > 0 else -normal
    point = rng.normal(size=d)
    g = np.zeros(d)
    g[-1] = -9.81
    tangent = random_unit(rng, d)
    tangent -= (tangent @ normal) * normal
    tangent /= np.linalg.norm(tangent)
    names = ["static_hold", "static_slip", "sliding", "slow_normal", "lifting", "off_plane",
             "fast_normal", "pinned", "tiny_vt"]
    idx = {name: i for i, name in enumerate(names)}
    n = len(names)
    x = point + rng.normal(size=(n, d))
    x -= ((x - point) @ normal)[:, None] * normal  # onto the plane
    v = np.zeros((n, d))
    u = np.zeros((n, d))
    m = np.ones(n)
    fn_grav = 9.81 * normal[-1]  # |N . g| for unit mass
    g_t = g - (g @ normal) * normal  # gravity along the plane, cancelled by the control below
    u[idx["static_hold"]] = -g_t + 0.2 * friction * fn_grav * tangent  # inside the friction cone
    u[idx["static_slip"]] = -g_t + 5.0 * fn_grav * tangent  # outside it (for friction <= 1)
    v[idx["sliding"]] = 2.0 * tangent
    v[idx["slow_normal"]] = 0.7 * tangent - 0.05 * normal  # |v_n| < rest_speed
    u[idx["lifting"]] = 3.0 * 9.81 * normal  # pulls away: no contact force
    x[idx["off_plane"]] += 5e-3 * normal  # beyond eps
    v[idx["fast_normal"]] = tangent - 0.5 * normal  # |v_n| >= rest_speed
    m[idx["pinned"]] = np.inf
    v[idx["tiny_vt"]] = 1e-6 * tangent  # below the stick speed: static branch
    x[idx["sliding"]] += 4e-4 * normal  # inside eps, off the surface
    ps = sim.ParticleSystem(x, v, m)
    ps.add(sim.Gravity(g), sim.ControlForce(),
           sim.Plane(point, normal, friction=friction, eps=1e-3, rest_speed=0.1))
    ps.set_control(u)
    return ps, idx


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("friction", [0.0, 0.4, 0.9])
def test_deriv_matches_reference_contact_branches(d: int, friction: float) -> None:
    ps, idx = _contact_scene(d, friction)
    assert_matches_reference(ps)
    acc = ps.deriv().reshape(ps.n, 2, d)[:, 1]
    normal = ps.planes[0].normal
    # the physics, stated directly: a contact never accelerates into the plane ...
    for name in ("static_hold", "static_slip", "sliding", "slow_normal", "tiny_vt"):
        assert acc[idx[name]] @ normal == pytest.approx(0.0, abs=1e-12), name
    # ... and the particles out of contact feel gravity's normal part (and the lift)
    g_n = -9.81 * normal[-1]
    for name in ("off_plane", "fast_normal"):
        assert acc[idx[name]] @ normal == pytest.approx(g_n, rel=1e-12), name
    np.testing.assert_array_equal(acc[idx["pinned"]], 0.0)
    if friction > 0:
        # static friction holds the particle inside the cone exactly
        np.testing.assert_array_equal(acc[idx["static_hold"]], 0.0)
        # kinetic friction opposes the sliding velocity with magnitude mu |F_N|
        vt = ps.v[idx["sliding"]]
        gt = np.zeros(d)
        gt[-1] = -9.81
        gt -= (gt @ normal) * normal
        friction_acc = acc[idx["sliding"]] - gt
        np.testing.assert_allclose(friction_acc, -friction * 9.81 * normal[-1] * vt
                                   / np.linalg.norm(vt), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("d", DIMS)
def test_deriv_matches_reference_with_user_force_field(d: int) -> None:
    rng = np.random.default_rng(11 + d)

    def field(t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
        for i in range(x.shape[0]):
            f[i, 0] += np.sin(3.0 * t) * x[i, 1] - 0.5 * v[i, 0] * x[i, 0]
            f[i, 1] += np.cos(t) * x[i, 0] * x[i, 0]

    ps = random_scene(rng, d, n=6)
    ps.add(sim.ForceField(field))
    for t in (0.0, 0.4, 2.5):
        assert_matches_reference(ps, t=t)
    y = ps.get_state() + rng.normal(scale=0.1, size=ps.state_dim)
    assert_matches_reference(ps, y, t=1.1)
    # and the field really acts: the time dependence shows in the derivative
    assert not np.allclose(ps.deriv(t=0.0), ps.deriv(t=0.5))


FORCE_MAKERS = {
    "gravity": lambda d, rng: sim.Gravity(rng.normal(size=d)),
    "drag": lambda d, rng: sim.ViscousDrag(rng.uniform(0, 2, size=5)),
    "springs": lambda d, rng: sim.DampedSprings([[0, 1], [1, 2], [4, 2]], ks=[3.0, 40.0, 9.0],
                                                kd=[0.1, 0.0, 1.3], rest=[0.5, 1.0, 0.0]),
    "magnetic": lambda d, rng: sim.MagneticField(1.7 if d == 2 else rng.normal(size=3),
                                                 rng.normal(size=5)),
    "vortex": lambda d, rng: sim.Vortex(rng.normal(size=d), -1.3, 1.5, core=0.2,
                                        axis=(0, 0, 1) if d == 2 else random_unit(rng, 3)),
    "control": lambda d, rng: sim.ControlForce(),
}


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("name", sorted(FORCE_MAKERS))
def test_each_force_alone_matches_reference(d: int, name: str) -> None:
    rng = np.random.default_rng(5)
    ps = sim.ParticleSystem(rng.normal(size=(5, d)), rng.normal(size=(5, d)),
                            rng.uniform(0.5, 2.0, size=5))
    ps.add(FORCE_MAKERS[name](d, rng))
    ps.set_control(rng.normal(size=(5, d)))
    assert_matches_reference(ps)
    assert np.abs(ps.deriv().reshape(5, 2, d)[:, 1]).max() > 0.01  # the force is not zero


def test_tornado_matches_reference_and_pulls_along_axis() -> None:
    rng = np.random.default_rng(9)
    axis = random_unit(rng, 3)
    ps = sim.ParticleSystem(rng.normal(size=(6, 3)))
    ps.add(sim.Tornado((0.0, 0.0, 0.0), 0.0, -2.0, axis=axis, core=0.1))
    assert_matches_reference(ps)
    acc = ps.deriv().reshape(6, 2, 3)[:, 1]
    # with zero swirl the force is the pull alone, along -axis, of size |pull| / R_c
    r = ps.x - np.outer(ps.x @ axis, axis)
    rc = np.sqrt(np.sum(r * r, axis=1) + 0.1**2)
    np.testing.assert_allclose(acc, -2.0 * np.outer(1.0 / rc, axis), rtol=1e-12)


def test_vortex_2d_turns_counter_clockwise_about_plus_z() -> None:
    # at (1, 0) with the axis +z and positive magnitude the swirl points +y
    ps = sim.ParticleSystem([[1.0, 0.0]])
    ps.add(sim.Vortex((0.0, 0.0), 2.0, 1.0, core=0.1))
    acc = ps.deriv()[2:]
    assert acc[0] == pytest.approx(0.0, abs=1e-15)
    assert acc[1] == pytest.approx(2.0 / (1.0 + 0.01), rel=1e-12)  # magnitude |r| / R_c^2
