"""``python -m train.sweep``: a Ray Tune sweep over a task's hyperparameters and seeds, with ASHA
early stopping, on this machine or on a Ray cluster unchanged.

Each trial is one ``python -m train`` run (SB3 or RLlib engine) with a sample of the search
space, writing its own run folder; it reports every periodic evaluation (success rate, mean
return, at the timesteps reached) to Tune, whose ASHA scheduler stops the worse half of the
trials at each rung (``grace`` steps, then x2). The search space is the ``[sweep.<algo>]``
table of the task's config file (``[sweep.rllib_<algo>]`` for RLlib), keys of the algorithm's
table (``learning_rate``, ``gamma``...; RLlib: keys of ``training``) with one of::

    learning_rate = { loguniform = [1e-4, 1e-3] }
    gamma = { choice = [0.98, 0.99, 0.995] }
    n_epochs = { randint = [5, 11] }     # 5 .. 10
    clip_range = { uniform = [0.1, 0.3] }

``--num-samples K`` samples K points, each trained with every seed of ``--seeds``. The sweep
folder ``<out>/sweep-<env>-<engine>-<algo>-<time>/`` holds Tune's own records (``tune/``),
``results.csv`` (one row per trial: parameters, seed, timesteps, last and best success rate,
last mean return, the trial's run folder) and ``best_trials.png`` (success rate against
timesteps of the best trials); the table is printed at the end.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from .config import config_path, load_table
from .vec import short_id

SPACES = ("loguniform", "uniform", "choice", "randint")
METRIC = "success_rate"


def search_space(table: dict[str, Any]) -> dict[str, Any]:
    """Tune's search space of a ``[sweep.<algo>]`` table (module docstring)."""
    from ray import tune

    space: dict[str, Any] = {}
    for key, spec in table.items():
        if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in SPACES):
            raise ValueError(f"sweep parameter {key!r} must be one of {{{', '.join(SPACES)} = "
                             f"[...]}}, got {spec!r}")
        (kind, values), = spec.items()
        space[key] = (tune.choice(list(values)) if kind == "choice"
                      else getattr(tune, kind)(*values))
    return space


def run_trial(params: dict[str, Any]) -> None:
    """One trial: ``python -m train`` with the sampled ``hp`` and ``seed``, reporting each
    periodic evaluation to Tune (and the last one again at the end, with the run folder)."""
    from ray import tune

    from .__main__ import Args, train

    args = Args(**params["args"], seed=params["seed"], out=tune.get_context().get_trial_dir(),
                progress=False, eval_episodes=0)
    last: dict[str, float] = {}

    def report(metrics: dict[str, float]) -> None:
        last.update(metrics)
        tune.report(metrics)

    run = train(args, overrides=params["hp"], report=report)
    if last:
        tune.report({**last, "run": str(run)})


def sweep(env: str, engine: str = "sb3", algo: str = "ppo", num_samples: int = 4,
          seeds: tuple[int, ...] = (0,), *, timesteps: int | None = None,
          eval_freq: int | None = None, grace: int | None = None, address: str | None = None,
          out: str = "runs", config: str | None = None, quick: bool = False,
          env_runners: int = 0) -> Path:
    """Run the sweep (module docstring); returns its folder. ``grace``: ASHA's first rung
    (env steps; default two evaluations); ``env_runners`` (RLlib): remote env runners per
    trial (0: each trial samples in its own process, one CPU per trial)."""
    import ray
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    name = short_id(env)
    cfg_file = Path(config) if config else config_path(name)
    table = f"rllib_{algo}" if engine == "rllib" else algo
    sweep_tables = load_table(cfg_file, "sweep")
    if table not in sweep_tables:
        raise KeyError(f"{cfg_file} has no [sweep.{table}] table; it has "
                       f"{sorted(sweep_tables)}")
    space = search_space(sweep_tables[table])
    base = load_table(cfg_file, table)
    max_t = timesteps or (256 if quick else base.get("timesteps", 100_000))
    every = eval_freq or (128 if quick else base.get("eval_freq", max_t // 4))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = Path(out).resolve() / f"sweep-{name}-{engine}-{algo}-{stamp}"
    folder.mkdir(parents=True, exist_ok=False)
    trial_args = {"env": env, "algo": algo, "engine": engine, "config": str(cfg_file.resolve()),
                  "quick": quick, "timesteps": timesteps, "eval_freq": eval_freq}
    if engine == "rllib":
        trial_args["env_runners"] = env_runners
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    try:
        trainable = tune.with_resources(
            run_trial, tune.PlacementGroupFactory([{"CPU": 1}] * (1 + env_runners)))
        tuner = tune.Tuner(
            trainable,
            param_space={"hp": space, "seed": tune.grid_search(list(seeds)),
                         "args": trial_args},
            tune_config=tune.TuneConfig(
                num_samples=num_samples, metric=METRIC, mode="max",
                scheduler=ASHAScheduler(time_attr="timesteps", max_t=max_t,
                                        grace_period=grace or min(2 * every, max_t),
                                        reduction_factor=2)),
            run_config=tune.RunConfig(storage_path=str(folder), name="tune", verbose=0))
        grid = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    rows = []
    for result in grid:
        if result.metrics is None:
            continue
        history = result.metrics_dataframe
        rows.append({"trial": Path(result.path).name, "seed": result.config["seed"],
                     **{f"hp.{k}": v for k, v in result.config["hp"].items()},
                     "timesteps": int(result.metrics.get("timesteps", 0)),
                     "success_rate": float(result.metrics.get(METRIC, float("nan"))),
                     "best_success_rate": float(history[METRIC].max()) if history is not None
                     and METRIC in history else float("nan"),
                     "mean_return": float(result.metrics.get("mean_return", float("nan"))),
                     "run": result.metrics.get("run", ""),
                     "history": history})
    rows.sort(key=lambda r: (-r["success_rate"], -r["mean_return"]))
    fields = [k for k in rows[0] if k != "history"] if rows else ["trial"]
    with open(folder / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    (folder / "sweep.json").write_text(json.dumps(
        {"env": env, "engine": engine, "algo": algo, "num_samples": num_samples,
         "seeds": list(seeds), "max_t": max_t, "eval_freq": every,
         "space": sweep_tables[table]}, indent=2) + "\n")
    _plot_best(rows, folder / "best_trials.png")
    print(format_rows(rows, fields))
    print(f"sweep folder: {folder}")
    return folder


def format_rows(rows: list[dict[str, Any]], fields: list[str]) -> str:
    """The results table as text, best trial first."""
    shown = [f for f in fields if f not in ("run", "trial")]
    lines = ["  ".join(f"{f:>14}" for f in shown)]
    for row in rows:
        cells = []
        for f in shown:
            value = row.get(f)
            cells.append(f"{value:>14.4g}" if isinstance(value, float) else f"{value!s:>14}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def _plot_best(rows: list[dict[str, Any]], out: Path, best: int = 5) -> None:
    """Success rate against timesteps of the ``best`` trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for row in rows[:best]:
        history = row["history"]
        if history is None or METRIC not in history:
            continue
        label = ", ".join(f"{k[3:]}={v:.3g}" if isinstance(v, float) else f"{k[3:]}={v}"
                          for k, v in row.items() if k.startswith("hp."))
        ax.plot(history["timesteps"], history[METRIC], "o-", label=f"seed {row['seed']}: "
                f"{label}")
    ax.set(xlabel="timesteps", ylabel="evaluation success rate", ylim=(-0.02, 1.02))
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


@dataclasses.dataclass
class _Cli:
    env: str
    engine: str
    algo: str
    num_samples: int
    seeds: list[int]
    timesteps: int | None
    eval_freq: int | None
    grace: int | None
    address: str | None
    out: str
    config: str | None
    quick: bool
    env_runners: int


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train.sweep``."""
    p = argparse.ArgumentParser(prog="python -m train.sweep", description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True, help="env id, with or without particle_env/")
    p.add_argument("--engine", choices=("sb3", "rllib"), default="sb3")
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--num-samples", type=int, default=4, help="points sampled from the space")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds per point")
    p.add_argument("--timesteps", type=int, default=None, help="env steps per trial at most")
    p.add_argument("--eval-freq", type=int, default=None, help="env steps between reports")
    p.add_argument("--grace", type=int, default=None, help="ASHA's first rung (env steps)")
    p.add_argument("--address", default=None, help="Ray cluster to join (auto or host:port)")
    p.add_argument("--out", default="runs", help="parent folder of the sweep folder")
    p.add_argument("--config", default=None, help="config file (default: the task's)")
    p.add_argument("--quick", action="store_true", help="smoke sweep: trials of 256 steps")
    p.add_argument("--env-runners", type=int, default=0,
                   help="rllib: remote env runners per trial (0: sample in the trial)")
    a = _Cli(**vars(p.parse_args(argv)))
    if a.num_samples < 1:
        p.error(f"--num-samples must be >= 1, got {a.num_samples}")
    try:
        sweep(a.env, a.engine, a.algo, a.num_samples, tuple(a.seeds), timesteps=a.timesteps,
              eval_freq=a.eval_freq, grace=a.grace, address=a.address, out=a.out,
              config=a.config, quick=a.quick, env_runners=a.env_runners)
    except KeyError as exc:  # no search space (or algorithm table) in the config file
        print(f"python -m train.sweep: error: {exc.args[0]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
