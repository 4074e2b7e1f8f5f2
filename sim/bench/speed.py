"""Speed of the simulator: ``python -m sim.bench speed [--quick]``.

Prints, measured in one run (medians of repeats, after compilation; the cells of each table are
timed in turn, round by round, so that the shared machine's busy spells hit them all alike):
- a check of the machine's own speed during the first table (``core_timer``, ``memory_gbs``);
- ns per particle-step of every method on a chain with gravity, drag, springs and a floor, at
  n = 8, 1,024 and 100,000;
- the wall time of one ``step`` call on a one-particle scene (Python overhead included);
- what a scene pays for what it has: gravity only, gravity + floor, the full chain scene;
- the first-call time (import + build + first step) in a fresh process with a cold and a warm
  numba cache.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np
from numba import njit

import sim
from sim import aligned
from sim.bench.timing import interleaved, paired_ratio


def chain_scene(n: int, d: int = 2, *, springs: bool = True, drag: bool = True,
                floor: bool = True) -> sim.ParticleSystem:
    """A chain of ``n`` unit masses 0.1 m apart, 1 m above a floor, under gravity."""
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
        ps.add(sim.Plane(np.zeros(d), normal, restitution=0.5, friction=0.3))
    return ps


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
    """Import + build + first rk4 step in a fresh interpreter; ``cache_dir`` None: default cache."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                         capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench speed", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    args = parser.parse_args(argv)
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
    timers: dict[object, Callable[[], float]] = {
        (method, n): scene_timer(chain_scene(n), method, 2 * max(3, min(10_000, 250_000 // n)))
        for method in methods for n in sizes}
    timers["core"] = core_timer()
    table = interleaved(timers, repeats)
    for method in methods:
        row = [statistics.median(table[method, n]) for n in sizes]
        print(f"{method:<18}" + "".join(f"{v:>12.1f}" for v in row))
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
