"""``python -m train.bench_rllib [--env ENV] [--envs-per-runner M] [--quick]``: RLlib's sampling
throughput on a task, with the native vector env in each env runner against RLlib's own
vectorisation of single envs (``gym_env_vectorize_mode="sync"``), with 1 and 2 env runners.

Each measurement builds PPO with the task's ``[rllib_ppo]`` config, lets every env runner
sample once (compilation, first resets), then times rounds in which all runners sample
``--steps`` env steps each in parallel (``EnvRunner.sample``: the RLModule's forward pass, the
connectors and the env, as in training; the episodes stay in the runners). It prints env steps
per second, medians over the rounds, and the ratio of native to sync.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Any

from .config import config_path
from .rllib_engine import NORMALIZE, build_config, load_rllib_config
from .vec import short_id


def sampling_rate(env: str, runners: int, per_runner: int, mode: str, steps: int,
                  rounds: int) -> float:
    """Median env steps per second of ``runners`` env runners of ``per_runner`` copies each
    sampling ``steps`` env steps per round (``mode``: ``"vector_entry_point"`` or ``"sync"``)."""
    cfg = load_rllib_config(config_path(short_id(env)), "ppo")
    cfg["normalize"] = dict(NORMALIZE)  # both modes alike: no observation or reward filter
    algo = build_config(env, "ppo", cfg, seed=0, env_runners=runners,
                        envs_per_runner=per_runner, vectorize=mode).build_algo()

    def sample(runner: Any) -> int:
        runner.sample(num_timesteps=steps)
        return steps

    try:
        group = algo.env_runner_group
        group.foreach_env_runner(sample, local_env_runner=False)  # warm up
        rates = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            done = sum(group.foreach_env_runner(sample, local_env_runner=False))
            rates.append(done / (time.perf_counter() - t0))
    finally:
        algo.stop()
    return statistics.median(rates)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train.bench_rllib``."""
    p = argparse.ArgumentParser(prog="python -m train.bench_rllib",
                                description=__doc__.split("\n")[0])
    p.add_argument("--env", default="ChainReach-v0", help="env id")
    p.add_argument("--envs-per-runner", type=int, default=64, help="copies per env runner")
    p.add_argument("--steps", type=int, default=None, help="env steps per runner per round")
    p.add_argument("--rounds", type=int, default=None, help="timed rounds per measurement")
    p.add_argument("--quick", action="store_true", help="fewer, shorter rounds")
    a = p.parse_args(argv)
    import ray

    steps = a.steps or (a.envs_per_runner * (10 if a.quick else 50))
    rounds = a.rounds or (2 if a.quick else 5)
    ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        rows = []
        for runners in (1, 2):
            if runners > cpus:
                rows.append((runners, None, None))
                continue
            native = sampling_rate(a.env, runners, a.envs_per_runner, "vector_entry_point",
                                   steps, rounds)
            sync = sampling_rate(a.env, runners, a.envs_per_runner, "sync", steps, rounds)
            rows.append((runners, native, sync))
    finally:
        ray.shutdown()
    print(f"RLlib PPO sampling, {short_id(a.env)}, {a.envs_per_runner} copies per env runner, "
          f"{steps} env steps per runner per round, medians of {rounds} rounds, {cpus} CPUs")
    print(f"{'env runners':>11}  {'native vector env':>17}  {'RLlib sync (single envs)':>24}"
          f"  {'native / sync':>13}")
    for runners, native, sync in rows:
        if native is None or sync is None:
            print(f"{runners:>11}  {'(needs more CPUs)':>17}")
            continue
        print(f"{runners:>11}  {native:>17,.0f}  {sync:>24,.0f}  {native / sync:>12.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
