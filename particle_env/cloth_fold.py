"""``ClothFold-v0``: fold a square cloth in half with two pickers (after SoftGym's ClothFold)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sim import validate as ck

from . import _kernels as kern
from . import cloth as cl
from ._base import Check, Start
from ._render import TARGET, Canvas
from .picker_task import PickerTaskEnv, PickerVectorEnv
from .pickers import ACTION_SIZE

FIXED_SHADE = (200, 232, 200)  # the fixed half's start, drawn under the cloth
MOVING_SHADE = (236, 226, 206)  # the moving half's start
AXES = (0, 1, "x", "y")
POS_BOUND = 1.0  # m: the observation's bound on particle positions
START_OFFSET = 0.05  # m: the cloth's centre starts within this of the origin in x and y
#: the widest cloth (m, ``(n_side - 1) spacing``) whose flat start, centred within
#: ``START_OFFSET`` of the origin, lies inside the observation's ``POS_BOUND``
MAX_WIDTH = 2.0 * (POS_BOUND - START_OFFSET)


def _axis(name: str, value: Any) -> int:
    """A reset option ``axis``: 0 or "x" (fold along x), 1 or "y"."""
    a = ck.one_of(name, value, AXES)
    return {0: 0, 1: 1, "x": 0, "y": 1}[a]


def _side(name: str, value: Any) -> int:
    return ck.one_of(name, value, (-1, 1))


class ClothFoldEnv(PickerTaskEnv):
    """
    ## Description
    A square cloth of ``n_side x n_side`` point masses (144 by default) lies flat on a floor with
    Coulomb friction, in 3-D (z up), under gravity and a little air drag; structural springs join
    grid neighbours, shear springs the diagonals of every cell, bending springs particles two
    apart (``cloth.cloth_system``). Two pickers move over it and grip it
    (``particle_env.pickers``: a gripped particle is held at its picker's point, the cloth
    follows through its springs). Each episode draws a goal: one of the cloth's two axes and a
    side; the task is to fold the half on that side over onto the other half, along the midline
    across that axis. The frames (a top view) shade the fixed half's start in green and the
    moving half's in sand, with the fold line, and draw the pickers (red rings, filled while
    gripping, larger when higher).

    ## Action Space
    ``Box(-1, 1, (8,), float32)``: ``(dx, dy, dz, grip)`` per picker; the displacement is scaled
    by ``picker_speed`` (m per step), ``grip > 0`` grips the nearest particle within
    ``grip_radius`` of the picker (or keeps holding), ``grip <= 0`` releases. Pickers stay in
    the workspace ``[-0.5, 0.5]^2 x [0, 0.3]`` m (above the floor).

    ## Observation Space
    ``Box(float32)`` of shape ``(6 N + 14,)``, ``N = n_side**2`` (878 for N = 144), clipped to
    finite bounds:

    | Num            | Observation                                          | Min  | Max | Unit |
    |----------------|------------------------------------------------------|------|-----|------|
    | 0 .. 3N-1      | particle positions (x, y, z), particle ``row n + col`` | -1 | 1   | m    |
    | 3N .. 6N-1     | particle velocities                                  | -10  | 10  | m/s  |
    | 6N .. 6N+7     | pickers: (x, y, z, gripping) each                    | -0.5 | 0.5 | m, 0/1 |
    | 6N+8 .. 6N+11  | goal one-hot: (axis x, side -), (x, +), (y, -), (y, +) | 0  | 1   |      |
    | 6N+12 .. 6N+13 | the cloth's start centre (x, y): where it started    | -1   | 1   | m    |

    (picker z lies in [0, 0.3]; the grip flags in [0, 1].) ``axis x`` folds along x: the fold
    line is the cloth's midline parallel to y and column c's mirror partner is column n - 1 - c;
    ``side +`` moves the half at larger x (for axis y: larger y) onto the other.

    ## Rewards
    SoftGym's: ``reward_dist = -(distance + 1.2 fixed_shift)``, where ``distance`` is the mean
    distance (m) between each particle of the moving half and its mirror partner and
    ``fixed_shift`` the mean displacement (m) of the fixed half from where it started
    (``cloth.fold_metrics``); ``reward_ctrl = -ctrl_cost * |a|^2``; ``reward_success =
    success_bonus`` on success. Terms, ``distance`` (the fold distance), ``fixed_shift``,
    ``height`` and ``is_success`` are in ``info``. A flat cloth reads ``distance = n_side
    spacing / 2`` (0.18 m), a perfect fold 0.

    ## Starting State
    The cloth lies flat and at rest on the floor, axis-aligned, its centre uniform within
    0.05 m of the origin in x and y; the goal (axis and side) is uniform over the four. The
    pickers start 5 cm above the cloth, 0.1 m either side of its centre along x.
    ``reset(options=...)`` accepts ``axis`` (0 or "x", 1 or "y") and ``side`` (-1 or 1).

    ## Episode End
    Terminated on success, SoftGym's fold metric within tolerances: ``distance <
    success_threshold`` (0.03 m by default), the fixed half in place (``fixed_shift <
    fixed_tolerance``, 0.03 m) and the moving half on top, precisely "not under": its mean height
    at least the fixed half's minus half a particle thickness (``height >= -0.005`` m). The
    simulator has no cloth self-collision, so a released layer rests on the floor *through* the
    lower one, at its height, not a thickness above it (``cloth`` module docstring); a cloth
    folded under (the fixed half a thickness above the moving one) reads ``height = -0.01`` and
    fails. The threshold is one grid spacing, a sixth of the flat cloth's 0.18 m. Measured with
    the scripted controller at the defaults (8 seeds): a clean fold, corners laid on their mirror
    points, settles at 0.014-0.018 m (fixed_shift 0.001-0.011 m), the crease taking about one
    spacing (two stacked layers need one between them, with no collision to hold the upper one
    up); the same fold with the corners laid one spacing short of their mirror points reads
    0.035-0.048 m on 5 seeds of 8 (visibly open: the upper layer stops a spacing short of the
    edge; 0.017 m on the other 3, where the cloth slid back into place); the moving half standing
    up at 90 degrees reads 0.127 m. Truncated at the time limit (``max_episode_steps=100``, 5 s;
    the scripted fold takes 34 steps) or on divergence (``info["diverged"]``).

    ## Arguments
    - ``n_side`` (an even integer >= 4): 12. ``spacing`` (m) 0.03, ``mass`` (kg per particle)
      0.002.
    - ``stiffness`` (N/m, structural) 200, ``shear_stiffness`` 100, ``bend_stiffness`` 2,
      ``friction`` 0.8 (the scene, ``cloth.cloth_system``, with damping 0.05 kg/s, bending
      damping 0.005 kg/s, drag 0.002 kg/s per particle).
    - ``picker_speed`` (m per step) 0.02, ``grip_radius`` (m) 0.015 (half a spacing: a picker
      grips the particle it is on).
    - ``success_threshold`` (m) 0.03, ``fixed_tolerance`` (m) 0.03, ``ctrl_cost`` 0.0,
      ``success_bonus`` 10.
    - ``integrator`` ("implicit_euler"), ``dt`` (s) per env step 0.05, ``substeps`` 4
      (h = 12.5 ms). Explicit settings at the defaults, from ``cloth_system().stable_dt(method)``
      (the Gershgorin bound of the stiffest particle: its structural, shear and bending springs
      over its mass, with their damping), as substeps at dt = 0.05 s for the bound / for 0.9 of
      it (what ``substeps="auto"`` keeps): symplectic Euler and Verlet 1.50 ms, 34 / 37; RK4
      2.68 ms, 19 / 21; midpoint 1.24 ms, 41 / 45; explicit Euler 0.32 ms, 157 / 174 (stable at
      all only through the damping). The estimate is conservative here: a scripted fold ran
      stable with symplectic Euler at 25 substeps and RK4 at 13 and diverged at 20 and 10.
      ``integrator="symplectic_euler", substeps=40`` (h = 1.25 ms) folds as well as the default
      at about 5x the speed (scripted fold, mean time per step: the implicit solve's CG
      iterations dominate while pickers move the cloth). Implicit Euler has no bound, but at 2
      substeps (h = 25 ms; contact forces are explicit) a released fold crumpled (distance
      0.03-0.06 m, the fixed half shifted 2-18 cm) where 4 substeps settle it like the explicit
      methods do (0.014-0.018 m).
    - ``render_mode``: None, "rgb_array" or "human" (a top view).

    Allowed: n_side an even integer in [4, 1024] (``cloth.MAX_N_SIDE``: 2**20 particles);
    spacing in (0, 1.9 / (n_side - 1)] m (``MAX_WIDTH``: the flat cloth, centred within 0.05 m
    of the origin, inside the observation's 1 m); stiffness, shear_stiffness, bend_stiffness,
    friction, ctrl_cost, success_bonus finite and >= 0; mass, picker_speed, grip_radius,
    success_threshold, fixed_tolerance, dt finite and > 0; substeps an integer >= 1. Anything
    else raises ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    default_max_episode_steps: ClassVar[int] = 100
    info_keys: ClassVar[tuple[str, ...]] = ("fixed_shift", "height")
    option_checks: ClassVar[dict[str, Check]] = {"axis": _axis, "side": _side}
    particle_radius = 0.006
    #: the pickers' workspace (m)
    workspace = ((-0.5, -0.5, 0.0), (0.5, 0.5, 0.3))
    fixed_weight = 1.2  # SoftGym's weight of the fixed half's displacement in the reward

    def __init__(self, *, n_side: int = cl.N_SIDE, spacing: float = cl.SPACING,
                 mass: float = cl.MASS, stiffness: float = cl.STIFFNESS,
                 shear_stiffness: float = cl.SHEAR_STIFFNESS,
                 bend_stiffness: float = cl.BEND_STIFFNESS, friction: float = cl.FRICTION,
                 picker_speed: float = 0.02, grip_radius: float = 0.015,
                 success_threshold: float = 0.03, fixed_tolerance: float = 0.03,
                 ctrl_cost: float = 0.0, success_bonus: float = 10.0,
                 integrator: str = cl.INTEGRATOR, dt: float = cl.DT,
                 substeps: int = cl.SUBSTEPS, render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        n = self.n_side = cl.check_n_side(n_side)
        most = MAX_WIDTH / (n - 1)
        self.spacing = ck.real(
            "spacing", spacing, f"in (0, {MAX_WIDTH:g} / (n_side - 1)] = (0, {most:.4g}] (m: "
            f"the flat cloth at most {MAX_WIDTH:g} m wide, so that it starts inside the "
            f"observation's {POS_BOUND:g} m)", lambda v: 0.0 < v <= most)
        threshold = ck.positive("success_threshold", success_threshold, "m")
        self.fixed_tolerance = ck.positive("fixed_tolerance", fixed_tolerance, "m")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        ps = cl.cloth_system(n, spacing=self.spacing, mass=mass, stiffness=stiffness,
                             shear_stiffness=shear_stiffness, bend_stiffness=bend_stiffness,
                             friction=friction)
        N = self.n_particles = n * n
        P = self.n_pickers
        self._pcols = ACTION_SIZE * P
        # task state: the pickers, the goal index 2 axis + (side > 0), the cloth's start centre
        self.task_state_size = self._pcols + 3
        self._moving, self._partner = cl.fold_pairs(n)
        self._flat = cl.flat_grid(n, self.spacing)
        half = 0.5 * (n - 1) * self.spacing
        view = max(0.45, half + 0.12)
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(0), act_cols=np.zeros(0), act_scale=np.zeros(0),
                    pos_idx=np.arange(N), vel_idx=np.arange(N), track=0, pos_bound=POS_BOUND,
                    vel_bound=10.0, w_dist=1.0, w_ctrl=ctrl_cost, bonus=success_bonus,
                    radius=threshold, vmax=math.inf, view=(-view, view, -view, view),
                    render_mode=render_mode)
        (lx, ly, lz), (hx, hy, hz) = self.workspace
        low = np.concatenate([np.full(3 * N, -1.0), np.full(3 * N, -10.0),
                              np.tile([lx, ly, lz, 0.0], P), np.zeros(4), np.full(2, -1.0)])
        high = np.concatenate([np.full(3 * N, 1.0), np.full(3 * N, 10.0),
                               np.tile([hx, hy, hz, 1.0], P), np.ones(4), np.full(2, 1.0)])
        self._setup_pickers(picker_speed=picker_speed, grip_radius=grip_radius, obs_low=low,
                            obs_high=high, workspace=self.workspace)

    # -- the task --------------------------------------------------------------------------
    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        r = rng.random(4)  # centre (2), axis, side: one draw per reset
        centre = START_OFFSET * (2.0 * r[:2] - 1.0)
        axis = opts.get("axis", int(r[2] < 0.5))
        side = opts.get("side", 1 if r[3] < 0.5 else -1)
        x = self._flat.copy()
        x[:, :2] += centre
        task = np.zeros(self.task_state_size)
        pick = task[:self._pcols].reshape(self.n_pickers, ACTION_SIZE)
        pick[0, :3] = (centre[0] - 0.1, centre[1], 0.05)
        pick[1, :3] = (centre[0] + 0.1, centre[1], 0.05)
        task[self._pcols] = 2 * axis + (side > 0)
        task[self._pcols + 1:] = centre
        return Start(x=x, v=np.zeros_like(x), target=np.array([centre[0], centre[1], 0.0]),
                     task=task)

    def goal_of(self, task: np.ndarray) -> tuple[int, int]:
        """``(axis, side)`` of a task-state row."""
        g = int(task[self._pcols])
        return g // 2, 1 if g % 2 else -1

    def metrics(self, Y: np.ndarray, task: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
        """``cloth.fold_metrics`` of the copies' states ``Y`` ``(B, n, 2, 3)`` and task states:
        ``(distance, fixed_shift, height)``, each ``(B,)`` (m)."""
        g = task[:, self._pcols].astype(np.int64)
        partner = self._partner[g]
        x0 = self._flat[partner]
        x0[..., :2] += task[:, None, self._pcols + 1:]
        return cl.fold_metrics(Y[:, :, 0], self._moving[g], partner, x0)

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations ``(B, 6 N + 14)`` and reward terms of the copies' states ``Y``
        ``(B, N, 2, 3)``, task states (pickers, goal, start centre) and clipped actions."""
        B = Y.shape[0]
        dist, shift, height = self.metrics(Y, task)
        w = self._par
        r_dist = -w[kern.P_W_DIST] * (dist + self.fixed_weight * shift)
        r_ctrl = -w[kern.P_W_CTRL] * np.einsum("ba,ba->b", act, act)
        success = ((dist < w[kern.P_RADIUS]) & (shift < self.fixed_tolerance)
                   & (height >= -0.5 * cl.THICKNESS))
        r_succ = np.where(success, w[kern.P_BONUS], 0.0)
        out[:, kern.OUT_DIST] = r_dist
        out[:, kern.OUT_CTRL] = r_ctrl
        out[:, kern.OUT_SUCCESS] = r_succ
        out[:, kern.OUT_REWARD] = r_dist + r_ctrl + r_succ
        out[:, kern.OUT_DISTANCE] = dist
        out[:, kern.OUT_IS_SUCCESS] = success
        out[:, kern.OUT_COLS] = shift
        out[:, kern.OUT_COLS + 1] = height
        onehot = np.zeros((B, 4))
        onehot[np.arange(B), task[:, self._pcols].astype(np.int64)] = 1.0
        raw = np.concatenate([Y[:, :, 0].reshape(B, -1), Y[:, :, 1].reshape(B, -1),
                              task[:, :self._pcols], onehot, task[:, self._pcols + 1:]], axis=1)
        np.clip(raw, self._obs_lo, self._obs_hi, out=raw)
        obs[...] = raw

    # -- rendering -------------------------------------------------------------------------
    def draw_goal(self, canvas: Canvas, task: np.ndarray) -> None:
        """The fixed half's start (green) and the moving half's (sand), each half a square of
        one spacing per particle, and the fold line (dark green)."""
        axis, side = self.goal_of(task)
        centre = task[self._pcols + 1:]
        half = 0.5 * self.n_side * self.spacing
        lo, hi = centre - half, centre + half
        inside = ((canvas.px[None, :] >= lo[0]) & (canvas.px[None, :] <= hi[0])
                  & (canvas.py[:, None] >= lo[1]) & (canvas.py[:, None] <= hi[1]))
        coord = canvas.px[None, :] if axis == 0 else canvas.py[:, None]
        moving = inside & ((coord - centre[axis]) * side > 0)
        canvas.frame[inside] = FIXED_SHADE
        canvas.frame[moving] = MOVING_SHADE
        a, b = centre.copy(), centre.copy()
        a[1 - axis], b[1 - axis] = lo[1 - axis], hi[1 - axis]
        canvas.line(a, b, 3.0, TARGET)


class ClothFoldVectorEnv(PickerVectorEnv):
    """``ClothFold-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = ClothFoldEnv
