"""The shared shell of the particle environments: a task builds a scene and samples starts; this
base class validates actions, steps the simulator and computes observations and rewards with
the compiled kernels of :mod:`particle_env._kernels`.

A single env steps a one-copy ``sim.batch.BatchSystem`` that shares its ``ParticleSystem``'s
arrays, and the native vector env steps a ``BatchSystem`` of N copies with the same kernels, so
the two agree bitwise.

**Task state.** A task that needs memory beyond the physics (a hold counter; later a picker's
position and grip, a goal's shape) declares ``task_state_size`` float64 entries per copy. The
env keeps them in an array ``(B, task_state_size)`` beside the batch: ``apply_start`` sets a
copy's row from ``Start.task`` (zeros by default) at every reset and autoreset, ``observe``
reads and, after a physics step (``stepped=True``), updates it, and pickling carries it. Single
and vector env run the same ``apply_start`` and ``observe`` on it, so they stay bitwise equal.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import sim
from sim import validate as ck
from sim.batch import FIXED_STEP_METHODS, BatchSystem
from sim.system import METHOD_CODES

from . import _kernels as kern
from ._render import GROUND, HEAD, PARTICLE, SPRING, TARGET, Canvas, Window

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
#: the batch's arrays that hold a copy's scene (pickled with the env, opaque to it)
SCENE_ARRAYS = ("pp", "g", "sp_par", "vort", "planes")
#: the scene parameters a start may draw for its episode (``Start.scene``), each written into
#: its copy through the public setter of ``sim.batch.BatchSystem`` named here
SCENE_PARAMETERS = {"mass": "set_mass (every particle, kg)",
                    "stiffness": "set_springs (every spring, ks in N/m)",
                    "damping": "set_springs (every spring, kd in kg/s)",
                    "friction": "set_planes (every plane)",
                    "drag": "set_drag (kg/s)",
                    "field": "set_magnetic_field (T)",
                    "vortex_strength": "set_vortex (vortex 0's magnitude)"}
MAX_ABS = 1e6  # a state entry beyond this (m or m/s) counts as divergence
#: the largest size (m) or speed (m/s) a task's constructor takes (a workspace's half size, a
#: chain's or a body's length, a cruising speed): a tenth of ``MAX_ABS``, so that a start, its
#: distances and the observation's bounds stay finite and far inside the divergence bound
MAX_EXTENT = 0.1 * MAX_ABS


class PhysicsDivergenceWarning(UserWarning):
    """The simulation diverged; the episode was truncated."""


@dataclass
class Start:
    """An episode's start: positions ``x`` and velocities ``v`` ``(n, d)`` (m, m/s), the target
    ``(d,)`` (m), for domain randomisation the scene parameters drawn for the episode by name
    (``SCENE_PARAMETERS``; ``None``: the scene as constructed), and the task state's first row
    ``(task_state_size,)`` (``None``: zeros)."""

    x: np.ndarray
    v: np.ndarray
    target: np.ndarray
    scene: dict[str, float] | None = None
    task: np.ndarray | None = None


def apply_scene(batch: BatchSystem, b: int, scene: dict[str, float]) -> None:
    """Write the scene parameters ``scene`` (``SCENE_PARAMETERS``) into copy ``b`` of ``batch``
    through its public setters."""
    unknown = [key for key in scene if key not in SCENE_PARAMETERS]
    if unknown:  # a task's sample_start named a parameter no setter takes
        raise ValueError(f"unknown scene parameters {unknown}; a start may draw "
                         f"{', '.join(SCENE_PARAMETERS)}")
    if "mass" in scene:
        batch.set_mass(b, np.arange(batch.n), scene["mass"])
    if "stiffness" in scene or "damping" in scene:
        batch.set_springs(b, ks=scene.get("stiffness"), kd=scene.get("damping"))
    if "friction" in scene:
        batch.set_planes(b, friction=scene["friction"])
    if "drag" in scene:
        batch.set_drag(b, scene["drag"])
    if "field" in scene:
        batch.set_magnetic_field(b, scene["field"])
    if "vortex_strength" in scene:
        batch.set_vortex(b, 0, magnitude=scene["vortex_strength"])


#: a check of the vocabulary, ``check(name, value)``, returning the value as a float
Check = Callable[[str, Any], float]


def uniform_param(name: str, value: float | tuple[float, float],
                  check: Check = ck.real) -> tuple[float, float]:
    """A constructor parameter given as a value or a ``(low, high)`` range to sample from, each
    end taken by ``check`` (a function of :mod:`sim.validate`, such as ``ck.positive``)."""
    if isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim == 1):
        if len(value) != 2:
            raise ValueError(f"{name} must be a number or a range (low, high) of two numbers, "
                             f"got {value!r}")
        lo, hi = check(f"{name} (low)", value[0]), check(f"{name} (high)", value[1])
        if lo > hi:
            raise ValueError(f"{name} must be a range (low, high) with low <= high, got "
                             f"{value!r}")
        return lo, hi
    x = check(name, value)
    return x, x


def draw(rng: np.random.Generator, rng_range: tuple[float, float]) -> float:
    """A sample of ``rng_range``; a degenerate range draws nothing (keeps the stream intact)."""
    lo, hi = rng_range
    return lo if lo == hi else float(rng.uniform(lo, hi))


def stability_note(method: str, h: float, ks: float, m: float) -> str:
    """A sentence naming the explicit-integrator stability bound h * omega_max < c for springs of
    stiffness ``ks`` (N/m) between masses ``m`` (kg), with substep ``h`` (s)."""
    if ks <= 0.0:
        return (f"the state exceeded {MAX_ABS:g} with integrator {method!r} and substep "
                f"h={h:.3g} s; use more substeps or a smaller dt")
    omega = 2.0 * math.sqrt(ks / m)  # the highest normal mode of a chain of springs
    bounds = {"symplectic_euler": 2.0, "verlet": 2.0, "rk4": 2.83}
    c = bounds.get(method)
    if c is None:
        bound = ("no bound without damping (undamped springs grow every step)"
                 if method in ("euler", "midpoint") else "an implicit method's bound")
    else:
        bound = f"the bound h*omega_max < {c:g}, i.e. h < {c / omega:.3g} s"
    return (f"stiffness ks={ks:g} N/m on masses m={m:g} kg gives omega_max = 2 sqrt(ks/m) = "
            f"{omega:.3g} rad/s, so h*omega_max = {h * omega:.3g} with integrator {method!r} and "
            f"substep h={h:.3g} s, beyond {bound}; use more substeps, a smaller dt, a softer "
            "spring or integrator='implicit_euler'")


class ParticleEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base class; subclasses check their arguments and build the scene in ``__init__``, call
    ``_setup``, list their reset options in ``option_checks`` and define ``sample_start``; a task
    with a task state (module docstring) sets ``task_state_size`` and overrides ``observe``.
    See the concrete environments for the documentation of each task.

    Input is taken with :mod:`sim.validate` where it enters (constructor, ``reset``); per step
    only the action is checked: a single env takes exactly shape ``(A,)``, a vector env
    ``(N, A)``, real and finite, never reshaped."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "render_fps": 20}
    #: the time limit registered with the env (steps); the vector env uses it by default
    default_max_episode_steps: ClassVar[int] = 200
    frame_size: tuple[int, int] = (256, 256)  # (W, H) pixels
    #: float64 entries of per-copy task state (see the module docstring); 0: none. Set on the
    #: class, or in ``__init__`` before ``_setup`` when it depends on the arguments
    task_state_size: int = 0
    #: names of extra per-copy numbers reported in ``info`` (single and vector env alike): the
    #: task's ``observe`` writes entry j into column ``kern.OUT_COLS + j`` of ``out``
    info_keys: ClassVar[tuple[str, ...]] = ()
    particle_radius: float = 0.04  # drawn radius (m)

    system: sim.ParticleSystem
    _init_kwargs: dict[str, Any]

    # -- construction ----------------------------------------------------------------------
    def _setup(self, system: sim.ParticleSystem, *, integrator: str, dt: float, substeps: int,
               act_rows: np.ndarray, act_cols: np.ndarray, act_scale: np.ndarray,
               pos_idx: np.ndarray, vel_idx: np.ndarray, track: int, pos_bound: float,
               vel_bound: float, w_dist: float, w_ctrl: float, bonus: float, radius: float,
               vmax: float, view: tuple[float, float, float, float],
               render_mode: str | None,
               extra_bounds: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())) -> None:
        """Shared set-up. The observation is ``pos_idx``'s positions, ``vel_idx``'s velocities,
        the target and target - x[track] (bounds ``pos_bound`` m, ``vel_bound`` m/s,
        ``pos_bound``, ``2 pos_bound``), then entries a task appends in ``observe``, bounded by
        ``extra_bounds = (lows, highs)``."""
        # the task's own arguments are checked by its constructor; these are shared by all
        integrator = ck.one_of("integrator", integrator, FIXED_STEP_METHODS)
        dt = ck.positive("dt", dt, "s")
        substeps = ck.integer("substeps", substeps, 1, ck.MAX_STEPS)
        ck.positive("dt / substeps", dt / substeps, "s")
        render_mode = ck.one_of("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        self.system = system
        self.integrator = integrator
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.render_mode = render_mode
        self._code = METHOD_CODES[integrator]
        self._h = self.dt / self.substeps
        self._act_rows = np.ascontiguousarray(act_rows, dtype=np.int64)
        self._act_cols = np.ascontiguousarray(act_cols, dtype=np.int64)
        self._act_scale = np.ascontiguousarray(act_scale, dtype=np.float64)
        self._pos_idx = np.ascontiguousarray(pos_idx, dtype=np.int64)
        self._vel_idx = np.ascontiguousarray(vel_idx, dtype=np.int64)
        self._track = int(track)
        self._target_bound = float(pos_bound)  # m: the observation's bound on the target
        d = system.dim
        n_act = self._act_rows.shape[0]
        lo = np.concatenate([np.full(d * len(pos_idx), -pos_bound),
                             np.full(d * len(vel_idx), -vel_bound),
                             np.full(d, -pos_bound), np.full(d, -2 * pos_bound)])
        hi = np.concatenate([-lo, np.asarray(extra_bounds[1], dtype=np.float64)])
        lo = np.concatenate([lo, np.asarray(extra_bounds[0], dtype=np.float64)])
        self._obs_lo = lo
        self._obs_hi = hi
        self._par = np.zeros(kern.N_PAR)
        self._par[kern.P_W_DIST] = w_dist
        self._par[kern.P_W_CTRL] = w_ctrl
        self._par[kern.P_BONUS] = bonus
        self._par[kern.P_RADIUS] = radius
        self._par[kern.P_VMAX] = vmax
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float32)
        self.observation_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32),
                                            dtype=np.float32)
        self.view = view
        self._batch = BatchSystem.over(system)
        self._target = np.zeros((1, d))
        self._randomised = np.zeros(1, dtype=bool)
        self._act = np.zeros((1, n_act))
        self._obs = np.zeros((1, self.observation_space.shape[0]), dtype=np.float32)
        self._out = np.zeros((1, kern.OUT_COLS + len(self.info_keys)))
        self._task = np.zeros((1, self.task_state_size))
        #: ``observe`` of the single env after a step, its arguments bound (no Python frame)
        self._observe_step: Callable[[], Any] = functools.partial(
            kern.observe_reward, self._batch.Y, self._target, self._act, self._pos_idx,
            self._vel_idx, self._track, self._obs_lo, self._obs_hi, self._par, self._obs,
            self._out)
        self._act_args = (self._act_rows, self._act_cols, self._act_scale, self._batch.ctrl,
                          self._act)
        self._act_shape = (n_act,)
        self._canvas: Canvas | None = None
        self._window: Window | None = None

    def _own_spaces(self, n_actions: int, obs_low: np.ndarray, obs_high: np.ndarray) -> None:
        """After ``_setup``, for a task not driven by control forces and with its own
        ``observe``: the action space ``Box(-1, 1, (n_actions,))``, the observation space of
        bounds ``obs_low`` and ``obs_high``, and the single env's buffers and bound ``observe``
        that go with them."""
        self.action_space = spaces.Box(-1.0, 1.0, (n_actions,), dtype=np.float32)
        self._act = np.zeros((1, n_actions))
        self._act_shape = (n_actions,)
        self._obs_lo = np.asarray(obs_low, dtype=np.float64)
        self._obs_hi = np.asarray(obs_high, dtype=np.float64)
        self.observation_space = spaces.Box(self._obs_lo.astype(np.float32),
                                            self._obs_hi.astype(np.float32), dtype=np.float32)
        self._obs = np.zeros((1, self._obs_lo.shape[0]), dtype=np.float32)
        self._observe_step = functools.partial(self.observe, self._batch.Y, self._target,
                                               self._act, self._task, self._obs, self._out, True)

    def advance_physics(self, batch: BatchSystem) -> int:
        """One env step of physics for every copy of ``batch`` (a batch of this task): ``dt``
        in ``substeps`` steps of the task's integrator; returns the number of copies that
        diverged (``batch.status`` says which)."""
        return batch.advance_code(self._h, self.substeps, self._code)

    # -- the task --------------------------------------------------------------------------
    #: the reset options a task takes besides ``target``, in order: key -> the check of
    #: :mod:`sim.validate` its value goes through, ``check(name, value) -> float``
    option_checks: ClassVar[dict[str, Check]] = {}

    def check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """``reset``'s ``options`` checked like the constructor's arguments, before ``reset``
        changes anything: ``target`` a finite vector of length d (m), the other keys those of
        ``option_checks``. Returns them as taken (floats, a fresh target array); ``{}`` for
        None."""
        if options is None:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        keys = ("target", *self.option_checks)
        unknown = [k for k in options if k not in keys]
        if unknown:
            task = type(self).__name__.removesuffix("Env")
            raise ValueError(f"unknown reset options {sorted(unknown, key=repr)}; {task} takes "
                             f"{', '.join(keys)}")
        out: dict[str, Any] = {}
        for key, value in options.items():
            name = f"options[{key!r}]"
            if key == "target":
                target = ck.as_array(name, value, (self.system.dim,))
                bound = self._target_bound
                if np.abs(target).max() > bound:  # observed clipped, rewarded far away
                    raise ValueError(f"{name} must lie within [-{bound:g}, {bound:g}] m in each "
                                     f"coordinate (the observation's bounds), got {value!r}")
                out[key] = target
            else:
                out[key] = self.option_checks[key](name, value)
        return out

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        """Draw an episode's start from ``rng`` (``self.np_random`` or a vector env's copy);
        ``opts`` are reset options already taken by ``check_options``."""
        raise NotImplementedError

    def chain_overrides(self, start: Start, rng: np.random.Generator,
                        opts: dict[str, Any]) -> Start:
        """``start`` with the scene of a spring chain drawn for the episode: ``mass`` (kg),
        ``stiffness`` (N/m), ``damping`` (kg/s) and floor ``friction`` from ``opts`` where given,
        else from the task's ``ranges`` (one draw each, in that order), as ``Start.scene``."""
        ranges: dict[str, tuple[float, float]] = self.ranges  # type: ignore[attr-defined]
        start.scene = {key: opts[key] if key in opts else draw(rng, rr)
                       for key, rr in ranges.items()}
        return start

    def scene_defaults(self) -> dict[str, float]:
        """The constructed values of the scene parameters this task's starts may draw (the
        low ends of its ``ranges``), put back in a copy whose earlier episode drew others."""
        ranges: dict[str, tuple[float, float]] = getattr(self, "ranges", {})
        return {key: lo for key, (lo, _) in ranges.items()}

    def apply_start(self, batch: BatchSystem, b: int, start: Start, target: np.ndarray,
                    randomised: np.ndarray, task: np.ndarray) -> None:
        """Write ``start`` into copy ``b`` of ``batch``, row ``b`` of ``target`` and row ``b``
        of the task state ``task`` ``(B, task_state_size)`` (zeros unless ``start.task``).

        ``randomised[b]`` records whether copy b's scene parameters were drawn by an earlier
        start (then ``scene_defaults`` are put back when ``start`` draws none).
        """
        batch.reset_copy(b, start.x, start.v, 0.0)
        batch.ctrl[b] = 0.0
        if start.scene is not None:
            apply_scene(batch, b, start.scene)
        elif randomised[b]:
            apply_scene(batch, b, self.scene_defaults())
        randomised[b] = start.scene is not None
        target[b] = start.target
        task[b] = 0.0 if start.task is None else start.task

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations ``obs`` ``(B, O)`` and reward terms ``out`` ``(B, OUT_COLS + k)``
        (``k = len(info_keys)``) of the states ``Y`` ``(B, n, 2, d)``, targets ``(B, d)`` (m),
        clipped actions ``(B, A)`` and task states ``task`` ``(B, task_state_size)``.
        ``stepped``: called after a physics step (a task updates its state then) rather than
        at a reset. A task overriding this also
        sets ``self._observe_step`` (the same for the single env, ``stepped=True``)."""
        kern.observe_reward(Y, target, act, self._pos_idx, self._vel_idx, self._track,
                            self._obs_lo, self._obs_hi, self._par, obs, out)

    def write_action(self, action: Any, ctrl: np.ndarray, clipped: np.ndarray,
                     name: str = "actions") -> None:
        """Check, clip and scale a batch of actions into ``ctrl`` (N). ``action`` must have
        exactly the shape ``(B, A)`` of ``clipped`` (never reshaped) and hold real, finite
        numbers; otherwise a ``ValueError`` naming ``name`` is raised and nothing changes."""
        if not (type(action) is np.ndarray and action.shape == clipped.shape
                and action.dtype in _FLOATS):
            action = ck.as_array(name, action, clipped.shape,
                                 note=f" (one action of shape {clipped.shape[1:]} per copy)")
        if kern.write_control(action, self._act_rows, self._act_cols, self._act_scale, ctrl,
                              clipped):
            raise ValueError(f"{name} must be finite, got {action!r}; the environment state is "
                             "unchanged")

    def divergence_message(self, batch: BatchSystem, b: int) -> str:
        """Why copy ``b`` of ``batch`` diverged, naming the stability bound of its stiffest
        spring and lightest particle (``stability_note``)."""
        ks = float(batch.spring_stiffness[b].max()) if batch.spring_stiffness.shape[1] else 0.0
        m = float(batch.m[b].min())
        return ("the physics diverged and the episode was truncated: "
                + stability_note(self.integrator, self._h, ks, m))

    # -- Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        opts = self.check_options(options)  # first: a refused option changes nothing
        super().reset(seed=seed)
        start = self.sample_start(self.np_random, opts)
        self.apply_start(self._batch, 0, start, self._target, self._randomised, self._task)
        self._act[:] = 0.0
        self.observe(self._batch.Y, self._target, self._act, self._task, self._obs, self._out,
                     False)
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), {"distance": float(self._out[0, kern.OUT_DISTANCE])}

    def apply_action(self, action: Any) -> None:
        """Take one action ``(A,)`` before the physics step: checked, clipped and, by default,
        written into the control forces (a task with other actuators, such as pickers,
        overrides this); a refused action raises ``ValueError`` and changes nothing."""
        if (type(action) is np.ndarray and action.shape == self._act_shape
                and action.dtype in _FLOATS):
            # fast path: the kernel reads float32 or float64 actions as they are
            if kern.write_control(action[None], *self._act_args):
                raise ValueError(f"action must be finite, got {action!r}; the environment "
                                 "state is unchanged")
        else:  # exactly (A,): a (1, A) or (A, 1) array is refused, not reshaped
            a = ck.as_array("action", action, self._act_shape)
            self.write_action(a[None], self._batch.ctrl, self._act, "action")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.apply_action(action)
        diverged = self.advance_physics(self._batch) > 0
        self._observe_step()
        reward, r_dist, r_ctrl, r_succ, dist, succ, *extra = self._out[0].tolist()
        if diverged:
            warnings.warn(self.divergence_message(self._batch, 0),
                          PhysicsDivergenceWarning, stacklevel=2)
        info = {"reward_dist": r_dist, "reward_ctrl": r_ctrl, "reward_success": r_succ,
                "distance": dist, "is_success": succ > 0.0, "diverged": diverged,
                **dict(zip(self.info_keys, extra, strict=True))}
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), reward, succ > 0.0, diverged, info

    @property
    def target(self) -> np.ndarray:
        """The current target (m), ``(d,)``."""
        return self._target[0].copy()

    @property
    def task_state(self) -> np.ndarray:
        """The current task state, ``(task_state_size,)`` (see the module docstring)."""
        return self._task[0].copy()

    # -- rendering -------------------------------------------------------------------------
    def _make_canvas(self) -> Canvas:
        canvas = Canvas(self.view, self.frame_size)
        self._draw_background(canvas)
        return canvas

    def _draw_background(self, canvas: Canvas) -> None:
        """Static parts of the frame: planes, and fields in subclasses."""
        up = self.system.dim - 1
        for plane in self.system.planes:
            p = plane.point[[0, up]]
            nrm = plane.normal[[0, up]]
            if np.linalg.norm(nrm) > 1e-9:
                canvas.half_plane(p, nrm, GROUND, canvas.background)
        canvas.clear()

    def render_copy(self, Y: np.ndarray, target: np.ndarray,
                    task: np.ndarray | None = None) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 frame of one copy's state ``Y`` ``(n, 2, d)``, target and task
        state row ``(task_state_size,)`` (which a task with a goal shape draws)."""
        if self._canvas is None:
            self._canvas = self._make_canvas()
        c = self._canvas
        c.clear()
        up = self.system.dim - 1
        xy = Y[:, 0][:, [0, up]]
        r_px = max(3.0, self.particle_radius * c.scale)
        c.disk(target[[0, up]], self._par[kern.P_RADIUS] * c.scale, TARGET, ring=2.0)
        c.disk(target[[0, up]], 3.0, TARGET)
        for i, j in self.system.packed().sp_ij:
            c.line(xy[i], xy[j], 2.0, SPRING)
        actuated = set(self._act_rows.tolist())
        for i in range(xy.shape[0]):
            c.disk(xy[i], r_px, HEAD if i in actuated else PARTICLE)
        return c.frame.copy()

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw it in a window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode="
                            "'rgb_array' or 'human' to gymnasium.make")
            return None
        frame = self.render_copy(self._batch.Y[0], self._target[0], self._task[0])
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = Window(self.frame_size, type(self).__name__)
        self._window.show(frame, self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None

    # -- pickling --------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        b = self._batch
        return {"kwargs": self._init_kwargs,
                "arrays": {"Y": b.Y.copy(), "t": b.t.copy(), "ctrl": b.ctrl.copy(),
                           "target": self._target.copy(), "act": self._act.copy(),
                           "obs": self._obs.copy(), "out": self._out.copy(),
                           "randomised": self._randomised.copy(), "task": self._task.copy(),
                           **{name: getattr(b, name).copy() for name in SCENE_ARRAYS}},
                "np_random": self._np_random, "np_random_seed": self._np_random_seed}

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, **state["kwargs"])
        b = self._batch
        arrays = state["arrays"]
        for name in ("Y", "ctrl", *SCENE_ARRAYS):
            getattr(b, name)[...] = arrays[name]
        b.reset_copy(0, b.Y[0, :, 0], b.Y[0, :, 1], float(arrays["t"][0]))
        self._target[...] = arrays["target"]
        self._act[...] = arrays["act"]
        self._obs[...] = arrays["obs"]
        self._out[...] = arrays["out"]
        self._randomised[...] = arrays["randomised"]
        self._task[...] = arrays.get("task", 0.0)  # pickles made before task states had none
        self._np_random = state["np_random"]
        self._np_random_seed = state["np_random_seed"]
