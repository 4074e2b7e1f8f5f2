"""The accuracy report's baselines: the hand-written right-hand sides are ``ps.deriv``, the
solvers reach the closed forms, and the report shows them (or says why CyRK is missing)."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.bench import accuracy as acc
from sim.bench import peers

TINY = acc.Settings(budget=0.0, min_repeats=1, max_repeats=1, long_run=0.1,
                    rtols=(1e-4, 1e-7), scipy_cap=0.5)
# position noise (m) small against each problem's spring lengths, so no spring comes near zero
POSITION_NOISE = {"1": 0.2, "2": 0.5, "3": 0.5, "4": 0.2, "5": 0.01}


def _problem(key: str) -> acc.Problem:
    return next(p for p in acc.problems() if p.key == key)


def _random_states(prob: acc.Problem, k: int = 4) -> np.ndarray:
    """``k`` states (k, state_dim) near the initial one: positions moved by POSITION_NOISE,
    velocities N(0, 1 m/s), pinned particles' too (their derivative must still match)."""
    y0 = prob.build().get_state()
    rng = np.random.default_rng(int(prob.key))
    Y = np.tile(y0, (k, 1)).reshape(k, -1, 2, 2)
    Y[:, :, 0] += rng.normal(0.0, POSITION_NOISE[prob.key], Y[:, :, 0].shape)
    Y[:, :, 1] = rng.normal(0.0, 1.0, Y[:, :, 1].shape)
    return Y.reshape(k, -1)


def _assert_is_ps_deriv(prob: acc.Problem, rhs: object) -> None:
    ps = prob.build()
    for i, y in enumerate(_random_states(prob)):
        t = 0.37 * i
        ref = ps.deriv(y, t)
        got = rhs(prob, y, t)  # type: ignore[operator]
        assert got.shape == ref.shape and np.isfinite(got).all()
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    assert np.abs(ref).max() > 0.1  # the states exercise the forces


@pytest.mark.parametrize("key", ["1", "2", "3", "4", "5"])
def test_numpy_rhs_is_ps_deriv(key: str) -> None:
    _assert_is_ps_deriv(_problem(key), peers.numpy_deriv)


@pytest.mark.parametrize("key", ["1", "2", "3", "4", "5"])
def test_cfunc_rhs_is_ps_deriv(key: str) -> None:
    """The compiled cfunc, called through ctypes with the args CyRK would pass."""
    _assert_is_ps_deriv(_problem(key), peers.cfunc_deriv)


def test_peer_numbers_are_the_problems() -> None:
    """One definition: the peers' parameters are the builders' constants."""
    assert peers.PEERS["1"].numpy_params == (acc.SPRING_KS, acc.SPRING_KD, acc.SPRING_REST,
                                             acc.SPRING_MASS)
    assert peers.PEERS["5"].cfunc_params[0] == acc.HANG_N == _problem("5").build().n
    assert peers.PEERS["4"].cfunc_params[0] == acc.FREE_CHAIN_N == _problem("4").build().n
    assert peers.PEERS["5"].cfunc_params[-1] == 1.0 and peers.PEERS["4"].cfunc_params[-1] == 0.0


@pytest.mark.parametrize("key", ["1", "2", "3"])
def test_lean_scipy_reaches_the_closed_form(key: str) -> None:
    prob = _problem(key)
    Y = peers.lean_scipy_solve(prob, "DOP853", 1e-10)
    assert acc.state_error(Y[-1], prob.answer()) < 1e-7
    loose = peers.lean_scipy_solve(prob, "RK45", 1e-4)
    assert acc.state_error(loose[-1], prob.answer()) > 1e-7  # the check can fail


@pytest.mark.parametrize("key", ["1", pytest.param("2", marks=pytest.mark.slow),
                                 pytest.param("3", marks=pytest.mark.slow)])
def test_cyrk_reaches_the_closed_form(key: str) -> None:
    pytest.importorskip("CyRK")
    prob = _problem(key)
    Y = peers.cyrk_solve(prob, "DOP853", 1e-10)
    assert Y.shape == (1, prob.build().state_dim)
    assert acc.state_error(Y[-1], prob.answer()) < 1e-7
    loose = peers.cyrk_solve(prob, "RK45", 1e-4)
    assert acc.state_error(loose[-1], prob.answer()) > 1e-7


@pytest.mark.slow  # each of CyRK's methods compiles in its solver on first use
def test_every_cyrk_method_runs_and_converges() -> None:
    """The method list is what CyRK accepts: each converges on problem 1, tighter with rtol."""
    pytest.importorskip("CyRK")
    prob = _problem("1")
    for method in peers.cyrk_methods():
        errors = [acc.state_error(peers.cyrk_solve(prob, method, rtol)[-1], prob.answer())
                  for rtol in (1e-4, 1e-8)]
        assert errors[1] < 1e-4 and errors[1] < errors[0] / 10, (method, errors)
    with pytest.raises(Exception, match="Unknown"):
        peers.cyrk_solve(prob, "Euler", 1e-4)


def test_energy_problem_is_sampled_at_the_sample_times() -> None:
    """Problem 4: states at accuracy.sample_times (the first the initial state), so the energy
    error covers the trajectory; the two DOP853s agree on it until the chain's chaos (their
    difference grows ~1e4x in 4 s) takes over."""
    pytest.importorskip("CyRK")
    prob = _problem("4")
    n_samples = acc.sample_times(prob).size
    Yc = peers.cyrk_solve(prob, "DOP853", 1e-8)
    Ys = peers.lean_scipy_solve(prob, "DOP853", 1e-8)
    assert Yc.shape == Ys.shape == (n_samples, prob.build().state_dim)
    np.testing.assert_allclose(Yc[0], prob.build().get_state(), rtol=1e-15)
    assert acc.solution_error(prob, Yc) < 1e-4
    assert acc.solution_error(prob, Ys) < 1e-4
    early = round(2.0 / prob.sample)  # t = 2 s
    assert acc.state_error(Yc[early], Ys[early]) < 1e-9


def test_measure_points_have_the_new_kinds() -> None:
    prob = _problem("3")
    lean = peers.sweep_lean_scipy(prob, "DOP853", TINY)
    assert [p.kind for p in lean] == ["scipy-lean"] * 2
    assert all(p.status == "ok" and p.time > 0 for p in lean)
    assert lean[1].error < lean[0].error
    assert acc.measure_scipy(prob, "DOP853", 1e-6, TINY).kind == "scipy-psderiv"
    if peers.cyrk_missing() is None:
        pt = peers.measure_cyrk(prob, "Vern7", 1e-7, TINY)
        assert pt.kind == "cyrk" and pt.family == "CyRK, cfunc RHS" and pt.error < 1e-6


def test_quick_table_prints_the_baselines(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert acc.main(["--quick", "--problems", "3", "--methods", "rk4,rk45", "--no-png",
                     "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    header = next(line for line in printed.splitlines() if line.startswith("| error target"))
    for column in ("best project method", "best CyRK method", "CyRK / project",
                   "best lean scipy method", "lean scipy / project",
                   "best scipy, ps.deriv RHS", "ps.deriv / project"):
        assert column in header
    assert len(header.split("|")) == 14
    row = next(line for line in printed.splitlines() if line.startswith("| 1e-06 |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1].split()[0] in ("rk4", "rk45")
    with (tmp_path / "accuracy.csv").open() as fh:
        kinds = {r["kind"] for r in csv.DictReader(fh)}
    assert {"scipy-lean", "scipy-psderiv"} <= kinds and "scipy" not in kinds
    assert cells[6].split()[0] in acc.SCIPY_METHODS and cells[8].endswith("x")
    if peers.cyrk_missing() is None:
        assert "cyrk" in kinds and cells[3].split()[0] in peers.CYRK_METHODS
        assert cells[5].endswith("x")
        assert "CyRK 0." in printed.splitlines()[1]
    else:
        assert "CyRK series skipped" in printed


def test_missing_cyrk_is_skipped_with_the_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "CyRK", None)  # import CyRK now raises ImportError
    assert "not importable" in str(peers.cyrk_missing())
    assert peers.cyrk_label() == "CyRK not installed"
    prob = _problem("3")
    logged: list[str] = []
    pts = acc.run_problem(prob, TINY, logged.append, methods=["rk4"], baselines=("cyrk",))
    assert {p.kind for p in pts} == {"sim"}
    assert any("CyRK series skipped" in line and "pip install" in line for line in logged)
    assert "CyRK series skipped" in acc.table(prob, pts)
