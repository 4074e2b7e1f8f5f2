"""The first step in a fresh process: with an empty numba cache, and with the cache that run left.

``python -m sim.bench coldstart [--quick] [--envs]`` runs each row in a new interpreter with
``NUMBA_CACHE_DIR`` pointed at a new, empty folder ("cold": everything the row needs compiles),
then once more with that folder ("warm": the compiled kernels are loaded). Each time is measured
inside the new interpreter from before ``import sim`` (or ``import particle_env``) to the end of
the first step; the import share is printed beside it. Interpreter start-up is not included.

The rows are the scenes the README's speed section shows, the chain scene (gravity, drag,
springs, a floor) with every method at n = 1,024, streamed at n = 100,000, in 3-D, and with
gravity alone, and, with ``--envs``, every registered ``particle_env`` task's ``gym.make`` +
``reset`` + ``step``. A row with an empty cache compiles only its own scene's kernels
(``sim.kernels.specialise``); the generic kernels that compiled every method, force and
dimension whatever the scene took 20-30 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap

import sim
from sim.bench.speed import FLOOR_FRICTION

#: build a scene with ``sim.bench.speed.chain_scene`` and take one step; prints import and
#: total seconds
_SCENE = """
import time
t0 = time.perf_counter()
import sim
from sim.bench.speed import chain_scene
t1 = time.perf_counter()
ps = chain_scene({n}, {d}, springs={springs}, drag={drag}, floor={floor}, friction={friction})
ps.step(1e-4, {method!r})
print(t1 - t0, time.perf_counter() - t0)
"""

_ENV = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import particle_env
t1 = time.perf_counter()
env = gym.make({env_id!r})
env.reset(seed=0)
env.step(env.action_space.sample())
print(t1 - t0, time.perf_counter() - t0)
"""


def scene_rows(quick: bool) -> list[tuple[str, str]]:
    """(label, snippet) for the README's scenes."""
    def scene(method: str, n: int, d: int = 2, springs: bool = True, drag: bool = True,
              floor: bool = True) -> str:
        return _SCENE.format(n=n, d=d, springs=springs, drag=drag, floor=floor, method=method,
                             friction=FLOOR_FRICTION.get(method, 0.3))

    rows = [(f"chain n=1024 {method}" + (" (no friction)" if method in FLOOR_FRICTION else ""),
             scene(method, 1024))
            for method in (("rk4",) if quick else sim.METHODS)]
    rows.append(("chain n=100000 rk4 (streamed)", scene("rk4", 100_000)))
    if not quick:
        rows.append(("chain n=100000 symplectic_euler (streamed)",
                     scene("symplectic_euler", 100_000)))
        rows.append(("3-D chain n=1024 rk4", scene("rk4", 1024, 3)))
        rows.append(("gravity only n=1024 rk4",
                     scene("rk4", 1024, springs=False, drag=False, floor=False)))
    return rows


def env_rows(quick: bool) -> list[tuple[str, str]]:
    """(label, snippet) for every registered task (``particle_env`` must be installed)."""
    import gymnasium as gym

    import particle_env  # noqa: F401  (registers the tasks)

    ids = [k for k in gym.registry if k.startswith("particle_env/")]
    if quick:
        ids = ids[:2]
    return [(f"make + step {env_id.split('/')[1]}", _ENV.format(env_id=env_id))
            for env_id in ids]


def fresh_process(snippet: str, cache_dir: str) -> tuple[float, float]:
    """(import s, total s) of ``snippet`` run in a new interpreter with ``cache_dir`` as numba's
    cache (the generated kernels of ``sim.kernels.specialise`` go there too)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(snippet)], env=env,
                         check=True, capture_output=True, text=True)
    first, total = out.stdout.strip().splitlines()[-1].split()
    return float(first), float(total)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench coldstart", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a few rows")
    parser.add_argument("--envs", action="store_true",
                        help="also every particle_env task's first make + reset + step")
    args = parser.parse_args(argv)
    rows = scene_rows(args.quick) + (env_rows(args.quick) if args.envs else [])
    print(f"sim {sim.__version__} on {os.cpu_count()} cores: seconds from import to the end of "
          "the first step in a fresh process (import share in brackets)")
    print(f"{'row':<44}{'cold cache':>16}{'warm cache':>16}")
    for label, snippet in rows:
        with tempfile.TemporaryDirectory() as cache:
            cold = fresh_process(snippet, cache)
            warm = fresh_process(snippet, cache)
        print(f"{label:<44}{cold[1]:>8.2f} ({cold[0]:.2f}){warm[1]:>9.2f} ({warm[0]:.2f})",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
