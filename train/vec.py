"""The wrapper stack training and evaluation share, over ``particle_env.sb3``'s SB3 adapter of
the native batched vector envs: adapter -> ``TimedVecEnv`` (wall time inside the env's
``step``/``reset`` calls, for the env's share of training time) -> ``VecMonitor`` (episode
returns, lengths, ``is_success``) -> optionally ``VecNormalize``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from particle_env.sb3 import make_sb3_vec_env

NAMESPACE = "particle_env/"


def full_id(env: str) -> str:
    """``ParticleReach-v0`` or ``particle_env/ParticleReach-v0`` -> the registered id."""
    return env if "/" in env else NAMESPACE + env


def short_id(env: str) -> str:
    """The id without its namespace, used for config files and run folders."""
    return env.split("/")[-1]


class TimedVecEnv(VecEnvWrapper):
    """Counts the wall time (s) spent inside the wrapped env's ``reset`` and ``step_wait``.

    It first resets and steps the env once, unseeded and untimed, so numba's one-off
    compilation or cache load is not counted; seed the stack afterwards (``make_env`` does).
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        venv.reset()
        venv.step(np.zeros((self.num_envs, *self.action_space.shape), dtype=np.float32))
        self.env_seconds = 0.0
        self.env_calls = 0

    def reset(self) -> VecEnvObs:
        t0 = time.perf_counter()
        obs = self.venv.reset()
        self.env_seconds += time.perf_counter() - t0
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.env_seconds += time.perf_counter() - t0
        self.env_calls += 1
        return out


def make_env(env_id: str, n_envs: int, seed: int, *, env_kwargs: dict[str, Any] | None = None,
             monitor_file: str | None = None, normalize: dict[str, Any] | None = None,
             training: bool = True) -> VecEnv:
    """``n_envs`` copies of ``env_id`` (copy i seeded ``seed + i`` at the first reset), timed,
    monitored (to ``monitor_file``) and, if ``normalize`` holds ``VecNormalize`` arguments,
    normalised."""
    env: VecEnv = TimedVecEnv(make_sb3_vec_env(full_id(env_id), n_envs, **(env_kwargs or {})))
    env.seed(seed)
    env = VecMonitor(env, filename=monitor_file, info_keywords=("is_success",))
    if normalize is not None:
        env = VecNormalize(env, training=training, **normalize)
    return env


def timer_of(env: VecEnv) -> TimedVecEnv:
    """The ``TimedVecEnv`` in a wrapper stack built by ``make_env``."""
    inner: Any = env
    while not isinstance(inner, TimedVecEnv):
        inner = inner.venv
    return inner
