"""Saved models reload with their normalisation, evaluation repeats exactly on fixed seeds, the
SB3 adapter honours the VecEnv contract and every config file loads."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from train.config import CONFIG_DIR, load_config, model_kwargs
from train.controllers import CONTROLLERS
from train.evaluate import load_policy, random_policy, rollout
from train.vec import full_id, make_env, timer_of


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[PPO, VecNormalize, Path]:
    """A PPO model trained a few steps, saved with its VecNormalize stats."""
    d = tmp_path_factory.mktemp("model")
    env = make_env("ParticleReach-v0", 4, 0, normalize={"norm_obs": True, "norm_reward": True})
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    model.save(d / "model.zip")
    assert isinstance(env, VecNormalize)
    env.save(str(d / "vecnormalize.pkl"))
    return model, env, d


def test_save_load_round_trip_keeps_policy_and_stats(
        saved: tuple[PPO, VecNormalize, Path]) -> None:
    model, env, d = saved
    policy = load_policy(d / "model.zip", d / "vecnormalize.pkl", "ParticleReach-v0", {}, "ppo")
    loaded = VecNormalize.load(str(d / "vecnormalize.pkl"), make_env("ParticleReach-v0", 1, 0))
    np.testing.assert_array_equal(loaded.obs_rms.mean, env.obs_rms.mean)
    np.testing.assert_array_equal(loaded.obs_rms.var, env.obs_rms.var)
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 8)).astype(np.float32)
    expected, _ = model.predict(env.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(policy(obs), expected)
    assert np.abs(env.obs_rms.mean).sum() > 0  # the stats were really learned and saved


def test_evaluation_repeats_exactly(saved: tuple[PPO, VecNormalize, Path]) -> None:
    _, _, d = saved
    space = gym.make(full_id("ParticleReach-v0")).action_space
    runs = []
    for _ in range(2):
        trained = load_policy(d / "model.zip", d / "vecnormalize.pkl", "ParticleReach-v0", {})
        runs.append([rollout("ParticleReach-v0", {}, pol, 6, 123) for pol in
                     (trained, random_policy(space, 123), CONTROLLERS["ParticleReach-v0"])])
    assert runs[0] == runs[1]
    assert runs[0][0] != rollout("ParticleReach-v0", {}, trained, 6, 124)


def test_rollout_episode_i_is_the_single_env_reset_with_seed_plus_i() -> None:
    ctl = CONTROLLERS["ChainReach-v0"]
    row = rollout("ChainReach-v0", {}, ctl, 3, 7)
    env = gym.make(full_id("ChainReach-v0"))
    for i in range(3):
        obs, _ = env.reset(seed=7 + i)
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(ctl(obs[None])[0].astype(np.float32))
            ret, done = ret + float(r), term or trunc
        assert ret == pytest.approx(row["returns"][i], abs=1e-5)


def test_env_stack_counts_env_time_and_keeps_the_sb3_contract() -> None:
    env = make_env("ParticleReach-v0", 3, 5)
    timer = timer_of(env)
    assert timer.env_seconds == 0.0  # the warm-up step is not counted
    obs = env.reset()
    assert obs.shape == (3, 8)
    steps = 0
    dones = np.zeros(3, dtype=bool)
    while not dones.any():
        obs, _, dones, infos = env.step(np.zeros((3, 2), dtype=np.float32))
        assert len(infos) == 3
        steps += 1
    assert steps == 200 and dones.all()  # zero thrust never succeeds: every copy times out
    for info in infos:
        assert info["TimeLimit.truncated"] and not info["is_success"]
        assert info["terminal_observation"].shape == (8,)
        assert info["episode"]["l"] == 200
    assert timer.env_seconds > 0 and timer.env_calls == 200


def test_seeded_stacks_agree() -> None:
    a, b = make_env("ChainReach-v0", 2, 9), make_env("ChainReach-v0", 2, 9)
    np.testing.assert_array_equal(a.reset(), b.reset())


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.toml")), ids=lambda p: p.stem)
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_config_files_load(path: Path, algo: str) -> None:
    cfg = load_config(path, algo)
    gym.spec(full_id(path.stem))  # the file is named after a registered env
    kwargs = model_kwargs(cfg)
    assert cfg["n_envs"] >= 1 and cfg["timesteps"] > 0 and isinstance(kwargs, dict)
