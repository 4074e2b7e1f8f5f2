"""The high-order methods: ``dop853`` (adaptive Dormand-Prince 8(5,3)), ``yoshida4`` (Yoshida's
4th-order composition of velocity Verlet) and ``blanes_moan4`` (Blanes & Moan's 4th-order
kick-drift splitting): orders, error control, energy, stability, collisions, batches."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_sim_convergence import cyclotron_error, fitted_order, spring_error

import sim
from sim.bench import accuracy as acc
from sim.stability import COMPOSED, SPLIT, split_map, verlet_map

#: an error control that accepts every step: the adaptive method then steps at dt exactly
NO_CONTROL = {"rtol": 1e30, "atol": 1e30}


def undamped_spring_error(method: str, dt: float, T: float = 1.0, **kw: float) -> float:
    """Phase-space error at T of a unit mass on an undamped spring (ks = 100, rest 1) to an
    anchor, started stretched by 0.5: x = 1 + 0.5 cos(10 t)."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.5, 0.0]], m=[np.inf, 1.0])
    ps.add(sim.DampedSprings([[1, 0]], ks=100.0, kd=0.0, rest=1.0))
    ps.run(T, dt, method, **kw)
    u, du = 0.5 * math.cos(10.0 * T), -5.0 * math.sin(10.0 * T)
    return math.hypot(ps.x[1, 0] - 1.0 - u, (ps.v[1, 0] - du) / 10.0)


def free_chain(n: int = 8, seed: int = 0) -> sim.ParticleSystem:
    """An undamped free chain (ks = 100, m = 1), perturbed: nonlinear, conservative."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 2))
    x[:, 0] = np.arange(n)
    ps = sim.ParticleSystem(x + rng.normal(0.0, 0.1, x.shape), rng.normal(0.0, 0.3, x.shape))
    return ps.add(sim.DampedSprings([(i, i + 1) for i in range(n - 1)], 100.0, 0.0, 1.0))


def energy_deviation(method: str, dt: float, seconds: int) -> float:
    """The free chain's largest relative energy error |E - E0| / E0, sampled every second over
    ``seconds`` s of ``method`` at ``dt``; asserts that it does not drift (the last quarter's
    largest deviation is within twice the first quarter's)."""
    ps = free_chain()
    e0 = sim.total_energy(ps)
    dev = []
    for _ in range(seconds):
        ps.run(1.0, dt, method)
        dev.append(abs(sim.total_energy(ps) - e0) / e0)
    d = np.array(dev)
    quarter = seconds // 4
    assert d[-quarter:].max() < 2.0 * d[:quarter].max() + 1e-12, (method, dt)  # no drift
    return float(d.max())


# -- dop853 --------------------------------------------------------------------------------------

def test_dop853_is_eighth_order_at_fixed_steps() -> None:
    """With every step accepted it steps at dt: the error falls as dt^8 (damped spring)."""
    dts = [1 / 10, 1 / 14, 1 / 20, 1 / 28, 1 / 40]
    errors = []
    for dt in dts:
        ps = sim.ParticleSystem([[0.0, 0.0], [1.5, 0.0]], m=[np.inf, 1.0])
        ps.add(sim.DampedSprings([[1, 0]], ks=100.0, kd=0.5, rest=1.0))
        ps.run(1.0, dt, "dop853", **NO_CONTROL)
        assert ps.last_run_stats["rejected"] == 0
        assert ps.last_run_stats["accepted"] == round(1.0 / dt)
        errors.append(acc.state_error(ps.get_state(), acc._spring_anchor_exact(1.0)))
    assert fitted_order(errors, dts) == pytest.approx(8.0, abs=0.3)
    assert min(errors) > 1e-13  # the sweep stays above round-off


@pytest.mark.parametrize(("method", "order", "dts"), [
    ("rk45", 5, [1 / 40, 1 / 56, 1 / 80, 1 / 113]),
    ("dop853", 8, [1 / 20, 1 / 28, 1 / 40]),
])
def test_adaptive_methods_have_their_order_at_fixed_steps(method: str, order: int,
                                                          dts: list[float]) -> None:
    """Every step accepted, on the undamped spring: rk45's 5th and dop853's 8th order."""
    errors = [undamped_spring_error(method, dt, **NO_CONTROL) for dt in dts]
    assert fitted_order(errors, dts) == pytest.approx(order, abs=0.2)


def test_dop853_order_on_velocity_dependent_force() -> None:
    """The magnetic force depends on v: dop853 keeps its order there too (cyclotron)."""
    dts = [1 / 8, 1 / 11, 1 / 16, 1 / 22]
    errors = []
    for dt in dts:
        ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]]).add(sim.MagneticField(4.0, 1.0))
        ps.run(1.0, dt, "dop853", **NO_CONTROL)
        exact = np.array([0.25 * math.sin(4.0), -0.25 * (1.0 - math.cos(4.0))])
        errors.append(float(np.linalg.norm(ps.x[0] - exact)))
    assert fitted_order(errors, dts) == pytest.approx(8.0, abs=0.4)


@pytest.mark.parametrize("key", ["1", "2", "3"])
def test_dop853_meets_tolerance_with_fewer_steps_than_rk45(key: str) -> None:
    """On the accuracy report's closed-form problems the error follows rtol, and at a tight
    tolerance dop853 takes several times fewer steps than rk45."""
    prob = next(p for p in acc.problems() if p.key == key)
    steps = {}
    for method in ("rk45", "dop853"):
        ps = prob.build()
        ps.run(prob.T, prob.T, method, rtol=1e-10, atol=1e-10 * prob.atol_scale)
        assert acc.state_error(ps.get_state(), prob.answer()) < 1e-8
        steps[method] = ps.last_run_stats["accepted"]
    assert steps["dop853"] * 3 < steps["rk45"]


def test_dop853_error_estimate_controls_the_step() -> None:
    """Tighter tolerances give smaller errors and more steps, and the error stays within a
    modest multiple of rtol (the estimate is of the local error per step)."""
    errors, steps = [], []
    for rtol in (1e-5, 1e-8, 1e-11):
        ps = acc._spring_anchor()
        ps.run(10.0, 10.0, "dop853", rtol=rtol, atol=rtol * 1e-3)
        errors.append(acc.state_error(ps.get_state(), acc._spring_anchor_exact(10.0)))
        steps.append(ps.last_run_stats["accepted"])
        assert errors[-1] < 100 * rtol
    assert errors[0] > errors[1] > errors[2]
    assert steps[0] < steps[1] < steps[2]


def test_dop853_energy_on_free_chain() -> None:
    """A conservative chain over 100 s: at rtol 1e-10 the energy drifts by < 1e-7 of itself."""
    ps = free_chain()
    e0 = sim.total_energy(ps)
    ps.run(100.0, 1.0, "dop853", rtol=1e-10, atol=1e-13)
    assert abs(sim.total_energy(ps) - e0) < 1e-7 * e0


def test_dop853_bounces_at_step_boundaries() -> None:
    """A ball dropped on a floor with restitution 0.5: collisions apply at accepted steps, so
    it bounces (never below the floor, the rebound's peak ~ e^2 of the drop's height)."""
    ps = sim.ParticleSystem([[0.0, 1.0]]).add(sim.Gravity((0.0, -9.81)))
    ps.add(sim.Plane((0.0, 0.0), (0.0, 1.0), restitution=0.5))
    heights = []
    for _ in range(120):
        ps.run(0.01, 0.01, "dop853", rtol=1e-8, atol=1e-10)
        heights.append(ps.x[0, 1])
    h = np.array(heights)
    assert h.min() >= 0.0 and np.isfinite(ps.get_state()).all()
    first = int(np.argmax(np.diff(h) > 0))  # the first step that goes up: the bounce
    peak = h[first:].max()
    assert 0.15 < peak < 0.35, peak  # e^2 = 0.25 of the 1 m drop


def test_dop853_diverges_loudly_not_with_nan() -> None:
    """A force that overflows: DivergenceError naming the method, state left finite."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]]).add(
        sim.DampedSprings([[0, 1]], ks=1e300, kd=0.0, rest=0.5))
    with pytest.raises(sim.DivergenceError, match="dop853"):
        ps.run(1.0, 0.1, "dop853", max_steps=1000)
    assert np.isfinite(ps.get_state()).all()


def test_batches_refuse_adaptive_methods() -> None:
    batch = sim.BatchSystem(acc._spring_anchor(), 2)
    with pytest.raises(ValueError, match="dop853"):
        batch.advance(1e-3, 1, "dop853")


# -- yoshida4 ------------------------------------------------------------------------------------

def test_yoshida_coefficients() -> None:
    w1, w0, w2 = COMPOSED["yoshida4"]
    assert w1 == w2 and w1 + w0 + w2 == pytest.approx(1.0, abs=1e-15)
    assert 2 * w1**3 + w0**3 == pytest.approx(0.0, abs=1e-14)  # kills the h^3 error term


def test_yoshida4_is_fourth_order_on_conservative_forces() -> None:
    dts = [2e-2 / 2**k for k in range(4)]
    errors = [undamped_spring_error("yoshida4", dt) for dt in dts]
    assert fitted_order(errors, dts) == pytest.approx(4.0, abs=0.3)
    # on a nonlinear chain too, against a fine rk4 reference
    ref = free_chain()
    ref.run(1.0, 1e-4, "rk4")
    errs = []
    for dt in (0.04, 0.02, 0.01):
        ps = free_chain()
        ps.run(1.0, dt, "yoshida4")
        errs.append(acc.state_error(ps.get_state(), ref.get_state()))
    assert fitted_order(errs, [0.04, 0.02, 0.01]) == pytest.approx(4.0, abs=0.3)


def test_yoshida4_is_third_order_where_forces_depend_on_velocity() -> None:
    """Documented: its Verlet steps give a velocity-dependent force the predicted velocity, so
    they are not symmetric and the composition gains one order, not two."""
    dts = [2e-2 / 2**k for k in range(4)]
    damped = [spring_error("yoshida4", dt) for dt in dts]
    assert fitted_order(damped, dts) == pytest.approx(3.0, abs=0.3)
    cyc = [cyclotron_error("yoshida4", dt) for dt in [1e-2 / 2**k for k in range(4)]]
    assert fitted_order(cyc, [1e-2 / 2**k for k in range(4)]) == pytest.approx(3.0, abs=0.3)


def test_yoshida4_energy_bounded_on_free_chain_and_beats_verlet() -> None:
    """Symplectic: the energy error oscillates without drift over 200 s, and at the same cost
    (yoshida4 at 3 dt: three Verlet steps a step) it is far smaller than Verlet's once the step
    resolves the fastest mode (w dt = 0.05 for Verlet; at w dt = 0.2 the two are alike)."""
    errs = {m: energy_deviation(m, dt, 200) for m, dt in (("verlet", 0.0025),
                                                          ("yoshida4", 0.0075))}
    assert errs["yoshida4"] < 0.1 * errs["verlet"], errs


def test_yoshida4_stability_model_matches_the_kernel() -> None:
    """The stability model's Verlet map is the kernel's step on a linear spring, and the bound
    on an undamped spring is h omega = 1.5734 (Yoshida's triple jump)."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.3, 0.0]], [[0.0, 0.0], [0.4, 0.0]], [np.inf, 1.0])
    ps.add(sim.DampedSprings([[0, 1]], ks=100.0, kd=3.0, rest=1.0))
    ps.step(0.01, "verlet")
    M = verlet_map(np.array([0.01]), np.array([10.0]), np.array([3.0]))[0]
    np.testing.assert_allclose([ps.x[1, 0] - 1.0, ps.v[1, 0]], M @ [0.3, 0.4], rtol=1e-12)
    spring = sim.ParticleSystem([[0.0, 0.0], [1.5, 0.0]], m=[np.inf, 1.0])
    spring.add(sim.DampedSprings([[1, 0]], ks=100.0, kd=0.0, rest=1.0))
    assert spring.stable_dt("yoshida4") * 10.0 == pytest.approx(1.5734, abs=1e-3)


def test_yoshida4_in_a_batch_is_bitwise_a_single_system() -> None:
    systems = [free_chain(seed=s) for s in range(3)]
    batch = sim.BatchSystem(free_chain(), 3)
    for b, ps in enumerate(systems):
        batch.Y[b] = ps.state_view
    batch.advance(0.01, 50, "yoshida4")
    for b, ps in enumerate(systems):
        ps.run(0.5, 0.01, "yoshida4")
        np.testing.assert_array_equal(batch.x[b], ps.x)


# -- blanes_moan4 --------------------------------------------------------------------------------

def test_blanes_moan_coefficients() -> None:
    kicks, drifts = SPLIT["blanes_moan4"]
    assert sum(kicks) == pytest.approx(1.0, abs=1e-15)
    assert sum(drifts) == pytest.approx(1.0, abs=1e-15)
    assert kicks == kicks[::-1] and drifts == drifts[::-1]  # palindromic: time-symmetric


def test_blanes_moan4_is_fourth_order_with_a_small_error_constant() -> None:
    """4th order on conservative forces, with an error some 4,000x below yoshida4's at the
    same dt (undamped spring) and 16x a halving on the nonlinear chain."""
    dts = [2e-2 / 2**k for k in range(4)]
    errors = [undamped_spring_error("blanes_moan4", dt) for dt in dts]
    assert fitted_order(errors, dts) == pytest.approx(4.0, abs=0.3)
    assert errors[0] < 1e-3 * undamped_spring_error("yoshida4", dts[0])
    ref = free_chain()
    ref.run(1.0, 1e-4, "rk4")
    errs = []
    for dt in (0.04, 0.02, 0.01):
        ps = free_chain()
        ps.run(1.0, dt, "blanes_moan4")
        errs.append(acc.state_error(ps.get_state(), ref.get_state()))
    assert fitted_order(errs, [0.04, 0.02, 0.01]) == pytest.approx(4.0, abs=0.3)


def test_blanes_moan4_is_first_order_where_forces_depend_on_velocity() -> None:
    """Documented: its kicks take a velocity-dependent force explicitly, at the velocity of
    the moment, and are not symmetric in v: drag, spring damping and magnetic forces make it
    first order (yoshida4 keeps third)."""
    dts = [2e-2 / 2**k for k in range(4)]
    damped = [spring_error("blanes_moan4", dt) for dt in dts]
    assert fitted_order(damped, dts) == pytest.approx(1.0, abs=0.2)
    cyc = [cyclotron_error("blanes_moan4", dt) for dt in [1e-2 / 2**k for k in range(4)]]
    assert fitted_order(cyc, [1e-2 / 2**k for k in range(4)]) == pytest.approx(1.0, abs=0.2)


def test_blanes_moan4_energy_bounded_and_beats_yoshida4_at_equal_cost() -> None:
    """Over 100 s of the free chain the energy error stays bounded (no drift), and at equal
    cost (7 force evaluations a step against yoshida4's 6) it is 100x smaller."""
    errs = {m: energy_deviation(m, dt, 100) for m, dt in (("yoshida4", 0.0075),
                                                          ("blanes_moan4", 0.0075 * 7 / 6))}
    assert errs["blanes_moan4"] < 0.01 * errs["yoshida4"], errs


def test_blanes_moan4_stability_model_matches_the_kernel() -> None:
    """The stability model's kick-drift map is the kernel's step on a damped linear spring,
    and the bound on an undamped spring is h omega = 5.03."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.3, 0.0]], [[0.0, 0.0], [0.4, 0.0]], [np.inf, 1.0])
    ps.add(sim.DampedSprings([[0, 1]], ks=100.0, kd=3.0, rest=1.0))
    ps.step(0.01, "blanes_moan4")
    M = split_map(*SPLIT["blanes_moan4"], np.array([0.01]), np.array([10.0]),
                  np.array([3.0]))[0]
    np.testing.assert_allclose([ps.x[1, 0] - 1.0, ps.v[1, 0]], M @ [0.3, 0.4], rtol=1e-12)
    spring = sim.ParticleSystem([[0.0, 0.0], [1.5, 0.0]], m=[np.inf, 1.0])
    spring.add(sim.DampedSprings([[1, 0]], ks=100.0, kd=0.0, rest=1.0))
    bound = spring.stable_dt("blanes_moan4")
    assert bound * 10.0 == pytest.approx(5.027, abs=2e-3)
    spring.run(20.0, 0.97 * bound, "blanes_moan4")
    with pytest.raises(sim.DivergenceError):
        spring.run(50.0, 1.03 * bound, "blanes_moan4")
