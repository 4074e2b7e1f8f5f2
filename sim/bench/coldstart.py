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

Two rows give the floor under every other: numba's own cost in a fresh process, ``import numpy``
and ``numba`` and the first call of a one-line cached kernel (numba sets up its typing and
lowering registries on the first compile or load), then the same with ``import gymnasium``. When
SciPy is installed, numba imports ``scipy.linalg`` in that set-up; ``--hide-scipy`` runs every row
as in an install without SciPy (``particle-gym[env]`` alone; the benches and tests install it).

Each row runs as a user's process would (``sim.bench.timing.fresh_process``): the bytecode of
``sim`` and ``particle_env`` is written first, as ``pip install`` does, and Python's default of
writing bytecode holds (``PYTHONDONTWRITEBYTECODE`` is dropped), so a warm row reads the
bytecode of the kernel modules generated for its scene, as a user's second run does. An env
row seeds its action space, so its cold and warm runs take the same first step.
"""

from __future__ import annotations

import argparse
import os
import tempfile

import sim
from sim.bench import timing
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
env.action_space.seed(0)  # the cold and the warm run take the same first step
env.step(env.action_space.sample())
print(t1 - t0, time.perf_counter() - t0)
"""


#: the floor rows' kernel, a module of its own in the row's cache folder
_FLOOR_KERNEL = """
from numba import njit


@njit(cache=True)
def total(a):
    return a.sum()
"""

_FLOOR = """
import os, sys, time
folder = os.path.join(os.environ["NUMBA_CACHE_DIR"], "floor")
if not os.path.exists(os.path.join(folder, "floor_kernel.py")):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "floor_kernel.py"), "w") as f:
        f.write({source!r})
sys.path.insert(0, folder)
t0 = time.perf_counter()
import numpy as np
import numba
{gym}t1 = time.perf_counter()
import floor_kernel
floor_kernel.total(np.zeros(4))
print(t1 - t0, time.perf_counter() - t0)
"""

#: put before a snippet: ``import scipy`` then raises ImportError, as without SciPy installed
_HIDE_SCIPY = 'import sys\nsys.modules["scipy"] = None\n'


def floor_rows() -> list[tuple[str, str]]:
    """(label, snippet) for numba's own first-call cost, without and with gymnasium."""
    return [("numba floor: one-line kernel", _FLOOR.format(source=_FLOOR_KERNEL, gym="")),
            ("numba floor + import gymnasium",
             _FLOOR.format(source=_FLOOR_KERNEL, gym="import gymnasium\n"))]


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
    cache (``sim.bench.timing.fresh_process``)."""
    first, total = timing.fresh_process(snippet, cache_dir)
    return first, total


def _has_scipy() -> bool:
    import importlib.util
    return importlib.util.find_spec("scipy") is not None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench coldstart", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a few rows")
    parser.add_argument("--envs", action="store_true",
                        help="also every particle_env task's first make + reset + step")
    parser.add_argument("--hide-scipy", action="store_true",
                        help="run every row as without SciPy installed")
    args = parser.parse_args(argv)
    rows = floor_rows() + scene_rows(args.quick) + (env_rows(args.quick) if args.envs else [])
    if args.hide_scipy:
        rows = [(label, _HIDE_SCIPY + snippet) for label, snippet in rows]
    compiled = timing.precompile()
    print(f"sim {sim.__version__} on {os.cpu_count()} cores: seconds from import to the end of "
          "the first step in a fresh process (import share in brackets)")
    print("SciPy " + ("hidden" if args.hide_scipy else "installed" if _has_scipy() else
                      "not installed") + "; bytecode of sim and particle_env "
          + ("written first" if compiled else "not written (a folder is read-only)"))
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
