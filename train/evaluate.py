"""``python -m train.evaluate RUN_OR_MODEL``: score a trained policy (an SB3 run or model, or an
RLlib run) against a random policy and the scripted controller of :mod:`train.controllers` on
the same fixed seeds.

Episode ``i`` of every policy starts from ``reset(seed=seed + i)`` (copy ``i`` of one native
vector env), so the three rows of the table face the same starts and the numbers repeat
exactly. Writes ``results.json``, ``learning_curve.png`` (from the run's ``evaluations.npz`` and
``monitor.csv``) and ``episodes.gif`` (the trained policy on the first few seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from .controllers import CONTROLLERS
from .vec import full_id, make_env, short_id

Policy = Callable[[np.ndarray], np.ndarray]
EVAL_SEED = 1_000_000  # far from the training (seed + i) and EvalCallback (seed + 10_000 + i) seeds


def resolve(path: str | Path) -> tuple[Path, Path | None, dict[str, Any]]:
    """``(model.zip, VecNormalize stats or None, run config)`` of a run folder or model file;
    the stats of ``X_model.zip``/``model.zip`` are ``X_vecnormalize.pkl``/``vecnormalize.pkl``.
    An RLlib run folder (``train.rllib_engine``) gives ``(its checkpoint/, None, config)``."""
    p = Path(path)
    if p.is_dir() and (p / "checkpoint").is_dir() and not (p / "model.zip").exists():
        cfg_file = p / "config.json"
        return p / "checkpoint", None, json.loads(cfg_file.read_text()) if cfg_file.exists() \
            else {}
    model = p / "model.zip" if p.is_dir() else p
    if not model.exists():
        raise FileNotFoundError(f"no model at {model}")
    stats = model.with_name(model.stem.replace("model", "vecnormalize") + ".pkl")
    cfg_file = model.parent / "config.json"
    cfg = json.loads(cfg_file.read_text()) if cfg_file.exists() else {}
    return model, (stats if stats.exists() else None), cfg


def load_policy(model_path: Path, stats_path: Path | None, env_id: str,
                env_kwargs: dict[str, Any], algo: str | None = None) -> Policy:
    """A deterministic policy ``obs (B, O) -> actions (B, A)`` of a saved model, normalising
    observations with its saved ``VecNormalize`` statistics."""
    cls: type[BaseAlgorithm] = {"ppo": PPO, "sac": SAC}.get(algo or "", PPO)
    try:
        model = cls.load(model_path, device="cpu")
    except (KeyError, ValueError, TypeError):
        model = (SAC if cls is PPO else PPO).load(model_path, device="cpu")
    norm: VecNormalize | None = None
    if stats_path is not None:
        norm = VecNormalize.load(str(stats_path), make_env(env_id, 1, 0, env_kwargs=env_kwargs))
        norm.training = False

    def policy(obs: np.ndarray) -> np.ndarray:
        x = norm.normalize_obs(obs) if norm is not None else obs
        action, _ = model.predict(x, deterministic=True)
        return np.asarray(action)

    return policy


def random_policy(action_space: gym.Space, seed: int) -> Policy:
    """Uniform random actions from a generator seeded once, so runs repeat exactly."""
    rng = np.random.default_rng(seed)
    low, high = action_space.low, action_space.high  # type: ignore[attr-defined]

    def policy(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(obs.shape[0], *low.shape)).astype(np.float32)

    return policy


def rollout(env_id: str, env_kwargs: dict[str, Any], policy: Policy, episodes: int,
            seed: int) -> dict[str, Any]:
    """Run one episode per copy from ``reset(seed=seed + i)``; success rate, returns, lengths."""
    venv = gym.make_vec(full_id(env_id), num_envs=episodes,
                        vectorization_mode="vector_entry_point", **env_kwargs)
    obs, _ = venv.reset(seed=seed)
    active = np.ones(episodes, dtype=bool)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    success = np.zeros(episodes, dtype=bool)
    while active.any():
        obs, reward, terminated, truncated, info = venv.step(policy(obs).astype(np.float32))
        returns += np.where(active, reward, 0.0)
        lengths += active
        success |= active & info["is_success"]
        active &= ~(terminated | truncated)
    venv.close()
    return {"success_rate": float(success.mean()), "mean_return": float(returns.mean()),
            "std_return": float(returns.std()), "mean_length": float(lengths.mean()),
            "episodes": episodes, "seed": seed, "returns": returns.round(6).tolist(),
            "lengths": lengths.tolist(), "successes": success.tolist()}


def read_monitor(path: Path) -> dict[str, np.ndarray]:
    """The columns of a ``VecMonitor`` CSV (after its JSON header line) as float arrays."""
    with open(path, newline="") as fh:
        fh.readline()
        rows = list(csv.DictReader(fh))
    cols = rows[0].keys() if rows else ("r", "l")
    return {c: np.array([float(r[c] == "True") if r[c] in ("True", "False") else float(r[c])
                         for r in rows]) for c in cols}


def learning_curve(run: Path, out: Path, baselines: dict[str, float]) -> Path | None:
    """Success rate and return of the periodic evaluations (and a rolling mean of the training
    episodes from ``monitor.csv``) against timesteps; dashed lines: the baselines' rates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev_file, mon_file = run / "evaluations.npz", run / "monitor.csv"
    if not ev_file.exists() and not mon_file.exists():
        return None
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(10, 3.8))
    if mon_file.exists():
        mon = read_monitor(mon_file)
        if len(mon["r"]) > 1:
            steps = np.cumsum(mon["l"])
            k = max(1, min(100, len(steps) // 10))
            kern = np.ones(k) / k
            if "is_success" in mon:
                ax_s.plot(steps[k - 1:], np.convolve(mon["is_success"], kern, "valid"),
                          color="0.6", lw=1, label=f"training episodes (mean of {k})")
            ax_r.plot(steps[k - 1:], np.convolve(mon["r"], kern, "valid"), color="0.6", lw=1,
                      label="training episodes")
    if ev_file.exists():
        ev = np.load(ev_file)
        t = ev["timesteps"]
        if "successes" in ev and ev["successes"].size:
            ax_s.plot(t, ev["successes"].mean(axis=1), "o-", color="C0",
                      label="evaluation (deterministic)")
        ax_r.plot(t, ev["results"].mean(axis=1), "o-", color="C0", label="evaluation")
    for (name, rate), color in zip(baselines.items(), ("C3", "C2"), strict=False):
        ax_s.axhline(rate, ls="--", color=color, label=f"{name} policy")
    ax_s.set(xlabel="timesteps", ylabel="success rate", ylim=(-0.02, 1.02))
    ax_r.set(xlabel="timesteps", ylabel="episode return (unnormalised)")
    for ax in (ax_s, ax_r):
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    ax_s.legend(fontsize=8, loc="lower right")
    ax_r.legend(fontsize=8, loc="lower right")
    fig.suptitle(run.name, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def make_gif(env_id: str, env_kwargs: dict[str, Any], policy: Policy, seeds: list[int],
             out: Path, every: int = 1) -> Path:
    """Frames of the policy on single envs reset with ``seeds``, every ``every``-th step."""
    from PIL import Image

    frames: list[Image.Image] = []
    env = gym.make(full_id(env_id), render_mode="rgb_array", **env_kwargs)
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done, t = False, 0
        while not done:
            if t % every == 0:
                frames.append(Image.fromarray(env.render()))  # type: ignore[arg-type]
            obs, _, terminated, truncated, _ = env.step(policy(obs[None])[0])
            done, t = terminated or truncated, t + 1
        last = Image.fromarray(env.render())  # type: ignore[arg-type]
        frames.extend([last] * 10)  # hold the final frame half a second
    env.close()
    fps = env.metadata.get("render_fps", 20) / every
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                   loop=0, optimize=True)
    return out


def evaluate(path: str | Path, episodes: int = 100, seed: int = EVAL_SEED,
             env: str | None = None, out: str | Path | None = None, gif_episodes: int = 4,
             ) -> dict[str, Any]:
    """Score the model at ``path`` against random and scripted policies; write the outputs
    into ``out`` (default: the model's folder) and return the results."""
    torch.set_num_threads(1)
    model_path, stats_path, cfg = resolve(path)
    env_id = full_id(env or cfg.get("env_id", ""))
    if env_id == full_id(""):
        raise ValueError(f"{path} has no config.json naming its env; pass --env")
    env_kwargs = cfg.get("config", {}).get("env_kwargs", {})
    algo = cfg.get("args", {}).get("algo")
    out_dir = Path(out) if out is not None else model_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.get("engine") == "rllib" or model_path.name == "checkpoint":
        from .rllib_engine import load_policy as load_rllib_policy

        trained = load_rllib_policy(model_path)
    else:
        trained = load_policy(model_path, stats_path, env_id, env_kwargs, algo)
    space = gym.make(env_id, **env_kwargs).action_space
    policies: dict[str, Policy] = {"trained": trained, "random": random_policy(space, seed)}
    scripted = CONTROLLERS.get(short_id(env_id))
    if scripted is not None and not env_kwargs:
        policies["scripted"] = scripted
    rows = {name: rollout(env_id, env_kwargs, pol, episodes, seed)
            for name, pol in policies.items()}
    results: dict[str, Any] = {"model": str(model_path), "vecnormalize": str(stats_path),
                               "env_id": env_id, "env_kwargs": env_kwargs,
                               "episodes": episodes, "seed": seed, "policies": rows}
    curve = learning_curve(model_path.parent, out_dir / "learning_curve.png",
                           {k: v["success_rate"] for k, v in rows.items() if k != "trained"})
    gif = make_gif(env_id, env_kwargs, trained, [seed + i for i in range(gif_episodes)],
                   out_dir / "episodes.gif") if gif_episodes > 0 else None
    results["learning_curve"] = str(curve) if curve else None
    results["gif"] = str(gif) if gif else None
    summary_file = model_path.parent / "summary.json"
    if summary_file.exists():
        results["training"] = json.loads(summary_file.read_text())
    (out_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    return results


def format_table(results: dict[str, Any]) -> str:
    """The evaluation table as text."""
    lines = [f"{short_id(results['env_id'])}: {results['episodes']} episodes, seeds "
             f"{results['seed']}..{results['seed'] + results['episodes'] - 1}",
             f"{'policy':<10} {'success':>8} {'return':>16} {'length':>7}"]
    for name, r in results["policies"].items():
        lines.append(f"{name:<10} {100 * r['success_rate']:>7.1f}% "
                     f"{r['mean_return']:>8.1f} ± {r['std_return']:<6.1f} {r['mean_length']:>7.1f}")
    tr = results.get("training")
    if tr:
        lines.append(f"training: {tr['timesteps']} steps in {tr['wall_seconds']:.0f} s, "
                     f"env time {100 * tr['env_share']:.1f}% of wall time")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train.evaluate``."""
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.split(
        "\n")[0])
    p.add_argument("path", help="a run folder or a model .zip")
    p.add_argument("--episodes", type=int, default=100, help="episodes per policy")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="seed of episode 0")
    p.add_argument("--env", default=None, help="env id if the run has no config.json")
    p.add_argument("--out", default=None, help="output folder (default: the model's)")
    p.add_argument("--gif-episodes", type=int, default=4, help="episodes in the GIF (0: none)")
    a = p.parse_args(argv)
    results = evaluate(a.path, a.episodes, a.seed, a.env, a.out, a.gif_episodes)
    print(format_table(results))
    print(f"results: {Path(a.out or resolve(a.path)[0].parent) / 'results.json'}")
    print(f"learning curve: {results['learning_curve']}\nGIF: {results['gif']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
