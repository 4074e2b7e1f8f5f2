"""Stability suite: ``python -m sim.bench stability [--quick] [--out DIR]``.

Every case runs with every method at the case's step and records the outcome: ``stable``,
``diverged`` (raised ``DivergenceError``), ``wrong`` (finite but physically wrong, reason given),
``refused`` (the method refuses the scene with a ``ValueError``: yoshida4 with friction) or
``NaN`` (a non-finite state without an error: never expected), and the energy growth
(E_end - E0) / |E0|. Beside it: the largest step that stays bounded (see ``bounded``) found by
bisection, and ``ps.stable_dt`` (the estimate). Prints a
table (cases as rows, methods as columns) and writes ``stability.csv`` and ``stability.png``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import sim

G = 9.81


@dataclass
class Case:
    """A scene, its step and duration, and a physics check returning a reason when wrong."""

    name: str
    build: Callable[[], sim.ParticleSystem]
    dt: float
    duration: float
    check: Callable[[sim.ParticleSystem, float], str | None]
    conservative: bool = False  # energy must not grow beyond round-off
    bisect: bool = True  # False where energy says nothing about stability (a driven scene)


def _spring(ks: float, kd: float = 0.0, m: tuple[float, float] = (np.inf, 1.0),
            rest: float = 0.9) -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], m=list(m))
    ps.add(sim.DampedSprings([(0, 1)], ks=ks, kd=kd, rest=rest))
    return ps


def hanging_chain(n: int = 32, ks: float = 1e6, kd: float = 10.0, spacing: float = 0.1,
                  d: int = 2, drag: float = 2.0) -> sim.ParticleSystem:
    """n unit masses hanging in a vertical spring chain from a pinned top particle.

    The drag settles the slow modes within the suite's 20 s (the spring damping alone would take
    minutes), so every stable method must end at the static sag.
    """
    x = np.zeros((n, d))
    x[:, 1] = -spacing * np.arange(n)
    m = np.ones(n)
    m[0] = np.inf
    ps = sim.ParticleSystem(x, m=m)
    g = np.zeros(d)
    g[1] = -G
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    ps.add(sim.Gravity(g), sim.DampedSprings(pairs, ks=ks, kd=kd, rest=spacing),
           sim.ViscousDrag(drag))
    return ps


def chain_static_sag(n: int = 32, ks: float = 1e6, spacing: float = 0.1) -> np.ndarray:
    """Analytic equilibrium heights (m) of ``hanging_chain``: spring k carries (n - k) m g."""
    ext = np.array([(n - k) * G / ks for k in range(1, n)])
    return np.concatenate([[0.0], -np.cumsum(spacing + ext)])


def _energy_ok(ps: sim.ParticleSystem, e0: float) -> str | None:
    e = sim.total_energy(ps)
    if e > e0 + 1e-6 * max(1.0, abs(e0)):
        return f"energy grew by {(e - e0) / max(abs(e0), 1e-300):.2g}"
    return None


def _chain_check(ps: sim.ParticleSystem, e0: float) -> str | None:
    sag = chain_static_sag()
    err = np.max(np.abs(ps.x[:, 1] - sag))
    total = abs(sag[-1] + 0.1 * 31)
    if err > 0.01 * total + 1e-9:
        return f"not at the static sag: error {err:.3g} m vs total stretch {total:.3g} m"
    return _energy_ok(ps, e0)


def _ball(v: float, restitution: float = 0.5, friction: float = 0.0, h0: float = 0.1,
          vx: float = 0.0) -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, h0]], v=[[vx, v]])
    ps.add(sim.Gravity([0.0, -G]),
           sim.Plane([0.0, 0.0], [0.0, 1.0], restitution=restitution, friction=friction))
    return ps


def _above_floor(ps: sim.ParticleSystem, e0: float) -> str | None:
    if (ps.x[:, 1] < -1e-9).any():
        return f"below the floor: y = {ps.x[:, 1].min():.3g} m"
    return _energy_ok(ps, e0)


def _at_rest(ps: sim.ParticleSystem, e0: float) -> str | None:
    if np.any(ps.x[:, 1] != 0.0) or np.any(ps.v != 0.0):
        return f"moved: max |y| {np.abs(ps.x[:, 1]).max():.3g} m, max |v| {np.abs(ps.v).max():.3g}"
    return None


def _stack() -> sim.ParticleSystem:
    n = 5
    x = np.zeros((n, 2))
    x[:, 1] = 0.1 * np.arange(n)
    ps = sim.ParticleSystem(x)
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    ps.add(sim.Gravity([0.0, -G]), sim.DampedSprings(pairs, ks=1e4, kd=20.0, rest=0.1),
           sim.Plane([0.0, 0.0], [0.0, 1.0], restitution=0.0, friction=0.5))
    return ps


def _stack_check(ps: sim.ParticleSystem, e0: float) -> str | None:
    expect = np.cumsum([0.0] + [0.1 - (5 - k) * G / 1e4 for k in range(1, 5)])
    err = np.max(np.abs(ps.x[:, 1] - expect))
    if err > 1e-3:
        return f"stack not at rest on the floor: height error {err:.3g} m"
    return _above_floor(ps, e0)


def _bounce_check(kr: float) -> Callable[[sim.ParticleSystem, float], str | None]:
    def check(ps: sim.ParticleSystem, e0: float) -> str | None:
        if (ps.x[:, 1] < -1e-9).any():
            return "below the floor"
        e = sim.total_energy(ps)
        if kr == 0.0 and (ps.x[0, 1] != 0.0 or ps.v[0, 1] != 0.0):
            return "restitution 0 did not stop the ball on the floor"
        if e > e0 * (1 + 1e-3) + 1e-9:
            return f"energy grew by {(e - e0) / e0:.2g}"
        return None
    return check


def _slide_check(mu: float) -> Callable[[sim.ParticleSystem, float], str | None]:
    def check(ps: sim.ParticleSystem, e0: float) -> str | None:
        if ps.v[0, 0] < 0.0:
            return "sliding reversed"
        if mu > 0 and ps.v[0, 0] != 0.0:
            return f"still sliding at {ps.v[0, 0]:.3g} m/s"
        if mu == 0 and abs(ps.v[0, 0] - 2.0) > 1e-12:
            return "frictionless slide changed speed"
        return None
    return check


def _coincident() -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    ps.add(sim.DampedSprings([(0, 1), (1, 2)], ks=1e3, kd=1.0, rest=[0.5, 0.0]))
    return ps


def _vortex_axis() -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, 0.0, 0.0]])
    ps.add(sim.Tornado([0.0, 0.0, 0.0], magnitude=5.0, pull=-1.0, core=0.05))
    return ps


def _finite(ps: sim.ParticleSystem, e0: float) -> str | None:
    return None if np.isfinite(ps.get_state()).all() else "non-finite state"


def _mass_ratio(r: float) -> Callable[[], sim.ParticleSystem]:
    return lambda: _spring(100.0, 0.0, m=(1.0, r), rest=0.9)


def cases(quick: bool = False) -> list[Case]:
    """The suite's cases (a smaller stiffness sweep in quick mode)."""
    out = []
    for ks in ([1e2, 1e4, 1e6, 1e8] if quick else [1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8]):
        out.append(Case(f"stiff spring ks={ks:.0e}", lambda ks=ks: _spring(ks), 1e-2, 1.0,
                        _energy_ok, conservative=True))
    out.append(Case("hanging chain 32, ks=1e6", hanging_chain, 1e-2, 20.0, _chain_check))
    out.append(Case("huge dt=1 s, ks=1e4", lambda: _spring(1e4), 1.0, 20.0, _energy_ok,
                    conservative=True))
    for r in (1e-6, 1e6):
        out.append(Case(f"mass ratio {r:.0e}", _mass_ratio(r), 1e-3, 1.0, _energy_ok,
                        conservative=True))
    out.append(Case("coincident + zero rest", _coincident, 1e-3, 1.0, _energy_ok))
    out.append(Case("particle on vortex axis", _vortex_axis, 1e-3, 1.0, _finite, bisect=False))
    out.append(Case("impact 1000 m/s", lambda: _ball(-1000.0), 1e-3, 0.5, _above_floor))
    out.append(Case("resting contact 1000 steps", lambda: _ball(0.0, h0=0.0, friction=0.5),
                    1e-3, 1.0, _at_rest))
    out.append(Case("stack of 5 on floor", _stack, 1e-3, 3.0, _stack_check))
    for kr in (0.0, 1.0):
        out.append(Case(f"bounce restitution {kr:g}", lambda kr=kr: _ball(0.0, kr, h0=1.0),
                        1e-3, 3.0, _bounce_check(kr)))
    for mu in (0.0, 5.0):
        out.append(Case(f"slide friction {mu:g}",
                        lambda mu=mu: _ball(0.0, 0.0, mu, h0=0.0, vx=2.0), 1e-3, 1.0,
                        _slide_check(mu)))
    return out


def run_case(case: Case, method: str, dt: float | None = None) -> dict[str, object]:
    """Run ``case`` with ``method`` at ``dt`` (default: the case's) and classify the outcome."""
    ps = case.build()
    e0 = sim.total_energy(ps)
    dt = case.dt if dt is None else dt
    kwargs = {"rtol": 1e-6, "atol": 1e-9} if method in sim.ADAPTIVE_METHODS else {}
    try:
        ps.run(case.duration, dt, method, **kwargs)
    except ValueError as exc:  # a method that refuses the scene (yoshida4 with friction)
        return {"outcome": "refused", "growth": math.nan, "reason": str(exc).split(":")[0]}
    except sim.DivergenceError:
        if not np.isfinite(ps.get_state()).all():
            return {"outcome": "NaN", "growth": math.nan, "reason": "non-finite after error"}
        return {"outcome": "diverged", "growth": math.nan, "reason": f"at t={ps.t:.3g}"}
    if not np.isfinite(ps.get_state()).all():
        return {"outcome": "NaN", "growth": math.nan, "reason": "non-finite state, no error"}
    e = sim.total_energy(ps)
    growth = (e - e0) / abs(e0) if e0 != 0 else e - e0
    reason = case.check(ps, e0)
    return {"outcome": "wrong" if reason else "stable", "growth": growth, "reason": reason or ""}


def bounded(case: Case, method: str, dt: float, steps: int = 2000) -> bool:
    """Whether ``case`` at step ``dt`` stays finite, raises no ``DivergenceError`` and its energy
    stays below E0 + 10 |E0| over ``steps`` steps (or its duration, if shorter).

    The margin admits the bounded energy oscillation of the symplectic methods near their limit
    (a factor up to 1 / (1 - h^2 omega^2 / 4)); exponential growth crosses it quickly.
    """
    ps = case.build()
    e0 = sim.total_energy(ps)
    try:
        ps.run(min(case.duration, steps * dt), dt, method)
    except (sim.DivergenceError, ValueError):
        return False
    finite = bool(np.isfinite(ps.get_state()).all())
    return finite and sim.total_energy(ps) <= e0 + 10.0 * abs(e0) + 1e-12


def largest_stable_dt(case: Case, method: str, lo: float = 1e-6, hi: float = 1.0,
                      iters: int = 14) -> float:
    """Bisection (in log dt) for the largest step at which ``case`` stays ``bounded``; 0 when
    even ``lo`` is not (explicit Euler on an undamped spring), ``hi`` when ``hi`` is."""
    if bounded(case, method, hi):
        return hi
    if not bounded(case, method, lo):
        return 0.0
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        if bounded(case, method, mid):
            lo = mid
        else:
            hi = mid
    return lo


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench stability", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer cases, no bisection plot")
    parser.add_argument("--out", default="results/stability", help="folder for CSV and PNG")
    parser.add_argument("--no-bisect", action="store_true", help="skip the dt bisection")
    parser.add_argument("--methods", default=None,
                        help="comma-separated methods (default: every one of sim.METHODS)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    methods = list(sim.METHODS) if args.methods is None else [
        m.strip() for m in args.methods.split(",")]
    unknown = [m for m in methods if m not in sim.METHODS]
    if unknown:
        parser.error(f"--methods: unknown {', '.join(unknown)}; choose from {sim.METHODS}")
    rows = []
    short = {"stable": "ok", "diverged": "DIV", "wrong": "WRONG", "NaN": "NaN!",
             "refused": "n/a"}
    print("outcome at the case's dt / largest stable dt found by bisection (estimate from "
          "stable_dt in brackets)\n")
    print(f"{'case':<28}{'dt':>7}" + "".join(f"{m:>22}" for m in methods))
    for case in cases(args.quick):
        cells = []
        for method in methods:
            res = run_case(case, method)
            skip = args.no_bisect or not case.bisect or method in sim.ADAPTIVE_METHODS
            best = math.nan if skip else largest_stable_dt(case, method,
                                                           iters=8 if args.quick else 14)
            est = case.build().stable_dt(method)
            rows.append({"case": case.name, "method": method, "dt": case.dt, **res,
                         "largest_stable_dt": best, "stable_dt_estimate": est})
            cell = short[str(res["outcome"])]
            if not math.isnan(best):
                cell += f" {best:.1e}"
            if math.isfinite(est):
                cell += f" ({est:.0e})"
            cells.append(cell)
        print(f"{case.name:<28}{case.dt:>7.0e}" + "".join(f"{c:>22}" for c in cells))
    path = os.path.join(args.out, "stability.csv")
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"\nwrote {path}")
    _plot(rows, methods, os.path.join(args.out, "stability.png"))
    nan = [r for r in rows if r["outcome"] == "NaN"]
    print(f"silent NaN: {len(nan)} of {len(rows)} runs")
    return 1 if nan else 0


def _plot(rows: list[dict[str, object]], methods: list[str], path: str) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is in the bench extra
        print("matplotlib not installed: no PNG")
        return
    names = list(dict.fromkeys(str(r["case"]) for r in rows))
    colour = {"stable": 0, "wrong": 1, "diverged": 2, "NaN": 3, "refused": 4}
    grid = np.zeros((len(names), len(methods)))
    for r in rows:
        grid[names.index(str(r["case"])), methods.index(str(r["method"]))] = colour[
            str(r["outcome"])]
    fig, ax = plt.subplots(figsize=(9, 0.35 * len(names) + 1.5))
    cmap = matplotlib.colors.ListedColormap(["#4caf50", "#ffb300", "#e53935", "#000000",
                                             "#bdbdbd"])
    ax.imshow(grid, cmap=cmap, vmin=0, vmax=4, aspect="auto")
    ax.set_xticks(range(len(methods)), methods, rotation=30, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.set_title("stable (green) / wrong (amber) / DivergenceError (red) / NaN (black) / "
                 "refused (grey)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
