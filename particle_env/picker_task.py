"""The shell of the manipulation tasks: particles moved by pickers (``particle_env.pickers``),
not by control forces, after SoftGym's action model.

A picker task is a 3-D scene (z up, a floor at z = 0) without a ``ControlForce``. Its action is
``(dx, dy, dz, grip)`` per picker in [-1, 1]; its task state (``ParticleEnv``'s per-copy array)
starts with the pickers' observation, ``(x, y, z, gripping)`` per picker (``4 P`` entries),
kept up to date by this shell, followed by the task's own entries (a goal shape, say), which
its ``sample_start`` fills through ``Start.task`` together with the pickers' start points. A task
subclasses ``PickerTaskEnv``, builds its scene, calls ``_setup`` and then ``_setup_pickers``,
and writes ``observe`` (observation and reward terms from the states, the task state and the
clipped actions, vectorised over copies) and ``draw_goal`` (for the frames).

Single env and vector env (``PickerVectorEnv``) run the same ``Pickers`` code on ``B = 1`` and
``B = N`` copies and the same ``observe``, so they agree bitwise.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sim import validate as ck

from ._base import _FLOATS, ParticleEnv
from ._render import HEAD, PARTICLE, SPRING, Canvas
from .pickers import ACTION_SIZE, Pickers
from .vector import ParticleVectorEnv

PICKER = (200, 40, 40)


class PickerTaskEnv(ParticleEnv):
    """Base class of picker tasks (see the module docstring)."""

    n_pickers: ClassVar[int] = 2
    frame_size = (320, 320)
    particle_radius = 0.008

    def _setup_pickers(self, *, picker_speed: float, grip_radius: float,
                       obs_low: np.ndarray, obs_high: np.ndarray,
                       workspace: tuple[Any, Any] | None = None) -> None:
        """After ``_setup``: the pickers (``picker_speed`` m per step, ``grip_radius`` m, kept
        inside the ``workspace`` box ``(low, high)`` of 3-vectors (m) and at z >= 0), the action
        space ``(4 P,)`` and the observation space of bounds ``obs_low`` and ``obs_high`` (the
        task's own layout, written by its ``observe``; keep the workspace inside them, so that a
        picker is never observed clipped)."""
        self._picker_kwargs = {"picker_speed": picker_speed, "grip_radius": grip_radius,
                               "floor": 0.0, "bounds": workspace}
        self._pickers = self.make_pickers(1)
        P = self.n_pickers
        self._picker_cols = ACTION_SIZE * P
        self._own_spaces(ACTION_SIZE * P, obs_low, obs_high)

    def make_pickers(self, num: int) -> Pickers:
        """The pickers of ``num`` copies of this task."""
        return Pickers(num, self.n_pickers, **self._picker_kwargs)

    def picker_start(self, task: np.ndarray) -> np.ndarray:
        """The pickers' points ``(P, 3)`` (m) in a task-state row written by ``sample_start``."""
        return task[:self._picker_cols].reshape(self.n_pickers, ACTION_SIZE)[:, :3]

    # -- the action --------------------------------------------------------------------------
    def apply_action(self, action: Any) -> None:
        """Move the pickers and grip or release (``Pickers.apply``) with one action
        ``(4 P,)``; a refused action raises ``ValueError`` and changes nothing."""
        if not (type(action) is np.ndarray and action.shape == self._act_shape
                and action.dtype in _FLOATS):
            action = ck.as_array("action", action, self._act_shape,
                                 note=" ((dx, dy, dz, grip) per picker)")
        # Pickers.apply refuses a NaN or infinite action before it changes anything
        self._act[...] = self._pickers.apply(action[None], self._batch, self.dt)
        self._task[:, :self._picker_cols] = self._pickers.observation()

    # -- episodes --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        self.check_options(options)  # before the pickers let go: a refused option changes nothing
        self._pickers.release_all(self._batch)  # before the new start's masses are written
        obs, info = super().reset(seed=seed, options=options)
        self._pickers.reset(0, self.picker_start(self._task[0]))
        return obs, info

    # -- rendering -------------------------------------------------------------------------
    def _draw_background(self, canvas: Canvas) -> None:
        """A top view (x, y) of the floor: nothing static to draw."""
        canvas.clear()

    def draw_goal(self, canvas: Canvas, task: np.ndarray) -> None:
        """Draw the goal of a task-state row on ``canvas`` (the task's)."""

    def render_copy(self, Y: np.ndarray, target: np.ndarray,
                    task: np.ndarray | None = None) -> np.ndarray:
        """A top view (x right, y up) of one copy: the goal, the springs, the particles (a held
        one in orange) and the pickers (red rings, filled while gripping, larger when
        higher)."""
        if self._canvas is None:
            self._canvas = self._make_canvas()
        c = self._canvas
        c.clear()
        if task is not None:
            self.draw_goal(c, task)
        xy = Y[:, 0, :2]
        for i, j in self.system.packed().sp_ij:
            if abs(i - j) == 1:  # structural springs only: the bending ones would clutter
                c.line(xy[i], xy[j], 1.5, SPRING)
        r_px = max(2.0, self.particle_radius * c.scale)
        held = set()
        if task is not None:
            pick = task[:self._picker_cols].reshape(self.n_pickers, ACTION_SIZE)
            held = {int(np.argmin(np.linalg.norm(Y[:, 0] - p[:3], axis=1)))
                    for p in pick if p[3] > 0.0}
        for i in range(xy.shape[0]):
            c.disk(xy[i], r_px, HEAD if i in held else PARTICLE)
        if task is not None:
            for p in task[:self._picker_cols].reshape(self.n_pickers, ACTION_SIZE):
                radius = 5.0 + 40.0 * min(float(p[2]), 0.25)
                c.disk(p[:2], radius, PICKER, ring=2.0)
                if p[3] > 0.0:
                    c.disk(p[:2], 3.0, PICKER)
        return c.frame.copy()

    # -- pickling --------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["pickers"] = self._pickers
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._pickers = state["pickers"]
        # the base class restores the batch's particle parameters, not the ParticleSystem's
        # own masses: without this ``system.m`` would not show the held (pinned) particles
        self.system.set_mass(np.arange(self.system.n), self._batch.m[0])


class PickerVectorEnv(ParticleVectorEnv):
    """The native vector env of a picker task: one ``Pickers`` of ``N`` copies."""

    env_class: ClassVar[type[PickerTaskEnv]]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.pickers = self.proto.make_pickers(self.num_envs)
        self._picker_cols = self.proto._picker_cols

    def apply_actions(self, actions: Any) -> None:
        self._act[...] = self.pickers.apply(actions, self.batch, self.proto.dt)
        self._task[:, :self._picker_cols] = self.pickers.observation()

    def _reset_copy(self, b: int) -> None:
        # let go first (the held particles get their masses back before the new start)
        self.pickers.reset(b, self.pickers.position[b], self.batch)
        super()._reset_copy(b)
        self.pickers.reset(b, self.proto.picker_start(self._task[b]))

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["pickers"] = self.pickers
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.pickers = state["pickers"]


__all__ = ["PICKER", "PickerTaskEnv", "PickerVectorEnv"]
