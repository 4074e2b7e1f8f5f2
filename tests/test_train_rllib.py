"""``python -m train --engine rllib`` and ``python -m train.sweep`` (needs the ``ray`` extra):
RLlib's env runners step the native vector env with the observations of single envs, a run on
a two-node cluster samples on both nodes and writes its run folder, ``train.evaluate`` scores
it, and a two-trial Tune sweep writes its table."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("ray.rllib")

import ray
from ray.cluster_utils import Cluster
from ray.rllib.env.env_context import EnvContext
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

import particle_env
from train.__main__ import Args, parse_args, train
from train.config import config_path
from train.evaluate import evaluate
from train.rllib_engine import (
    _algo_obs_filter,
    build_config,
    deterministic_policy,
    env_creator,
    load_policy,
    load_rllib_config,
    obs_filter,
)
from train.sweep import search_space, sweep

ENV = "ParticleReach-v0"
ID = "particle_env/ParticleReach-v0"


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    """A local Ray cluster of two nodes, one CPU each, with this process connected."""
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    ray.init(address=c.address, include_dashboard=False, log_to_driver=False)
    yield c
    ray.shutdown()
    c.shutdown()


def test_env_creator_seeds_each_runner_copy_as_its_own_single_env() -> None:
    """Copy i of env runner w, reset as RLlib resets it (seed + w), is the single env seeded
    seed + (w - 1) M + i, step by step; runners never share a stream."""
    M, seed = 3, 40
    rng = np.random.default_rng(0)
    for w in (1, 2):
        venv = env_creator(EnvContext({"env_id": ID, "seed": seed, "num_envs": M},
                                      worker_index=w))
        obs, _ = venv.reset(seed=seed + w)  # as RLlib resets runner w
        singles = [gym.make(ID) for _ in range(M)]
        for i, env in enumerate(singles):
            assert np.array_equal(env.reset(seed=seed + (w - 1) * M + i)[0], obs[i])
        done = np.zeros(M, dtype=bool)
        for _ in range(20):
            a = rng.uniform(-1, 1, (M, 2)).astype(np.float32)
            obs, rew, term, trunc, _ = venv.step(a)
            for i, env in enumerate(singles):  # a finished copy resets at the next step
                o, r = (env.reset()[0], 0.0) if done[i] else env.step(a[i])[:2]
                assert np.array_equal(o, obs[i]) and r == rew[i]
            done = term | trunc
        assert venv.env_steps == 20 * M and venv.env_seconds > 0.0
    single = env_creator(EnvContext({"env_id": ID, "seed": seed}, worker_index=1))  # sync mode
    assert isinstance(single.unwrapped, particle_env.ParticleReachEnv)


def test_rllib_env_runner_steps_the_native_vector_env_like_single_envs() -> None:
    """RLlib's own env runner samples the native vector env: every episode it returns replays
    exactly in a single env with the seed of its copy."""
    cfg = load_rllib_config(config_path(ENV), "ppo")
    runner = SingleAgentEnvRunner(config=build_config(ENV, "ppo", cfg, seed=7, env_runners=0,
                                                      envs_per_runner=4))
    assert isinstance(runner.env.unwrapped, particle_env.ParticleReachVectorEnv)
    episodes = runner.sample(num_timesteps=120, random_actions=True)
    pending = [(np.asarray(ep.get_observations()), np.asarray(ep.get_actions()), ep.is_done)
               for ep in episodes]
    replayed = 0
    for i in range(4):  # the local runner samples as runner 1: copy i has seed 7 + i
        env = gym.make(ID)
        first = env.reset(seed=7 + i)[0]
        while True:  # this copy's episodes, one after the other
            found = [k for k, (obs, _, _) in enumerate(pending) if np.array_equal(obs[0], first)]
            if not found:
                break
            obs, acts, is_done = pending.pop(found[0])
            for k in range(len(acts)):
                assert np.array_equal(env.step(acts[k])[0], obs[k + 1])
            replayed += len(acts)
            if not is_done:
                break
            first = env.reset()[0]
    assert not pending and replayed == 120
    runner.stop()


def test_reward_normalisation_is_sb3_vecnormalizes() -> None:
    """``normalize.norm_reward``: each runner's rewards are divided by the running standard
    deviation of the discounted return and clipped, as SB3's ``VecNormalize`` does."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    M, gamma, clip = 3, 0.99, 10.0
    ctx = {"env_id": "particle_env/ChainLift-v0", "seed": 5, "num_envs": M}
    raw = env_creator(EnvContext(ctx, worker_index=1))
    normed = env_creator(EnvContext({**ctx, "reward_norm": {"gamma": gamma, "clip": clip}},
                                    worker_index=1))
    raw.reset(seed=6)
    normed.reset(seed=6)
    ret_rms, returns = RunningMeanStd(shape=()), np.zeros(M)
    rng = np.random.default_rng(1)
    for _ in range(60):  # no episode ends: ChainLift's time limit is 200 steps
        a = rng.uniform(-1, 1, (M, 2)).astype(np.float32)
        r = raw.step(a)[1]
        returns = returns * gamma + r
        ret_rms.update(returns)
        expected = np.clip(r / np.sqrt(ret_rms.var + 1e-8), -clip, clip)
        got = normed.step(a)[1]
        assert np.allclose(got, expected, rtol=1e-6, atol=0.0)
    assert normed.env_steps == 60 * M  # the timing wrapper is outermost


def test_obs_filter_computes_as_rllibs_mean_std_filter() -> None:
    from ray.rllib.connectors.env_to_module import MeanStdFilter
    from ray.rllib.utils.filter import MeanStdFilter as Filter

    rng = np.random.default_rng(2)
    filt = Filter((5,), clip=3.0)
    for x in rng.normal(4.0, 2.5, (200, 5)):
        filt(x)
    state = {"MeanStdFilter": MeanStdFilter._get_state_from_filters({None: filt})}
    obs = rng.normal(4.0, 6.0, (7, 5)).astype(np.float32)
    mine = obs_filter(state)
    assert mine is not None and obs_filter({}) is None
    expected = np.stack([filt(o, update=False) for o in obs])
    assert np.array_equal(mine(obs), expected)
    assert np.abs(expected).max() == 3.0  # the clip is taken from the state


def test_normalised_run_saves_the_filter_load_policy_applies(cluster: Cluster,
                                                            tmp_path: Path) -> None:
    """A run with ``normalize.norm_obs``: the checkpoint's policy filters observations with
    the statistics training ended with (not raw, not fresh ones), and acts as the policy of
    the training algorithm did. (On the module's cluster: an algorithm built without one
    starts a Ray instance of its own, which the cluster's ``ray.init`` then refuses.)"""
    cfg = load_rllib_config(config_path("ChainLift-v0"), "ppo")
    assert cfg["normalize"]["norm_obs"] and cfg["normalize"]["norm_reward"]
    cfg["training"] = {**cfg["training"], "train_batch_size_per_learner": 256,
                       "minibatch_size": 128, "num_epochs": 1}
    algo = build_config("ChainLift-v0", "ppo", cfg, seed=3, env_runners=0,
                        envs_per_runner=4).build_algo()
    try:
        algo.train()
        trained = deterministic_policy(algo.get_module(), _algo_obs_filter(algo))
        raw = deterministic_policy(algo.get_module())
        algo.save_to_path(str(tmp_path / "checkpoint"))
    finally:
        algo.stop()
    obs = np.stack([gym.make("particle_env/ChainLift-v0").reset(seed=s)[0] for s in range(8)])
    loaded = load_policy(tmp_path / "checkpoint")
    assert np.array_equal(loaded(obs), trained(obs))
    assert not np.allclose(loaded(obs), raw(obs))


def test_a_normalize_table_with_an_unknown_key_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "X-v0.toml"
    path.write_text("[rllib_ppo]\nnormalize = { norm_obs = true, norm_return = true }\n")
    with pytest.raises(ValueError, match=r"unknown keys \['norm_return'\]"):
        load_rllib_config(path, "ppo")
    cfg = load_rllib_config(config_path("ChainLift-v0"), "ppo")
    with pytest.raises(ValueError, match="norm_reward needs the native vector env"):
        build_config("ChainLift-v0", "ppo", cfg, seed=0, vectorize="sync")


def test_parse_args_keeps_engine_flags_to_their_engine(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    assert parse_args(["--engine", "rllib", "--env-runners", "2"]).env_runners == 2
    for argv, pattern in ((["--env-runners", "2"], "apply to --engine rllib only"),
                          (["--engine", "rllib", "--n-envs", "8"], "--envs-per-runner"),
                          (["--engine", "jax"], "--engine must be one of")):
        with pytest.raises(SystemExit):
            parse_args(argv)
        assert pattern in capsys.readouterr().err


def test_run_on_two_nodes_samples_on_both_and_writes_its_folder(cluster: Cluster,
                                                                tmp_path: Path) -> None:
    args = Args(env=ENV, engine="rllib", env_runners=2, envs_per_runner=4, quick=True,
                out=str(tmp_path), progress=False, eval_episodes=0)
    run = train(args)
    runners = json.loads((run / "runners.json").read_text())
    assert len(runners) == 2
    assert len({r["node_id"] for r in runners}) == 2  # one env runner on each node
    assert all(r["env_steps"] > 0 for r in runners)
    for name in ("config.json", "summary.json", "progress.csv", "evaluations.npz"):
        assert (run / name).exists(), name
    assert (run / "checkpoint" / "rllib_checkpoint.json").exists()
    assert any((run / "tb").glob("events.out.tfevents.*"))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] >= 512 and summary["engine"] == "rllib"
    results = evaluate(run, episodes=4, gif_episodes=1)
    assert set(results["policies"]) == {"trained", "random", "scripted"}
    assert results["policies"]["scripted"]["success_rate"] == 1.0
    assert (run / "learning_curve.png").exists()
    assert (run / "episodes.gif").read_bytes()[:6] == b"GIF89a"


def test_sac_quick_run_trains_and_evaluates(cluster: Cluster, tmp_path: Path) -> None:
    run = train(Args(env=ENV, engine="rllib", algo="sac", quick=True, out=str(tmp_path),
                     progress=False, eval_episodes=0))
    assert json.loads((run / "summary.json").read_text())["algo"] == "sac"
    results = evaluate(run, episodes=2, gif_episodes=0)
    assert results["policies"]["trained"]["episodes"] == 2


def test_a_config_without_the_engines_table_is_a_clear_error(
        capsys: pytest.CaptureFixture[str]) -> None:
    from train.__main__ import main

    assert main(["--engine", "rllib", "--algo", "sac", "--env", "ChainReach-v0"]) == 2
    assert "has no [rllib_sac] table" in capsys.readouterr().err


def test_two_trial_sweep_writes_its_table(cluster: Cluster, tmp_path: Path) -> None:
    folder = sweep(ENV, "sb3", "ppo", num_samples=2, quick=True, out=str(tmp_path))
    with open(folder / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    for row in rows:
        assert 1e-4 <= float(row["hp.learning_rate"]) <= 1e-3
        assert float(row["hp.gamma"]) in (0.98, 0.99, 0.995)
        assert int(row["timesteps"]) >= 128 and Path(row["run"]).is_dir()
    assert (folder / "best_trials.png").stat().st_size > 0


def test_a_sweep_without_a_search_space_is_a_clear_error(
        capsys: pytest.CaptureFixture[str]) -> None:
    from train.sweep import main

    assert main(["--env", "ChainReach-v0", "--quick"]) == 2
    assert "has no [sweep] table" in capsys.readouterr().err


def test_search_space_refuses_an_unknown_distribution() -> None:
    assert set(search_space({"lr": {"loguniform": [1e-4, 1e-3]}})) == {"lr"}
    with pytest.raises(ValueError, match=r"sweep parameter 'lr' must be one of"):
        search_space({"lr": {"normal": [0.0, 1.0]}})


@pytest.mark.slow
def test_particle_reach_trained_with_rllib_reaches_90_percent_in_10_minutes(
        tmp_path: Path) -> None:
    run = train(Args(env=ENV, engine="rllib", out=str(tmp_path), progress=False))
    results = evaluate(run, episodes=100, gif_episodes=0)
    assert results["policies"]["trained"]["success_rate"] >= 0.9
    assert results["training"]["wall_seconds"] <= 600
