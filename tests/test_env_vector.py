"""The native vector envs and the SB3 adapter agree exactly with single envs seeded alike."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import particle_env
from particle_env.sb3 import SB3VecEnv, make_sb3_vec_env
from sim.kernels.layout import SP_KS

IDS = particle_env.FORCE_ENV_IDS
N = 4
LIMIT = 12  # a short time limit so that autoresets happen inside the test


def actions(env_id: str, steps: int, seed: int = 0, **kw: object) -> np.ndarray:
    dim = gym.make(env_id, **kw).action_space.shape[0]
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (steps, N, dim)).astype(np.float32)


def make_vec(env_id: str, **kw: object) -> VectorEnv:
    return gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point",
                        max_episode_steps=LIMIT, **kw)


def test_make_vec_returns_the_native_vector_env() -> None:
    venv = make_vec(IDS[1])
    assert isinstance(venv.unwrapped, particle_env.ChainReachVectorEnv)
    assert venv.observation_space.shape == (N, *venv.single_observation_space.shape)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


CASES = [(IDS[0], {"target_radius": 0.3}),  # a large radius: successes happen too
         (IDS[1], {}),
         (IDS[1], {"dim": 3, "control": "all", "n_particles": 4, "friction": (0.2, 0.8)}),
         (IDS[2], {"target_radius": 0.3, "field": (-2.5, -1.5)}),
         (IDS[3], {"target_radius": 0.5, "hold_steps": 2, "friction": (0.2, 0.8)})]


@pytest.mark.parametrize(("env_id", "kw"), CASES)
def test_vector_env_equals_single_envs_next_step_autoreset(env_id: str, kw: dict) -> None:
    venv = make_vec(env_id, **kw)
    singles = [gym.make(env_id, max_episode_steps=LIMIT, **kw) for _ in range(N)]
    obs, _ = venv.reset(seed=11)
    for i, env in enumerate(singles):
        assert np.array_equal(obs[i], env.reset(seed=11 + i)[0])
    done = np.zeros(N, dtype=bool)
    n_done = 0
    for a in actions(env_id, 3 * LIMIT, **kw):
        obs, rew, term, trunc, info = venv.step(a)
        for i, env in enumerate(singles):
            if done[i]:  # Gymnasium's next-step autoreset
                o, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, inf = env.step(a[i])
                assert inf["is_success"] == info["is_success"][i]
            assert np.array_equal(o, obs[i]) and r == rew[i]
            assert (te, tr) == (term[i], trunc[i])
        done = term | trunc
        n_done += int(done.sum())
    assert n_done >= N


def test_same_step_autoreset_reports_final_obs() -> None:
    env_id = IDS[0]
    venv = make_vec(env_id, autoreset_mode=AutoresetMode.SAME_STEP)
    singles = [gym.make(env_id, max_episode_steps=LIMIT) for _ in range(N)]
    obs, _ = venv.reset(seed=3)
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    for a in actions(env_id, 2 * LIMIT + 1):
        obs, rew, term, trunc, info = venv.step(a)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(a[i])
            assert r == rew[i] and (te, tr) == (term[i], trunc[i])
            if te or tr:
                assert info["_final_obs"][i] and np.array_equal(info["final_obs"][i], o)
                o = env.reset()[0]
            assert np.array_equal(o, obs[i])


def test_vector_nan_action_raises_and_leaves_state() -> None:
    venv = make_vec(IDS[1]).unwrapped
    venv.reset(seed=0)
    venv.step(np.zeros((N, 2)))
    Y, ctrl, steps = venv.batch.Y.copy(), venv.batch.ctrl.copy(), venv._steps.copy()
    a = np.zeros((N, 2))
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)
    assert np.array_equal(Y, venv.batch.Y) and np.array_equal(ctrl, venv.batch.ctrl)
    assert np.array_equal(steps, venv._steps)


def test_vector_env_pickles_and_renders() -> None:
    venv = make_vec(IDS[2], render_mode="rgb_array").unwrapped
    venv.reset(seed=0)
    a = actions(IDS[2], 5)
    venv.step(a[0])
    clone = pickle.loads(pickle.dumps(venv))
    for k in range(1, 5):
        assert np.array_equal(venv.step(a[k])[0], clone.step(a[k])[0])
    frames = venv.render()
    assert len(frames) == N and frames[0].shape == (256, 256, 3)


def test_vector_env_divergence_truncates_only_that_copy() -> None:
    venv = make_vec(IDS[1]).unwrapped
    venv.reset(seed=0)
    venv.batch.sp_par[1, SP_KS] = 1e7  # copy 1 only: beyond symplectic Euler's bound
    match = "copies \\[1\\]: .*ks=1e\\+07"
    with pytest.warns(particle_env.PhysicsDivergenceWarning, match=match):
        obs, _, _, trunc, info = venv.step(np.ones((N, 2)))
    assert trunc.tolist() == [False, True, False, False]
    assert info["diverged"].tolist() == [False, True, False, False]
    assert np.isfinite(obs).all()


@pytest.mark.parametrize("env_id", [IDS[0], IDS[2], IDS[3]])
def test_sb3_adapter_equals_dummy_vec_env(env_id: str) -> None:
    kw = {"target_radius": 0.3}
    ours = make_sb3_vec_env(env_id, N, seed=21, max_episode_steps=LIMIT, **kw)
    ref = DummyVecEnv([lambda: gym.make(env_id, max_episode_steps=LIMIT, **kw)] * N)
    ref.seed(21)
    assert np.array_equal(ours.reset(), ref.reset())
    n_done = 0
    for a in actions(env_id, 3 * LIMIT):
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = ref.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r1.dtype == r2.dtype
        for x, y in zip(i1, i2, strict=True):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            assert x["is_success"] == y["is_success"]
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
        n_done += int(d1.sum())
    assert n_done >= N


def test_ppo_smoke_on_native_vector_env() -> None:
    with pytest.raises(ValueError, match=r"autoreset_mode=AutoresetMode\.SAME_STEP"):
        SB3VecEnv(make_vec(IDS[1]).unwrapped)  # SB3 resets in the same step
    same = make_vec(IDS[1], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    venv = VecMonitor(SB3VecEnv(same.unwrapped))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
