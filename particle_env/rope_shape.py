"""``RopeShape-v0``: lay a rope on the floor in a goal shape with two pickers (after SoftGym's
RopeConfiguration)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sim import validate as ck

from . import _kernels as kern
from . import rope_shapes as rs
from ._base import Check, Start
from ._render import TARGET, Canvas
from .picker_task import PickerTaskEnv, PickerVectorEnv
from .pickers import ACTION_SIZE

#: the columns of ``out`` that ``rope_shapes.observe_shape`` writes, in its order
_OUT_COLS = np.array([kern.OUT_REWARD, kern.OUT_DIST, kern.OUT_CTRL, kern.OUT_SUCCESS,
                      kern.OUT_DISTANCE, kern.OUT_IS_SUCCESS], dtype=np.int64)


class RopeShapeEnv(PickerTaskEnv):
    """
    ## Description
    A rope of ``n_particles`` point masses (damped stretch springs between neighbours, bending
    springs between i and i + 2) lies on a floor with Coulomb friction under gravity, in 3-D
    (z up). Two pickers move over it and grip it (``particle_env.pickers``: a gripped particle
    is held at its picker's point, the rest of the rope follows through its springs). Each
    episode draws a goal shape of the rope's length on the floor (straight at a random angle,
    U, S or a circle arc, ``shapes=`` selects) away from the rope; the task is to lay the rope
    on it. The goal is drawn in the frames (green), with the pickers (red rings, filled while
    gripping).

    ## Action Space
    ``Box(-1, 1, (8,), float32)``: ``(dx, dy, dz, grip)`` per picker; the displacement is scaled
    by ``picker_speed`` (m per step), ``grip > 0`` grips the nearest particle within
    ``grip_radius`` (or keeps holding), ``grip <= 0`` releases. Pickers stay in the workspace
    [-0.6, 0.6]^2 x [0, 0.3] m (above the floor).

    ## Observation Space
    ``Box(float32)`` of shape ``(9 n + 8,)`` (224 for n = 24), clipped to finite bounds:

    | Num              | Observation                                       | Min | Max | Unit |
    |------------------|---------------------------------------------------|-----|-----|------|
    | 0 .. 3n-1        | particle positions (x, y, z)                      | -2  | 2   | m    |
    | 3n .. 6n-1       | particle velocities                               | -10 | 10  | m/s  |
    | 6n .. 6n+7       | pickers: (x, y, z, gripping) each                 | -2  | 2   | m, 0/1 |
    | 6n+8 .. 9n+7     | goal points (x, y, z), in the rope's order        | -2  | 2   | m    |

    ## Rewards
    ``reward_dist = -distance``, the mean distance (m) between the rope's particles and the
    goal's corresponding points, taking the better of the two orderings of the rope
    (``rope_shapes.shape_distance``); ``reward_ctrl = -ctrl_cost * |a|^2``; ``reward_success =
    success_bonus`` on success. Terms, ``distance`` and ``is_success`` are in ``info``.

    ## Starting State
    The rope lies straight and at rest on the floor at a random angle, its centre at a random
    point within 0.1 m of the origin; the goal's centre lies 0.15-0.25 m from the rope's, in a
    random direction (``rope_shapes.goal_shape``, turned and mirrored at random). The pickers
    start 5 cm above the rope's two ends. ``reset(options=...)`` accepts ``shape`` (one of
    ``shapes``).

    ## Episode End
    Terminated on success: ``distance < success_threshold``. The threshold, 0.02 m by default,
    is one rope spacing: a rope that looks like the goal to the eye succeeds (the goal shifted by
    1.5 cm reads 0.015 m, turned by 5 degrees 0.007-0.011 m), one a visible rotation away does
    not (15 degrees: 0.020-0.031 m), and no shape of the family passes for another (the closest
    pair, S and arc at their best alignment, is 0.048 m apart). Truncated at the time limit
    (``max_episode_steps=300``, 15 s) or on divergence (``info["diverged"]``).

    ## Arguments
    - ``n_particles`` (>= 3): 24. ``shapes``: the goal family, a subset of ("straight", "U",
      "S", "arc"), all by default.
    - ``stiffness`` (N/m) 200 and ``bend_stiffness`` 20, ``friction`` 0.5 (the rope's scene,
      ``rope_shapes.rope_system``).
    - ``picker_speed`` (m per step) 0.03, ``grip_radius`` (m) 0.02.
    - ``success_threshold`` (m) 0.02, ``ctrl_cost`` 0.01, ``success_bonus`` 10.
    - ``integrator`` ("symplectic_euler"), ``dt`` (s) per env step 0.05, ``substeps`` 10
      (h = 5 ms, 0.86 of ``stable_dt("symplectic_euler")`` = 5.81 ms at the defaults).
    - ``render_mode``: None, "rgb_array" or "human" (a top view).

    Allowed: n_particles an integer >= 3; stiffness, bend_stiffness, friction, ctrl_cost,
    success_bonus finite and >= 0; picker_speed, grip_radius, success_threshold, dt finite and
    > 0; substeps an integer >= 1. Anything else raises ``ValueError`` naming the argument.

    ## Version History
    - v0: initial version. The workspace box was added after the first PPO runs (0% success,
      pickers flown out of the observed range), which it may make easier to learn.
    """

    default_max_episode_steps: ClassVar[int] = 300
    #: the pickers' workspace (m): every start and goal lies within 0.6 m of the origin
    workspace = ((-0.6, -0.6, 0.0), (0.6, 0.6, 0.3))
    option_checks: ClassVar[dict[str, Check]] = {
        "shape": lambda name, value: ck.one_of(name, value, rs.SHAPES)}

    def __init__(self, *, n_particles: int = rs.N_PARTICLES,
                 shapes: tuple[str, ...] = rs.SHAPES, stiffness: float = rs.STIFFNESS,
                 bend_stiffness: float = rs.BEND_STIFFNESS, friction: float = rs.FRICTION,
                 picker_speed: float = 0.03, grip_radius: float = 0.02,
                 success_threshold: float = rs.SUCCESS_THRESHOLD, ctrl_cost: float = 0.01,
                 success_bonus: float = 10.0, integrator: str = rs.INTEGRATOR,
                 dt: float = rs.DT, substeps: int = rs.SUBSTEPS,
                 render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        n = self.n_particles = ck.integer("n_particles", n_particles, 3)
        self.shapes = rs.check_shapes(shapes)
        threshold = ck.positive("success_threshold", success_threshold, "m")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        ps = rs.rope_system(n, stiffness=stiffness, bend_stiffness=bend_stiffness,
                            friction=friction)
        P = self.n_pickers
        self.task_state_size = ACTION_SIZE * P + 3 * n  # pickers, then the goal points
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(0), act_cols=np.zeros(0), act_scale=np.zeros(0),
                    pos_idx=np.arange(n), vel_idx=np.arange(n), track=0, pos_bound=2.0,
                    vel_bound=10.0, w_dist=1.0, w_ctrl=ctrl_cost, bonus=success_bonus,
                    radius=threshold, vmax=math.inf, view=(-0.45, 0.45, -0.45, 0.45),
                    render_mode=render_mode)
        low = np.concatenate([np.full(3 * n, -2.0), np.full(3 * n, -10.0),
                              np.tile([-2.0, -2.0, -2.0, 0.0], P), np.full(3 * n, -2.0)])
        high = np.concatenate([np.full(3 * n, 2.0), np.full(3 * n, 10.0),
                               np.tile([2.0, 2.0, 2.0, 1.0], P), np.full(3 * n, 2.0)])
        w = self._par
        self._weights = np.array([w[kern.P_W_DIST], w[kern.P_W_CTRL], w[kern.P_BONUS],
                                  w[kern.P_RADIUS]])
        self._setup_pickers(picker_speed=picker_speed, grip_radius=grip_radius, obs_low=low,
                            obs_high=high, workspace=self.workspace)

    # -- the task --------------------------------------------------------------------------
    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        n = self.n_particles
        r = rng.random(5)  # the rope's angle and centre, the goal's direction and distance
        angle = 2.0 * math.pi * r[0]
        direction = np.array([math.cos(angle), math.sin(angle), 0.0])
        centre = np.array([0.1 * (2.0 * r[1] - 1.0), 0.1 * (2.0 * r[2] - 1.0), 0.0])
        x = centre + rs.SPACING * (np.arange(n) - 0.5 * (n - 1))[:, None] * direction
        shape = opts.get("shape")
        if shape is not None and shape not in self.shapes:
            raise ValueError(f"options['shape'] must be one of this env's shapes "
                             f"{self.shapes}, got {shape!r}")
        if shape is None:
            shape = self.shapes[int(rng.integers(len(self.shapes)))] if len(self.shapes) > 1 \
                else self.shapes[0]
        goal = rs.goal_shape(shape, rng, n, offset=0.0)
        away = 2.0 * math.pi * r[3]
        goal[:, :2] += centre[:2] + (0.15 + 0.1 * r[4]) * np.array([math.cos(away),
                                                                    math.sin(away)])
        task = np.zeros(self.task_state_size)
        pick = task[:ACTION_SIZE * self.n_pickers].reshape(self.n_pickers, ACTION_SIZE)
        pick[0, :3] = x[0] + (0.0, 0.0, 0.05)
        pick[1, :3] = x[-1] + (0.0, 0.0, 0.05)
        task[ACTION_SIZE * self.n_pickers:] = goal.ravel()
        return Start(x=x, v=np.zeros((n, 3)), target=goal.mean(axis=0), task=task)

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations ``(B, 9 n + 8)`` and reward terms of the copies' states ``Y``
        ``(B, n, 2, 3)``, task states (pickers, goal points) and clipped actions ``(B, 8)``."""
        B, n = Y.shape[0], self.n_particles
        goal = task[:, ACTION_SIZE * self.n_pickers:].reshape(B, n, 3)
        rs.observe_shape(Y, task, goal, act, self._weights, self._obs_lo, self._obs_hi,
                         _OUT_COLS, obs, out)

    def draw_goal(self, canvas: Canvas, task: np.ndarray) -> None:
        goal = task[ACTION_SIZE * self.n_pickers:].reshape(self.n_particles, 3)
        for i in range(goal.shape[0] - 1):
            canvas.line(goal[i, :2], goal[i + 1, :2], 5.0, (170, 225, 175))
        for p in goal:
            canvas.disk(p[:2], 2.0, TARGET)


class RopeShapeVectorEnv(PickerVectorEnv):
    """``RopeShape-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = RopeShapeEnv
