"""Closed-form physics: free fall, drag, a damped spring, cyclotron motion and plane contact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DIMS, EXPLICIT_ORDERS, random_unit, swept

import sim

G = 9.81
#: the methods that take Coulomb friction (yoshida4 refuses it: see test_yoshida4_refuses_friction)
FRICTION_METHODS = tuple(m for m in sim.METHODS if m != "yoshida4")


def down(d: int, g: float = G) -> np.ndarray:
    """Gravity along the last axis."""
    out = np.zeros(d)
    out[-1] = -g
    return out


def floor(d: int, **kwargs: float) -> sim.Plane:
    """The plane through the origin whose normal is the last axis."""
    n = np.zeros(d)
    n[-1] = 1.0
    return sim.Plane(np.zeros(d), n, **kwargs)


# -- free fall, drag, spring ------------------------------------------------------------------

@pytest.mark.parametrize("d", DIMS)
def test_free_fall_rk4_exact(d: int) -> None:
    """RK4 integrates a constant acceleration exactly (the solution is a quadratic)."""
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(3, d))
    v0 = rng.normal(scale=5.0, size=(3, d))
    g = rng.normal(scale=10.0, size=d)
    ps = sim.ParticleSystem(x0, v0, [1.0, 2.5, 0.1]).add(sim.Gravity(g))
    ps.run(2.0, 0.01, "rk4")
    t = 2.0
    assert ps.t == pytest.approx(t, abs=1e-12)
    # 200 steps of round-off, each ~1e-16 of values ~30: 1e-11 is ample and far below any
    # truncation error a wrong scheme would make (O(dt) = 1e-2)
    np.testing.assert_allclose(ps.x, x0 + v0 * t + 0.5 * g * t**2, rtol=0, atol=1e-11)
    np.testing.assert_allclose(ps.v, v0 + g * t, rtol=0, atol=1e-11)


@pytest.mark.parametrize("method", ["midpoint", "verlet"])
def test_free_fall_second_order_methods_exact(method: str) -> None:
    """Midpoint and velocity Verlet are also exact for a constant force (second order)."""
    ps = sim.ParticleSystem([[0.0, 10.0]], [[1.0, 3.0]]).add(sim.Gravity((0.0, -G)))
    ps.run(1.0, 0.05, method)
    np.testing.assert_allclose(ps.x[0], [1.0, 10.0 + 3.0 - 0.5 * G], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ps.v[0], [1.0, 3.0 - G], rtol=0, atol=1e-12)


@pytest.mark.parametrize("d", DIMS)
def test_gravity_and_drag_terminal_velocity(d: int) -> None:
    """m dv/dt = m g - k v: v(t) = v_T + (v0 - v_T) exp(-k t / m) with v_T = m g / k."""
    m, k = 2.0, 0.5
    g = down(d)
    v0 = np.zeros(d)
    v0[0] = 3.0
    ps = sim.ParticleSystem(np.zeros((1, d)), v0[None], m).add(sim.Gravity(g), sim.ViscousDrag(k))
    v_T = m * g / k
    tau = m / k
    for t in (0.5, 2.0, 5.0):
        ps.run(t - ps.t, 0.01, "rk4")
        expect = v_T + (v0 - v_T) * math.exp(-t / tau)
        # RK4's global error ~ (dt/tau)^4 |v_T| ~ 1e-11; 1e-9 relative is a safe margin
        np.testing.assert_allclose(ps.v[0], expect, rtol=1e-9, atol=1e-9)
        x_expect = v_T * t + (v0 - v_T) * tau * (1.0 - math.exp(-t / tau))
        np.testing.assert_allclose(ps.x[0], x_expect, rtol=1e-9, atol=1e-9)
    ps.run(40.0 * tau, 0.05, "rk4")  # exp(-40) ~ 4e-18: at terminal velocity
    np.testing.assert_allclose(ps.v[0], v_T, rtol=1e-9, atol=1e-12)
    assert ps.v[0, -1] == pytest.approx(-m * G / k, rel=1e-9)


def spring_exact(t: np.ndarray | float, u0: float = 0.5, v0: float = 0.0, ks: float = 100.0,
                 kd: float = 0.5, m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Under-damped m u'' = -ks u - kd u': displacement and velocity at time(s) t."""
    gam = kd / (2.0 * m)
    wd = math.sqrt(ks / m - gam**2)
    a, b = u0, (v0 + gam * u0) / wd
    t = np.asarray(t, dtype=float)
    e = np.exp(-gam * t)
    u = e * (a * np.cos(wd * t) + b * np.sin(wd * t))
    du = e * ((wd * b - gam * a) * np.cos(wd * t) - (gam * b + wd * a) * np.sin(wd * t))
    return u, du


def anchored_spring(d: int, direction: np.ndarray | None = None) -> sim.ParticleSystem:
    """A unit mass on a spring (ks=100, kd=0.5, rest 1) to a pinned anchor, stretched by 0.5."""
    e = np.zeros(d)
    e[0] = 1.0
    e = e if direction is None else direction
    anchor = np.full(d, 0.3)
    ps = sim.ParticleSystem([anchor, anchor + 1.5 * e], m=[np.inf, 1.0])
    return ps.add(sim.DampedSprings([[1, 0]], ks=100.0, kd=0.5, rest=1.0))


@pytest.mark.parametrize("d", DIMS)
def test_damped_spring_to_pinned_anchor_closed_form(d: int) -> None:
    e = random_unit(np.random.default_rng(d), d)
    ps = anchored_spring(d, e)
    anchor = ps.x[0].copy()
    dt = 1e-3
    for t in np.arange(1, 11) * 0.3:
        ps.run(t - ps.t, dt, "rk4")
        u, du = spring_exact(t)
        # RK4 global error ~ (w dt)^4 * t ~ 1e-8 * ... measured < 1e-10 here; 1e-8 is safe and
        # far below the O(1e-3) effect of a wrong damping term over 3 s
        np.testing.assert_allclose(ps.x[1], anchor + (1.0 + u) * e, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ps.v[1], du * e, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(ps.x[0], anchor)  # the anchor never moves


# -- charged particle in a uniform magnetic field ----------------------------------------------

@pytest.mark.parametrize("q", [1.0, -2.0])
def test_cyclotron_2d_radius_period_and_sense(q: float) -> None:
    m, B, speed = 1.5, 2.0, 3.0
    radius = m * speed / (abs(q) * B)
    period = 2.0 * math.pi * m / (abs(q) * B)
    ps = sim.ParticleSystem([[0.0, 0.0]], [[speed, 0.0]], m).add(sim.MagneticField(B, q))
    nsteps = 2000
    dt = period / nsteps
    xs = np.empty((nsteps, 2))
    for k in range(nsteps):
        ps.step(dt, "rk4")
        xs[k] = ps.x[0]
    # positive q with B out of the plane turns clockwise: moving +x it curves towards -y, about
    # the centre (0, -radius); negative q the other way
    centre = np.array([0.0, -radius if q > 0 else radius])
    r = np.linalg.norm(xs - centre, axis=1)
    # RK4 with w dt = 2 pi / 2000: relative error ~ (w dt)^4 per period ~ 1e-12; 1e-9 is safe
    np.testing.assert_allclose(r, radius, rtol=1e-9)
    rel = xs - centre
    vel = np.gradient(xs, dt, axis=0)
    turn = rel[:, 0] * vel[:, 1] - rel[:, 1] * vel[:, 0]  # z component of r x v
    assert (np.sign(turn[1:-1]) == (-1.0 if q > 0 else 1.0)).all()
    # after one period it is back where it started, with its initial velocity
    np.testing.assert_allclose(ps.x[0], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ps.v[0], [speed, 0.0], atol=1e-9)
    # and not before: a quarter period is a quarter turn
    ps2 = sim.ParticleSystem([[0.0, 0.0]], [[speed, 0.0]], m).add(sim.MagneticField(B, q))
    ps2.run(period / 4, dt, "rk4")
    np.testing.assert_allclose(ps2.x[0], [radius, centre[1]], atol=1e-9)


def test_cyclotron_3d_helix() -> None:
    rng = np.random.default_rng(3)
    m, q, Bmag = 0.7, 1.3, 2.5
    b = random_unit(rng, 3)
    v0 = rng.normal(size=3)
    v_par = (v0 @ b) * b
    v_perp = v0 - v_par
    radius = m * np.linalg.norm(v_perp) / (q * Bmag)
    period = 2.0 * math.pi * m / (q * Bmag)
    ps = sim.ParticleSystem([[0.0, 0.0, 0.0]], [v0], m).add(sim.MagneticField(Bmag * b, q))
    omega = q * Bmag * b / m
    centre0 = -np.cross(omega, v0) / (omega @ omega)  # guiding centre for x = 0
    nsteps = 1000
    for k in range(1, nsteps + 1):
        ps.step(period / nsteps, "rk4")
        if k % 50 == 0:
            t = k * period / nsteps
            rel = ps.x[0] - (centre0 + v_par * t)
            assert rel @ b == pytest.approx(0.0, abs=1e-9)  # the guiding centre drifts with v_par
            assert np.linalg.norm(rel) == pytest.approx(radius, rel=1e-9)
            assert np.linalg.norm(ps.v[0]) == pytest.approx(np.linalg.norm(v0), rel=1e-9)
    np.testing.assert_allclose(ps.x[0], v_par * period, atol=1e-9)
    np.testing.assert_allclose(ps.v[0], v0, atol=1e-9)


def test_cyclotron_3d_sense_matches_2d() -> None:
    """B along +z in 3-D turns a positive charge clockwise seen from +z, as in 2-D."""
    ps3 = sim.ParticleSystem([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]).add(
        sim.MagneticField((0.0, 0.0, 2.0), 1.0))
    ps2 = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]]).add(sim.MagneticField(2.0, 1.0))
    assert ps2.deriv()[2:4] == pytest.approx([0.0, -2.0], abs=1e-15)  # q v x B = -2 y
    assert ps3.deriv()[3:6] == pytest.approx([0.0, -2.0, 0.0], abs=1e-15)


# -- plane contact --------------------------------------------------------------------------

@pytest.mark.parametrize("method", swept())
@pytest.mark.parametrize("kr", [0.5, 0.8])
def test_bounce_apex_ratio(method: str, kr: float) -> None:
    h0, dt = 1.0, 1e-4
    ps = sim.ParticleSystem([[0.0, h0]]).add(sim.Gravity((0.0, -G)),
                                              floor(2, restitution=kr))
    t_fall = math.sqrt(2 * h0 / G)
    nsteps = int(1.9 * t_fall / dt)  # past the first bounce, before the second
    ys = np.empty(nsteps)
    vs = np.empty(nsteps)
    for k in range(nsteps):
        ps.step(dt, method)
        ys[k], vs[k] = ps.x[0, 1], ps.v[0, 1]
    assert ys.min() >= 0.0  # never below the floor
    up = np.flatnonzero(vs > 0)
    assert up.size, "it never bounced"
    apex = ys[up[0]:].max()
    # the impact is detected up to one step late and the particle is put back on the surface,
    # so the impact speed (and the apex) is off by up to ~ v_impact dt / h0 relative, twice over
    # (the fall and the rise sampled at steps): 2.5 * 4.4 m/s * 1e-4 s / 1 m ~ 1.1e-3
    tol = 2.5 * math.sqrt(2 * G * h0) * dt / h0
    assert apex / h0 == pytest.approx(kr**2, rel=tol)


@pytest.mark.parametrize("method", swept(FRICTION_METHODS))
@pytest.mark.parametrize("d", DIMS)
def test_resting_contact_neither_sinks_nor_jitters(method: str, d: int) -> None:
    x0 = np.zeros((2, d))
    x0[1, 0] = 0.7
    ps = sim.ParticleSystem(x0, m=[1.0, 3.0]).add(sim.Gravity(down(d)),
                                                   floor(d, restitution=0.5, friction=0.3))
    y0 = ps.get_state()
    # the contact force, not only the collision pass after each step, holds them: with gravity
    # cancelled every stage sees zero acceleration
    np.testing.assert_array_equal(ps.deriv(), 0.0)
    for _ in range(1000):
        ps.step(0.01, method)
    np.testing.assert_array_equal(ps.get_state(), y0)


@pytest.mark.parametrize("method", swept())
def test_bounce_settles_into_resting_contact(method: str) -> None:
    """A dropped ball's bounces shrink by k_r each time; once a rebound is slower than what
    gravity builds up in one step it cannot leave the surface, and must settle exactly at rest
    (Plane: "slower rebounds are set to zero so bounces settle")."""
    ps = sim.ParticleSystem([[0.0, 0.1]]).add(sim.Gravity((0.0, -G)),
                                              floor(2, restitution=0.5))
    ps.run(5.0, 0.01, method)  # the bounces die out after ~0.6 s
    np.testing.assert_array_equal(ps.get_state(), [0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("method", swept(FRICTION_METHODS))
def test_dropped_sliding_particle_feels_friction(method: str) -> None:
    """Dropped onto a floor with friction while moving sideways, it must come to rest: once
    the bounces die out it is in resting contact and friction stops it."""
    ps = sim.ParticleSystem([[0.0, 0.05]], [[0.5, 0.0]]).add(
        sim.Gravity((0.0, -G)), floor(2, restitution=0.5, friction=0.5))
    ps.run(3.0, 0.01, method)
    # without friction it would be at x = 1.5; mu g = 4.9 m/s^2 stops it within ~0.3 m
    assert ps.x[0, 0] < 0.4
    np.testing.assert_array_equal(ps.v[0], 0.0)


@pytest.mark.parametrize("method", swept(FRICTION_METHODS))
@pytest.mark.parametrize("d", DIMS)
def test_sliding_friction_slows_and_stops(method: str, d: int) -> None:
    mu, v0, dt = 0.5, 2.0, 0.005
    e = np.zeros(d)
    e[0] = 1.0
    if d == 3:
        e = np.array([0.6, 0.8, 0.0])
    ps = sim.ParticleSystem(np.zeros((1, d)), [v0 * e]).add(
        sim.Gravity(down(d)), floor(d, friction=mu, restitution=0.5))
    speeds = []
    for _ in range(200):  # 1 s; it stops at v0 / (mu g) = 0.41 s
        ps.step(dt, method)
        speeds.append(ps.v[0] @ e)
        # it stays on the floor, sliding along e
        assert ps.x[0, -1] == 0.0
        np.testing.assert_allclose(ps.v[0] - (ps.v[0] @ e) * e, 0.0, atol=1e-14)  # round-off
    s = np.array(speeds)
    assert (np.diff(s) <= 0).all(), "friction accelerated the particle"
    assert s.min() >= 0.0, "friction reversed the motion"
    stop = v0**2 / (2 * mu * G)
    # the stopping distance is off by at most the travel of one step (v0 dt = 0.01 m): the
    # velocity's decrease is exact (constant deceleration), only where within the final step the
    # particle stops is quantised
    assert ps.x[0] @ e == pytest.approx(stop, abs=v0 * dt)
    np.testing.assert_array_equal(ps.v[0], 0.0)  # stopped exactly, not creeping


@pytest.mark.parametrize("method", sorted(EXPLICIT_ORDERS))
@pytest.mark.parametrize("mu", [0.3, 0.7])
def test_incline_static_and_kinetic_friction(method: str, mu: float) -> None:
    """On a 30 degree incline a particle at rest stays (mu > tan 30 = 0.577) or slides down
    with a = g (sin - mu cos)."""
    th = math.radians(30.0)
    n = np.array([-math.sin(th), math.cos(th)])
    ps = sim.ParticleSystem([[0.0, 0.0]]).add(sim.Gravity((0.0, -G)),
                                              sim.Plane((0.0, 0.0), n, friction=mu))
    ps.run(1.0, 0.001, method)
    a = G * (math.sin(th) - mu * math.cos(th))
    if a <= 0:
        np.testing.assert_array_equal(ps.get_state(), 0.0)
    else:
        tangent = np.array([-math.cos(th), -math.sin(th)])
        # displacement 0.5 a t^2; first-order methods are off by ~ v dt = 2.4e-3 m
        assert ps.x[0] @ tangent == pytest.approx(0.5 * a, abs=3e-3)
        assert ps.x[0] @ n == pytest.approx(0.0, abs=1e-9)  # stays on the plane


@pytest.mark.parametrize("method", swept(FRICTION_METHODS))
def test_box_3d_keeps_particles_inside(method: str) -> None:
    rng = np.random.default_rng(4)
    lo, hi = np.array([-1.0, 0.0, -0.5]), np.array([1.0, 2.0, 0.5])
    x = rng.uniform(lo + 0.05, hi - 0.05, size=(30, 3))
    v = rng.normal(scale=20.0, size=(30, 3))
    ps = sim.ParticleSystem(x, v).add(sim.Gravity((0.0, 0.0, -G)),
                                      sim.box(lo, hi, restitution=0.9, friction=0.2))
    for _ in range(300):
        ps.step(0.01, method)
        assert (ps.x >= lo).all() and (ps.x <= hi).all()
    # it did bounce around: the particles are spread over the box, not stuck in a corner
    assert np.ptp(ps.x[:, 0]) > 0.5


@pytest.mark.parametrize("method", swept())
@pytest.mark.parametrize("d", DIMS)
def test_fast_particle_does_not_tunnel(method: str, d: int) -> None:
    """v dt = 10 m >> eps = 1e-6 m: the particle jumps far behind the floor in one step and must
    be put back on the free side and reflected."""
    v0 = np.zeros(d)
    v0[-1] = -1000.0
    x0 = np.zeros(d)
    x0[-1] = 0.5
    ps = sim.ParticleSystem([x0], [v0]).add(floor(d, restitution=1.0, eps=1e-6))
    ps.step(0.01, method)
    assert ps.x[0, -1] >= 0.0
    assert ps.v[0, -1] == pytest.approx(1000.0)  # reflected, k_r = 1
    for _ in range(20):
        ps.step(0.01, method)
        assert ps.x[0, -1] >= 0.0


def test_yoshida4_refuses_friction() -> None:
    """Its middle Verlet step runs backwards in time, where Coulomb friction would speed a
    sliding particle up: a system or batch with friction refuses it, naming friction, and
    keeps its state; with the friction set to 0 it runs."""
    ps = sim.ParticleSystem([[0.0, 0.0]], [[2.0, 0.0]]).add(
        sim.Gravity((0.0, -G)), floor(2, friction=0.5))
    before = ps.get_state()
    with pytest.raises(ValueError, match=r"yoshida4.*friction"):
        ps.run(0.1, 0.01, "yoshida4")
    np.testing.assert_array_equal(ps.get_state(), before)
    batch = sim.BatchSystem(ps, 2)
    with pytest.raises(ValueError, match=r"yoshida4.*friction"):
        batch.advance(0.01, 1, "yoshida4")
    ps.set_planes(friction=0.0)
    ps.run(0.1, 0.01, "yoshida4")
    assert ps.v[0, 0] == pytest.approx(2.0, abs=1e-12)  # frictionless: it slides on
