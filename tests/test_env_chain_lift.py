"""``ChainLift-v0``: the hold counter (the per-copy task state) and its success, the vector env
through autoresets, pickling mid-hold, rendering, bad input, divergence, and that the task is
solvable by the scripted controller but not by chance."""

from __future__ import annotations

import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from env_checks import assert_human_mode_runs, assert_seeded_runs_repeat, vector_matches_singles
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import particle_env
from particle_env import PhysicsDivergenceWarning
from particle_env import _kernels as kern
from particle_env._render import TARGET
from train.controllers import CONTROLLERS
from train.evaluate import random_policy, rollout

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.CHAIN_LIFT_ID
SCRIPTED = CONTROLLERS["ChainLift-v0"]


def scripted(obs: np.ndarray) -> np.ndarray:
    """The scripted controller on one observation."""
    return SCRIPTED(obs[None])[0].astype(np.float32)


def hang_at(env: gym.Env, tail: np.ndarray) -> None:
    """Put the chain at rest, hanging straight down from its head, with its tail at ``tail``."""
    u = env.unwrapped
    x = np.zeros((u.n_particles, 2))
    x[:, 0] = tail[0]
    x[:, 1] = tail[1] + u._offsets[::-1]
    u.system.x = x
    u.system.v = np.zeros_like(x)


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, n_particles=3, stiffness=(300.0, 500.0), hold_steps=2).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_and_defaults() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    n = u.n_particles
    assert env.observation_space.shape == (4 * n + 5,) and env.action_space.shape == (2,)
    assert env.observation_space.dtype == np.float32
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert env.spec.max_episode_steps == 200
    weight = n * 0.1 * 9.81
    assert u.max_force == pytest.approx(1.25 * weight)  # a little above the chain's weight
    obs, info = env.reset(seed=0)
    assert np.all(obs[1:2 * n:2] == 0.0)  # the chain lies on the floor
    assert 0.3 * u.length <= u.target[1] <= 0.7 * u.length
    assert abs(u.target[0] - obs[0]) <= 0.5
    assert obs[-1] == 0.0 and info["distance"] > 0.0


def test_hold_counter_counts_consecutive_steps_inside_and_restarts_outside() -> None:
    env = gym.make(ID, hold_steps=4)
    env.reset(seed=1, options={"target": [0.2, 0.3]})
    u = env.unwrapped
    target = u.target
    above = target + np.array([0.0, 0.2])
    zero = np.zeros(2, dtype=np.float32)
    held = []
    # three steps inside (free fall over one step is 1.2 cm < target_radius), then one outside
    for tail in (target, target, target, above, target, target, target):
        hang_at(env, tail)
        obs, reward, terminated, truncated, info = env.step(zero)
        held.append(u.task_state[kern.T_HOLD])
        assert not terminated and not info["is_success"] and info["reward_success"] == 0.0
        assert obs[-1] == np.float32(held[-1] / 4)
    assert held == [1, 2, 3, 0, 1, 2, 3]
    hang_at(env, target)
    obs, reward, terminated, truncated, info = env.step(zero)  # the 4th in a row
    assert terminated and info["is_success"] and not truncated
    assert info["reward_success"] == 10.0 and obs[-1] == 1.0
    assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"] + 10.0)
    assert info["distance"] < 0.05
    env.reset()
    assert u.task_state[kern.T_HOLD] == 0.0  # reset clears the task state


def test_reset_options_and_validation() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"target": [0.1, 0.4], "stiffness": 500.0, "friction": 0.2})
    u = env.unwrapped
    assert np.array_equal(u.target, [0.1, 0.4]) and u._batch.sp_par[0, 0, 0] == 500.0
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"hold_steps": 3})
    for kw, name in (({"hold_steps": 0}, "hold_steps"), ({"hold_steps": 2.5}, "hold_steps"),
                     ({"max_force": np.nan}, "max_force"), ({"max_force": -1.0}, "max_force"),
                     ({"target_radius": 0.0}, "target_radius"), ({"drag": -0.1}, "drag"),
                     ({"n_particles": 1}, "n_particles"), ({"stiffness": (5.0, 1.0)},
                                                           "stiffness")):
        with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
            particle_env.ChainLiftEnv(**kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises(bad: float) -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    before = env.unwrapped.system.get_state()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad, 0.0]))
    assert np.array_equal(before, env.unwrapped.system.get_state())
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    a = np.zeros((3, 2))
    a[1, 0] = bad
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)


def test_divergence_truncates() -> None:
    env = gym.make(ID, stiffness=1e6)
    env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*omega_max"):
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(np.ones(2, dtype=np.float32))
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)


def _scripted_vector_run(autoreset_mode: gym.vector.AutoresetMode, steps: int = 130,
                         limit: int = 110) -> None:
    """The vector env, driven by the scripted controller with a little noise through successes,
    time limits and autoresets, equals single envs seeded alike, hold counters included."""
    noise = np.random.default_rng(0).normal(scale=0.05, size=(steps, 4, 2))
    ends = vector_matches_singles(
        ID, lambda obs, k: (SCRIPTED(obs) + noise[k]).astype(np.float32), n=4, steps=steps,
        limit=limit, mode=autoreset_mode)
    assert ends["success"] >= 2


def test_vector_env_equals_single_envs_through_successes_and_autoresets() -> None:
    _scripted_vector_run(gym.vector.AutoresetMode.NEXT_STEP)


def test_vector_env_same_step_autoreset() -> None:
    _scripted_vector_run(gym.vector.AutoresetMode.SAME_STEP)


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 40)


def test_pickle_mid_hold_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_000)
    while env.unwrapped.task_state[kern.T_HOLD] < 3:
        obs, _, terminated, truncated, _ = env.step(scripted(obs))
        assert not (terminated or truncated)
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped.task_state, env.unwrapped.task_state)
    o2, te = obs, False
    while not te:  # on to a success (the scripted controller solves this seed), in both alike
        obs, r, te, tr, _ = env.step(scripted(obs))
        o2, r2, te2, tr2, _ = clone.step(scripted(o2))
        assert np.array_equal(obs, o2) and (r, te, tr) == (r2, te2, tr2)
        assert not tr
    assert np.array_equal(env.reset()[0], clone.reset()[0])


def test_vector_env_pickles_mid_episode() -> None:
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point").unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(95):  # the scripted lift takes about 95 steps: some hold counters run
        obs = venv.step(SCRIPTED(obs).astype(np.float32))[0]
    clone = pickle.loads(pickle.dumps(venv))
    assert np.array_equal(clone._task, venv._task)
    o2 = obs
    for _ in range(15):
        obs, r, te, tr, _ = venv.step(SCRIPTED(obs).astype(np.float32))
        o2, r2, te2, tr2, _ = clone.step(SCRIPTED(o2).astype(np.float32))
        assert np.array_equal(obs, o2) and np.array_equal(r, r2)
        assert np.array_equal(te, te2) and np.array_equal(tr, tr2)


def _target_pixels(frame: np.ndarray) -> np.ndarray:
    return np.argwhere(np.all(frame == TARGET, axis=-1))


def test_rgb_array_shows_the_target_where_it_is() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    env.reset(seed=0, options={"target": [-0.8, 0.3]})
    left = env.render()
    w, h = env.unwrapped.frame_size
    assert left.shape == (h, w, 3) and left.dtype == np.uint8
    env.reset(seed=0, options={"target": [0.8, 0.45]})
    right = env.render()
    pl, pr = _target_pixels(left).mean(axis=0), _target_pixels(right).mean(axis=0)
    # 0.8 m of x at 128 px/m; and the higher target is drawn higher (smaller row)
    assert pr[1] - pl[1] == pytest.approx(1.6 * 128, abs=3) and pr[0] < pl[0] - 15
    for _ in range(10):
        env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert not np.array_equal(right, env.render())
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(len(_target_pixels(f)) > 20 for f in frames)


def test_scripted_controller_solves_and_random_policy_does_not() -> None:
    episodes, seed = 8, 1_000_000
    solved = rollout("ChainLift-v0", {}, SCRIPTED, episodes, seed)
    assert solved["success_rate"] == 1.0
    space = gym.make(ID).action_space
    rand = rollout("ChainLift-v0", {}, random_policy(space, seed), episodes, seed)
    assert rand["success_rate"] == 0.0
    assert solved["mean_return"] > rand["mean_return"]
