"""A native ``gymnasium.vector.VectorEnv`` over ``sim.batch.BatchSystem``: N copies of one task
stepped in one compiled call, with per-copy random streams so that it agrees bitwise with N
single envs seeded ``seed, seed + 1, ...`` (as ``SyncVectorEnv`` seeds them)."""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sim import BatchSystem
from sim import validate as ck

from . import _kernels as kern
from ._base import ParticleEnv, PhysicsDivergenceWarning


class ParticleVectorEnv(VectorEnv):
    """``num_envs`` copies of ``env_class``'s task (subclasses set ``env_class``).

    :param num_envs: number of copies N, an integer in [1, 2**31] (``sim.validate.MAX_COPIES``).
    :param max_episode_steps: time limit (steps); ``gymnasium.make_vec`` passes the registered
        one; default ``env_class.default_max_episode_steps``.
    :param render_mode: None or "rgb_array" (``render`` returns one frame per copy).
    :param autoreset_mode: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default: a finished copy
        is reset by the following ``step``, which returns its first observation with reward 0)
        or ``AutoresetMode.SAME_STEP`` (reset at once; the final observation goes to
        ``info["final_obs"]`` with mask ``info["_final_obs"]``).
    :param num_threads: threads that step the copies' physics: an integer >= 1, or ``None``
        (automatic: more than one only once a step is measured to cost enough, see
        ``sim.BatchSystem``). Results do not depend on it.
    :param env_kwargs: the single env's constructor arguments (scene, reward, integrator).
    """

    env_class: ClassVar[type[ParticleEnv]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20,
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 num_threads: int | None = None, **env_kwargs: Any) -> None:
        num_envs = ck.integer("num_envs", num_envs, 1, ck.MAX_COPIES)
        max_episode_steps = (self.env_class.default_max_episode_steps if max_episode_steps is None
                             else ck.integer("max_episode_steps", max_episode_steps, 1,
                                             ck.MAX_STEPS))
        render_mode = ck.one_of("render_mode", render_mode, (None, "rgb_array"))
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in modes:
            raise ValueError(f"autoreset_mode must be one of {', '.join(map(str, modes))}; got "
                             f"{autoreset_mode!r}")
        num_threads = None if num_threads is None else ck.integer("num_threads", num_threads, 1)
        self._init_kwargs = {"num_envs": num_envs, "max_episode_steps": max_episode_steps,
                             "render_mode": render_mode, "autoreset_mode": mode,
                             "num_threads": num_threads, **env_kwargs}
        self.proto = self.env_class(**env_kwargs)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.single_action_space = self.proto.action_space
        self.single_observation_space = self.proto.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.batch = BatchSystem(self.proto.system, self.num_envs, num_threads=num_threads)
        N = self.num_envs
        self._target = np.zeros((N, self.proto.system.dim))
        self._act = np.zeros((N, self.single_action_space.shape[0]))
        self._obs = np.zeros((N, self.single_observation_space.shape[0]), dtype=np.float32)
        self._out = np.zeros((N, kern.OUT_COLS + len(self.proto.info_keys)))
        self._steps = np.zeros(N, dtype=np.int64)
        self._randomised = np.zeros(N, dtype=bool)
        self._task = np.zeros((N, self.proto.task_state_size))  # per-copy task state
        self._prev_done = np.zeros(N, dtype=bool)
        self._rngs: list[np.random.Generator] | None = None
        self._options: dict[str, Any] = {}  # reset's options as check_options took them
        self._true = np.ones(N, dtype=bool)

    @property
    def unwrapped_system(self) -> BatchSystem:
        """The batched simulator (``sim.batch.BatchSystem``) under the env."""
        return self.batch

    # -- resetting -------------------------------------------------------------------------
    def _reset_copy(self, b: int) -> None:
        assert self._rngs is not None
        start = self.proto.sample_start(self._rngs[b], self._options)
        self.proto.apply_start(self.batch, b, start, self._target, self._randomised,
                               self._task)
        self._steps[b] = 0
        sl = slice(b, b + 1)
        self._act[sl] = 0.0
        self.proto.observe(self.batch.Y[sl], self._target[sl], self._act[sl], self._task[sl],
                           self._obs[sl], self._out[sl], False)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every copy; copy i's stream is seeded ``seed + i`` (or ``seed[i]``)."""
        opts = self.proto.check_options(options)  # first: a refused option changes nothing
        N = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * N
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(N)]
        else:
            if not isinstance(seed, (list, tuple, np.ndarray)) or len(seed) != N or any(
                    not (s is None or isinstance(s, (int, np.integer)))
                    or isinstance(s, bool) for s in seed):
                raise ValueError(f"seed must be None, an int or a list of {N} ints (or None), "
                                 f"got {seed!r}")
            seeds = [None if s is None else int(s) for s in seed]
        if any(s is not None and s < 0 for s in seeds):
            raise ValueError(f"seed must be >= 0 (copy i takes seed + i), got {seed!r}")
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else None)
        if self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        else:
            for i, s in enumerate(seeds):
                if s is not None:
                    self._rngs[i] = seeding.np_random(s)[0]
        self._options = opts
        for b in range(N):
            self._reset_copy(b)
        self._prev_done[:] = False
        return self._obs.copy(), {"distance": self._out[:, kern.OUT_DISTANCE].copy(),
                                  "_distance": self._true.copy()}

    # -- stepping --------------------------------------------------------------------------
    def _advance(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every copy; returns (reward, terminated, truncated, diverged), all ``(N,)``."""
        if self._rngs is None:
            raise RuntimeError("call reset() before step()")
        self.apply_actions(actions)
        bad = self.proto.advance_physics(self.batch)
        diverged = self.batch.status != 0 if bad else np.zeros(self.num_envs, dtype=bool)
        self.proto.observe(self.batch.Y, self._target, self._act, self._task, self._obs,
                           self._out, True)
        self._steps += 1
        reward = self._out[:, kern.OUT_REWARD].copy()
        terminated = self._out[:, kern.OUT_IS_SUCCESS] > 0.0
        truncated = (self._steps >= self.max_episode_steps) | diverged
        return reward, terminated, truncated, diverged

    def apply_actions(self, actions: Any) -> None:
        """Take the actions ``(N, A)`` before the physics step (``ParticleEnv.apply_action``
        for the batch): by default checked, clipped and written into the control forces."""
        self.proto.write_action(actions, self.batch.ctrl, self._act)

    def _infos(self, diverged: np.ndarray) -> dict[str, Any]:
        """Gymnasium vector infos: an ``(N,)`` array per key with its all-True ``_key`` mask."""
        out = self._out
        mask = self._true.copy()
        extra: dict[str, np.ndarray] = {}
        for j, key in enumerate(self.proto.info_keys):
            extra[key] = out[:, kern.OUT_COLS + j].copy()
            extra[f"_{key}"] = mask
        return {"reward_dist": out[:, kern.OUT_DIST].copy(), "_reward_dist": mask,
                "reward_ctrl": out[:, kern.OUT_CTRL].copy(), "_reward_ctrl": mask,
                "reward_success": out[:, kern.OUT_SUCCESS].copy(), "_reward_success": mask,
                "distance": out[:, kern.OUT_DISTANCE].copy(), "_distance": mask,
                "is_success": out[:, kern.OUT_IS_SUCCESS] > 0.0, "_is_success": mask,
                "diverged": diverged, "_diverged": mask, **extra}

    def _warn(self, diverged: np.ndarray) -> None:
        if diverged.any():
            idx = np.flatnonzero(diverged)
            b = int(idx[0])
            msg = self.proto.divergence_message(self.batch, b)
            warnings.warn(f"copies {idx.tolist()}: {msg}", PhysicsDivergenceWarning,
                          stacklevel=3)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict[str, Any]]:
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same(actions)
        reward, terminated, truncated, diverged = self._advance(actions)
        prev = self._prev_done
        if prev.any():
            for b in np.flatnonzero(prev):
                self._reset_copy(int(b))
            reward[prev] = 0.0
            terminated[prev] = False
            truncated[prev] = False
            diverged[prev] = False
            self._out[prev, kern.OUT_IS_SUCCESS] = 0.0
        self._warn(diverged)
        infos = self._infos(diverged)
        self._prev_done = terminated | truncated
        return self._obs.copy(), reward, terminated, truncated, infos

    def _step_same(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        reward, terminated, truncated, diverged = self._advance(actions)
        self._warn(diverged)
        infos = self._infos(diverged)
        done = terminated | truncated
        if done.any():
            final = np.empty(self.num_envs, dtype=object)
            for b in np.flatnonzero(done):
                final[b] = self._obs[b].copy()
                self._reset_copy(int(b))
            infos["final_obs"] = final
            infos["_final_obs"] = done.copy()
        return self._obs.copy(), reward, terminated, truncated, infos

    # -- rendering, pickling ---------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``(H, W, 3)`` uint8 frame per copy in "rgb_array" mode."""
        if self.render_mode is None:
            return None
        return tuple(self.proto.render_copy(self.batch.Y[b], self._target[b], self._task[b])
                     for b in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        proto = getattr(self, "proto", None)  # None if the constructor refused its arguments
        if proto is not None:
            proto.close()

    def __getstate__(self) -> dict[str, Any]:
        b = self.batch
        return {"kwargs": self._init_kwargs, "rngs": self._rngs, "options": self._options,
                "arrays": {name: getattr(b, name).copy() for name in
                           ("Y", "t", "ctrl", "pp", "g", "sp_par", "vort", "planes")},
                "env": {name: getattr(self, name).copy() for name in
                        ("_target", "_act", "_obs", "_out", "_steps", "_prev_done",
                         "_randomised", "_task")}}

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, **state["kwargs"])
        for name, arr in state["arrays"].items():
            getattr(self.batch, name)[...] = arr
        for name, arr in state["env"].items():
            getattr(self, name)[...] = arr
        self._rngs = state["rngs"]
        self._options = state["options"]

