"""Work-precision report: error against wall time for every integrator, side by side with the
solvers a user would pick instead.

``python -m sim.bench accuracy [--quick] [--out DIR] [--problems 1,2,...] [--methods rk4,...]
[--baselines cyrk,scipy-lean,scipy-psderiv]`` runs five problems with known answers, sweeps every
fixed-step method of ``sim.METHODS`` over dt (6 values per decade, from the largest useful step
down to the round-off floor or a time cap) and every adaptive method of ``sim.ADAPTIVE_METHODS``
over rtol 1e-3 .. 1e-11 (atol = rtol * the problem's atol scale), then the baselines over the
same rtols (``sim.bench.peers``):

- ``cyrk``: ``CyRK.nbsolve2_ivp`` with a hand-written numba cfunc right-hand side, every method
  CyRK offers (skipped, with the reason printed, when CyRK is not installed);
- ``scipy-lean``: ``scipy.integrate.solve_ivp`` (RK45, DOP853, Radau, LSODA) with a hand-written
  NumPy right-hand side;
- ``scipy-psderiv``: ``solve_ivp`` with this project's ``ps.deriv`` as the right-hand side.

It measures the error at the final time (problem 4: the largest relative energy error over the
whole trajectory) and the median wall time (s) of the whole integration after a warm-up run
(numba compilation excluded, construction included: the project's timed call is
``ps = prob.build(); ps.run(...)``). OpenBLAS is limited to one thread, like every solver here.

It prints per problem the fastest measured point of this project and of each baseline at the
error targets 1e-3, 1e-6 and 1e-9 with each baseline's time over the project's, writes
``accuracy.csv`` with every point to ``--out`` and one log-log work-precision PNG per problem
(``--png-dir``, default the same directory).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import sim

if TYPE_CHECKING:
    from matplotlib.axes import Axes

SCIPY_METHODS: tuple[str, ...] = ("RK45", "DOP853", "Radau", "LSODA")
TARGETS: tuple[float, ...] = (1e-3, 1e-6, 1e-9)
CSV_COLUMNS: tuple[str, ...] = (
    "problem", "method", "kind", "dt_s", "rtol", "atol", "error", "time_median_s", "time_min_s",
    "repeats", "status",
)


# -- settings ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """Sweep and timing settings; times in s."""

    per_decade: int = 6          # dt values per decade of the fixed-step sweeps
    max_decades: float = 8.0     # never sweep dt over more than this many decades
    floor: float = 1e-11         # stop refining once the error is below this
    run_cap: float = 1.0         # stop refining once one run takes longer than this (s)
    rtols: tuple[float, ...] = tuple(10.0 ** (-k / 2) for k in range(6, 23))
    scipy_cap: float = 3.0       # stop tightening rtol once one scipy run takes longer (s)
    budget: float = 0.3          # timing budget per point (s): repeats ~ budget / run time
    min_repeats: int = 3
    max_repeats: int = 25
    long_run: float = 1.0        # runs longer than this (s) are timed once after the warm-up
    ref_log2_dt: int = 17        # problem 5 reference: rk4 at dt = 2**-ref_log2_dt s
    ref_check_scipy: bool = True  # also compare the problem-5 reference with DOP853 rtol 1e-13
    reuse_warmup: bool = False   # time long runs by the warm-up run itself (repeats = 0)


FULL = Settings(run_cap=0.5, scipy_cap=2.0, long_run=0.5)
QUICK = Settings(floor=1e-10, run_cap=0.015, rtols=(1e-3, 1e-5, 1e-7, 1e-9), scipy_cap=0.25,
                 budget=0.01, min_repeats=3, max_repeats=5, long_run=0.1, ref_log2_dt=15,
                 ref_check_scipy=False, reuse_warmup=True)


# -- problems ----------------------------------------------------------------------------------
@dataclass
class Problem:
    """A system with a known answer; ``T`` (s) the duration, ``dt_max`` (s) the sweep's start."""

    key: str
    title: str
    T: float
    build: Callable[[], sim.ParticleSystem]
    dt_max: float
    atol_scale: float = 1e-3
    exact: Callable[[float], np.ndarray] | None = None   # closed-form state at time t
    energy: bool = False                                   # measure max |E - E0| / E0
    sample: float = 0.25                                   # energy sampling interval (s)
    reference: np.ndarray | None = None                    # numerical reference state at T
    notes: list[str] = field(default_factory=list)

    def answer(self) -> np.ndarray:
        """The state at ``T``: closed form or the numerical reference."""
        if self.exact is not None:
            return self.exact(self.T)
        if self.reference is None:
            raise RuntimeError(f"{self.key}: the reference has not been computed")
        return self.reference


# The problems' numbers, one definition for the builders below and for the hand-written peers
# of ``sim.bench.peers`` (SI units: m, s, kg, N/m, kg/s, C, T).
SPRING_KS = 100.0          # problem 1: stiffness (N/m)
SPRING_KD = 0.5            # damping (kg/s)
SPRING_REST = 1.0          # rest length (m)
SPRING_MASS = 1.0          # the free end's mass (kg); the anchor at the origin is pinned
SPRING_X0 = 1.5            # the free end's start on the x axis (m), at rest
GYRO_B = 1.0               # problem 2: field out of the plane (T)
GYRO_Q = 1.0               # charge (C)
GYRO_MASS = 1.0            # mass (kg)
G = np.array([0.0, -9.81])  # problem 3 and 5: gravity (m/s^2)
V0 = np.array([10.0, 10.0])  # problem 3: launch velocity (m/s)
K_DRAG = 0.5               # problem 3: linear drag (kg/s)
PROJECTILE_MASS = 1.0      # problem 3: mass (kg)
FREE_CHAIN_N = 16          # problem 4: particles
FREE_CHAIN_SPACING = 1.0   # spacing (m), also the springs' rest length
FREE_CHAIN_MASS = 1.0      # mass of each particle (kg)
FREE_CHAIN_KS = 100.0      # stiffness (N/m), undamped
HANG_N = 32                # problem 5: particles, the first pinned
HANG_SPACING = 0.05        # spacing (m), also the springs' rest length
HANG_MASS = 0.01           # mass of each free particle (kg)
HANG_KS = 1e4              # stiffness (N/m)
HANG_KD = 1.0              # spring damping (kg/s)
HANG_DRAG = 0.01           # linear drag on every particle (kg/s)


def _gyro_rate() -> float:
    """Problem 2's angular rate q B / m (1/s)."""
    return GYRO_Q * GYRO_B / GYRO_MASS


def _spring_anchor() -> sim.ParticleSystem:
    x = np.array([[0.0, 0.0], [SPRING_X0, 0.0]])
    ps = sim.ParticleSystem(x, None, np.array([np.inf, SPRING_MASS]))
    return ps.add(sim.DampedSprings(np.array([[0, 1]]), SPRING_KS, SPRING_KD, SPRING_REST))


def _spring_anchor_exact(t: float) -> np.ndarray:
    """Closed form: u'' = -(ks/m) u - (kd/m) u' for the stretch u = x - rest (m), at rest at t=0."""
    ks, kd, m, u0 = SPRING_KS, SPRING_KD, SPRING_MASS, SPRING_X0 - SPRING_REST
    gam = kd / (2 * m)
    wd = math.sqrt(ks / m - gam**2)
    c, s, e = math.cos(wd * t), math.sin(wd * t), math.exp(-gam * t)
    b = gam * u0 / wd
    u = e * (u0 * c + b * s)
    du = e * (-gam * (u0 * c + b * s) + wd * (-u0 * s + b * c))
    return np.array([0.0, 0.0, 0.0, 0.0, SPRING_REST + u, 0.0, du, 0.0])


def _gyro() -> sim.ParticleSystem:
    ps = sim.ParticleSystem(np.array([[1.0, 0.0]]), np.array([[0.0, -_gyro_rate()]]), GYRO_MASS)
    return ps.add(sim.MagneticField(GYRO_B, GYRO_Q))


def _gyro_exact(t: float) -> np.ndarray:
    """Closed form: the unit circle about the origin, clockwise at w = q B / m (1/s)."""
    w = _gyro_rate()
    c, s = math.cos(w * t), math.sin(w * t)
    return np.array([c, -s, -w * s, -w * c])


def _projectile() -> sim.ParticleSystem:
    ps = sim.ParticleSystem(np.zeros((1, 2)), V0[None, :], PROJECTILE_MASS)
    return ps.add(sim.Gravity(G), sim.ViscousDrag(K_DRAG))


def _projectile_exact(t: float) -> np.ndarray:
    """Closed form of m v' = m g - k v: v = vt + (v0 - vt) e^(-k t / m), vt = m g / k."""
    m = PROJECTILE_MASS
    vt = m * G / K_DRAG
    e = math.exp(-K_DRAG * t / m)
    x = vt * t + (V0 - vt) * (1.0 - e) * m / K_DRAG
    v = vt + (V0 - vt) * e
    return np.concatenate([x, v])


def _chain(n: int, spacing: float, m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.zeros((n, 2))
    x[:, 0] = np.arange(n) * spacing
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    return x, pairs, np.full(n, m)


def _free_chain() -> sim.ParticleSystem:
    x, pairs, m = _chain(FREE_CHAIN_N, FREE_CHAIN_SPACING, FREE_CHAIN_MASS)
    rng = np.random.default_rng(4)
    ps = sim.ParticleSystem(x + rng.normal(0.0, 0.1, x.shape), rng.normal(0.0, 0.3, x.shape), m)
    return ps.add(sim.DampedSprings(pairs, FREE_CHAIN_KS, 0.0, FREE_CHAIN_SPACING))


def _hanging_chain() -> sim.ParticleSystem:
    x, pairs, m = _chain(HANG_N, HANG_SPACING, HANG_MASS)
    m[0] = np.inf
    ps = sim.ParticleSystem(x, None, m)
    return ps.add(sim.Gravity(G), sim.DampedSprings(pairs, HANG_KS, HANG_KD, HANG_SPACING),
                  sim.ViscousDrag(HANG_DRAG))


def problems() -> list[Problem]:
    """The five problems of issue 4 (problem 5's reference is filled in by ``reference5``)."""
    return [
        Problem("1", f"damped spring to a pinned anchor (ks={SPRING_KS:g} N/m, kd={SPRING_KD:g} "
                f"kg/s, m={SPRING_MASS:g} kg, T=10 s)",
                10.0, _spring_anchor, 0.1, exact=_spring_anchor_exact),
        Problem("2", f"charged particle in a uniform B field, 20 periods (qB/m={_gyro_rate():g} "
                "1/s, T=40π s)",
                40 * math.pi / _gyro_rate(), _gyro, 1.0, exact=_gyro_exact),
        Problem("3", f"projectile with gravity and linear drag (k={K_DRAG:g} kg/s, "
                f"m={PROJECTILE_MASS:g} kg, T=2 s)",
                2.0, _projectile, 0.2, exact=_projectile_exact),
        Problem("4", f"undamped free {FREE_CHAIN_N}-particle spring chain (ks={FREE_CHAIN_KS:g} "
                f"N/m, m={FREE_CHAIN_MASS:g} kg, T=100 s)",
                100.0, _free_chain, 0.1, energy=True),
        Problem("5", f"{HANG_N}-particle hanging chain, gravity + damping (ks={HANG_KS:g} N/m, "
                f"m={HANG_MASS:g} kg, T=1 s)",
                1.0, _hanging_chain, 2e-3, atol_scale=1e-4),
    ]


def sample_times(prob: Problem) -> np.ndarray:
    """The energy problems' output times (s): 0, ``prob.sample``, ..., ``prob.T``."""
    return np.linspace(0.0, prob.T, round(prob.T / prob.sample) + 1)


# -- errors ------------------------------------------------------------------------------------
def state_error(y: np.ndarray, ref: np.ndarray) -> float:
    """Relative 2-norm error ||y - ref|| / ||ref|| of a state [x, v] (SI units)."""
    return float(np.linalg.norm(y - ref) / np.linalg.norm(ref))


def energies(ps: sim.ParticleSystem, Y: np.ndarray) -> np.ndarray:
    """Total energy (J) of states ``Y`` (k, state_dim): kinetic + spring + gravity, vectorised."""
    Yr = Y.reshape(Y.shape[0], ps.n, 2, ps.dim)
    m = ps.m
    free = np.isfinite(m)
    x, v = Yr[:, :, 0], Yr[:, :, 1]
    e = 0.5 * np.einsum("i,kia->k", np.where(free, m, 0.0), v**2)
    for f in ps.forces:
        if isinstance(f, sim.DampedSprings):
            d = np.linalg.norm(x[:, f.pairs[:, 0]] - x[:, f.pairs[:, 1]], axis=2)
            e += 0.5 * np.sum(f.ks * (d - f.rest) ** 2, axis=1)
        elif isinstance(f, sim.Gravity):
            e -= np.einsum("i,kia,a->k", np.where(free, m, 0.0), x, f.g)
    return e


def energy_error(ps: sim.ParticleSystem, Y: np.ndarray, e0: float) -> float:
    """max |E - E0| / |E0| over the sampled states ``Y``."""
    return float(np.max(np.abs(energies(ps, Y) - e0)) / abs(e0))


# -- timing ------------------------------------------------------------------------------------
# The kinds of point: this project's fixed-step and adaptive methods, then the baselines: CyRK's
# nbsolve2_ivp with a numba cfunc right-hand side, solve_ivp with a hand-written NumPy one, and
# solve_ivp with this project's ps.deriv (the label says so: no user would write that).
KIND_LABELS: dict[str, str] = {
    "sim": "sim", "sim-adaptive": "sim", "cyrk": "CyRK, cfunc RHS",
    "scipy-lean": "scipy, NumPy RHS", "scipy-psderiv": "scipy, ps.deriv RHS",
}
BASELINES: tuple[str, ...] = ("cyrk", "scipy-lean", "scipy-psderiv")


@dataclass
class Point:
    """One measured point of a sweep; times in s."""

    problem: str
    method: str
    kind: str                 # a key of KIND_LABELS: "sim", "sim-adaptive", "cyrk", ...
    dt: float = math.nan
    rtol: float = math.nan
    atol: float = math.nan
    error: float = math.nan
    time: float = math.nan
    time_min: float = math.nan
    repeats: int = 0
    status: str = "ok"

    @property
    def label(self) -> str:
        return f"dt={self.dt:.3g}" if self.kind == "sim" else f"rtol={self.rtol:.0e}"

    @property
    def family(self) -> str:
        """Who computed the point: "sim" or a baseline's label (``KIND_LABELS``)."""
        return KIND_LABELS.get(self.kind, self.kind)


def timed(fn: Callable[[], object], cfg: Settings) -> tuple[float, float, int]:
    """Median and min wall time (s) of ``fn`` after one warm-up call, and the repeat count.

    The numba kernels are compiled before any timing (``compile_kernels``), so the warm-up
    only fills caches; with ``cfg.reuse_warmup`` a run longer than ``cfg.long_run`` is timed
    once by it.
    """
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    if first > cfg.long_run and cfg.reuse_warmup:
        return first, first, 0
    if first > cfg.long_run:
        n = 1
    else:
        n = int(min(max(cfg.budget / max(first, 1e-7), cfg.min_repeats), cfg.max_repeats))
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), n


# -- this project's methods --------------------------------------------------------------------
def _run_kwargs(method: str, rtol: float, atol: float) -> dict[str, float]:
    return {"rtol": rtol, "atol": atol} if method in sim.ADAPTIVE_METHODS else {}


def sim_trajectory(prob: Problem, method: str, dt: float, rtol: float = math.nan,
                   atol: float = math.nan) -> tuple[sim.ParticleSystem, np.ndarray]:
    """Run ``prob`` in chunks of whole steps about ``prob.sample`` s long; states (k, dim).

    The chunks hold whole steps of ``dt`` (fixed-step methods), so the steps taken are those of
    one uninterrupted ``ps.run(T, dt)``.
    """
    ps = prob.build()
    kw = _run_kwargs(method, rtol, atol)
    chunk = prob.sample if kw else max(1, round(prob.sample / dt)) * dt
    states = [ps.get_state()]
    while ps.t < prob.T - 1e-12 * prob.T:
        ps.run(min(chunk, prob.T - ps.t), dt, method, **kw)
        states.append(ps.get_state())
    return ps, np.array(states)


def measure_sim(prob: Problem, method: str, cfg: Settings, dt: float, rtol: float = math.nan,
                ) -> Point:
    """Error and median time of one run of this project's ``method`` on ``prob``.

    Construction included: the timed call builds the system and runs it,
    ``ps = prob.build(); ps.run(prob.T, dt, method)``, as a user's script would (the baselines'
    timed calls likewise start from the problem's numbers); the error is that run's.
    """
    adaptive = method in sim.ADAPTIVE_METHODS
    atol = rtol * prob.atol_scale
    pt = Point(prob.key, method, "sim-adaptive" if adaptive else "sim", dt=dt,
               rtol=rtol if adaptive else math.nan, atol=atol if adaptive else math.nan)
    kw = _run_kwargs(method, rtol, atol)
    last: list[sim.ParticleSystem] = []

    def once() -> None:
        ps = prob.build()
        ps.run(prob.T, dt, method, **kw)
        last[:] = [ps]

    try:
        if prob.energy:
            pse, Y = sim_trajectory(prob, method, dt, rtol, atol)
            pt.error = energy_error(pse, Y, float(energies(pse, Y[:1])[0]))
        pt.time, pt.time_min, pt.repeats = timed(once, cfg)
        if not prob.energy:
            pt.error = state_error(last[-1].get_state(), prob.answer())
    except sim.DivergenceError:
        pt.status = "diverged"
    if not math.isfinite(pt.error) and pt.status == "ok":
        pt.status = "diverged"
    return pt


def dt_values(dt_max: float, cfg: Settings) -> list[float]:
    """dt_max * 10**(-k / per_decade), k = 0, 1, ... over ``max_decades``."""
    return [dt_max * 10.0 ** (-k / cfg.per_decade)
            for k in range(int(cfg.max_decades * cfg.per_decade) + 1)]


def sweep_fixed(prob: Problem, method: str, cfg: Settings,
                dts: Sequence[float] | None = None) -> list[Point]:
    """dt sweep, from large to small, until the error is below the floor or a run is too slow."""
    pts = []
    for dt in dt_values(prob.dt_max, cfg) if dts is None else dts:
        pt = measure_sim(prob, method, cfg, dt)
        pts.append(pt)
        if dts is None and pt.status == "ok" and (pt.error < cfg.floor or pt.time > cfg.run_cap):
            break
    return pts


def sweep_adaptive(prob: Problem, method: str, cfg: Settings) -> list[Point]:
    """rtol sweep of an adaptive method of this project (dt = dt_max: the initial/max step)."""
    pts = []
    for rtol in cfg.rtols:
        pt = measure_sim(prob, method, cfg, prob.dt_max, rtol)
        pts.append(pt)
        if pt.status == "ok" and pt.time > cfg.run_cap:
            break
    return pts


# -- solvers of other packages ---------------------------------------------------------------
def solution_error(prob: Problem, Y: np.ndarray) -> float:
    """The error of states ``Y`` (k, state_dim): at T (the last row) against ``prob.answer()``,
    or for an energy problem the largest relative energy error over the rows (sample times)."""
    if prob.energy:
        ps = prob.build()
        return energy_error(ps, Y, float(energies(ps, Y[:1])[0]))
    return state_error(Y[-1], prob.answer())


def measure_solver(prob: Problem, kind: str, method: str, rtol: float, cfg: Settings,
                   solve: Callable[[], np.ndarray]) -> Point:
    """Error and median time of ``solve()``, which returns the states (k, state_dim) at its
    output times (the last at T; an energy problem's at ``sample_times``) and raises
    ``RuntimeError`` when the solver fails."""
    pt = Point(prob.key, method, kind, rtol=rtol, atol=rtol * prob.atol_scale)
    last: list[np.ndarray] = []

    def once() -> None:
        last[:] = [solve()]

    try:
        pt.time, pt.time_min, pt.repeats = timed(once, cfg)
    except RuntimeError:
        pt.status = "failed"
        return pt
    pt.error = solution_error(prob, last[-1])
    if not math.isfinite(pt.error):
        pt.status = "diverged"
    return pt


def sweep_solver(prob: Problem, method: str, cfg: Settings,
                 measure: Callable[[Problem, str, float, Settings], Point]) -> list[Point]:
    """rtol sweep of ``measure``, loose to tight, until a run takes longer than
    ``cfg.scipy_cap`` (s)."""
    pts = []
    for rtol in cfg.rtols:
        pt = measure(prob, method, rtol, cfg)
        pts.append(pt)
        if pt.status == "ok" and pt.time > cfg.scipy_cap:
            break
    return pts


def scipy_solve(prob: Problem, method: str, rtol: float,
                atol: float | None = None) -> tuple[sim.ParticleSystem, np.ndarray]:
    """``solve_ivp`` with ``ps.deriv`` as the right-hand side; states at the output times.

    The output times are the solver's own steps (the last one is at T) or, for an energy
    problem, the sample times every ``prob.sample`` s (dense output).
    """
    from scipy.integrate import solve_ivp

    ps = prob.build()
    y0 = ps.get_state()
    t_eval = sample_times(prob) if prob.energy else None
    sol = solve_ivp(lambda t, y: ps.deriv(y, t), (0.0, prob.T), y0, method=method, rtol=rtol,
                    atol=rtol * prob.atol_scale if atol is None else atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} rtol={rtol:g}: {sol.message}")
    return ps, sol.y.T


def measure_scipy(prob: Problem, method: str, rtol: float, cfg: Settings) -> Point:
    """Error and median time of ``solve_ivp(method, rtol)`` with ``ps.deriv`` on ``prob``
    (kind ``"scipy-psderiv"``)."""
    return measure_solver(prob, "scipy-psderiv", method, rtol, cfg,
                          lambda: scipy_solve(prob, method, rtol)[1])


def sweep_scipy(prob: Problem, method: str, cfg: Settings) -> list[Point]:
    """rtol sweep of ``measure_scipy``, loose to tight, until a run takes longer than
    ``cfg.scipy_cap``."""
    return sweep_solver(prob, method, cfg, measure_scipy)


# -- problem 5 reference -----------------------------------------------------------------------
@dataclass
class Convergence:
    """Self-convergence of the problem-5 reference: rk4 at dt = 2**-k s."""

    dts: list[float]
    diffs: list[float]       # ||y(dt) - y(dt/2)|| / ||y(dt/2)||, one per dt but the last
    estimate: float          # Richardson estimate of the reference's error: last diff / 15
    scipy_diff: float = math.nan   # relative difference to DOP853 at rtol 1e-13


def reference5(prob: Problem, cfg: Settings) -> Convergence:
    """Fill ``prob.reference`` with rk4 at dt = 2**-ref_log2_dt s and show it converged."""
    ks = list(range(10, cfg.ref_log2_dt + 1))   # 2**-10 s is inside rk4's stability limit
    states = []
    for k in ks:
        ps = prob.build()
        ps.run(prob.T, 2.0**-k, "rk4")
        states.append(ps.get_state())
    diffs = [state_error(a, b) for a, b in itertools.pairwise(states)]
    prob.reference = states[-1]
    conv = Convergence([2.0**-k for k in ks], diffs, diffs[-1] / 15.0)
    prob.notes.append(f"reference: rk4 at dt=2^-{cfg.ref_log2_dt} s; successive rk4 differences "
                      f"fall ~16x per halving, last {diffs[-1]:.1e} -> error ~{conv.estimate:.0e}")
    if cfg.ref_check_scipy:
        _, Y = scipy_solve(prob, "DOP853", 1e-13, 1e-16)
        conv.scipy_diff = state_error(Y[-1], prob.reference)
        prob.notes.append(f"DOP853 rtol=1e-13 atol=1e-16 differs from it by {conv.scipy_diff:.1e}")
    return conv


# -- tables ------------------------------------------------------------------------------------
def best(points: Sequence[Point], target: float, kinds: Sequence[str]) -> Point | None:
    """The fastest ok point of the given kinds whose error is <= target."""
    ok = [p for p in points if p.kind in kinds and p.status == "ok" and p.error <= target]
    return min(ok, key=lambda p: p.time) if ok else None


# the table's baseline columns: (header of the method column, short name in the ratio's header,
# the kind of point)
TABLE_BASELINES: tuple[tuple[str, str, str], ...] = (
    ("best CyRK method", "CyRK", "cyrk"),
    ("best lean scipy method", "lean scipy", "scipy-lean"),
    ("best scipy, ps.deriv RHS", "ps.deriv", "scipy-psderiv"),
)


def ratio_text(ratio: float) -> str:
    """A time ratio as "12x", "3.4x" or "0.25x" (whole numbers from 10, else two significant
    digits)."""
    return f"{ratio:.0f}x" if ratio >= 9.5 else f"{ratio:.2g}x"


def _cell(pt: Point | None) -> str:
    return f"{pt.method} ({pt.label}, err {pt.error:.1e}) | {pt.time:.2e}" if pt \
        else "none reached it | -"


def table(prob: Problem, points: Sequence[Point]) -> str:
    """Markdown table of the fastest method of this project and of each baseline at the error
    targets, with each baseline's time over the project's: > 1 means the project is faster."""
    head = ["error target", "best project method", "time (s)"]
    for column, short, _ in TABLE_BASELINES:
        head += [column, "time (s)", f"{short} / project"]
    rows = [f"Problem {prob.key}: {prob.title}", "", "| " + " | ".join(head) + " |",
            "|" + "---|" * len(head)]
    for target in TARGETS:
        ours = best(points, target, ("sim", "sim-adaptive"))
        cells = [f"{target:.0e}", _cell(ours)]
        for _, _, kind in TABLE_BASELINES:
            ref = best(points, target, (kind,))
            cells += [_cell(ref), ratio_text(ref.time / ours.time) if ours and ref else "-"]
        rows.append("| " + " | ".join(cells) + " |")
    rows.extend(f"  ({n})" for n in prob.notes)
    return "\n".join(rows)


def write_csv(points: Sequence[Point], path: Path) -> None:
    """All points, one a row, columns ``CSV_COLUMNS`` (times in s)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for p in points:
            w.writerow([p.problem, p.method, p.kind, f"{p.dt:.6g}", f"{p.rtol:.3g}",
                        f"{p.atol:.3g}", f"{p.error:.6e}", f"{p.time:.6e}", f"{p.time_min:.6e}",
                        p.repeats, p.status])


# -- machine and plots -------------------------------------------------------------------------
def machine() -> str:
    """CPU model, cores and load average on one line, package versions on a second."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import matplotlib
    import numba
    import scipy

    from sim.bench import peers

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return (f"{cpu}, {os.cpu_count()} cores (shared machine; load average now {load})\nPython "
            f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
            f"scipy {scipy.__version__}, {peers.cyrk_label()}, "
            f"matplotlib {matplotlib.__version__}, sim {sim.__version__}")


# a colour per method name (the baselines' shared names, RK45 say, share a colour and differ by
# line style); names not listed take C0..C9 by position
def limit_blas_threads(n: int = 1) -> str:
    """Limit the BLAS libraries this process has loaded (numpy's and scipy's, the latter
    loaded here) to ``n`` threads for the rest of the process (threadpoolctl); what it did, as
    text.

    Every solver here runs on one core (this project's runs, CyRK's C++); scipy's implicit
    methods factorise with LAPACK, whose OpenBLAS threads on this shared two-core machine made
    each LU of problem 5 (256 x 256) take ~12 ms instead of ~1 ms.
    """
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS)
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(limits=n, user_api="blas")
    libs = sorted({Path(info["filepath"]).name for info in threadpool_info()
                   if info.get("user_api") == "blas"})
    if not libs:
        return "BLAS threads left as they are (no BLAS found)"
    return f"BLAS limited to {n} thread{'s' if n > 1 else ''} ({', '.join(libs)})"


STYLE = {"euler": "C0", "symplectic_euler": "C1", "midpoint": "C2", "rk4": "C3", "verlet": "C4",
         "implicit_euler": "C9", "rk45": "k", "dop853": "#7f3b08", "yoshida4": "#1b7837",
         "blanes_moan4": "#762a83",
         "RK45": "C5", "DOP853": "C6", "Radau": "C7", "LSODA": "C8",
         "RK23": "#b2182b", "BDF": "#2166ac", "Tsit5": "#e08214", "Vern7": "#8c6bb1",
         "Vern8": "#35978f"}
# line style and marker per kind of point: one family of lines each
KIND_STYLE: dict[str, tuple[str, str]] = {
    "sim": ("-", "o"), "sim-adaptive": ("-", "o"), "cyrk": (":", "D"),
    "scipy-lean": ("-.", "^"), "scipy-psderiv": ("--", "s"),
}


def energy_series(prob: Problem, methods: Sequence[str], dt: float
                  ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """|E(t) - E0| / E0 against t (s) for each method at one dt (diverged methods left out)."""
    out = {}
    for method in methods:
        try:
            ps, Y = sim_trajectory(prob, method, dt, 1e-6, 1e-6 * prob.atol_scale)
        except sim.DivergenceError:
            continue
        e = energies(ps, Y)
        t = np.minimum(np.arange(len(e)) * max(1, round(prob.sample / dt)) * dt, prob.T)
        out[method] = (t, np.abs(e - e[0]) / abs(e[0]))
    return out


def plot(prob: Problem, points: Sequence[Point], path: Path, footer: str,
         extra: Callable[[Axes], None] | None = None) -> None:
    """Log-log work-precision diagram (error vs median time) with an optional second panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2 if extra else 1, figsize=(14 if extra else 8.5, 7.5),
                             squeeze=False)
    ax = axes[0, 0]
    series = list(dict.fromkeys((p.kind, p.method) for p in points))
    for i, (kind, method) in enumerate(series):
        pts = [p for p in points if (p.kind, p.method) == (kind, method) and p.status == "ok"
               and p.error > 0]
        if not pts:
            continue
        line, marker = KIND_STYLE.get(kind, ("-", "x"))
        ax.loglog([p.error for p in pts], [p.time for p in pts], ls=line, marker=marker,
                  color=STYLE.get(method, f"C{i % 10}"), ms=3.5, lw=1.2,
                  label=f"{method} ({pts[0].family})")
    for target in TARGETS:
        ax.axvline(target, color="0.85", lw=0.8, zorder=0)
    ax.set_xlim(right=10.0)
    ax.set_xlabel("max relative energy error over the run" if prob.energy
                  else "relative state error at T")
    ax.set_ylabel("median wall time of the whole run (s)")
    ax.set_title(f"Problem {prob.key}: {prob.title}", fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    columns = 5 if extra else 3
    rows = -(-len(labels) // columns)
    legend_height = 0.06 + 0.022 * rows    # figure fraction under the axes: legend and footer
    fig.legend(handles, labels, loc="lower center", ncol=columns, fontsize=6,
               bbox_to_anchor=(0.5, 0.045), frameon=False)
    if extra:
        extra(axes[0, 1])
    fig.text(0.01, 0.01, footer, fontsize=6, color="0.3")
    fig.tight_layout(rect=(0, legend_height, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _energy_panel(prob: Problem, dt: float) -> Callable[[Axes], None]:
    shown = [m for m in ("symplectic_euler", "verlet", "yoshida4", "blanes_moan4", "rk4")
             if m in sim.METHODS]
    series = energy_series(prob, shown, dt)

    def draw(ax: Axes) -> None:
        for method, (t, err) in series.items():
            ax.plot(t, err, lw=1.0, color=STYLE.get(method), label=method)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|E(t) - E0| / E0")
        ax.set_ylim(bottom=0.0)
        ax.set_title(f"energy error along the run, dt = {dt:g} s: symplectic bounded, "
                     "rk4 drifts", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return draw


def _convergence_panel(conv: Convergence) -> Callable[[Axes], None]:
    def draw(ax: Axes) -> None:
        dts = np.array(conv.dts[:-1])
        ax.loglog(dts, conv.diffs, "-o", color="C3", ms=4,
                  label="||y_rk4(dt) - y_rk4(dt/2)|| / ||y||")
        ax.loglog(dts, conv.diffs[-1] * (dts / dts[-1]) ** 4, ":", color="0.4",
                  label="slope 4")
        if math.isfinite(conv.scipy_diff):
            ax.axhline(conv.scipy_diff, color="C6", ls="--", lw=1,
                       label=f"|ref - DOP853(rtol 1e-13)| = {conv.scipy_diff:.1e}")
        ax.set_xlabel("rk4 dt (s)")
        ax.set_ylabel("relative difference")
        ax.set_title(f"reference: rk4 at dt = {conv.dts[-1]:.2e} s, converged "
                     f"(error ~{conv.estimate:.0e})", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return draw


# -- report ------------------------------------------------------------------------------------
def compile_kernels(prob: Problem, methods: Sequence[str] | None = None) -> None:
    """Compile (or load) the kernels of ``prob``'s scene for every method (or ``methods``) and
    its derivative before anything is timed: each scene composition has kernels of its own."""
    for method in sim.METHODS if methods is None else methods:
        ps = prob.build()
        try:
            ps.step(prob.dt_max, method, **_run_kwargs(method, 1e-6, 1e-9))
        except sim.DivergenceError:
            pass
    prob.build().deriv()


Sweep = Callable[[Problem, str, Settings], list[Point]]   # (problem, method, settings) -> points


def run_problem(prob: Problem, cfg: Settings, log: Callable[[str], None] = print,
                methods: Sequence[str] | None = None,
                baselines: Sequence[str] = BASELINES) -> list[Point]:
    """Every sim method (or ``methods``), then the ``baselines`` (kinds of ``BASELINES``) on
    ``prob``: CyRK (skipped with a note when it is not installed), solve_ivp with the
    hand-written NumPy right-hand side, solve_ivp with ``ps.deriv``."""
    import scipy.integrate  # noqa: F401  (imported here, not inside the first timed run)

    from sim.bench import peers

    adaptive = tuple(getattr(sim, "ADAPTIVE_METHODS", ()))
    points: list[Point] = []
    compile_kernels(prob, methods)
    for method in sim.METHODS if methods is None else methods:
        t0 = time.perf_counter()
        pts = (sweep_adaptive if method in adaptive else sweep_fixed)(prob, method, cfg)
        points += pts
        log(f"  problem {prob.key} {method:17s} {len(pts):3d} points "
            f"{time.perf_counter() - t0:6.1f} s")
    peer_sweeps: list[tuple[str, Sequence[str], Sweep]] = []
    has_peer = prob.key in peers.PEERS
    if "cyrk" in baselines and has_peer:
        why = peers.cyrk_missing()
        if why is None:
            log(f"  problem {prob.key} CyRK ready: {peers.compile_cyrk(prob)}")
            peer_sweeps.append(("cyrk", peers.cyrk_methods(), peers.sweep_cyrk))
        else:
            prob.notes.append(f"CyRK series skipped: {why}")
            log(f"  problem {prob.key} CyRK series skipped: {why}")
    if "scipy-lean" in baselines and has_peer:
        peer_sweeps.append(("scipy-lean", SCIPY_METHODS, peers.sweep_lean_scipy))
    if "scipy-psderiv" in baselines:
        peer_sweeps.append(("scipy-psderiv", SCIPY_METHODS, sweep_scipy))
    for kind, kind_methods, sweep in peer_sweeps:
        for method in kind_methods:
            t0 = time.perf_counter()
            pts = sweep(prob, method, cfg)
            points += pts
            log(f"  problem {prob.key} {kind + ' ' + method:24s} {len(pts):3d} points "
                f"{time.perf_counter() - t0:6.1f} s")
    return points


def report(cfg: Settings, out: Path, png_dir: Path | None, keys: Sequence[str] | None = None,
           log: Callable[[str], None] = print, methods: Sequence[str] | None = None,
           baselines: Sequence[str] = BASELINES) -> tuple[list[Problem], list[Point]]:
    """Run the sweeps, print the tables, write the CSV and (unless png_dir is None) the PNGs."""
    probs = [p for p in problems() if keys is None or p.key in keys]
    log(f"machine: {machine()}")
    log(f"BLAS: {limit_blas_threads(1)}")
    points: list[Point] = []
    tables = []
    for prob in probs:
        extra = None
        if prob.key == "5":
            extra = _convergence_panel(reference5(prob, cfg))
        pts = run_problem(prob, cfg, log, methods, baselines)
        points += pts
        if prob.energy:
            extra = _energy_panel(prob, 0.02)
        tables.append(table(prob, pts))
        if png_dir is not None:
            mode = "quick" if cfg == QUICK else "full"
            plot(prob, pts, png_dir / f"problem{prob.key}.png",
                 f"{machine()} | {mode} mode, {time.strftime('%Y-%m-%d')}", extra)
    write_csv(points, out / "accuracy.csv")
    log("")
    log("\n\n".join(tables))
    log(f"\nmachine at the end: {machine().splitlines()[0]}")
    log(f"CSV: {out / 'accuracy.csv'}" + (f"; PNGs: {png_dir}" if png_dir else ""))
    return probs, points


def _names(text: str | None, allowed: Sequence[str], what: str) -> list[str] | None:
    """A comma-separated option as a list, each name checked against ``allowed``."""
    if text is None:
        return None
    names = [k.strip() for k in text.split(",") if k.strip()]
    unknown = [k for k in names if k not in allowed]
    if unknown:
        raise SystemExit(f"unknown {what} {', '.join(unknown)}: choose from {', '.join(allowed)}")
    return names


def main(argv: list[str]) -> int:
    """``python -m sim.bench accuracy [--quick] [--out DIR] [--png-dir DIR] [--no-png]
    [--problems 1,2] [--methods rk4,dop853] [--baselines cyrk,scipy-lean,scipy-psderiv]``."""
    ap = argparse.ArgumentParser(prog="python -m sim.bench accuracy", description=__doc__.split(
        "\n")[0])
    ap.add_argument("--quick", action="store_true", help="short sweeps (under a minute)")
    ap.add_argument("--out", type=Path, default=Path("results/accuracy"),
                    help="directory of the CSV (default results/accuracy)")
    ap.add_argument("--png-dir", type=Path, default=None,
                    help="directory of the PNGs (default: --out; docs/accuracy for the README)")
    ap.add_argument("--no-png", action="store_true", help="skip the diagrams")
    ap.add_argument("--problems", default=None, help="comma-separated problem numbers (1-5)")
    ap.add_argument("--methods", default=None,
                    help="comma-separated methods of this project (default: all of sim.METHODS)")
    ap.add_argument("--baselines", default=",".join(BASELINES),
                    help=f"comma-separated baselines (default: all, {','.join(BASELINES)})")
    args = ap.parse_args(argv)
    keys = None if args.problems is None else [k.strip() for k in args.problems.split(",")]
    methods = _names(args.methods, sim.METHODS, "method")
    baselines = _names(args.baselines, BASELINES, "baseline") or []
    png_dir = None if args.no_png else (args.png_dir or args.out)
    t0 = time.perf_counter()
    report(QUICK if args.quick else FULL, args.out, png_dir, keys, methods=methods,
           baselines=baselines)
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0
