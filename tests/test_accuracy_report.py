"""The accuracy report's machinery on tiny sweeps, and the physics it relies on."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.bench import accuracy as acc

TINY = acc.Settings(budget=0.0, min_repeats=1, max_repeats=1, long_run=0.1, ref_log2_dt=13,
                    ref_check_scipy=False)


def _problem(key: str) -> acc.Problem:
    return next(p for p in acc.problems() if p.key == key)


@pytest.mark.parametrize(("method", "order", "dts"), [
    ("euler", 1, (2e-4, 1e-4, 5e-5)),
    ("symplectic_euler", 1, (2e-4, 1e-4, 5e-5)),
    ("midpoint", 2, (2e-3, 1e-3, 5e-4)),
    ("verlet", 2, (2e-3, 1e-3, 5e-4)),
    ("rk4", 4, (1e-2, 5e-3, 2.5e-3)),
])
def test_errors_fall_with_dt_at_the_method_order(method: str, order: int,
                                                 dts: tuple[float, ...]) -> None:
    pts = acc.sweep_fixed(_problem("1"), method, TINY, dts)
    assert all(p.status == "ok" and p.time > 0 for p in pts)
    slopes = np.diff(np.log([p.error for p in pts])) / np.diff(np.log(dts))
    assert np.all(np.abs(slopes - order) < 0.2), slopes


@pytest.mark.parametrize("key", ["1", "2", "3"])
def test_closed_form_solves_the_ode(key: str) -> None:
    """The closed form's time derivative (central differences) is ps.deriv of it."""
    prob = _problem(key)
    exact = prob.exact
    assert exact is not None
    ps = prob.build()
    np.testing.assert_allclose(exact(0.0), ps.get_state(), atol=1e-15)
    for t in (0.3, 0.5 * prob.T, prob.T):
        h = 1e-5
        fd = (exact(t + h) - exact(t - h)) / (2 * h)
        np.testing.assert_allclose(fd, ps.deriv(exact(t), t), atol=1e-7)


@pytest.mark.parametrize("key", ["1", "2", "3"])
def test_scipy_reference_agrees_with_closed_form(key: str) -> None:
    prob = _problem(key)
    _, Y = acc.scipy_solve(prob, "DOP853", 1e-11)
    assert acc.state_error(Y[-1], prob.answer()) < 1e-8
    pt = acc.measure_scipy(prob, "RK45", 1e-6, TINY)
    assert pt.status == "ok" and 1e-9 < pt.error < 1e-3 and pt.time > 0
    assert pt.kind == "scipy-psderiv" and pt.family == "scipy, ps.deriv RHS"


@pytest.mark.parametrize("key", ["4", "5"])
def test_vectorised_energy_is_total_energy(key: str) -> None:
    ps = _problem(key).build()
    ps.run(0.05, 1e-4, "rk4")
    y = ps.get_state()
    assert acc.energies(ps, y[None, :])[0] == pytest.approx(sim.total_energy(ps), rel=1e-12)


def test_symplectic_energy_bounded_rk4_drifts() -> None:
    """Problem 4 at dt = 0.02 s: verlet's energy error does not grow, rk4's does."""
    series = acc.energy_series(_problem("4"), ["verlet", "symplectic_euler", "rk4"], 0.02)
    half = {m: (err[: len(err) // 2].max(), err[len(err) // 2:].max())
            for m, (_, err) in series.items()}
    for m in ("verlet", "symplectic_euler"):
        assert half[m][1] < 1.5 * half[m][0], (m, half[m])
    assert half["rk4"][1] > 1.7 * half["rk4"][0], half["rk4"]
    assert series["rk4"][1][-1] > 2.5 * series["rk4"][1][len(series["rk4"][1]) // 4]


def test_problem5_reference_converges_at_fourth_order() -> None:
    prob = _problem("5")
    conv = acc.reference5(prob, TINY)
    ratios = np.array(conv.diffs[:-1]) / np.array(conv.diffs[1:])
    assert np.all((ratios > 12) & (ratios < 20)), ratios
    assert prob.reference is not None and conv.estimate < 1e-7


def test_best_picks_the_fastest_point_under_target() -> None:
    pts = [acc.Point("1", "a", "sim", dt=0.1, error=1e-4, time=2.0),
           acc.Point("1", "b", "sim", dt=0.1, error=1e-7, time=3.0),
           acc.Point("1", "c", "sim", dt=0.1, error=1e-2, time=0.1),
           acc.Point("1", "RK45", "scipy-psderiv", rtol=1e-6, error=1e-7, time=30.0),
           acc.Point("1", "Vern7", "cyrk", rtol=1e-6, error=1e-7, time=0.75),
           acc.Point("1", "DOP853", "scipy-lean", rtol=1e-4, error=1e-4, time=0.5),
           acc.Point("1", "d", "sim", error=math.nan, status="diverged")]
    best = {t: acc.best(pts, t, ("sim",)) for t in acc.TARGETS}
    assert [None if b is None else b.method for b in best.values()] == ["a", "b", None]
    text = acc.table(_problem("1"), pts)
    assert ("| 1e-06 | b (dt=0.1, err 1.0e-07) | 3.00e+00 | Vern7 (rtol=1e-06, err 1.0e-07) "
            "| 7.50e-01 | 0.25x | none reached it | - | - | RK45 (rtol=1e-06, err 1.0e-07) "
            "| 3.00e+01 | 10x |") in text
    assert "| DOP853 (rtol=1e-04, err 1.0e-04) | 5.00e-01 | 0.25x |" in text   # 1e-3 row
    assert "CyRK / project | best lean scipy method" in text
    assert [acc.ratio_text(r) for r in (0.0123, 0.25, 3.44, 9.6, 123.4)] == [
        "0.012x", "0.25x", "3.4x", "10x", "123x"]


def test_quick_report_writes_csv_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    assert acc.main(["--quick", "--problems", "3", "--baselines", "scipy-psderiv",
                     "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "| 1e-06 |" in printed and "cores" in printed
    with (tmp_path / "accuracy.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == acc.CSV_COLUMNS
    methods = {r["method"] for r in rows}
    assert set(sim.METHODS) | set(acc.SCIPY_METHODS) <= methods
    assert {r["kind"] for r in rows} == {"sim", "sim-adaptive", "scipy-psderiv"}
    fixed = [r for r in rows if r["kind"] == "sim" and r["method"] == "rk4"]
    dts = sorted(float(r["dt_s"]) for r in fixed)
    assert len(dts) >= 6 and dts[-1] / dts[-7] == pytest.approx(10.0, rel=1e-6)
    assert all(float(r["time_median_s"]) > 0 for r in rows if r["status"] == "ok")
    png = tmp_path / "problem3.png"
    assert png.exists() and png.stat().st_size < 200_000
