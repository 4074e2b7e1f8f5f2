"""``SoftWalker-v0``: walk a soft lattice body along a floor by setting its spring muscles' rest
lengths (after Evolution Gym's Walker-v0)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

import sim
from sim import validate as ck
from sim.batch import BatchSystem

from . import _kernels as kern
from ._base import MAX_ABS, MAX_EXTENT, Check, Start, uniform_param
from ._render import PARTICLE, TARGET, Canvas
from .actuated import ActuatedEnv, ActuatedVectorEnv

GRAVITY = 9.81  # m/s^2
#: a muscle's rest length, as a fraction of its nominal length, at actions -1 and +1
REST_MIN, REST_MAX = 0.75, 1.25
#: the muscle presets (``muscles=``): which of the lattice's springs are muscles
MUSCLE_SETS = ("outer_rows", "horizontal", "vertical", "diagonal", "structural", "all")
MAX_SIDE = 32  # the most columns or rows of the lattice
#: the largest body (m, ``(columns + rows) spacing``, the observation's position bound)
MAX_SIZE = MAX_EXTENT

# entries of a copy's task state
T_START = 0  # the centre of mass's x at the start (m)
T_PREV = 1  # the centre of mass's x after the previous step (m)
T_STEPS = 2  # env steps since the reset: the clock
T_FLIPPED = 3  # 1.0 once the body has flipped over in this episode, else 0.0
T_GOAL = 4  # the episode's goal distance (m)
T_REST = 5  # T_REST + j: muscle j's rest length / its nominal length, in [0.75, 1.25]

# entries of the ``par`` array of ``observe_walker``
W_FORWARD = 0  # weight of the forward displacement per step (1/m)
W_CTRL = 1  # weight of the squared action
W_BONUS = 2  # success bonus
W_DT = 3  # env step (s)
W_CLOCK = 4  # clock period (s)
N_W = 5

MUSCLE_NEUTRAL = (150, 110, 160)  # a muscle at its nominal length
MUSCLE_CONTRACTED = (220, 30, 30)  # at 0.75 of it
MUSCLE_EXTENDED = (30, 80, 230)  # at 1.25 of it
PASSIVE = (165, 165, 165)  # the springs that are not muscles
START_MARK = (110, 110, 110)
TICK = (150, 140, 120)


def lattice(shape: tuple[int, int], spacing: float) -> tuple[np.ndarray, np.ndarray,
                                                              dict[str, np.ndarray]]:
    """The rest positions ``(nx ny, 2)`` (m) of an ``nx x ny`` lattice (particle ``r nx + c``
    at column c, row r, row 0 on the floor, its lower left corner at the origin), its springs'
    end points ``(S, 2)`` and the indices of each family of springs: ``horizontal`` (row-major,
    spring ``r (nx - 1) + c`` joins (r, c) and (r, c + 1)), ``vertical`` (then ``r nx + c``
    joins (r, c) and (r + 1, c)), ``diagonal`` (then two per cell (r, c): (r, c)-(r + 1, c + 1)
    and (r, c + 1)-(r + 1, c)), and ``bottom``/``top``, the horizontal springs of rows 0 and
    ny - 1."""
    nx, ny = shape

    def at(r: int, c: int) -> int:
        return r * nx + c

    x = np.array([[c * spacing, r * spacing] for r in range(ny) for c in range(nx)])
    hor = [(at(r, c), at(r, c + 1)) for r in range(ny) for c in range(nx - 1)]
    ver = [(at(r, c), at(r + 1, c)) for r in range(ny - 1) for c in range(nx)]
    diag = [p for r in range(ny - 1) for c in range(nx - 1)
            for p in ((at(r, c), at(r + 1, c + 1)), (at(r, c + 1), at(r + 1, c)))]
    pairs = np.array(hor + ver + diag, dtype=np.int64)
    nh, nv = len(hor), len(ver)
    families = {"horizontal": np.arange(nh), "vertical": nh + np.arange(nv),
                "diagonal": nh + nv + np.arange(len(diag)),
                "bottom": np.arange(nx - 1), "top": (ny - 1) * (nx - 1) + np.arange(nx - 1)}
    return x, pairs, families


def muscle_indices(muscles: str | Sequence[int] | np.ndarray,
                   families: dict[str, np.ndarray], n_springs: int) -> np.ndarray:
    """The springs that are muscles: a preset of ``MUSCLE_SETS`` or distinct spring indices
    (``lattice``'s order), as an int64 array in the order given (the actions' order)."""
    if isinstance(muscles, str):
        name = ck.one_of("muscles", muscles, MUSCLE_SETS)
        f = families
        return {"outer_rows": np.concatenate([f["bottom"], f["top"]]),
                "horizontal": f["horizontal"], "vertical": f["vertical"],
                "diagonal": f["diagonal"],
                "structural": np.concatenate([f["horizontal"], f["vertical"]]),
                "all": np.arange(n_springs)}[name].astype(np.int64)
    idx = ck.index_array("muscles", muscles, (None,), n_springs)
    if idx.size == 0:
        raise ValueError(f"muscles must name at least one spring: one of {MUSCLE_SETS} or "
                         f"spring indices in [0, {n_springs - 1}]")
    if np.unique(idx).size != idx.size:
        raise ValueError(f"muscles must be distinct spring indices, got {idx.tolist()}")
    return idx


def _shape(value: Any) -> tuple[int, int]:
    """``shape`` as ``(columns, rows)``, each an integer in [2, MAX_SIDE]."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise ValueError(f"shape must be (columns, rows), two integers in [2, {MAX_SIDE}]; "
                         f"got {value!r}")
    return (ck.integer("shape[0] (columns)", value[0], 2, MAX_SIDE),
            ck.integer("shape[1] (rows)", value[1], 2, MAX_SIDE))


@njit(cache=True, _nrt=False)
def observe_walker(Y, act, task, stepped, nx, par, lo, hi, obs, out):
    """Observations ``obs`` ``(B, 4 n + M + 7)`` (float32) and reward terms ``out`` (columns
    ``kern.OUT_*``, then travelled (m) and flipped) of the copies' states ``Y`` ``(B, n, 2, 2)``
    (the lattice row-major, ``nx`` particles a row, bottom row first), clipped actions ``act``
    ``(B, M)`` and task states ``task`` (``T_*``). ``stepped``: after a physics step, when the
    task state is updated (previous x, clock, flip latch) and success can happen; otherwise at
    a reset, when the start x is taken.

    The particles' masses are equal, so the centre of mass is their mean position.
    """
    B, n = Y.shape[0], Y.shape[1]
    M = act.shape[1]
    top = n - nx
    for b in range(B):
        cx = 0.0
        cy = 0.0
        vx = 0.0
        vy = 0.0
        for i in range(n):
            cx += Y[b, i, 0, 0]
            cy += Y[b, i, 0, 1]
            vx += Y[b, i, 1, 0]
            vy += Y[b, i, 1, 1]
        cx /= n
        cy /= n
        vx /= n
        vy /= n
        up = 0.0  # the up vector's y, (top row - bottom row) summed over the columns
        for c in range(nx):
            up += Y[b, top + c, 0, 1] - Y[b, c, 0, 1]
        dx = 0.0
        if stepped:
            dx = cx - task[b, T_PREV]
            task[b, T_STEPS] += 1.0
            if up < 0.0:
                task[b, T_FLIPPED] = 1.0
        else:  # at a reset: the start, in this very arithmetic
            task[b, T_START] = cx
        task[b, T_PREV] = cx
        flipped = task[b, T_FLIPPED] > 0.0
        goal = task[b, T_GOAL]
        travelled = cx - task[b, T_START]
        r_dist = 0.0 if flipped else par[W_FORWARD] * dx
        a2 = 0.0
        for j in range(M):
            a2 += act[b, j] * act[b, j]
        r_ctrl = -par[W_CTRL] * a2
        success = stepped and not flipped and travelled >= goal
        r_succ = par[W_BONUS] if success else 0.0
        out[b, kern.OUT_DIST] = r_dist
        out[b, kern.OUT_CTRL] = r_ctrl
        out[b, kern.OUT_SUCCESS] = r_succ
        out[b, kern.OUT_REWARD] = r_dist + r_ctrl + r_succ
        out[b, kern.OUT_DISTANCE] = goal - travelled
        out[b, kern.OUT_IS_SUCCESS] = 1.0 if success else 0.0
        out[b, kern.OUT_COLS] = travelled
        out[b, kern.OUT_COLS + 1] = 1.0 if flipped else 0.0
        k = 0
        for i in range(n):
            obs[b, k] = min(max(Y[b, i, 0, 0] - cx, lo[k]), hi[k])
            obs[b, k + 1] = min(max(Y[b, i, 0, 1] - cy, lo[k + 1]), hi[k + 1])
            k += 2
        for i in range(n):
            obs[b, k] = min(max(Y[b, i, 1, 0] - vx, lo[k]), hi[k])
            obs[b, k + 1] = min(max(Y[b, i, 1, 1] - vy, lo[k + 1]), hi[k + 1])
            k += 2
        obs[b, k] = min(max(vx, lo[k]), hi[k])
        obs[b, k + 1] = min(max(vy, lo[k + 1]), hi[k + 1])
        obs[b, k + 2] = min(max(cy, lo[k + 2]), hi[k + 2])
        obs[b, k + 3] = 1.0 if flipped else 0.0
        k += 4
        for j in range(M):
            obs[b, k + j] = min(max(task[b, T_REST + j], lo[k + j]), hi[k + j])
        k += M
        obs[b, k] = min(max(travelled / goal, lo[k]), hi[k])
        phase = 2.0 * math.pi * (task[b, T_STEPS] * par[W_DT] / par[W_CLOCK])
        obs[b, k + 1] = math.sin(phase)
        obs[b, k + 2] = math.cos(phase)


class SoftWalkerEnv(ActuatedEnv):
    """
    ## Description
    A soft body, a ``shape = (columns, rows)`` lattice of point masses (5 x 3 by default,
    ``spacing`` 0.2 m apart: 0.8 m long, 0.4 m tall) joined by damped springs (Witkin &
    Baraff's law) along its rows and columns (structural) and across each cell (both
    diagonals), stands on a floor with Coulomb friction under gravity, in a vertical plane
    (x along the floor, y up). Some of its springs are muscles: each step the agent sets every
    muscle's rest length within [0.75, 1.25] of its nominal length (``sim.BatchSystem.
    set_springs``, one call per step for the whole batch). By default the muscles are the
    horizontal springs of the bottom and the top row (8): contracting one row while extending
    the other bends the body, both together shorten or lengthen it, and a wave of contraction
    travelling along the body makes it walk (after Evolution Gym's Walker-v0). The task: move
    the centre of mass ``goal_distance`` (3 m) forward, in +x, without flipping over. The
    frames (a side view) colour each muscle by its current rest length (red contracted, blue
    extended, purple nominal), the other springs grey, and mark the start (grey line) and the
    goal (green line) on the floor, with a tick every 0.5 m.

    ## Action Space
    ``Box(-1, 1, (M,), float32)``, one action per muscle (M = 8 by default, in the order of
    ``env.unwrapped.muscles``: the bottom row's springs from left to right, then the top
    row's): action a sets the muscle's rest length to ``(1 + 0.25 a)`` times its nominal
    length, 0.75 at a = -1, 1.25 at a = +1. Out-of-range actions are clipped; NaN or infinite
    actions raise ``ValueError`` and change nothing.

    ## Observation Space
    ``Box(float32)`` of shape ``(4 n + M + 7,)`` (75 for the default n = 15 particles and
    M = 8 muscles), clipped to finite bounds; ``P = (columns + rows) spacing`` (1.6 m):

    | Num              | Observation                                        | Min  | Max  | Unit |
    |------------------|----------------------------------------------------|------|------|------|
    | 0 .. 2n-1        | particle positions (x, y) relative to the COM      | -P   | P    | m    |
    | 2n .. 4n-1       | particle velocities relative to the COM's          | -10  | 10   | m/s  |
    | 4n .. 4n+1       | the centre of mass's velocity (x, y)               | -10  | 10   | m/s  |
    | 4n+2             | the centre of mass's height above the floor        | 0    | P    | m    |
    | 4n+3             | flipped: 1 once the body has flipped over, else 0  | 0    | 1    |      |
    | 4n+4 .. 4n+M+3   | the muscles' rest lengths / their nominal lengths  | 0.75 | 1.25 |      |
    | 4n+M+4           | distance travelled / goal distance                 | -1   | 1    |      |
    | 4n+M+5 .. 4n+M+6 | a clock: sin and cos of 2 pi t / ``clock_period``   | -1   | 1    |      |

    Particles are numbered ``r columns + c`` (column c, row r, row 0 the bottom); COM: the
    centre of mass (the particles' masses are equal, so it is their mean position).
    ``t`` is the time since the reset (s), ``steps dt``. The clock is a gait's phase for a
    policy that wants one (the scripted controller walks with it); the default period, 0.28 s
    (7 steps), is that of the scripted gait.

    ## Rewards
    Per step ``reward_dist + reward_ctrl + reward_success``: ``reward_dist = forward_weight *
    dx``, the centre of mass's forward displacement dx (m) over the step, 0 once the body has
    flipped; ``reward_ctrl = -ctrl_cost * |a|^2``; ``reward_success = success_bonus`` on the step
    of success. Each term, ``distance`` (the goal distance minus the distance travelled, m),
    ``travelled`` (m), ``flipped`` (0 or 1) and ``is_success`` are in ``info``. The task state
    (``env.unwrapped.task_state``): the start x of the centre of mass, its x after the last step,
    the step count, the flip latch, the goal distance and the M rest fractions (``T_*``).

    ## Starting State
    The lattice at its rest shape, its bottom row on the floor, its centre of mass at x ~
    U(-0.1, 0.1) m, every particle shifted by U(-0.01, 0.01) m in x and (above the bottom row)
    in y, at rest; every muscle at its nominal length. The goal is the line ``goal_distance``
    ahead of the centre of mass's start. ``reset(options=...)`` accepts ``goal_distance`` (m) and
    scene overrides ``mass``, ``stiffness``, ``damping``, ``friction`` (a ``target`` is refused:
    the goal is a distance).

    ## Episode End
    Terminated on success: the centre of mass ``goal_distance`` or more ahead of its start,
    without the body having flipped in the episode (``info["is_success"]``). The body has
    *flipped* when its up vector, the mean position of its top row minus that of its bottom
    row, points below the horizontal (y < 0: it has turned by more than 90 degrees); a flip
    is latched for the rest of the episode, forbids success and stops the forward reward, but
    does not end the episode (an episode terminates on success only). Truncated at the time
    limit (``max_episode_steps=500``, 20 s) or on divergence (``info["diverged"]``, with a
    warning naming the stability bound). Measured on 100 episodes (seeds 1000000-1000099):
    the scripted travelling wave (``train.controllers``) reaches the goal in all of them, in
    97 steps on average (3.9 s); uniform random actions in none (after 499 steps they have
    moved the body by at most 0.54 m, 0.01 m on average, and flipped it in none).

    ## Arguments
    - ``shape`` ``(columns, rows)``, each an integer in [2, 32]: (5, 3). ``spacing`` (m): 0.2.
    - ``muscles``: which springs are muscles: one of ``"outer_rows"`` (default: the bottom and
      top rows' horizontal springs), ``"horizontal"``, ``"vertical"``, ``"diagonal"``,
      ``"structural"`` (horizontal and vertical), ``"all"``, or distinct spring indices in the
      order of ``soft_walker.lattice`` (horizontal row-major, vertical, diagonal; the springs
      are ``env.unwrapped.springs``, ``(S, 2)`` particle indices).
    - ``mass`` (kg per particle), ``stiffness`` (N/m), ``damping`` (kg/s), ``friction``: a value
      or a ``(low, high)`` range sampled per episode; defaults 0.1, 80, 0.2, 0.8. At rest under
      gravity the default body sags by 2.5 cm, 6% of its 0.4 m height.
    - ``goal_distance`` (m): 3. ``clock_period`` (s): 0.28.
    - ``forward_weight`` (1/m) 10, ``ctrl_cost`` 0.005, ``success_bonus`` 10.
    - ``integrator`` ("symplectic_euler"), ``dt`` (s) per env step 0.04, ``substeps`` 3
      (h = 13.3 ms). Stability: ``ps.stable_dt("symplectic_euler")`` of the default scene
      (``sim.stability``: Gershgorin's bound on the stiffest particle, an interior one with 8
      springs, omega = sqrt(16 ks / m) = 113 rad/s, damping rate 16 kd / m = 32 /s, and
      h^2 omega^2 + 2 h gamma < 4) is 15.4 ms, so h = 0.87 of it; the lattice's true highest
      mode (the eigenvalues of its stiffness matrix, 71.8 rad/s) allows 25 ms. Stiffer or
      heavier-damped springs need more substeps: keep ``dt / substeps`` below 0.9 ``stable_dt``.
      The gait is resolved: the scripted gait takes 97 steps to the goal at 3 substeps, 93 at
      6, 91 at 12 and 89 at 24.
    - ``render_mode``: None, "rgb_array" or "human".

    Allowed: spacing in (0, 1e5 / (columns + rows)] m (``MAX_SIZE``: the body's size, the
    observation's position bound, a tenth of the state's divergence bound 1e6 m); mass,
    goal_distance, clock_period, dt > 0; stiffness, damping, friction,
    forward_weight, ctrl_cost, success_bonus >= 0; all finite real numbers (no bools or
    strings), ranges with low <= high; substeps an integer >= 1. Anything else raises
    ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    default_max_episode_steps: ClassVar[int] = 500
    info_keys: ClassVar[tuple[str, ...]] = ("travelled", "flipped")
    option_checks: ClassVar[dict[str, Check]] = {
        "goal_distance": lambda name, x: ck.positive(name, x, "m"),
        "mass": ck.mass,
        "stiffness": lambda name, x: ck.non_negative(name, x, "N/m"),
        "damping": lambda name, x: ck.non_negative(name, x, "kg/s"),
        "friction": ck.non_negative}
    particle_radius = 0.025

    def __init__(self, *, shape: tuple[int, int] = (5, 3), spacing: float = 0.2,
                 muscles: str | Sequence[int] = "outer_rows",
                 mass: float | tuple[float, float] = 0.1,
                 stiffness: float | tuple[float, float] = 80.0,
                 damping: float | tuple[float, float] = 0.2,
                 friction: float | tuple[float, float] = 0.8, goal_distance: float = 3.0,
                 clock_period: float = 0.28, forward_weight: float = 10.0,
                 ctrl_cost: float = 0.005, success_bonus: float = 10.0,
                 integrator: str = "symplectic_euler", dt: float = 0.04, substeps: int = 3,
                 render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        self.shape = _shape(shape)
        nx, ny = self.shape
        most = MAX_SIZE / (nx + ny)
        self.spacing = ck.real(
            "spacing", spacing, f"in (0, {MAX_SIZE:g} / (columns + rows)] = (0, {most:.4g}] (m: "
            f"the body's size (columns + rows) spacing, the observation's position bound, at "
            f"most {MAX_SIZE:g} m, a tenth of the state's divergence bound {MAX_ABS:g} m)",
            lambda v: 0.0 < v <= most)
        checks = self.option_checks
        self.ranges = {"mass": uniform_param("mass", mass, checks["mass"]),
                       "stiffness": uniform_param("stiffness", stiffness, checks["stiffness"]),
                       "damping": uniform_param("damping", damping, checks["damping"]),
                       "friction": uniform_param("friction", friction, checks["friction"])}
        self._randomise = any(lo != hi for lo, hi in self.ranges.values())
        self.goal_distance = checks["goal_distance"]("goal_distance", goal_distance)
        self.clock_period = ck.positive("clock_period", clock_period, "s")
        forward_weight = ck.non_negative("forward_weight", forward_weight, "1/m")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        x, pairs, families = lattice(self.shape, self.spacing)
        self.springs = pairs
        self.muscles = muscle_indices(muscles, families, pairs.shape[0])
        n = self.n_particles = nx * ny
        M = self.n_muscles = self.muscles.shape[0]
        self._rest_shape = x
        self._nominal = np.linalg.norm(x[pairs[self.muscles, 0]] - x[pairs[self.muscles, 1]],
                                       axis=1)
        self.task_state_size = T_REST + M
        ps = sim.ParticleSystem(x, m=self.ranges["mass"][0], max_abs=MAX_ABS)
        ps.add(sim.Gravity([0.0, -GRAVITY]),
               sim.DampedSprings(pairs, self.ranges["stiffness"][0], self.ranges["damping"][0]),
               sim.Plane([0.0, 0.0], [0.0, 1.0], restitution=0.0,
                         friction=self.ranges["friction"][0]))
        P = (nx + ny) * self.spacing
        self.view, self.frame_size = self._frame(P)
        empty = np.zeros(0, dtype=np.int64)
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps, act_rows=empty,
                    act_cols=empty, act_scale=np.zeros(0), pos_idx=empty, vel_idx=empty,
                    track=0, pos_bound=P, vel_bound=10.0, w_dist=forward_weight,
                    w_ctrl=ctrl_cost, bonus=success_bonus, radius=0.0, vmax=math.inf,
                    view=self.view, render_mode=render_mode)
        self._w = np.zeros(N_W)
        self._w[W_FORWARD] = forward_weight
        self._w[W_CTRL] = ctrl_cost
        self._w[W_BONUS] = success_bonus
        self._w[W_DT] = self.dt
        self._w[W_CLOCK] = self.clock_period
        low = np.concatenate([np.full(2 * n, -P), np.full(2 * n, -10.0), [-10.0, -10.0, 0.0, 0.0],
                              np.full(M, REST_MIN), [-1.0, -1.0, -1.0]])
        high = np.concatenate([np.full(2 * n, P), np.full(2 * n, 10.0), [10.0, 10.0, P, 1.0],
                               np.full(M, REST_MAX), [1.0, 1.0, 1.0]])
        self._setup_actuators(n_actions=M, obs_low=low, obs_high=high,
                              action_note=f" (one action per muscle, {M})")
        self._pairs_of: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._canvases: dict[tuple[float, float, float, float], Canvas] = {}

    def _frame(self, P: float) -> tuple[tuple[float, float, float, float], tuple[int, int]]:
        """The side view ``(x0, x1, y0, y1)`` (m) from a metre behind the start to past the goal,
        at most 8 m wide (beyond that the view follows the body), and its size (W, H) px."""
        width = self.goal_distance + 0.5 * P + 1.5
        self._follow = width > 8.0
        width = min(width, 8.0)
        height = max(1.0, 1.5 * self.shape[1] * self.spacing) + 0.25
        w_px = 640
        h_px = max(64, round(w_px * height / width))
        return (-1.0, width - 1.0, -0.25, -0.25 + h_px * width / w_px), (w_px, h_px)

    # -- the task --------------------------------------------------------------------------
    def check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        if isinstance(options, dict) and "target" in options:
            raise ValueError("SoftWalker takes no target option: the goal is a distance; "
                             "pass goal_distance (m)")
        return super().check_options(options)

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        n = self.n_particles
        nx = self.shape[0]
        r = rng.random(1 + 2 * n)  # one draw per reset: cheap autoresets in the vector env
        x = self._rest_shape - self._rest_shape.mean(axis=0) * np.array([1.0, 0.0])
        x[:, 0] += 0.2 * r[0] - 0.1 + 0.02 * r[1:n + 1] - 0.01
        x[nx:, 1] += 0.02 * r[n + 1 + nx:] - 0.01
        goal = opts.get("goal_distance", self.goal_distance)
        com = float(x[:, 0].mean())
        task = np.zeros(self.task_state_size)  # the start x: taken by observe at the reset
        task[T_GOAL] = goal
        task[T_REST:] = 1.0
        start = Start(x=x, v=np.zeros((n, 2)), target=np.array([com + goal, 0.0]), task=task)
        if not (set(opts) - {"goal_distance"} or self._randomise):
            return start
        return self.chain_overrides(start, rng, opts)

    def _pairs(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        """(copy, muscle spring) index pairs of a batch of B copies, flattened copy-major."""
        pairs = self._pairs_of.get(B)
        if pairs is None:
            pairs = (np.repeat(np.arange(B), self.n_muscles), np.tile(self.muscles, B))
            self._pairs_of[B] = pairs
        return pairs

    def actuate(self, batch: BatchSystem, clipped: np.ndarray, task: np.ndarray) -> None:
        """Rest fractions ``1 + 0.25 a`` into the task states and the muscles' rest lengths
        (m) of every copy, in one ``set_springs`` call."""
        frac = task[:, T_REST:]
        np.multiply(clipped, 0.5 * (REST_MAX - REST_MIN), out=frac)
        frac += 1.0
        bb, ii = self._pairs(clipped.shape[0])
        batch.set_springs(bb, ii, rest=(frac * self._nominal).ravel())

    def start_actuators(self, batch: BatchSystem, b: int, task: np.ndarray) -> None:
        """Copy ``b``'s muscles at the rest fractions of its fresh task state (nominal)."""
        batch.set_springs(b, self.muscles, rest=task[T_REST:] * self._nominal)

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations and reward terms (``observe_walker``)."""
        observe_walker(Y, act, task, stepped, self.shape[0], self._w, self._obs_lo,
                       self._obs_hi, obs, out)

    # -- rendering -------------------------------------------------------------------------
    def _canvas_for(self, com_x: float) -> Canvas:
        """The canvas of the fixed view or, for a goal beyond it, of a view following the
        centre of mass (moved a metre at a time)."""
        x0, x1, y0, y1 = self.view
        width = x1 - x0
        if self._follow:
            x0 = float(math.floor(com_x - 0.3 * width))
        view = (x0, x0 + width, y0, y1)
        canvas = self._canvases.get(view)
        if canvas is None:
            if len(self._canvases) > 8:
                self._canvases.clear()
            canvas = Canvas(view, self.frame_size)
            self._draw_background(canvas)
            self._canvases[view] = canvas
        return canvas

    def muscle_colour(self, fraction: float) -> tuple[int, int, int]:
        """A muscle's colour at rest fraction ``fraction``: from purple at 1 towards red at
        0.75 (contracted) or blue at 1.25 (extended)."""
        s = min(max((fraction - 1.0) / (0.5 * (REST_MAX - REST_MIN)), -1.0), 1.0)
        end = MUSCLE_EXTENDED if s > 0 else MUSCLE_CONTRACTED
        w = abs(s)
        return tuple(round((1 - w) * a + w * e)  # type: ignore[return-value]
                     for a, e in zip(MUSCLE_NEUTRAL, end, strict=True))

    def render_copy(self, Y: np.ndarray, target: np.ndarray,
                    task: np.ndarray | None = None) -> np.ndarray:
        """A side view ``(H, W, 3)`` uint8 of one copy: floor with ticks, start and goal lines,
        passive springs grey, muscles coloured by their rest fraction, the particles."""
        assert task is not None
        xy = Y[:, 0]
        start_x = float(task[T_START])
        c = self._canvas_for(float(xy[:, 0].mean()))
        c.clear()
        tick = 0.5 * math.floor(c.x0 / 0.5)
        while tick <= c.x1:
            c.line(np.array([tick, 0.0]), np.array([tick, -0.08]), 1.0, TICK)
            tick += 0.5
        top = 0.75 * c.y1
        c.line(np.array([start_x, -0.2]), np.array([start_x, top]), 2.0, START_MARK)
        c.line(np.array([target[0], -0.2]), np.array([target[0], top]), 3.0, TARGET)
        muscle_of = {int(s): j for j, s in enumerate(self.muscles)}
        for s, (i, j) in enumerate(self.springs):
            if s not in muscle_of:
                c.line(xy[i], xy[j], 1.5, PASSIVE)
        for s, k in muscle_of.items():
            i, j = self.springs[s]
            c.line(xy[i], xy[j], 4.0, self.muscle_colour(float(task[T_REST + k])))
        r_px = max(2.5, self.particle_radius * c.scale)
        for p in xy:
            c.disk(p, r_px, PARTICLE)
        return c.frame.copy()


class SoftWalkerVectorEnv(ActuatedVectorEnv):
    """``SoftWalker-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = SoftWalkerEnv


__all__ = ["SoftWalkerEnv", "SoftWalkerVectorEnv", "lattice", "muscle_indices"]

