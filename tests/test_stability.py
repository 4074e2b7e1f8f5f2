"""Stiff and extreme cases: implicit Euler, rk45, stable-dt estimates and the stability suite."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DEFAULT_METHODS, HIGH_ORDER

import sim
from sim.bench import stability as suite

EXPLICIT = ("euler", "symplectic_euler", "midpoint", "rk4", "verlet", "yoshida4", "blanes_moan4")
#: derivative evaluations per attempted step of each adaptive method (FSAL: one more at start)
STAGE_EVALS = {"rk45": 6, "dop853": 12}
STIFF_CASES = [c for c in suite.cases(quick=False)
               if c.name.startswith(("stiff spring", "huge dt", "mass ratio"))]


def spring(ks: float, kd: float = 0.0, m: float = 1.0) -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], m=[np.inf, m])
    ps.add(sim.DampedSprings([(0, 1)], ks=ks, kd=kd, rest=0.9))
    return ps


@pytest.mark.parametrize("case", STIFF_CASES, ids=lambda c: c.name)
def test_implicit_euler_bounded_and_never_gains_energy(case: suite.Case) -> None:
    ps = case.build()
    e0 = sim.total_energy(ps)
    energies = []
    for _ in range(20):
        ps.run(case.duration / 20, max(case.dt, 1e-2), "implicit_euler")
        energies.append(sim.total_energy(ps))
    assert np.isfinite(ps.get_state()).all()
    # backward Euler only dissipates: energy is non-increasing (to round-off) at every check
    scale = 1e-9 * max(1.0, abs(e0))
    assert energies[0] <= e0 + scale
    assert np.all(np.diff(energies) <= scale)


def test_hanging_stiff_chain_settles_to_static_sag() -> None:
    ps = suite.hanging_chain()
    ps.run(20.0, 1e-2, "implicit_euler")
    sag = suite.chain_static_sag()
    stretch = sag[0] - sag[-1] - 0.1 * 31  # total spring extension, 4.9 mm
    err = np.max(np.abs(ps.x[:, 1] - sag))
    assert err < 0.01 * stretch
    assert np.abs(ps.v).max() < 1e-6


def test_hanging_chain_3d_and_pinned_top_stays() -> None:
    ps = suite.hanging_chain(n=8, d=3)
    ps.run(5.0, 1e-2, "implicit_euler")
    assert np.array_equal(ps.x[0], [0.0, 0.0, 0.0])
    assert np.all(np.diff(ps.x[:, 1]) < 0)


def test_implicit_euler_coincident_particles_finite() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    ps.add(sim.DampedSprings([(0, 1), (1, 2)], ks=1e6, kd=1.0, rest=[0.5, 0.0]))
    ps.run(1.0, 1e-2, "implicit_euler")
    assert np.isfinite(ps.get_state()).all()


def test_implicit_euler_first_order_on_damped_spring() -> None:
    """Backward Euler converges at order 1 to the under-damped closed form."""
    ks, kd, m, x0 = 100.0, 0.5, 1.0, 0.1
    w0 = math.sqrt(ks / m)
    zeta = kd / (2 * math.sqrt(ks * m))
    wd = w0 * math.sqrt(1 - zeta ** 2)
    t_end = 1.0

    def exact(t: float) -> float:
        return x0 * math.exp(-zeta * w0 * t) * (math.cos(wd * t)
                                                + zeta * w0 / wd * math.sin(wd * t))

    errs = []
    dts = [2e-3, 1e-3, 5e-4]
    for dt in dts:
        ps = spring(ks, kd, m)
        ps.x = [[0.0, 0.0], [0.9 + x0, 0.0]]
        ps.run(t_end, dt, "implicit_euler")
        errs.append(abs(ps.x[1, 0] - 0.9 - exact(t_end)))
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert order == pytest.approx(1.0, abs=0.15)


def _observed_threshold(method: str, ks: float, kd: float) -> float:
    """Largest dt at which the spring stays bounded over 2,000 steps (log bisection)."""
    def bounded(dt: float) -> bool:
        ps = spring(ks, kd)
        try:
            ps.run(2000 * dt, dt, method)
        except sim.DivergenceError:
            return False
        return bool(np.abs(ps.x[1, 0] - 0.9) <= 10 * 0.1 + 1e-12)

    lo, hi = 1e-5, 1.0
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if bounded(mid) else (lo, mid)
    return lo


@pytest.mark.parametrize("method", EXPLICIT)
@pytest.mark.parametrize("kd", [0.0, 2.0])
def test_stable_dt_within_factor_two_of_observed(method: str, kd: float) -> None:
    ks = 100.0
    est = spring(ks, kd).stable_dt(method)
    if est == 0.0:
        # documented as unstable at any dt: energy grows even at a tiny step
        assert kd == 0.0 and method in ("euler", "midpoint")
        ps = spring(ks, kd)
        ps.x = [[0.0, 0.0], [1.0, 0.0]]
        e0 = sim.total_energy(ps)
        ps.run(5.0, 1e-3, method)
        assert sim.total_energy(ps) > e0
        return
    observed = _observed_threshold(method, ks, kd)
    assert 0.5 <= observed / est <= 2.0


@pytest.mark.parametrize("method", EXPLICIT)
def test_explicit_within_bound_is_stable_beyond_raises(method: str) -> None:
    ps = spring(1e4, kd=5.0)
    est = ps.stable_dt(method)
    ps.run(2.0, 0.8 * est, method)
    assert np.abs(ps.x[1, 0] - 0.9) < 1.0
    far = spring(1e4, kd=5.0)
    with pytest.raises(sim.DivergenceError) as info:
        far.run(50.0, 3.0 * est, method)
    assert info.value.bound and "stable step" in str(info.value)
    assert np.isfinite(far.get_state()).all()


def test_substeps_auto_keeps_rk4_stable_on_stiff_spring() -> None:
    ps = spring(1e6)
    ps.x = [[0.0, 0.0], [0.91, 0.0]]
    e0 = sim.total_energy(ps)
    ps.run(1.0, 1e-2, "rk4", substeps="auto")
    assert ps.t == pytest.approx(1.0)
    assert sim.total_energy(ps) <= e0 * (1 + 1e-9)
    with pytest.raises(ValueError, match="unstable on this scene at any dt"):
        spring(1e6).step(1e-2, "euler", substeps="auto")
    with pytest.raises(ValueError, match="substeps"):
        spring(1e6).step(1e-2, "rk4", substeps=0)


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
def test_adaptive_meets_tolerance_and_counts_steps(method: str) -> None:
    """Damped spring to a pinned anchor: error shrinks with rtol; stats are consistent."""
    ks, kd, x0 = 100.0, 0.5, 0.1
    w0 = 10.0
    zeta = kd / 20.0
    wd = w0 * math.sqrt(1 - zeta ** 2)
    exact = x0 * math.exp(-zeta * w0 * 5.0) * (math.cos(wd * 5.0)
                                               + zeta * w0 / wd * math.sin(wd * 5.0))
    errors = []
    for rtol in (1e-4, 1e-7, 1e-10):
        ps = spring(ks, kd)
        ps.x = [[0.0, 0.0], [0.9 + x0, 0.0]]
        ps.run(5.0, 0.5, method, rtol=rtol, atol=rtol * 1e-3)
        assert ps.t == 5.0
        stats = ps.last_run_stats
        # FSAL: the new evaluations of each attempted step plus the first one
        assert stats["nfev"] == STAGE_EVALS[method] * (stats["accepted"] + stats["rejected"]) + 1
        errors.append(abs(ps.x[1, 0] - 0.9 - exact))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-9


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
def test_adaptive_rejects_steps_when_started_too_large(method: str) -> None:
    ps = spring(1e4)
    ps.x = [[0.0, 0.0], [1.0, 0.0]]
    ps.run(0.1, 0.1, method, rtol=1e-8, atol=1e-10)
    assert ps.last_run_stats["rejected"] >= 1


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
def test_adaptive_bad_tolerance(method: str) -> None:
    with pytest.raises(ValueError, match="rtol"):
        spring(1.0).run(1.0, 0.1, method, rtol=0.0)
    with pytest.raises(ValueError, match="atol"):
        spring(1.0).run(1.0, 0.1, method, atol=math.nan)


@pytest.mark.parametrize("methods", [DEFAULT_METHODS,
                                     pytest.param(HIGH_ORDER, marks=pytest.mark.slow)])
def test_suite_never_returns_nan_and_implicit_always_stable(methods: tuple[str, ...]) -> None:
    for case in suite.cases(quick=True):
        for method in methods:
            res = suite.run_case(case, method)
            assert res["outcome"] != "NaN", (case.name, method)
        assert suite.run_case(case, "implicit_euler")["outcome"] == "stable", case.name


def test_report_writes_csv_and_png(tmp_path) -> None:
    methods = ("rk4", "implicit_euler", "rk45")
    assert suite.main(["--quick", "--no-bisect", "--out", str(tmp_path),
                       "--methods", ",".join(methods)]) == 0
    text = (tmp_path / "stability.csv").read_text().splitlines()
    assert text[0].startswith("case,method,dt,outcome")
    assert len(text) == 1 + len(suite.cases(quick=True)) * len(methods)
    assert (tmp_path / "stability.png").stat().st_size > 1000
    with pytest.raises(SystemExit):
        suite.main(["--quick", "--methods", "leapfrog", "--out", str(tmp_path)])


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
def test_adaptive_chained_runs_end_exactly(method: str) -> None:
    """Round-off must not leave a sliver of a step (it used to end in a step-size underflow)."""
    ps = spring(100.0, 1.0)
    ps.set_state(ps.get_state(), t=4.001)
    for duration in (1.0, 0.1, 0.3, 2.0 / 3.0, 1e-3, 1.0):
        t_end = ps.t + duration
        ps.run(duration, 1e-2, method, rtol=1e-8, atol=1e-10)
        assert ps.t == t_end


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
def test_adaptive_step_limit_raises_clear_error(method: str) -> None:
    ps = spring(1e8)  # omega = 1e4: an explicit method needs ~1e4 steps per simulated second
    ps.x = [[0.0, 0.0], [1.0, 0.0]]
    with pytest.raises(sim.DivergenceError, match=f"{method} took its max_steps=100") as info:
        ps.run(10.0, 1e-2, method, max_steps=100)
    assert info.value.bound == "step limit"
    assert 0.0 < ps.t < 10.0 and np.isfinite(ps.get_state()).all()
    with pytest.raises(ValueError, match="max_steps"):
        ps.run(1.0, 1e-2, method, max_steps=0)


def test_report_bisection_agrees_with_estimate() -> None:
    case = next(c for c in suite.cases() if c.name == "stiff spring ks=1e+04")
    for method in ("symplectic_euler", "rk4", "verlet"):
        found = suite.largest_stable_dt(case, method, iters=10)
        assert 0.5 <= found / case.build().stable_dt(method) <= 2.0, method
    assert suite.largest_stable_dt(case, "implicit_euler", iters=4) == 1.0
