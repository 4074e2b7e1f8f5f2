"""Checks shared by the per-task env tests: a native vector env against single envs seeded
alike, through successes, time limits and autoresets; seeded runs that repeat."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

Policy = Callable[[np.ndarray, int], np.ndarray]  # (observations (N, O), step k) -> actions


def vector_matches_singles(env_id: str, policy: Policy, *, n: int, steps: int, limit: int,
                           mode: gym.vector.AutoresetMode, seed: int = 40,
                           kwargs: dict[str, Any] | None = None,
                           extra: Callable[[gym.Env, Any, int], None] | None = None
                           ) -> dict[str, int]:
    """Drive ``make_vec(env_id, n)`` with ``policy`` and step ``n`` single envs seeded
    ``seed + i`` with the same actions: observations, rewards, termination and truncation flags,
    ``is_success``, ``distance`` and task states must agree bitwise at every step (and
    ``extra(single_env, vector_env, i)`` must pass). Returns the counts of successes and of
    truncations seen."""
    kw = kwargs or {}
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=limit, autoreset_mode=mode, **kw).unwrapped
    singles = [gym.make(env_id, max_episode_steps=limit, **kw) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        assert np.array_equal(obs[i], env.reset(seed=seed + i)[0])
    done = np.zeros(n, dtype=bool)
    ends = {"success": 0, "limit": 0}
    same = mode == gym.vector.AutoresetMode.SAME_STEP
    for k in range(steps):
        a = policy(obs, k)
        obs, rew, term, trunc, info = venv.step(a)
        for i, env in enumerate(singles):
            if done[i] and not same:
                o, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, inf = env.step(a[i])
                assert inf["is_success"] == info["is_success"][i]
                assert inf["distance"] == info["distance"][i]
                for key in env.unwrapped.info_keys:  # the task's own info, bitwise too
                    assert inf[key] == info[key][i]
                if same and (te or tr):
                    assert np.array_equal(info["final_obs"][i], o)
                    o = env.reset()[0]
            assert np.array_equal(o, obs[i]) and r == rew[i] and (te, tr) == (term[i], trunc[i])
            assert np.array_equal(env.unwrapped.task_state, venv._task[i])
            if extra is not None:
                extra(env, venv, i)
        done = term | trunc
        ends["success"] += int(term.sum())
        ends["limit"] += int(trunc.sum())
    return ends


def assert_seeded_runs_repeat(env_id: str, steps: int, kwargs: dict[str, Any] | None = None
                              ) -> None:
    """Two runs of random actions from ``reset(seed=3)`` agree bitwise; seed 4 starts
    elsewhere."""
    def run(seed: int) -> list[np.ndarray]:
        env = gym.make(env_id, **(kwargs or {}))
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(steps):
            obs, r, te, tr, _ = env.step(env.action_space.sample())
            out += [obs, np.array([r, te, tr])]
        return out

    a, b = run(3), run(3)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], run(4)[0])


def assert_human_mode_runs(env_id: str) -> None:
    """``render_mode="human"`` opens a window (the tests run SDL on its dummy driver), draws a
    reset and a step, and closes."""
    pytest.importorskip("pygame")
    env = gym.make(env_id, render_mode="human")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def assert_vector_pickle_continues(venv: Any, obs: np.ndarray,
                                   policy: Callable[[np.ndarray], np.ndarray],
                                   steps: int) -> Any:
    """Pickle the native vector env ``venv`` (unwrapped) mid-episode, at observations ``obs``,
    and step it and its clone ``steps`` times with ``policy``: task states, observations,
    rewards and flags must agree bitwise, through any autoresets. Returns the clone."""
    import pickle

    clone = pickle.loads(pickle.dumps(venv))
    assert np.array_equal(clone._task, venv._task)
    o2 = obs
    for _ in range(steps):
        obs, r, te, tr, _ = venv.step(policy(obs))
        o2, r2, te2, tr2, _ = clone.step(policy(o2))
        assert np.array_equal(obs, o2) and np.array_equal(r, r2)
        assert np.array_equal(te, te2) and np.array_equal(tr, tr2)
    return clone


def assert_pickle_continues_to_success(env: gym.Env, obs: np.ndarray,
                                       policy: Callable[[np.ndarray], np.ndarray]) -> gym.Env:
    """Pickle the single env ``env`` mid-episode, at observation ``obs``, and step it and its
    clone with ``policy`` (which must solve the episode) on to the success: task states,
    observations, rewards and flags agree bitwise, and so do their next resets. Returns the
    clone (made before the steps)."""
    import pickle

    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped.task_state, env.unwrapped.task_state)
    o2, te = obs, False
    while not te:
        obs, r, te, tr, _ = env.step(policy(obs))
        o2, r2, te2, tr2, _ = clone.step(policy(o2))
        assert np.array_equal(obs, o2) and (r, te, tr) == (r2, te2, tr2)
        assert not tr
    assert np.array_equal(env.reset()[0], clone.reset()[0])
    return clone
