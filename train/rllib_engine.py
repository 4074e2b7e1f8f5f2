"""``python -m train --engine rllib``: the tasks trained with Ray RLlib (PPO or SAC on RLlib's
current API stack), locally or on a Ray cluster, with the run folder of the SB3 engine.

Each env runner steps the native batched vector env of the task: RLlib's ``gym.make_vec(...,
vectorization_mode="vector_entry_point")`` path, through ``env_creator`` below. RLlib seeds the
vector env of env runner ``w`` with ``seed + w``, so two runners' copies would share 31 of 32
random streams; ``env_creator`` wraps the vector env (``RunnerEnv``) so that copy ``i`` of
runner ``w`` is seeded ``seed + (w - 1) M + i`` (``M`` copies per runner, the local runner
counting as ``w = 1``): every copy of the run its own stream, and each copy still the single
env of that seed, bitwise.

A run folder ``<out>/<env>-rllib-<algo>-<seed>-<time>/`` holds ``config.json``, the RLlib
checkpoint (``checkpoint/``), TensorBoard logs (``tb/``), ``progress.csv`` (one row per
training iteration), ``evaluations.npz`` (deterministic evaluations every ``eval_freq``
steps, in the layout of SB3's ``EvalCallback``, so ``train.evaluate``'s learning curve reads
it), ``runners.json`` (the node, env steps and env seconds of every env runner) and
``summary.json``;
``python -m train.evaluate RUN`` then adds ``results.json``, the learning curve and the GIF as
for an SB3 run.

The hyperparameters are the ``[rllib_ppo]`` and ``[rllib_sac]`` tables of the task's config
file (``train/configs/<env>.toml``): ``env_runners``, ``envs_per_runner``, ``timesteps``,
``eval_freq``, ``eval_episodes``, ``env_kwargs``, ``training`` (keyword arguments of RLlib's
``AlgorithmConfig.training``) and ``model`` (RLlib's ``model_config``, e.g.
``fcnet_hiddens``) and ``normalize``, SB3's ``VecNormalize`` options in RLlib's terms:
``norm_obs`` (RLlib's ``MeanStdFilter`` connector on every env runner, its running mean and
standard deviation merged across runners and saved in the checkpoint, so ``load_policy``
filters observations as training saw them), ``clip_obs``, ``norm_reward`` (Gymnasium's
``NormalizeReward`` vector wrapper on each runner's env with the training ``gamma``: rewards
divided by the running standard deviation of the discounted return, as ``VecNormalize``
does; RLlib's ``episode_return_mean`` in ``progress.csv`` is then in those units, while the
evaluations in ``evaluations.npz`` are the task's own returns) and ``clip_reward``.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from .config import config_path, load_table
from .vec import full_id, short_id

if TYPE_CHECKING:
    from .__main__ import Args

#: defaults of an ``[rllib_<algo>]`` table
DEFAULTS: dict[str, Any] = {"env_runners": 1, "envs_per_runner": 16, "timesteps": 200_000,
                            "eval_freq": 50_000, "eval_episodes": 50, "env_kwargs": {},
                            "training": {}, "model": {}, "normalize": {}}
#: the keys of a ``normalize`` table, with their defaults (SB3's ``VecNormalize``'s)
NORMALIZE = {"norm_obs": False, "norm_reward": False, "clip_obs": 10.0, "clip_reward": 10.0}
#: the name under which ``env_creator`` is registered with Ray Tune's registry
RLLIB_ENV = "particle_env_rllib"
Report = Callable[[dict[str, float]], None]


def load_rllib_config(path: Path, algo: str) -> dict[str, Any]:
    """The ``[rllib_<algo>]`` table of ``path`` over ``DEFAULTS``."""
    cfg = copy.deepcopy(DEFAULTS)
    cfg.update(load_table(path, f"rllib_{algo}"))
    unknown = sorted(set(cfg["normalize"]) - set(NORMALIZE))
    if unknown:
        raise ValueError(f"{path}: [rllib_{algo}] normalize has unknown keys {unknown}; "
                         f"allowed: {sorted(NORMALIZE)}")
    cfg["normalize"] = {**NORMALIZE, **cfg["normalize"]}
    return cfg


class RunnerEnv(gym.vector.VectorWrapper):
    """The native vector env of ``M`` copies in env runner ``w``, seeded and timed for RLlib.

    RLlib resets a runner's env once with a seed (``seed + w``), then unseeded; this wrapper
    turns that seeded reset into copy ``i`` seeded ``seed + (w - 1) M + i``, from the run's
    ``seed`` it is given (the local runner samples as ``w = 1``): distinct streams across
    runners, copy by copy the single env of that seed. The wrapper counts the env steps taken
    and the wall time inside ``step`` and ``reset`` (``env_steps``, ``env_seconds``), for
    ``runners.json`` and the env's share of the run. With ``reward_norm`` (``gamma``,
    ``clip``) the rewards it returns are normalised by Gymnasium's ``NormalizeReward`` and
    clipped to ``[-clip, clip]``, SB3's ``VecNormalize(norm_reward=True)``. As
    ``train.vec.TimedVecEnv`` does, it first resets and steps the env once, untimed, so that
    numba's one-off compilation or cache load is not counted.
    """

    def __init__(self, env: gym.vector.VectorEnv, worker_index: int, seed: int,
                 reward_norm: dict[str, float] | None = None) -> None:
        env.reset()
        env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
        if reward_norm is not None:
            env = gym.wrappers.vector.ClipReward(
                gym.wrappers.vector.NormalizeReward(env, gamma=reward_norm["gamma"]),
                -reward_norm["clip"], reward_norm["clip"])
        super().__init__(env)
        self.first_seed = int(seed) + (max(int(worker_index), 1) - 1) * env.num_envs
        self.env_steps = 0
        self.env_seconds = 0.0

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if isinstance(seed, (int, np.integer)):
            seed = [self.first_seed + i for i in range(self.num_envs)]
        t0 = time.perf_counter()
        out = self.env.reset(seed=seed, options=options)
        self.env_seconds += time.perf_counter() - t0
        return out

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        t0 = time.perf_counter()
        out = self.env.step(actions)
        self.env_seconds += time.perf_counter() - t0
        self.env_steps += self.num_envs
        return out


def env_creator(ctx: Any) -> gym.Env | gym.vector.VectorEnv:
    """RLlib's env creator for a particle task: ``ctx`` (an ``EnvContext``) holds ``env_id``,
    the run's ``seed``, the env's constructor arguments and, when RLlib asks for a vector env,
    ``num_envs``."""
    import particle_env  # noqa: F401  (registers the ids in this worker process)

    kwargs = dict(ctx)
    env_id = kwargs.pop("env_id")
    seed = kwargs.pop("seed", 0)
    reward_norm = kwargs.pop("reward_norm", None)
    num_envs = kwargs.pop("num_envs", None)
    if num_envs is None:
        return gym.make(env_id, **kwargs)
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **kwargs)
    return RunnerEnv(venv, getattr(ctx, "worker_index", 1), seed, reward_norm)


def build_config(env: str, algo: str, cfg: dict[str, Any], seed: int, *,
                 env_runners: int | None = None, envs_per_runner: int | None = None,
                 vectorize: str = "vector_entry_point") -> Any:
    """RLlib's ``AlgorithmConfig`` of a run: the task's env (``env_creator``; with
    ``vectorize="sync"`` RLlib's own vectorisation of single envs instead of the native vector
    env), ``env_runners`` runners of ``envs_per_runner`` copies (the config's by default; 0
    runners: sampling in the driver), the config's ``training`` and ``model`` tables, the
    success-rate callback, the learner in the driver process, torch with one thread; the
    config's ``normalize`` table as the module docstring says."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.algorithms.sac import SACConfig
    from ray.tune.registry import register_env

    register_env(RLLIB_ENV, env_creator)
    config = {"ppo": PPOConfig, "sac": SACConfig}[algo]()
    runners = cfg["env_runners"] if env_runners is None else env_runners
    per_runner = cfg["envs_per_runner"] if envs_per_runner is None else envs_per_runner
    norm = {**NORMALIZE, **cfg.get("normalize", {})}
    env_config = {"env_id": full_id(env), "seed": seed, **cfg["env_kwargs"]}
    if norm["norm_reward"]:
        if vectorize != "vector_entry_point":
            raise ValueError("normalize.norm_reward needs the native vector env "
                             "(vectorize='vector_entry_point')")
        env_config["reward_norm"] = {"gamma": float(cfg["training"].get("gamma", 0.99)),
                                     "clip": float(norm["clip_reward"])}
    config.environment(env=RLLIB_ENV, env_config=env_config)
    config.env_runners(num_env_runners=runners, num_envs_per_env_runner=per_runner,
                       gym_env_vectorize_mode=vectorize, num_cpus_per_env_runner=1)
    if norm["norm_obs"]:
        config.env_runners(env_to_module_connector=functools.partial(
            _mean_std_filter, clip=float(norm["clip_obs"])))
    config.learners(num_learners=0)
    config.training(**cfg["training"])
    config.rl_module(model_config=cfg["model"])
    config.callbacks(on_episode_end=_log_success)
    config.debugging(seed=seed, log_level="ERROR")
    config.framework("torch", torch_compile_learner=False)
    config.python_environment(extra_python_environs_for_worker={"OMP_NUM_THREADS": "1"})
    return config


def _mean_std_filter(env: Any, spaces: Any = None, device: Any = None, *,
                     clip: float) -> Any:
    """RLlib's ``MeanStdFilter`` connector clipping at ``clip`` (``normalize.norm_obs``)."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return MeanStdFilter(clip_by_value=clip)


def obs_filter(pipeline_state: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray] | None:
    """``obs (B, O) -> filtered obs`` of the ``MeanStdFilter`` in the state of an env-to-module
    connector pipeline (``ConnectorPipelineV2.get_state()``), frozen at its statistics
    (``None`` without one): what the trained module saw in training, computed as the filter
    computes it."""
    from ray.rllib.utils.filter import SMALL_NUMBER, RunningStat

    if "MeanStdFilter" not in pipeline_state:
        return None
    (state,) = pipeline_state["MeanStdFilter"].values()
    (stats,) = state["running_stats"]
    stat = RunningStat.from_state(stats)
    mean, std, clip = stat.mean.copy(), stat.std.copy(), state["clip_by_value"]

    def filtered(obs: np.ndarray) -> np.ndarray:
        out = (np.asarray(obs, dtype=np.float32) - mean) / (std + SMALL_NUMBER)
        if clip:
            out = np.clip(out, -clip, clip)
        return out.astype(np.float32)

    return filtered


def _algo_obs_filter(algo: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    """``obs_filter`` of a training ``Algorithm``, from its env runners' merged state."""
    from ray.rllib.core import COMPONENT_ENV_RUNNER, COMPONENT_ENV_TO_MODULE_CONNECTOR

    state = algo.get_state(components=f"{COMPONENT_ENV_RUNNER}/"
                                      f"{COMPONENT_ENV_TO_MODULE_CONNECTOR}")
    return obs_filter(state.get(COMPONENT_ENV_RUNNER, {})
                      .get(COMPONENT_ENV_TO_MODULE_CONNECTOR, {}))


def _log_success(*, episode: Any, metrics_logger: Any, **kwargs: Any) -> None:
    """Log each finished episode's ``is_success`` (mean over the last 100)."""
    info = episode.get_infos(-1)
    metrics_logger.log_value("is_success", float(bool(info.get("is_success", False))),
                             reduce="mean", window=100)


def deterministic_policy(module: Any, obs_filter: Callable[[np.ndarray], np.ndarray] | None
                         = None) -> Callable[[np.ndarray], np.ndarray]:
    """``obs (B, O) -> actions (B, A)`` of an RLModule: its action distribution made
    deterministic (the mean), clipped to the tasks' action box [-1, 1]; the observations
    first through ``obs_filter`` when given (``normalize.norm_obs``)."""
    import torch
    from ray.rllib.core.columns import Columns

    dist_cls = module.get_inference_action_dist_cls()

    def policy(obs: np.ndarray) -> np.ndarray:
        if obs_filter is not None:
            obs = obs_filter(obs)
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.from_numpy(
                np.asarray(obs, dtype=np.float32))})
            action = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS]).to_deterministic()
            return np.clip(action.sample().numpy(), -1.0, 1.0)

    return policy


def load_policy(checkpoint: Path) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy of an RLlib checkpoint (no Ray instance needed), with the
    observation filter it was trained with."""
    from ray.rllib.connectors.connector_pipeline_v2 import ConnectorPipelineV2
    from ray.rllib.core.rl_module.rl_module import RLModule

    path = Path(checkpoint) / "learner_group" / "learner" / "rl_module" / "default_policy"
    connector = Path(checkpoint) / "env_runner" / "env_to_module_connector"
    filt = obs_filter(ConnectorPipelineV2.from_checkpoint(str(connector)).get_state()) \
        if connector.is_dir() else None
    return deterministic_policy(RLModule.from_checkpoint(str(path)), filt)


def _scalars(result: dict[str, Any]) -> dict[str, float]:
    """The numbers of a training iteration worth logging."""
    runners = result.get("env_runners", {})
    out = {"timesteps": float(result.get("num_env_steps_sampled_lifetime", 0.0)),
           "episode_return_mean": float(runners.get("episode_return_mean", np.nan)),
           "episode_len_mean": float(runners.get("episode_len_mean", np.nan)),
           "success_rate": float(runners.get("is_success", np.nan)),
           "iteration_seconds": float(result.get("time_this_iter_s", np.nan))}
    return out


def train_rllib(args: Args, overrides: dict[str, Any] | None = None,
                report: Report | None = None) -> Path:
    """Train one RLlib model as ``args`` ask (``args.engine == "rllib"``); returns the run
    folder. ``overrides`` replace entries of the config's ``training`` table (a sweep's
    sample); ``report`` gets each evaluation's numbers (a sweep's trial reports them)."""
    import ray
    import torch
    from torch.utils.tensorboard import SummaryWriter

    from .__main__ import git_commit
    from .evaluate import rollout

    env_name = short_id(args.env)
    cfg_file = Path(args.config) if args.config else config_path(env_name)
    cfg = load_rllib_config(cfg_file, args.algo)
    if args.quick:
        cfg.update(timesteps=512, eval_freq=256, eval_episodes=2, envs_per_runner=4)
        cfg["training"] = {**cfg["training"], **QUICK_TRAINING[args.algo]}
    if overrides:
        cfg["training"] = {**cfg["training"], **overrides}
    for key, value in (("timesteps", args.timesteps), ("eval_freq", args.eval_freq),
                       ("env_runners", args.env_runners),
                       ("envs_per_runner", args.envs_per_runner)):
        if value is not None:
            cfg[key] = value
    if args.env_kwargs:
        cfg["env_kwargs"] = {**cfg["env_kwargs"], **json.loads(args.env_kwargs)}

    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = Path(args.out).resolve() / f"{env_name}-rllib-{args.algo}-{args.seed}-{stamp}"
    run.mkdir(parents=True, exist_ok=False)
    torch.set_num_threads(args.threads)
    started = not ray.is_initialized()
    if started:
        ray.init(address=args.address, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    record = {"args": dataclasses.asdict(args), "engine": "rllib", "env_id": full_id(args.env),
              "config_file": str(cfg_file), "config": cfg, "git_commit": git_commit(),
              "torch_threads": args.threads, "ray_version": ray.__version__,
              "cluster_resources": ray.cluster_resources()}
    (run / "config.json").write_text(json.dumps(record, indent=2, default=str) + "\n")

    algo = build_config(args.env, args.algo, cfg, args.seed).build_algo()
    writer = SummaryWriter(str(run / "tb"))
    evals: dict[str, list[Any]] = {"timesteps": [], "results": [], "ep_lengths": [],
                                   "successes": []}
    rows: list[dict[str, float]] = []
    next_eval = cfg["eval_freq"]
    steps = 0
    t0 = time.perf_counter()
    try:
        while steps < cfg["timesteps"]:
            row = _scalars(algo.train())
            steps = int(row["timesteps"])
            row["wall_seconds"] = time.perf_counter() - t0
            rows.append(row)
            for key, value in row.items():
                if key != "timesteps" and np.isfinite(value):
                    writer.add_scalar(f"rllib/{key}", value, steps)
            if steps >= next_eval or steps >= cfg["timesteps"]:
                next_eval = steps + cfg["eval_freq"]
                policy = deterministic_policy(algo.get_module(),
                                              _algo_obs_filter(algo))
                ev = rollout(args.env, cfg["env_kwargs"], policy, cfg["eval_episodes"],
                             args.seed + 10_000)
                evals["timesteps"].append(steps)
                evals["results"].append(ev["returns"])
                evals["successes"].append(ev["successes"])
                evals["ep_lengths"].append(ev["lengths"])
                if args.progress:
                    print(f"{steps:>9} steps {row['wall_seconds']:>7.0f} s: evaluation success "
                          f"{100 * ev['success_rate']:.0f}%, return {ev['mean_return']:.1f}",
                          flush=True)
                writer.add_scalar("eval/success_rate", ev["success_rate"], steps)
                writer.add_scalar("eval/mean_return", ev["mean_return"], steps)
                if report is not None:
                    report({"timesteps": steps, "success_rate": ev["success_rate"],
                            "mean_return": ev["mean_return"]})
        wall = time.perf_counter() - t0
        algo.save_to_path(str(run / "checkpoint"))
        runners = _runner_record(algo)
    finally:
        algo.stop()
        writer.close()
        if started:
            ray.shutdown()
    with open(run / "progress.csv", "w", newline="") as fh:
        out = csv.DictWriter(fh, fieldnames=list(rows[0]))
        out.writeheader()
        out.writerows(rows)
    np.savez(run / "evaluations.npz", **{k: np.array(v) for k, v in evals.items()})
    (run / "runners.json").write_text(json.dumps(runners, indent=2) + "\n")
    env_seconds = float(np.mean([r["env_seconds"] for r in runners]))
    summary = {"env": env_name, "engine": "rllib", "algo": args.algo, "seed": args.seed,
               "timesteps": steps, "wall_seconds": wall, "steps_per_second": steps / wall,
               "env_seconds": env_seconds, "env_share": env_seconds / wall,
               "env_runners": cfg["env_runners"], "envs_per_runner": cfg["envs_per_runner"],
               "last_eval_success": float(np.mean(evals["successes"][-1]))
               if evals["successes"] else None}
    (run / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\nrun folder: {run}")
    print(f"timesteps {steps} in {wall:.1f} s wall = {steps / wall:.0f} steps/s "
          f"({cfg['env_runners']} env runners x {cfg['envs_per_runner']} envs)")
    print(f"env time: {env_seconds:.2f} s per env runner = {100 * summary['env_share']:.1f}% "
          "of training wall time")
    if summary["last_eval_success"] is not None:
        print(f"last evaluation: success rate {100 * summary['last_eval_success']:.0f}% over "
              f"{cfg['eval_episodes']} episodes")
    return run


#: ``--quick`` (a smoke run of a few hundred steps): tiny batches
QUICK_TRAINING: dict[str, dict[str, Any]] = {
    "ppo": {"train_batch_size_per_learner": 128, "minibatch_size": 64, "num_epochs": 1},
    "sac": {"num_steps_sampled_before_learning_starts": 64, "train_batch_size_per_learner": 32,
            "replay_buffer_config": {"type": "PrioritizedEpisodeReplayBuffer",
                                     "capacity": 1_000}},
}


def _runner_record(algo: Any) -> list[dict[str, Any]]:
    """Each remote env runner's node, env steps and seconds inside the env (the local
    runner's when there are no remote ones): where the sampling ran, and what it cost."""
    import ray

    def record(runner: Any) -> dict[str, Any]:
        env = runner.env
        while not isinstance(env, RunnerEnv):
            env = env.env
        return {"worker_index": int(runner.worker_index),
                "node_id": ray.get_runtime_context().get_node_id(),
                "env_steps": env.env_steps, "env_seconds": env.env_seconds}

    group = algo.env_runner_group
    remote = group.num_remote_env_runners() > 0
    return list(group.foreach_env_runner(record, local_env_runner=not remote))


__all__ = ["build_config", "env_creator", "load_policy", "load_rllib_config", "obs_filter",
           "train_rllib"]
