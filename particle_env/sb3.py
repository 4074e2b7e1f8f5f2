"""A Stable-Baselines3 ``VecEnv`` over a native ``ParticleVectorEnv``.

SB3's contract (``DummyVecEnv``): ``done = terminated or truncated``; a finished copy is reset
in the same step, its final observation in ``info["terminal_observation"]`` and
``info["TimeLimit.truncated"] = truncated and not terminated``; rewards float32. Seeds set by
``seed(s)`` apply at the next ``reset()``, copy i seeded ``s + i``, so this adapter agrees exactly
with a ``DummyVecEnv`` of single envs. Wrap it in ``VecMonitor`` for episode statistics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from .vector import ParticleVectorEnv


class SB3VecEnv(VecEnv):
    """SB3 view of ``venv``, a native vector env made with ``autoreset_mode=SAME_STEP`` (SB3
    resets a finished copy in the same step), through its public ``step`` and ``reset``."""

    def __init__(self, venv: ParticleVectorEnv) -> None:
        if not isinstance(venv, ParticleVectorEnv):
            raise TypeError(f"SB3VecEnv wraps a particle_env vector env, got {venv!r}")
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs a vector env made with autoreset_mode="
                             f"AutoresetMode.SAME_STEP (SB3 resets in the same step), got "
                             f"{venv.autoreset_mode}; make_sb3_vec_env makes one")
        self.venv = venv
        self._info_keys = venv.proto.info_keys
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.render_mode = venv.render_mode
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        options = next((o for o in self._options if o), None)
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        extra = [(key, info[key].tolist()) for key in self._info_keys]
        infos: list[dict[str, Any]] = [
            {"is_success": bool(s), "TimeLimit.truncated": bool(tr and not te),
             "diverged": bool(dv), "distance": float(dist)}
            for s, te, tr, dv, dist in zip(info["is_success"], terminated, truncated,
                                           info["diverged"], info["distance"], strict=True)]
        for key, values in extra:  # the task's own numbers (``info_keys``)
            for row, value in zip(infos, values, strict=True):
                row[key] = value
        for b in np.flatnonzero(dones):
            infos[b]["terminal_observation"] = info["final_obs"][b]
            self.reset_infos[b] = {}
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # -- attributes: every copy shares the prototype env's settings ------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv.proto, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv.proto, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv.proto, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


def make_sb3_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None,
                     **kwargs: Any) -> SB3VecEnv:
    """``gymnasium.make_vec(env_id, n_envs, vectorization_mode="vector_entry_point", **kwargs)``
    adapted for SB3; ``seed`` applies at the first ``reset``."""
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    env = SB3VecEnv(venv.unwrapped)  # type: ignore[arg-type]
    if seed is not None:
        env.seed(seed)
    return env
