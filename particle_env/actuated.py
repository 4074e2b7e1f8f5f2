"""The shell of the tasks controlled through the scene itself: the agent moves a tornado, turns
a magnetic field or sets springs' rest lengths, instead of pushing particles with control
forces.

An actuated task's action ``(A,)`` in [-1, 1] is checked (real, finite, exactly its shape) and
clipped by this shell; the task's ``actuate`` then changes the scene of every copy through the
simulator's public setters (``BatchSystem.set_vortex``, ``set_magnetic_field``,
``set_springs``, or the control forces ``BatchSystem.ctrl``) and keeps whatever it needs in the
per-copy task state (``ParticleEnv``'s module docstring), before the physics step. At every
reset and autoreset ``start_actuators`` puts a copy's actuated parameters to their start values
from its fresh task-state row. Both hooks are written once, vectorised over the copies of a
batch, and a single env calls them on ``B = 1`` with the same arithmetic as the native vector
env (``ActuatedVectorEnv``) on ``B = N``: the two agree bitwise.

A task subclasses ``ActuatedEnv``, builds its scene, calls ``_setup`` and then
``_setup_actuators`` and defines ``actuate``, ``start_actuators``, ``sample_start`` and ``observe``
(observation and reward terms of every copy, vectorised); extra per-copy numbers it wants in
``info`` go in ``info_keys`` (``ParticleEnv``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim import validate as ck
from sim.batch import BatchSystem

from . import _kernels as kern
from ._base import _FLOATS, ParticleEnv, Start
from .vector import ParticleVectorEnv


class ActuatedEnv(ParticleEnv):
    """Base class of the tasks actuated through scene parameters (see the module docstring)."""

    def _setup_actuators(self, *, n_actions: int, obs_low: np.ndarray,
                         obs_high: np.ndarray, action_note: str = "") -> None:
        """After ``_setup``: the action space ``Box(-1, 1, (n_actions,))`` and the observation
        space of bounds ``obs_low`` and ``obs_high`` (the task's own layout, written by its
        ``observe``). ``action_note`` follows the shape in a shape error, e.g. ``" ((vx, vy,
        strength))"``."""
        self._own_spaces(ck.integer("n_actions", n_actions, 1), obs_low, obs_high)
        self._action_note = action_note

    # -- the task's hooks ------------------------------------------------------------------
    def actuate(self, batch: BatchSystem, clipped: np.ndarray, task: np.ndarray) -> None:
        """Apply the clipped actions ``clipped`` ``(B, A)`` in [-1, 1] to the ``B`` copies of
        ``batch`` through ``sim``'s public setters, updating the task states ``task``
        ``(B, task_state_size)``; called before each physics step. (The task's.)"""
        raise NotImplementedError

    def start_actuators(self, batch: BatchSystem, b: int, task: np.ndarray) -> None:
        """Put copy ``b``'s actuated parameters to their start values, read from its fresh
        task-state row ``task`` ``(task_state_size,)``; called at every (auto)reset after the
        start is written. (The task's.)"""
        raise NotImplementedError

    # -- the shell -------------------------------------------------------------------------
    def clip_actions(self, action: Any, clipped: np.ndarray, name: str) -> None:
        """Check ``action`` (exactly the shape of ``clipped``, real and finite) and clip it to
        [-1, 1] into ``clipped``; a refused action raises ``ValueError`` naming ``name`` and
        changes nothing."""
        if not (type(action) is np.ndarray and action.shape == clipped.shape
                and action.dtype in _FLOATS):
            action = ck.as_array(name, action, clipped.shape, note=self._action_note)
        if kern.clip_actions(action, clipped):
            raise ValueError(f"{name} must be finite, got {action!r}; the environment state is "
                             "unchanged")

    def apply_action(self, action: Any) -> None:
        """Check and clip one action ``(A,)``, then ``actuate`` the one copy."""
        if not (type(action) is np.ndarray and action.shape == self._act_shape
                and action.dtype in _FLOATS):  # exactly (A,): never reshaped
            action = ck.as_array("action", action, self._act_shape, note=self._action_note)
        self.clip_actions(action[None], self._act, "action")
        self.actuate(self._batch, self._act, self._task)

    def apply_start(self, batch: BatchSystem, b: int, start: Start, target: np.ndarray,
                    randomised: np.ndarray, task: np.ndarray) -> None:
        super().apply_start(batch, b, start, target, randomised, task)
        self.start_actuators(batch, b, task[b])


class ActuatedVectorEnv(ParticleVectorEnv):
    """The native vector env of an actuated task: the same hooks on ``N`` copies."""

    env_class: type[ActuatedEnv]

    def apply_actions(self, actions: Any) -> None:
        proto = self.proto
        assert isinstance(proto, ActuatedEnv)
        proto.clip_actions(actions, self._act, "actions")
        proto.actuate(self.batch, self._act, self._task)


__all__ = ["ActuatedEnv", "ActuatedVectorEnv"]
