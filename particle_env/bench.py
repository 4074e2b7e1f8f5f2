"""Speed of the particle envs, side by side with MuJoCo's Reacher-v5 when installed.

``python -m particle_env.bench [--quick]`` prints env steps per second (medians over rounds in
which every measurement runs once, in turn: see ``sim.bench.timing``) for
a single env of each task, the native ChainReach vector env at N = 1, 64, 256, 1024, the
ChainLift, RopeShape and ClothFold (picker tasks) ones at N = 64, 256, those of the tasks
controlled through a field (TornadoHerd, MagnetSteer, SoftWalker) at N = 256, the bare batched
simulation each runs on, the vector env's overhead over it, the ChainReach vector env at N = 256
stepping its physics on 1 and 2 threads and with the automatic choice (``num_threads=None``)
beside the most 2 threads could give it (the thread pool's ratio on compute-only calls as long
as that env step's physics, with the rest of the step serial),
Reacher-v5 (single and ``make_vec(..., 64, vectorization_mode="sync")``) and the first ``make``
time with a cold and a warm numba cache. Actions are drawn beforehand from a numpy Generator.
``--burner`` keeps the last core busy throughout (a pure-Python loop pinned to it), as another
process on a shared machine would.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np

from sim.bench.timing import fresh_process, interleaved, paired_ratio

VECTOR_NS = (1, 64, 256, 1024)
LIFT_NS = (64, 256)  # ChainLift-v0's vector env
ROPE_NS = (64, 256)  # RopeShape-v0's vector env
CLOTH_NS = (64, 256)  # ClothFold-v0's vector env (144 particles, implicit Euler: slow)
FIELD_N = 256  # the field-controlled tasks' vector envs
THREAD_N, THREADS = 256, (1, 2, None)  # ChainReach's vector env on 1, 2, automatic threads
#: each field-controlled task's target: vector env at N = 256 / sync Reacher-v5 at N = 64
FIELD_TARGETS = {"particle_env/TornadoHerd-v0": 5.0, "particle_env/MagnetSteer-v0": 20.0,
                 "particle_env/SoftWalker-v0": 10.0}
MAKE_SNIPPET = """
import time
t = time.perf_counter()
import gymnasium as gym
import particle_env
env = gym.make("particle_env/ChainReach-v0")
env.reset(seed=0)
env.action_space.seed(0)
env.step(env.action_space.sample())
print(time.perf_counter() - t)
"""


def median_rate(fn: Callable[[int], None], calls: int, repeats: int) -> float:
    """Median calls per second of ``fn(k)`` for k in range(calls), over ``repeats`` runs."""
    fn(0)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for k in range(calls):
            fn(k)
        times.append(time.perf_counter() - t)
    return calls / float(np.median(times))


def rate_timer(fn: Callable[[int], None], calls: int, per_call: int) -> Callable[[], float]:
    """A timer of one sample: ``fn(k)`` for k in range(calls); returns env steps per second,
    ``per_call`` env steps per call."""

    def timed() -> float:
        t = time.perf_counter()
        for k in range(calls):
            fn(k)
        return calls * per_call / (time.perf_counter() - t)

    return timed


def single_env_timer(env_id: str, steps: int, samples: int = 1) -> Callable[[], float]:
    """Env steps per second of ``gymnasium.make(env_id)`` (with its default wrappers), ``steps``
    steps per sample, under random actions that differ from sample to sample for ``samples``
    samples in a row (then repeat)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps * samples,
                                                    *env.action_space.shape))
    acts = acts.astype(np.float32)
    taken = [0]

    def step(k: int) -> None:
        _, _, terminated, truncated, _ = env.step(acts[taken[0]])
        taken[0] = (taken[0] + 1) % acts.shape[0]
        if terminated or truncated:
            env.reset()

    return rate_timer(step, steps, 1)


def thread_timer(env_id: str, n: int, calls: int, num_threads: int | None
                 ) -> Callable[[], float]:
    """Timer of the vector env at ``n`` copies stepping its physics on ``num_threads`` threads
    (``None``: automatic), in env steps per second."""
    import gymnasium as gym

    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        num_threads=num_threads)
    venv.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (calls, *venv.action_space.shape))
    acts = acts.astype(np.float32)
    for k in range(min(calls, 5)):  # compile, and let an automatic one measure its step
        venv.step(acts[k])
    return rate_timer(lambda k: venv.step(acts[k]), calls, n)


def _spin(out: np.ndarray, c: int, iters: int) -> None:
    """``iters`` dependent multiply-adds into ``out[c]``: work with no memory traffic."""
    x = 1.0 + c
    for _ in range(iters):
        x = x * 1.0000001 + 1e-9
    out[c] = x


def ceiling_timers(seconds: float, calls: int) -> tuple[Callable[[], float],
                                                         Callable[[], float]]:
    """Timers (calls per second) of a call of ``seconds`` of compute-only work in two halves,
    run one after the other on the calling thread, and on two threads through the pool that
    steps the batches (``sim.threads.pool``): the most two threads can give a call of this
    size on this machine, whatever the kernel."""
    from numba import njit

    from sim.threads import pool

    spin = njit(nogil=True)(_spin)  # not cached: it compiles in a fraction of a second
    out = np.zeros(2)
    spin(out, 0, 1000)
    start = time.perf_counter()
    spin(out, 0, 10_000_000)
    iters = max(int(seconds / 2 / ((time.perf_counter() - start) / 1e7)), 1)
    two = pool(2)

    def serial(k: int) -> None:
        spin(out, 0, iters)
        spin(out, 1, iters)

    def threaded(k: int) -> None:
        two.run(lambda c: spin(out, c, iters), 2)

    return rate_timer(serial, calls, 1), rate_timer(threaded, calls, 1)


def start_burner() -> subprocess.Popen[bytes]:
    """A pure-Python loop in another process, pinned to the last core: the other core busy."""
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    cores = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(burner.pid, {cores[-1]})
    return burner


def vector_timers(env_id: str, n: int, calls: int, num_threads: int | None = None
                  ) -> tuple[Callable[[], float], Callable[[], float]]:
    """Timers of the vector env and of the bare batched sim at ``n`` copies, both stepping
    their physics on ``num_threads`` threads, in env steps per second. The bare sim gets the
    same actions (written straight into its control forces) from the same start states."""
    import gymnasium as gym

    from sim.batch import BatchSystem

    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        num_threads=num_threads)
    venv.reset(seed=0)
    proto = venv.unwrapped.proto
    batch = BatchSystem(proto.system, n, num_threads=num_threads)
    batch.Y[...] = venv.unwrapped.batch.Y
    acts = np.random.default_rng(0).uniform(-1, 1, (calls, *venv.action_space.shape))
    acts = acts.astype(np.float32)
    rows, cols, scale = proto._act_rows, proto._act_cols, proto._act_scale

    def bare(k: int) -> None:
        batch.ctrl[:, rows, cols] = acts[k] * scale
        proto.advance_physics(batch)

    return rate_timer(lambda k: venv.step(acts[k]), calls, n), rate_timer(bare, calls, n)


def actuated_vector_timers(env_id: str, n: int, calls: int) -> tuple[Callable[[], float],
                                                                     Callable[[], float]]:
    """``vector_timers`` for a task actuated otherwise than by control forces (pickers, a
    field): the vector env under random actions, and the bare batched sim (the physics alone,
    the scene as it starts) from the same start states."""
    import gymnasium as gym

    from sim.batch import BatchSystem

    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    proto = venv.unwrapped.proto
    batch = BatchSystem(proto.system, n)
    batch.Y[...] = venv.unwrapped.batch.Y
    acts = np.random.default_rng(0).uniform(-1, 1, (calls, *venv.action_space.shape))
    acts = acts.astype(np.float32)

    def bare(k: int) -> None:
        proto.advance_physics(batch)

    return rate_timer(lambda k: venv.step(acts[k]), calls, n), rate_timer(bare, calls, n)


def reacher_timers(steps: int, calls: int) -> tuple[Callable[[], float],
                                                    Callable[[], float]] | None:
    """Timers of Reacher-v5, single and a sync vector of 64 (env steps per second), None
    without mujoco."""
    if importlib.util.find_spec("mujoco") is None:
        return None
    import gymnasium as gym

    single = single_env_timer("Reacher-v5", steps)
    venv = gym.make_vec("Reacher-v5", num_envs=64, vectorization_mode="sync")
    venv.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (calls, 64, 2)).astype(np.float32)
    return single, rate_timer(lambda k: venv.step(acts[k]), calls, 64)


def first_make_times() -> tuple[float, float]:
    """Seconds to import, make, reset and step ChainReach in a fresh process: with an empty
    numba cache (everything compiles) and again with the cache it left (warm)."""
    with tempfile.TemporaryDirectory() as cache:
        cold = fresh_process(MAKE_SNIPPET, cache)[0]
        warm = fresh_process(MAKE_SNIPPET, cache)[0]
    return cold, warm


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m particle_env.bench", description=__doc__)
    parser.add_argument("--quick", action="store_true",
                        help="fewer steps and rounds, no cold-cache make (about 20 s)")
    parser.add_argument("--burner", action="store_true",
                        help="keep the last core busy (a pure-Python loop pinned to it) "
                             "throughout, as another process on a shared machine would")
    args = parser.parse_args(argv)
    burner = start_burner() if args.burner else None
    try:
        return _report(args)
    finally:
        if burner is not None:
            burner.kill()


def _report(args: argparse.Namespace) -> int:
    import particle_env

    # short samples (10-60 ms), every one once per round, medians over the rounds
    steps, rounds = (500, 5) if args.quick else (2000, 15)
    env_steps = 4096 if args.quick else 8192  # per sample of a vector env
    chain = "particle_env/ChainReach-v0"
    timers: dict[object, Callable[[], float]] = {}
    lift = particle_env.CHAIN_LIFT_ID
    rope = particle_env.ROPE_SHAPE_ID
    fields = particle_env.FIELD_ENV_IDS
    for env_id in (*particle_env.FORCE_ENV_IDS, rope, *fields):
        timers["single", env_id] = single_env_timer(env_id, steps)
    for n in VECTOR_NS:
        # about the same number of env steps (and seconds) per sample at every N
        calls = max(min(env_steps // n, steps // 5), 5)
        timers["vector", n], timers["bare", n] = vector_timers(chain, n, calls)
    for n in LIFT_NS:
        calls = max(min(env_steps // n, steps // 5), 5)
        timers["vector", lift, n], timers["bare", lift, n] = vector_timers(lift, n, calls)
    for n in ROPE_NS:
        calls = max(min(env_steps // n, steps // 5), 5)
        timers["vector", rope, n], timers["bare", rope, n] = actuated_vector_timers(rope, n,
                                                                                    calls)
    for env_id in fields:
        calls = max(min(env_steps // FIELD_N, steps // 5), 5)
        timers["vector", env_id], timers["bare", env_id] = actuated_vector_timers(
            env_id, FIELD_N, calls)
    cloth = particle_env.CLOTH_FOLD_ID
    # a ClothFold step costs ~1,000x a ChainReach one: a few calls per sample for the vector
    # env; for the single one a whole episode per sample, each with actions of its own: its
    # cost swings with the cloth's motion (no CG iterations at rest, 50-110 per substep while
    # a picker drags it), and one episode's random pickers may never reach the cloth
    from .cloth_fold import ClothFoldEnv

    timers["single", cloth] = single_env_timer(cloth, ClothFoldEnv.default_max_episode_steps,
                                               10)
    for n in CLOTH_NS:
        timers["vector", cloth, n], timers["bare", cloth, n] = actuated_vector_timers(
            cloth, n, 2 if args.quick else 3)
    thread_calls = max(env_steps // THREAD_N, 5)
    for k in THREADS:
        timers["threads", k] = thread_timer(chain, THREAD_N, thread_calls, k)
    # the pool's ceiling for a call the size of the env step's physics on one thread (its
    # bare batch, three samples here), and that physics' share of a 1-thread env step
    _, timers["bare threads", 1] = vector_timers(chain, THREAD_N, thread_calls, 1)
    physics = THREAD_N / statistics.median(timers["bare threads", 1]() for _ in range(3))
    timers["ceiling", 1], timers["ceiling", 2] = ceiling_timers(physics, thread_calls)
    reacher = reacher_timers(steps // 4, 20)
    if reacher is not None:
        timers["reacher", 1], timers["reacher", 64] = reacher
    rates = interleaved(timers, rounds)

    def med(key: object) -> float:
        return statistics.median(rates[key])

    rows: list[tuple[str, str, str]] = []
    for env_id in (*particle_env.FORCE_ENV_IDS, rope, *fields):
        rows.append((f"single {env_id.split('/')[1]}", f"{med(('single', env_id)):,.0f}", ""))
    for n in VECTOR_NS:
        overhead = paired_ratio(rates["bare", n], rates["vector", n]) - 1
        rows.append((f"vector ChainReach N={n}", f"{med(('vector', n)):,.0f}",
                     f"bare sim {med(('bare', n)):,.0f}/s, overhead {overhead:+.0%}"))
    for n in LIFT_NS:
        overhead = paired_ratio(rates["bare", lift, n], rates["vector", lift, n]) - 1
        rows.append((f"vector ChainLift N={n}", f"{med(('vector', lift, n)):,.0f}",
                     f"bare sim {med(('bare', lift, n)):,.0f}/s, overhead {overhead:+.0%}"))
    for n in ROPE_NS:
        overhead = paired_ratio(rates["bare", rope, n], rates["vector", rope, n]) - 1
        rows.append((f"vector RopeShape N={n}", f"{med(('vector', rope, n)):,.0f}",
                     f"bare sim (physics only) {med(('bare', rope, n)):,.0f}/s, overhead "
                     f"{overhead:+.0%}"))
    rows.append(("single ClothFold-v0", f"{med(('single', cloth)):,.0f}", "random actions"))
    for n in CLOTH_NS:
        rows.append((f"vector ClothFold N={n}", f"{med(('vector', cloth, n)):,.0f}",
                     f"random actions; bare sim (physics only, cloth at rest) "
                     f"{med(('bare', cloth, n)):,.0f}/s"))
    for env_id in fields:
        overhead = paired_ratio(rates["bare", env_id], rates["vector", env_id]) - 1
        rows.append((f"vector {env_id.split('/')[1].removesuffix('-v0')} N={FIELD_N}",
                     f"{med(('vector', env_id)):,.0f}",
                     f"bare sim (physics only) {med(('bare', env_id)):,.0f}/s, overhead "
                     f"{overhead:+.0%}"))
    one = rates["threads", 1]
    for k in THREADS:
        note = ("" if k == 1 else
                f"{paired_ratio(rates['threads', k], one):.2f}x of 1 thread (target >= 1.7 "
                "on an idle machine, >= 0.95 with the other core busy)")
        rows.append((f"vector ChainReach N={THREAD_N}, {k or 'automatic'} thread(s)",
                     f"{med(('threads', k)):,.0f}", note))
    # what 2 threads could give at best: the pool's ceiling on the physics, the rest serial
    ceiling = paired_ratio(rates["ceiling", 2], rates["ceiling", 1])
    serial = 1.0 - paired_ratio(rates["threads", 1], rates["bare threads", 1])
    rows.append((f"  pool ceiling, {physics * 1e6:.0f} us compute-only calls", f"{ceiling:.2f}x",
                 f"2 threads / 1; with the env's serial share ({serial:.0%} of a step): at "
                 f"best {1.0 / (serial + (1.0 - serial) / ceiling):.2f}x of 1 thread"))
    if reacher is None:
        rows.append(("Reacher-v5 (MuJoCo)", "not installed",
                     'pip install "particle-gym[mujoco]" to compare'))
    else:
        single = paired_ratio(rates["single", chain], rates["reacher", 1])
        vector = paired_ratio(rates["vector", 256], rates["reacher", 64])
        rows.append(("single Reacher-v5", f"{med(('reacher', 1)):,.0f}",
                     f"ChainReach single / Reacher = {single:.1f}x (target >= 3)"))
        lift_ratio = paired_ratio(rates["vector", lift, 256], rates["reacher", 64])
        rows.append(("sync vector Reacher-v5 N=64", f"{med(('reacher', 64)):,.0f}",
                     f"ChainReach N=256 / this = {vector:.1f}x, ChainLift N=256 / this = "
                     f"{lift_ratio:.1f}x (target >= 20)"))
        rope_ratio = paired_ratio(rates["vector", rope, 256], rates["reacher", 64])
        rows.append(("  RopeShape N=256 / sync Reacher N=64", f"{rope_ratio:.1f}x",
                     "(target >= 5)"))
        cloth_ratio = paired_ratio(rates["vector", cloth, 256], rates["reacher", 64])
        rows.append(("  ClothFold N=256 / sync Reacher N=64", f"{cloth_ratio:.2f}x",
                     "(target >= 1)"))
        for env_id, target in FIELD_TARGETS.items():
            ratio = paired_ratio(rates["vector", env_id], rates["reacher", 64])
            name = env_id.split("/")[1].removesuffix("-v0")
            rows.append((f"  {name} N={FIELD_N} / sync Reacher N=64", f"{ratio:.1f}x",
                         f"(target >= {target:g})"))
    if args.quick:
        rows.append(("first make, cold / warm cache", "skipped", "(--quick)"))
    else:
        cold, warm = first_make_times()
        rows.append(("first make, cold / warm cache", f"{cold:.2f} s / {warm:.2f} s",
                     "import + make + reset + step in a fresh process"))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in [*rows, ("", "env steps/s", "")])
    print(f"{'measurement':<{w0}}  {'env steps/s':>{w1}}  notes")
    print("-" * (w0 + w1 + 40))
    for name, value, note in rows:
        print(f"{name:<{w0}}  {value:>{w1}}  {note}")
    print(f"medians over {rounds} rounds, every measurement once per round in turn; overhead = "
          "(bare sim rate / vector env rate) - 1 (target < 30%) and the x ratios are medians of "
          "the per-round ratios")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
