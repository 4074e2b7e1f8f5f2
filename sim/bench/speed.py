"""Speed of the simulator: ``python -m sim.bench speed [--quick]``.

Prints, measured in one run (medians of repeats, after compilation; the cells of each table are
timed in turn, round by round, so that the shared machine's busy spells hit them all alike):
- a check of the machine's own speed during the first table (``core_timer``, ``memory_gbs``);
- ns per particle-step of every method on a chain with gravity, drag, springs and a floor, at
  n = 8, 1,024 and 100,000;
- the wall time of one ``step`` call on a one-particle scene (Python overhead included);
- what a scene pays for what it has: gravity only, gravity + floor, the full chain scene;
- the first-call time (import + build + first step) in a fresh process with a cold and a warm
  numba cache;
- the fixed cost of a small scene (``fixed_cost``): building a two-particle spring scene and a
  one-particle projectile (accuracy problems 1 and 3), their first ``run``, and a warm ``step``,
  in us, timed with cold and with warm caches. ``--fixed-cost`` prints only that table.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import tempfile
import time
from collections.abc import Callable

import numpy as np
from numba import njit

import sim
from sim import aligned
from sim.bench.accuracy import problems
from sim.bench.timing import K, fresh_process, interleaved, paired_ratio


def chain_scene(n: int, d: int = 2, *, springs: bool = True, drag: bool = True,
                floor: bool = True, friction: float = 0.3) -> sim.ParticleSystem:
    """A chain of ``n`` unit masses 0.1 m apart, 1 m above a floor (Coulomb coefficient
    ``friction``), under gravity."""
    x = np.zeros((n, d))
    x[:, 0] = 0.1 * np.arange(n)
    x[:, 1] = 1.0
    ps = sim.ParticleSystem(x, m=1.0)
    g = np.zeros(d)
    g[1] = -9.81
    ps.add(sim.Gravity(g))
    if drag:
        ps.add(sim.ViscousDrag(0.1))
    if springs and n > 1:
        pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
        ps.add(sim.DampedSprings(pairs, ks=1e3, kd=1.0))
    if floor:
        normal = np.zeros(d)
        normal[1] = 1.0
        ps.add(sim.Plane(np.zeros(d), normal, restitution=0.5, friction=friction))
    return ps


#: the chain's floor friction for the methods that refuse friction (``check_friction``)
FLOOR_FRICTION = {"yoshida4": 0.0}


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def scene_timer(ps: sim.ParticleSystem, method: str, steps: int) -> Callable[[], float]:
    """A timer that runs ``steps`` steps of ``ps`` from its state now and returns ns per
    particle-step."""
    start = ps.get_state()

    def timed() -> float:
        ps.set_state(start)
        t0 = time.perf_counter()
        ps.run(steps * 1e-4, 1e-4, method)
        return (time.perf_counter() - t0) / (steps * ps.n) * 1e9

    return timed


def interleaved_ns_per_particle_step(scenes: dict[str, sim.ParticleSystem], method: str,
                                     steps: int, repeats: int) -> dict[str, list[float]]:
    """ns per particle-step of several scenes with one method and step count, ``interleaved``."""
    return interleaved({name: scene_timer(ps, method, steps) for name, ps in scenes.items()},
                       repeats)


@njit(cache=True)
def _triads(a: np.ndarray, b: np.ndarray, c: np.ndarray, reps: int) -> None:
    """a = b + c / 2, ``reps`` times (b[0] changes between rounds, so they cannot be merged)."""
    for _ in range(reps):
        for i in range(a.shape[0]):
            a[i] = b[i] + 0.5 * c[i]
        b[0] = a[-1]


def core_timer(reps: int = 2_000) -> Callable[[], float]:
    """A timer of the core alone, independent of the simulator: ns per element of a
    vectorised triad over three 4 KB arrays, which stay in the L1 cache (the load, store and
    arithmetic units the kernels use, without memory). Timed among the simulator's cells it
    shows the machine's own speed during the table, which tells a slow machine from a slow
    kernel."""
    a, b, c = aligned.zeros(512), aligned.zeros(512) + 1.0, aligned.zeros(512) + 1.0
    _triads(a, b, c, 1)

    def timed() -> float:
        t0 = time.perf_counter()
        _triads(a, b, c, reps)
        return (time.perf_counter() - t0) / (reps * a.shape[0]) * 1e9

    return timed


def memory_gbs() -> float:
    """GB/s of a triad over three 32 MB arrays (the memory bus), median of 5."""
    a, b, c = np.zeros(4_000_000), np.ones(4_000_000), np.ones(4_000_000)
    return 3 * a.nbytes / _median_time(lambda: _triads(a, b, c, 1), 5) / 1e9


def step_call_us(ps: sim.ParticleSystem, method: str, calls: int, repeats: int) -> float:
    def go() -> None:
        for _ in range(calls):
            ps.step(1e-4, method)

    return _median_time(go, repeats) / calls * 1e6


_FIRST_CALL = (
    "import time; t0 = time.perf_counter(); import sim, numpy as np; "
    "ps = sim.ParticleSystem(np.zeros((2, 2)) + [[0, 1], [1, 1]], m=1.0); "
    "ps.add(sim.Gravity([0, -9.81]), sim.ViscousDrag(0.1), sim.DampedSprings([(0, 1)], 100.0), "
    "sim.Plane([0, 0], [0, 1])); ps.step(1e-3, 'rk4'); print(time.perf_counter() - t0)"
)


def first_call_seconds(cache_dir: str | None) -> float:
    """Import + build + first rk4 step in a fresh interpreter; ``cache_dir`` None: default cache
    (``sim.bench.timing.fresh_process``)."""
    return fresh_process(_FIRST_CALL, cache_dir)[0]


#: the fixed-cost table's rows: what each timer times (all in one process, kernels compiled)
FIXED_COST_ROWS = {
    "build": "construction (ParticleSystem + add)",
    "build+rk4": "construction + first run(1e-3, 1e-3, 'rk4')",
    "rk45 fixed": "construction + first run(T, dt, 'rk45') - the same run warm",
    "warm step": "warm step(1e-3, 'rk4')",
}
#: the scenes of the fixed-cost table: accuracy problems 1 and 3 (build, T and dt_max of each)
FIXED_COST_SCENES = {"1": "spring pair (n=2)", "3": "projectile (n=1)"}
RK45_TOLERANCES = {"rtol": 1e-6, "atol": 1e-9}


def fixed_cost_timers(build: Callable[[], sim.ParticleSystem], T: float,
                      dt: float) -> dict[str, Callable[[], float]]:
    """Timers (each returns seconds) of the fixed-cost rows for the scene ``build`` makes; the
    rk45 run covers ``T`` s from a first step of ``dt`` s. The ``"rk45 warm"`` timer runs the
    same rk45 run on a system that has been packed by a run of zero duration (which leaves its
    state, time and first step as they were): the run's physics alone."""
    warm = build()
    warm.run(1e-3, 1e-3, "rk4")

    def build_only() -> float:
        t0 = time.perf_counter()
        build()
        return time.perf_counter() - t0

    def build_rk4() -> float:
        t0 = time.perf_counter()
        build().run(1e-3, 1e-3, "rk4")
        return time.perf_counter() - t0

    def build_rk45() -> float:
        t0 = time.perf_counter()
        build().run(T, dt, "rk45", **RK45_TOLERANCES)
        return time.perf_counter() - t0

    def rk45_warm() -> float:
        ps = build()
        ps.run(0.0, dt, "rk45", **RK45_TOLERANCES)
        t0 = time.perf_counter()
        ps.run(T, dt, "rk45", **RK45_TOLERANCES)
        return time.perf_counter() - t0

    def warm_step() -> float:
        t0 = time.perf_counter()
        warm.step(1e-3, "rk4")
        return time.perf_counter() - t0

    return {"build": build_only, "build+rk4": build_rk4, "rk45 first": build_rk45,
            "rk45 warm": rk45_warm, "warm step": warm_step}


def warm_rk45_matches_fresh(build: Callable[[], sim.ParticleSystem], T: float,
                            dt: float) -> bool:
    """Whether the fixed-cost table's warm rk45 run gives bitwise the state and step counts of a
    fresh system's first run (so that their difference is the fixed cost alone)."""
    fresh, warm = build(), build()
    fresh.run(T, dt, "rk45", **RK45_TOLERANCES)
    warm.run(0.0, dt, "rk45", **RK45_TOLERANCES)
    warm.run(T, dt, "rk45", **RK45_TOLERANCES)
    return (np.array_equal(fresh.get_state(), warm.get_state())
            and fresh.last_run_stats == warm.last_run_stats)


#: how the fixed-cost table times its rows: one call of each timer in turn per round (the other
#: rows' code then fills the caches in between, as when a system is built among other work), or
#: runs of ``WARM_RUN`` calls of each (as when many systems are built in a loop)
FIXED_COST_MODES = {"cold": 1, "warm": 10}
WARM_RUN = FIXED_COST_MODES["warm"]


def _timed_in_runs(timers: dict[K, Callable[[], float]], calls: int,
                   run: int) -> dict[K, list[float]]:
    """Every timer's result over ``calls`` calls: each round calls every timer ``run`` times in
    a row, the timers in turn (as ``interleaved``, after one round of warm-up)."""
    out: dict[K, list[float]] = {key: [] for key in timers}
    for rep in range(-(-calls // run) + 1):
        for key, timed in timers.items():
            values = [timed() for _ in range(run)]
            if rep:
                out[key].extend(values)
    return out


def fixed_cost(repeats: int = 2000, run: int = 1) -> dict[str, dict[str, float]]:
    """The fixed-cost table, in us: per scene of ``FIXED_COST_SCENES``, the median of each row
    of ``FIXED_COST_ROWS`` over ``repeats`` calls, timed in runs of ``run`` consecutive calls
    of a timer, the timers of both scenes in turn each round (``FIXED_COST_MODES``). The rk45
    row is the median of the differences first run - warm run, call by call."""
    chosen = {p.key: p for p in problems() if p.key in FIXED_COST_SCENES}
    timers: dict[tuple[str, str], Callable[[], float]] = {}
    for key, prob in chosen.items():
        if not warm_rk45_matches_fresh(prob.build, prob.T, prob.dt_max):
            raise RuntimeError(f"problem {key}: a warm rk45 run differs from a fresh one")
        for row, timed in fixed_cost_timers(prob.build, prob.T, prob.dt_max).items():
            timers[key, row] = timed
    gc.collect()
    table = _timed_in_runs(timers, repeats, run)
    out: dict[str, dict[str, float]] = {}
    for key in chosen:
        us = {row: [1e6 * s for s in table[key, row]] for row in
              ("build", "build+rk4", "rk45 first", "rk45 warm", "warm step")}
        out[key] = {
            "build": statistics.median(us["build"]),
            "build+rk4": statistics.median(us["build+rk4"]),
            "rk45 fixed": statistics.median(a - b for a, b in zip(us["rk45 first"],
                                                                   us["rk45 warm"], strict=True)),
            "warm step": statistics.median(us["warm step"]),
        }
    return out


def print_fixed_cost(repeats: int) -> None:
    """Print ``fixed_cost(repeats, run)`` of both ``FIXED_COST_MODES`` as one table."""
    tables = {mode: fixed_cost(repeats, run) for mode, run in FIXED_COST_MODES.items()}
    print(f"Fixed cost of a small scene (us, medians of {repeats} calls; kernels compiled). "
          "cold: one call of each row in turn; warm: runs of "
          f"{WARM_RUN} calls of each row")
    columns = [(key, mode) for key in FIXED_COST_SCENES for mode in FIXED_COST_MODES]
    print(f"{'':<62}" + "".join(f"{FIXED_COST_SCENES[key]:>20}" for key in FIXED_COST_SCENES))
    print(f"{'':<62}" + "".join(f"{mode:>10}" for _, mode in columns))
    for row, text in FIXED_COST_ROWS.items():
        print(f"  {text:<60}" + "".join(f"{tables[mode][key][row]:>10.1f}"
                                        for key, mode in columns))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench speed", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    parser.add_argument("--fixed-cost", action="store_true",
                        help="print only the fixed-cost table of a small scene")
    args = parser.parse_args(argv)
    fixed_repeats = 2000  # each round takes well under a millisecond
    if args.fixed_cost:
        print_fixed_cost(fixed_repeats)
        return 0
    # many short samples (10-30 ms each for RK4), interleaved (sim.bench.timing): the medians
    # then ignore the machine's busy spells
    repeats = 5 if args.quick else 21
    sizes = [8, 1024] if args.quick else [8, 1024, 100_000]
    methods = [m for m in sim.METHODS if m not in sim.ADAPTIVE_METHODS]

    print(f"sim {sim.__version__} on {os.cpu_count()} cores; medians of {repeats} repeats\n")
    bus = [memory_gbs()]
    print("ns per particle-step, chain scene (gravity, drag, springs, floor), 2-D")
    print(f"{'method':<18}" + "".join(f"{'n=' + str(n):>12}" for n in sizes))
    # an even number of steps: the streamed kernels alternate two state buffers and copy back
    # after an odd count
    # yoshida4 refuses a plane with friction (sim.system.check_friction): its floor has none
    timers: dict[object, Callable[[], float]] = {
        (method, n): scene_timer(chain_scene(n, friction=FLOOR_FRICTION.get(method, 0.3)),
                                 method, 2 * max(3, min(10_000, 250_000 // n)))
        for method in methods for n in sizes}
    timers["core"] = core_timer()
    table = interleaved(timers, repeats)
    for method in methods:
        row = [statistics.median(table[method, n]) for n in sizes]
        note = "  (frictionless floor)" if method in FLOOR_FRICTION else ""
        print(f"{method:<18}" + "".join(f"{v:>12.1f}" for v in row) + note)
    bus.append(memory_gbs())
    core = table["core"]
    print("\nMachine check, not the simulator: an in-cache triad took "
          f"{statistics.median(core):.3f} ns per element (median; fastest round "
          f"{min(core):.3f}) timed in turn with the "
          f"table's cells; memory bandwidth before / after the table {bus[0]:.1f} / {bus[1]:.1f}"
          " GB/s")

    print("\nOne step() call, n = 1 (us, Python overhead included)")
    one = sim.ParticleSystem([[0.0, 1.0]])
    one.add(sim.Gravity([0.0, -9.81]), sim.Plane([0.0, 0.0], [0.0, 1.0]))
    for method in ("euler", "rk4"):
        print(f"  {method:<16}{step_call_us(one, method, 2000, repeats):8.2f}")

    print("\nWhat a scene pays for (rk4, n = 1024, ns per particle-step; ratios are medians of "
          "per-repeat ratios, the scenes timed in turn)")
    n = 1024
    steps = 200
    repeats = 15 if args.quick else 51
    scenes = {
        "gravity only": chain_scene(n, springs=False, drag=False, floor=False),
        "gravity + floor": chain_scene(n, springs=False, drag=False),
        "gravity + springs": chain_scene(n, drag=False, floor=False),
        "full chain scene": chain_scene(n),
        "3-D full chain scene": chain_scene(n, 3),
    }
    costs = interleaved_ns_per_particle_step(scenes, "rk4", steps, repeats)
    full = costs["full chain scene"]
    for name, cost in costs.items():
        ratio = paired_ratio(cost, full)
        print(f"  {name:<22}{statistics.median(cost):8.1f}   {ratio:6.3f} x full")  # vs 1/3

    print("\nFirst call in a fresh process: import sim + build + first rk4 step (s)")
    with tempfile.TemporaryDirectory() as tmp:
        cold = first_call_seconds(tmp)
        warm = first_call_seconds(tmp)
    print(f"  cold numba cache  {cold:7.2f}")
    print(f"  warm numba cache  {warm:7.2f}")

    print()
    print_fixed_cost(fixed_repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
