"""A Stable-Baselines3 ``VecEnv`` over the native batched Gymnasium vector envs of
:mod:`particle_env`, and the wrapper stack training and evaluation share.

The adapter runs the vector env in ``SAME_STEP`` autoreset mode, so a finished copy is reset in
the step that ends it, as SB3 expects: ``done = terminated or truncated``, the last observation in
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` on time-outs. It counts the
wall time spent inside the vector env's ``step`` and ``reset`` calls (``env_seconds``), so a run
can report the simulator's share of training time.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

import particle_env  # noqa: F401  (registers the env ids)

NAMESPACE = "particle_env/"


def full_id(env: str) -> str:
    """``ParticleReach-v0`` or ``particle_env/ParticleReach-v0`` -> the registered id."""
    return env if "/" in env else NAMESPACE + env


def short_id(env: str) -> str:
    """The id without its namespace, used for config files and run folders."""
    return env.split("/")[-1]


class NativeVecEnv(VecEnv):
    """SB3 view of a ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` env.

    :param env_id: a registered ``particle_env`` id.
    :param num_envs: number of copies stepped in one compiled call.
    :param env_kwargs: constructor arguments of the single env (scene, reward, integrator).
    :param render_mode: None or "rgb_array".
    """

    def __init__(self, env_id: str, num_envs: int, env_kwargs: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        self.venv = gym.make_vec(full_id(env_id), num_envs=num_envs,
                                 vectorization_mode="vector_entry_point",
                                 autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
                                 render_mode=render_mode, **(env_kwargs or {}))
        self._actions: np.ndarray | None = None
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self.warm_up()

    def warm_up(self) -> None:
        """One reset and step, so numba's one-off compilation or cache load is not counted as
        env time; the next ``reset`` re-seeds every copy (after ``seed``) as if fresh."""
        self.venv.reset(seed=0)
        self.venv.step(np.zeros((self.num_envs, *self.action_space.shape), dtype=np.float32))
        self.env_seconds = 0.0
        self.env_calls = 0

    def reset(self) -> VecEnvObs:
        """Reset every copy; after ``seed(s)`` copy i draws from seed ``s + i``."""
        seeds = self._seeds
        seed: list[int | None] | None = None if all(s is None for s in seeds) else list(seeds)
        options = self._options[0] or None
        t0 = time.perf_counter()
        obs, _ = self.venv.reset(seed=seed, options=options)
        self.env_seconds += time.perf_counter() - t0
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self.env_seconds += time.perf_counter() - t0
        self.env_calls += 1
        dones = terminated | truncated
        success = info["is_success"]
        distance = info["distance"]
        infos: list[dict[str, Any]] = [
            {"is_success": bool(success[i]), "distance": float(distance[i]),
             "TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
            for i in range(self.num_envs)]
        if dones.any():
            final = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final[i]
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    # -- attribute plumbing: one task, so every copy shares the prototype's attributes -------
    def _n(self, indices: VecEnvIndices) -> int:
        return len(list(self._get_indices(indices)))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            value = self.venv.render_mode
        else:
            value = getattr(self.venv.unwrapped.proto, attr_name)  # type: ignore[attr-defined]
        return [value] * self._n(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise NotImplementedError("the copies of a native vector env share one prototype")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv.unwrapped.proto, method_name)  # type: ignore[attr-defined]
        return [method(*method_args, **method_kwargs) for _ in range(self._n(indices))]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False] * self._n(indices)


def make_env(env_id: str, n_envs: int, seed: int, *, env_kwargs: dict[str, Any] | None = None,
             monitor_file: str | None = None, normalize: dict[str, Any] | None = None,
             training: bool = True) -> VecEnv:
    """The stack used for training and evaluation: native vector env, ``VecMonitor``
    (episode returns, lengths and ``is_success`` to ``monitor_file``) and, if ``normalize``
    holds ``VecNormalize`` arguments, observation/reward normalisation."""
    native = NativeVecEnv(env_id, n_envs, env_kwargs)
    native.seed(seed)
    env: VecEnv = VecMonitor(native, filename=monitor_file, info_keywords=("is_success",))
    if normalize is not None:
        env = VecNormalize(env, training=training, **normalize)
    return env


def native_of(env: VecEnv) -> NativeVecEnv:
    """The ``NativeVecEnv`` at the bottom of a wrapper stack."""
    inner: Any = env
    while not isinstance(inner, NativeVecEnv):
        inner = inner.venv
    return inner
