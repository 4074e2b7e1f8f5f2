"""``python -m train``: train PPO or SAC on a ``particle_env`` task, then evaluate it.

One run writes one folder ``<out>/<env>-<algo>-<seed>-<time>/`` holding the resolved config
(``config.json``), the final model (``model.zip``) with its ``VecNormalize`` statistics
(``vecnormalize.pkl``), the best model of the periodic evaluations (``best_model.zip``,
``best_vecnormalize.pkl``), ``evaluations.npz``, the training episodes (``monitor.csv``),
TensorBoard logs (``tb/``) and ``summary.json`` with timesteps, wall time and the environment's
share of it (time inside the vector env's ``step``/``reset`` calls over total training time).
At the end ``train.evaluate`` scores the final model against a random and a scripted policy
(``results.json``, ``learning_curve.png``, ``episodes.gif``) and prints the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from .config import config_path, load_config, model_kwargs
from .vec import full_id, make_env, short_id, timer_of

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
ENGINES = ("sb3", "rllib")
RLLIB_ONLY = ("env_runners", "envs_per_runner", "address")


@dataclass
class Args:
    """Command-line arguments of ``python -m train``."""

    env: str = "ChainReach-v0"
    """env id, with or without the ``particle_env/`` namespace"""
    algo: str = "ppo"
    """ppo or sac"""
    timesteps: int | None = None
    """total env steps (default: the config's)"""
    n_envs: int | None = None
    """parallel copies in the native vector env (default: the config's)"""
    seed: int = 0
    """seed of the model, the training envs (seed + i) and the eval envs (seed + 10_000 + i)"""
    out: str = "runs"
    """parent folder of the run folder"""
    config: str | None = None
    """TOML config file (default: train/configs/<env>.toml)"""
    threads: int = 1
    """torch threads (1 is fastest for these small networks on a shared 2-core machine)"""
    quick: bool = False
    """smoke run: a few hundred steps, small rollouts, one short evaluation"""
    progress: bool = True
    """show SB3's progress bar"""
    env_kwargs: str | None = None
    """JSON object of env constructor arguments, merged over the config's"""
    eval_episodes: int | None = None
    """episodes of the final ``train.evaluate`` run (default 100, 4 with --quick; 0: skip)"""
    eval_freq: int | None = None
    """total env steps between periodic evaluations (default: the config's)"""
    engine: str = "sb3"
    """sb3 (Stable-Baselines3, the default) or rllib (Ray RLlib, local or on a cluster)"""
    env_runners: int | None = None
    """rllib: env runners sampling in parallel, each its own process (default: the config's)"""
    envs_per_runner: int | None = None
    """rllib: copies of the native vector env in each env runner (default: the config's)"""
    address: str | None = None
    """rllib: the Ray cluster to join ("auto" or host:port); default: start one here"""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` into ``Args`` (one option per field, help from the field docstrings)."""
    p = argparse.ArgumentParser(prog="python -m train", description=__doc__.splitlines()[0])
    helps = _field_docs()
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type == "bool":
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                           help=helps.get(f.name))
        else:
            kind = int if "int" in str(f.type) else str
            p.add_argument(flag, type=kind, default=f.default, help=helps.get(f.name))
    ns = p.parse_args(argv)
    args = Args(**vars(ns))
    if args.algo not in ALGOS:
        p.error(f"--algo must be one of {sorted(ALGOS)}, got {args.algo!r}")
    if args.engine not in ENGINES:
        p.error(f"--engine must be one of {ENGINES}, got {args.engine!r}")
    if args.engine == "sb3":
        given = [f.name for f in dataclasses.fields(Args)
                 if f.name in RLLIB_ONLY and getattr(args, f.name) is not None]
        if given:
            flags = ", ".join("--" + name.replace("_", "-") for name in given)
            p.error(f"{flags} apply to --engine rllib only")
    elif args.n_envs is not None:
        p.error("--n-envs applies to --engine sb3; RLlib runs take --env-runners and "
                "--envs-per-runner")
    return args


def _field_docs() -> dict[str, str]:
    """The docstring under each ``Args`` field (CleanRL style), read from the source."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(Args))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = nxt.value.value  # type: ignore[attr-defined, union-attr]
    return docs


class SaveNormalizeCallback(BaseCallback):
    """On a new best evaluation, save the ``VecNormalize`` stats beside ``best_model.zip``."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path

    def _on_step(self) -> bool:
        env = self.model.get_vec_normalize_env()
        if env is not None:
            env.save(str(self.path))
        return True


class ReportCallback(BaseCallback):
    """After each periodic evaluation, pass its numbers to ``report`` (a sweep's trial)."""

    def __init__(self, report: Callable[[dict[str, float]], None]) -> None:
        super().__init__()
        self.report = report

    def _on_step(self) -> bool:
        parent = self.parent
        assert isinstance(parent, EvalCallback)
        success = parent.evaluations_successes[-1] if parent.evaluations_successes else []
        self.report({"timesteps": float(self.num_timesteps),
                     "success_rate": float(np.mean(success)) if len(success) else 0.0,
                     "mean_return": float(parent.last_mean_reward)})
        return True


def git_commit() -> str | None:
    """The repository's HEAD commit (for the record in config.json), if known."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def quick_overrides(cfg: dict[str, Any], algo: str) -> None:
    """Shrink a config for a smoke run (a few hundred steps, tiny rollouts and batches)."""
    cfg.update(timesteps=256, n_envs=min(cfg["n_envs"], 4), eval_freq=128, eval_episodes=2,
               eval_envs=2)
    m = cfg["model"]
    if algo == "ppo":
        m.update(n_steps=32, batch_size=32, n_epochs=1)
    else:
        m.update(learning_starts=32, batch_size=32, buffer_size=1_000)


def train(args: Args, overrides: dict[str, Any] | None = None,
          report: Callable[[dict[str, float]], None] | None = None) -> Path:
    """Train one model; returns the run folder. ``overrides`` replace entries of the config's
    ``model`` table (a sweep's sample); ``report`` gets each periodic evaluation's numbers
    (``timesteps``, ``success_rate``, ``mean_return``)."""
    if args.engine == "rllib":
        from .rllib_engine import train_rllib

        return train_rllib(args, overrides, report)
    env_name = short_id(args.env)
    cfg_file = Path(args.config) if args.config else config_path(env_name)
    cfg = load_config(cfg_file, args.algo)
    if args.quick:
        quick_overrides(cfg, args.algo)
    if args.timesteps is not None:
        cfg["timesteps"] = args.timesteps
    if args.n_envs is not None:
        cfg["n_envs"] = args.n_envs
    if args.eval_freq is not None:
        cfg["eval_freq"] = args.eval_freq
    if args.env_kwargs:
        cfg["env_kwargs"] = {**cfg["env_kwargs"], **json.loads(args.env_kwargs)}
    if overrides:
        cfg["model"] = {**cfg["model"], **overrides}

    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = Path(args.out) / f"{env_name}-{args.algo}-{args.seed}-{stamp}"
    run.mkdir(parents=True, exist_ok=False)
    record = {"args": dataclasses.asdict(args), "env_id": full_id(args.env),
              "config_file": str(cfg_file), "config": cfg, "git_commit": git_commit(),
              "torch_threads": args.threads}
    (run / "config.json").write_text(json.dumps(record, indent=2) + "\n")

    # the envs step on Python threads over GIL-free kernels (sim.threads), never on numba's
    # OpenMP pool, whose start would reset this (tests/test_env_batch.py checks it)
    torch.set_num_threads(args.threads)
    kwargs = model_kwargs(cfg)
    gamma = kwargs.get("gamma", 0.99)
    norm = cfg["normalize"]
    norm = None if norm is False else {"gamma": gamma, **norm}
    env = make_env(args.env, cfg["n_envs"], args.seed, env_kwargs=cfg["env_kwargs"],
                   monitor_file=str(run / "monitor.csv"), normalize=norm)
    eval_env = make_env(args.env, cfg["eval_envs"], args.seed + 10_000,
                        env_kwargs=cfg["env_kwargs"], normalize=norm, training=False)
    if isinstance(eval_env, VecNormalize):
        eval_env.norm_reward = False

    model = ALGOS[args.algo]("MlpPolicy", env, seed=args.seed, verbose=0, device="cpu",
                             **kwargs)
    # the console shows the progress bar, or (without it) SB3's table of each rollout
    outputs = ["csv", "tensorboard"] if args.progress else ["stdout", "csv", "tensorboard"]
    model.set_logger(configure(str(run / "tb"), outputs))
    eval_cb = EvalCallback(eval_env, n_eval_episodes=cfg["eval_episodes"],
                           eval_freq=max(cfg["eval_freq"] // cfg["n_envs"], 1),
                           log_path=str(run), best_model_save_path=str(run),
                           deterministic=True, verbose=0,
                           callback_on_new_best=SaveNormalizeCallback(
                               run / "best_vecnormalize.pkl"),
                           callback_after_eval=None if report is None else ReportCallback(
                               report))
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=cfg["timesteps"], callback=eval_cb,
                progress_bar=args.progress)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    model.save(run / "model.zip")
    venv_norm = model.get_vec_normalize_env()
    if venv_norm is not None:
        venv_norm.save(str(run / "vecnormalize.pkl"))

    train_timer, eval_timer = timer_of(env), timer_of(eval_env)
    steps = int(model.num_timesteps)
    last_success = None
    ev = np.load(run / "evaluations.npz") if (run / "evaluations.npz").exists() else None
    if ev is not None and "successes" in ev and len(ev["successes"]):
        last_success = float(np.mean(ev["successes"][-1]))
    summary = {"env": env_name, "algo": args.algo, "seed": args.seed, "timesteps": steps,
               "wall_seconds": wall, "cpu_seconds": cpu, "steps_per_second": steps / wall,
               "env_seconds": train_timer.env_seconds,
               "env_share": train_timer.env_seconds / wall,
               "eval_env_seconds": eval_timer.env_seconds,
               "env_share_incl_eval": (train_timer.env_seconds + eval_timer.env_seconds)
               / wall, "last_eval_success": last_success, "n_envs": cfg["n_envs"]}
    (run / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    env.close()
    eval_env.close()
    print(f"\nrun folder: {run}")
    print(f"timesteps {steps} in {wall:.1f} s wall ({cpu:.1f} s CPU) = {steps / wall:.0f} "
          f"steps/s ({cfg['n_envs']} envs, {torch.get_num_threads()} torch thread(s))")
    print(f"env time: {train_timer.env_seconds:.2f} s = {100 * summary['env_share']:.1f}% "
          f"of training wall time ({100 * summary['env_share_incl_eval']:.1f}% with the "
          "eval env)")
    if last_success is not None:
        print(f"last evaluation: success rate {100 * last_success:.0f}% over "
              f"{cfg['eval_episodes']} episodes")
    return run


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train``: train, then evaluate against the baselines."""
    args = parse_args(argv)
    try:
        run = train(args)
    except KeyError as exc:  # a config file without the engine's and algorithm's table
        print(f"python -m train: error: {exc.args[0]}", file=sys.stderr)
        return 2
    episodes = args.eval_episodes if args.eval_episodes is not None else (
        4 if args.quick else 100)
    if episodes > 0:
        from .evaluate import evaluate, format_table

        results = evaluate(run, episodes, gif_episodes=1 if args.quick else 4)
        print("\n" + format_table(results))
        print(f"results: {run / 'results.json'}\nlearning curve: {results['learning_curve']}"
              f"\nGIF: {results['gif']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
