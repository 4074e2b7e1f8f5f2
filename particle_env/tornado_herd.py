"""``TornadoHerd-v0``: herd light particles on a floor into a goal disc by moving a tornado over
them (control through a field: the particles are never pushed directly)."""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any, ClassVar

import numpy as np
from numba import njit

import sim
from sim import validate as ck
from sim.batch import BatchSystem

from . import _kernels as kern
from ._base import MAX_ABS, MAX_EXTENT, Check, Start
from ._render import PARTICLE, TARGET, Canvas
from .actuated import ActuatedEnv, ActuatedVectorEnv

GRAVITY = 9.81  # m/s^2
#: the largest ``half_size`` (m), so that the workspace, the particles in it and the
#: observation's bounds (2 half_size) stay finite
MAX_HALF_SIZE = MAX_EXTENT

# the task state's columns (per copy)
T_CX = 0  # tornado axis x (m)
T_CY = 1  # tornado axis y (m)
T_MAG = 2  # tornado magnitude (N m)
T_DIST = 3  # the particles' mean distance to the goal at the last observation (m)
T_FRAC = 4  # the fraction of particles inside the goal disc at the last observation
T_GAP = 5  # the tornado's distance to the particles' centroid at the last observation (m)
TASK_STATE_SIZE = 6

# ``observe_herd``'s parameters
H_RADIUS = 0  # goal radius (m)
H_NEED = 1  # particles inside the disc that make a success
H_PROGRESS = 2  # weight of the mean distance's decrease (1/m)
H_INSIDE = 3  # weight of the inside fraction's increase
H_APPROACH = 4  # weight of the tornado's approach to the centroid (1/m)
H_CTRL = 5  # weight of the squared action
H_BONUS = 6  # success bonus
H_MAG_LO = 7  # magnitude bounds (N m)
H_MAG_HI = 8
N_HPAR = 9

# the observation's layout (n particles)
O_TORNADO = 0  # tornado (x, y)
O_STRENGTH = 2  # (magnitude - low) / (high - low)
O_GOAL = 3  # goal - tornado (x, y)
O_CENTROID = 5  # centroid - tornado (x, y)
O_FRACTION = 7  # fraction inside the goal disc
O_PARTICLES = 8  # then particle - tornado (x, y) for each, then the velocities (x, y)

TORNADO_OFF = (150, 150, 150)  # the tornado's ring at the lowest magnitude
TORNADO_ON = (215, 40, 40)  # ... at the highest
GOAL_FILL = (212, 238, 212)
WORKSPACE = (120, 120, 120)
FLOOR = (238, 234, 222)


@njit(cache=True)
def move_tornado(clipped: np.ndarray, task: np.ndarray, step: float, half: float,
                 mag_lo: float, mag_hi: float, centres: np.ndarray,
                 magnitudes: np.ndarray) -> None:
    """One step of every copy's tornado from its clipped action ``(vx, vy, strength)``
    ``clipped`` ``(B, 3)`` in [-1, 1]: the axis moves by ``step * (vx, vy)`` (m), clamped to
    ``[-half, half]^2``, and the magnitude becomes ``mag_lo + (strength + 1) / 2 (mag_hi -
    mag_lo)`` (N m). Updates the task states ``task`` ``(B, TASK_STATE_SIZE)`` and writes the
    axis points ``centres`` ``(B, 3)`` (on the floor, z = 0) and ``magnitudes`` ``(B,)``."""
    for b in range(clipped.shape[0]):
        cx = min(max(task[b, T_CX] + step * clipped[b, 0], -half), half)
        cy = min(max(task[b, T_CY] + step * clipped[b, 1], -half), half)
        mag = mag_lo + 0.5 * (clipped[b, 2] + 1.0) * (mag_hi - mag_lo)
        task[b, T_CX] = cx
        task[b, T_CY] = cy
        task[b, T_MAG] = mag
        centres[b, 0] = cx
        centres[b, 1] = cy
        centres[b, 2] = 0.0
        magnitudes[b] = mag


@njit(cache=True)
def observe_herd(Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                 stepped: bool, par: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 obs: np.ndarray, out: np.ndarray) -> None:
    """Observations ``obs`` ``(B, 4 n + 8)`` (float32, clipped to ``[lo, hi]``) and reward terms
    ``out`` ``(B, OUT_COLS + 3)`` of the states ``Y`` ``(B, n, 2, 3)``, goals ``target``
    ``(B, 3)`` (m, z = 0), clipped actions ``act`` ``(B, 3)`` and task states ``task``.

    The distances are horizontal. After a physics step (``stepped``) the rewards are the
    progress terms against the previous observation's values in ``task``; at a reset they are 0.
    Either way ``task[:, T_DIST:]`` take the new values.
    """
    B, n = Y.shape[0], Y.shape[1]
    radius2 = par[H_RADIUS] * par[H_RADIUS]
    span = par[H_MAG_HI] - par[H_MAG_LO]
    for b in range(B):
        cx, cy = task[b, T_CX], task[b, T_CY]
        gx, gy = target[b, 0], target[b, 1]
        dist = 0.0
        inside = 0
        sx = 0.0
        sy = 0.0
        for i in range(n):
            x, y = Y[b, i, 0, 0], Y[b, i, 0, 1]
            dx, dy = x - gx, y - gy
            d2 = dx * dx + dy * dy
            dist += math.sqrt(d2)
            if d2 < radius2:
                inside += 1
            sx += x
            sy += y
            obs[b, O_PARTICLES + 2 * i] = min(max(x - cx, lo[O_PARTICLES + 2 * i]),
                                              hi[O_PARTICLES + 2 * i])
            obs[b, O_PARTICLES + 2 * i + 1] = min(max(y - cy, lo[O_PARTICLES + 2 * i + 1]),
                                                  hi[O_PARTICLES + 2 * i + 1])
            j = O_PARTICLES + 2 * n + 2 * i
            obs[b, j] = min(max(Y[b, i, 1, 0], lo[j]), hi[j])
            obs[b, j + 1] = min(max(Y[b, i, 1, 1], lo[j + 1]), hi[j + 1])
        dist /= n
        frac = inside / n
        px, py = sx / n - cx, sy / n - cy
        gap = math.sqrt(px * px + py * py)
        strength = (task[b, T_MAG] - par[H_MAG_LO]) / span if span > 0.0 else 0.0
        head = (cx, cy, strength, gx - cx, gy - cy, px, py, frac)
        for k in range(O_PARTICLES):
            obs[b, k] = min(max(head[k], lo[k]), hi[k])
        success = inside >= par[H_NEED]
        if stepped:
            r_dist = par[H_PROGRESS] * (task[b, T_DIST] - dist)
            r_inside = par[H_INSIDE] * (frac - task[b, T_FRAC])
            r_approach = par[H_APPROACH] * (task[b, T_GAP] - gap)
        else:
            r_dist = 0.0
            r_inside = 0.0
            r_approach = 0.0
        a2 = 0.0
        for k in range(act.shape[1]):
            a2 += act[b, k] * act[b, k]
        r_ctrl = -par[H_CTRL] * a2
        r_succ = par[H_BONUS] if success else 0.0
        out[b, kern.OUT_REWARD] = r_dist + r_inside + r_approach + r_ctrl + r_succ
        out[b, kern.OUT_DIST] = r_dist
        out[b, kern.OUT_CTRL] = r_ctrl
        out[b, kern.OUT_SUCCESS] = r_succ
        out[b, kern.OUT_DISTANCE] = dist
        out[b, kern.OUT_IS_SUCCESS] = 1.0 if success else 0.0
        out[b, kern.OUT_COLS] = frac
        out[b, kern.OUT_COLS + 1] = r_inside
        out[b, kern.OUT_COLS + 2] = r_approach
        task[b, T_DIST] = dist
        task[b, T_FRAC] = frac
        task[b, T_GAP] = gap


class TornadoHerdEnv(ActuatedEnv):
    """
    ## Description
    ``n_particles`` light particles lie scattered on a floor (the plane z = 0, with Coulomb
    friction) in 3-D (z up), under gravity and linear air drag. Over them stands a tornado
    (``sim.Tornado``, vertical axis): a swirl about its axis, ``magnitude (z x r) / R_c^2``
    with ``R_c = sqrt(R^2 + core^2)`` (N; ``R`` the horizontal distance to the axis,
    ``tightness`` 1), and a pull up its axis, ``pull / R_c`` (N), which lightens the particles
    near it (it stays below their weight, so none lifts off). The agent moves the tornado's
    axis over the floor and sets its strength; nothing else acts on the particles. The task is
    to herd them into a goal disc: at least ``success_fraction`` (80%) of them within
    ``goal_radius`` of the goal's centre.

    The swirl pushes each particle round the axis; the drag is strong (the particles'
    velocity relaxes in ``m / drag`` = 33 ms), so a particle moves at the swirl's speed, and
    inside the core (``R < core``) the swirl is close to a rigid rotation of rate
    ``magnitude / (drag core^2)`` (2.3 rad/s at the largest magnitude). A rigid rotation
    about the axis carries the whole cluster's centroid sideways, at right angles to the line
    from the axis: a tornado standing a little to the left of the cluster (seen along the way
    to the goal) rolls the cluster forward like a wheel, and following it keeps it rolling,
    compact. Near the axis the pull halves the floor's grip (by default), so the cluster's
    middle moves too. The swirl reaches far (``magnitude / R`` beyond the core, above the
    friction for several metres): a tornado moved at full strength towards a cluster sends it
    circling round instead, so the way to herd is to bring the tornado to the cluster calm,
    then spin it up. Friction holds a particle at rest where the swirl is weaker than the
    grip: at the lowest strength (0 by default) nothing moves. The particles do not collide
    with one another.

    The frames show a top view: the workspace (grey square), the goal disc (green), the
    particles (blue) and, under them, the tornado: a ring at its core radius and a disc at
    its axis, grey when calm and red at full strength, both thicker the stronger it is.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: ``(vx, vy, strength)``. The axis moves by ``max_speed * dt *
    (vx, vy)`` (m) per step (each component at most ``max_speed``, m/s), clamped to the
    workspace ``[-half_size, half_size]^2``; the magnitude is ``min_magnitude + (strength + 1)
    / 2 * (max_magnitude - min_magnitude)`` (N m), held over the step. Out-of-range actions
    are clipped; NaN or infinite actions raise ``ValueError`` and change nothing.

    ## Observation Space
    ``Box(float32)`` of shape ``(4 n + 8,)`` (104 for n = 24), clipped to finite bounds
    (``L = half_size``); positions are horizontal (x, y), relative to the tornado's axis where
    marked (the particles stay on the floor, z = 0):

    | Num          | Observation                                      | Min  | Max | Unit |
    |--------------|--------------------------------------------------|------|-----|------|
    | 0-1          | tornado axis (x, y)                              | -L   | L   | m    |
    | 2            | strength: (magnitude - min) / (max - min)        | 0    | 1   |      |
    | 3-4          | goal centre - axis                               | -2 L | 2 L | m    |
    | 5-6          | the particles' centroid - axis                   | -2 L | 2 L | m    |
    | 7            | fraction of the particles inside the goal disc   | 0    | 1   |      |
    | 8 .. 2n+7    | particle i - axis, (x, y) each                   | -2 L | 2 L | m    |
    | 2n+8 .. 4n+7 | particle velocities (vx, vy) each                | -5   | 5   | m/s  |

    ## Rewards
    Dense progress terms, per step: ``reward_dist = progress_weight * (d_before - d_after)``,
    the decrease of the particles' mean (horizontal) distance ``d`` (m) to the goal's centre;
    ``reward_inside = inside_weight * (f_after - f_before)``, the increase of the fraction
    ``f`` inside the goal disc; ``reward_approach = approach_weight * (g_before - g_after)``,
    the tornado's approach to the particles' centroid (``g``, m; a shaping term that helps
    find the cluster); ``reward_ctrl = -ctrl_cost * |a|^2``; ``reward_success =
    success_bonus`` on success. The three progress terms sum over an episode to the change of
    their quantities, so lingering earns nothing. Each term, ``distance`` (the mean distance
    ``d``), ``fraction_inside`` and ``is_success`` are in ``info``. The tornado's axis and
    magnitude and the last ``d``, ``f``, ``g`` are the env's task state
    (``env.unwrapped.task_state``: columns ``T_CX`` .. ``T_GAP`` of this module);
    ``env.unwrapped.target`` is the goal's centre (x, y, 0).

    ## Starting State
    A cluster centre is drawn uniformly in the square ``[-spawn_half_size,
    spawn_half_size]^2`` and the particles uniformly (by area) in the disc of radius
    ``scatter_radius`` around it, on the floor and at rest. The goal's centre is drawn in the
    same square at least ``min_goal_distance`` from the cluster centre (up to 64 draws, else
    the farthest). The tornado's axis starts uniformly in the workspace, at the lowest
    magnitude. ``reset(options=...)`` accepts ``goal``, ``cluster`` and ``tornado``, each
    ``(x, y)`` (m) in the workspace.

    ## Episode End
    Terminated on success: at least ``success_fraction`` of the particles (20 of 24) inside the
    goal disc after a step (``info["is_success"]``). Truncated at the time limit
    (``max_episode_steps=400``, 20 s) or on divergence (``info["diverged"]``, with a warning
    naming the step's stability bound). Over 100 episodes from seed 1_000_000 the scripted
    controller (``tornado_herd`` of ``train.controllers``) succeeds in all, in 212 steps on
    average; uniformly random actions in none.

    ## Arguments
    - ``n_particles`` (>= 1): 24. ``mass`` (kg per particle) 0.01, ``drag`` (kg/s per
      particle) 0.3, ``friction`` (floor, Coulomb) 0.5.
    - ``core`` (m) 0.6, ``tightness`` 1 (the swirl falls as ``1 / R^tightness`` beyond the
      core), ``pull`` (N m): default (None) half the lift-off value, ``0.5 mass g core``
      (0.029 N m); allowed below ``mass g core``, where the pull on the axis would match a
      particle's weight.
    - ``min_magnitude``, ``max_magnitude`` (N m): the strength's range, 0 and 0.25.
    - ``max_speed`` (m/s) of the axis per component: 0.5.
    - ``half_size`` (m) 2: the workspace ``[-half_size, half_size]^2`` of the axis (the
      particles are not walled in). ``spawn_half_size`` (m) 1.5: clusters and goals are drawn in
      ``[-spawn_half_size, spawn_half_size]^2``. ``scatter_radius`` (m) 0.35,
      ``goal_radius`` (m) 0.5, ``min_goal_distance`` (m) 1.5, ``success_fraction`` 0.8.
    - ``progress_weight`` (1/m) 10, ``inside_weight`` 10, ``approach_weight`` (1/m) 1,
      ``ctrl_cost`` 0, ``success_bonus`` 10.
    - ``integrator`` ("symplectic_euler"), ``dt`` (s) per env step 0.05, ``substeps`` 2
      (h = 25 ms). The stiff rate is the drag's, ``drag / mass`` = 30 1/s: symplectic Euler is
      stable for ``h drag / mass < 2`` (``sim``'s ``stable_dt``: 67 ms); here it is 0.75, and
      a particle set sliding from rest reaches its terminal speed within 1% in two steps.
      Towards 2 the velocity oscillates about that speed ever more slowly, and a particle
      starting from rest on the floor is stopped by the oscillation's reversal, which the
      floor takes for coming to rest (measured: at 1.975 it never slides). The swirl's rate
      in the core, ``sqrt(max_magnitude / (mass core^2))`` = 8.3 rad/s, gives h omega = 0.21.
      Against RK4 at 20 substeps, a scripted herd's centroid is 1-3 cm off after 7.5 s at 2
      substeps (2-5 cm at 1 substep, half as much at 4: first order).
    - ``render_mode``: None, "rgb_array" or "human" (a top view).

    Allowed: n_particles an integer in [1, 2**20] (``sim.validate.MAX_ENV_PARTICLES``); mass
    >= 1e-300 kg; drag, friction, tightness, min_magnitude, progress_weight, inside_weight,
    approach_weight, ctrl_cost, success_bonus finite and >= 0; max_magnitude >= min_magnitude;
    pull finite and < mass g core; core, max_speed, goal_radius, dt finite and > 0; half_size
    in (0, 1e5] m (``MAX_HALF_SIZE``, a tenth of the state's divergence bound 1e6 m, so the
    workspace, the particles in it and the observation's bounds stay finite and inside it);
    spawn_half_size and scatter_radius in (0, half_size] (a cluster no wider than the
    workspace); min_goal_distance in [0, 2 spawn_half_size]; success_fraction in (0, 1];
    substeps an integer >= 1; all real numbers (no bools or strings). Anything else raises
    ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    default_max_episode_steps: ClassVar[int] = 400
    task_state_size = TASK_STATE_SIZE
    info_keys: ClassVar[tuple[str, ...]] = ("fraction_inside", "reward_inside",
                                            "reward_approach")
    option_checks: ClassVar[dict[str, Check]] = {}
    option_keys: ClassVar[tuple[str, ...]] = ("goal", "cluster", "tornado")
    particle_radius = 0.04
    candidates = 64  # goal draws before the farthest one is taken

    def __init__(self, *, n_particles: int = 24, mass: float = 0.01, drag: float = 0.3,
                 friction: float = 0.5, core: float = 0.6, tightness: float = 1.0,
                 pull: float | None = None, min_magnitude: float = 0.0,
                 max_magnitude: float = 0.25, max_speed: float = 0.5, half_size: float = 2.0,
                 spawn_half_size: float = 1.5, scatter_radius: float = 0.35,
                 goal_radius: float = 0.5, min_goal_distance: float = 1.5,
                 success_fraction: float = 0.8, progress_weight: float = 10.0,
                 inside_weight: float = 10.0, approach_weight: float = 1.0,
                 ctrl_cost: float = 0.0, success_bonus: float = 10.0,
                 integrator: str = "symplectic_euler", dt: float = 0.05, substeps: int = 2,
                 render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        n = self.n_particles = ck.integer("n_particles", n_particles, 1, ck.MAX_ENV_PARTICLES)
        self.mass = ck.mass("mass", mass)
        self.drag = ck.non_negative("drag", drag, "kg/s")
        self.friction = ck.non_negative("friction", friction)
        self.core = ck.positive("core", core, "m")
        self.tightness = ck.non_negative("tightness", tightness)
        lift_off = self.mass * GRAVITY * self.core
        self.pull = (0.5 * lift_off if pull is None else ck.real(
            "pull", pull, f"finite and < mass g core = {lift_off:.4g} (N m, where the pull on "
            "the axis lifts a particle off the floor)", lambda v: v < lift_off))
        self.min_magnitude = ck.non_negative("min_magnitude", min_magnitude, "N m")
        self.max_magnitude = ck.real(
            "max_magnitude", max_magnitude,
            f"finite and >= min_magnitude = {self.min_magnitude:g} (N m)",
            lambda v: v >= self.min_magnitude)
        self.max_speed = ck.positive("max_speed", max_speed, "m/s")
        L = self.half_size = ck.real(
            "half_size", half_size, f"in (0, {MAX_HALF_SIZE:g}] (m: a tenth of the state's "
            f"divergence bound {MAX_ABS:g} m)", lambda v: 0.0 < v <= MAX_HALF_SIZE)
        self.spawn_half_size = ck.real("spawn_half_size", spawn_half_size,
                                       f"in (0, half_size] = (0, {L:g}] (m)",
                                       lambda v: 0.0 < v <= L)
        S = self.spawn_half_size
        self.scatter_radius = ck.real("scatter_radius", scatter_radius,
                                      f"in (0, half_size] = (0, {L:g}] (m)",
                                      lambda v: 0.0 < v <= L)
        self.goal_radius = ck.positive("goal_radius", goal_radius, "m")
        self.min_goal_distance = ck.in_range("min_goal_distance", min_goal_distance, 0.0,
                                             2.0 * S, "m")
        self.success_fraction = ck.real("success_fraction", success_fraction, "in (0, 1]",
                                        lambda v: 0.0 < v <= 1.0)
        weights = {name: ck.non_negative(name, value) for name, value in (
            ("progress_weight", progress_weight), ("inside_weight", inside_weight),
            ("approach_weight", approach_weight), ("ctrl_cost", ctrl_cost),
            ("success_bonus", success_bonus))}
        #: particles inside the goal disc that make a success
        self.needed = max(1, math.ceil(self.success_fraction * n - 1e-9))
        ps = sim.ParticleSystem(np.zeros((n, 3)), m=self.mass, max_abs=MAX_ABS)
        ps.add(sim.Gravity([0.0, 0.0, -GRAVITY]), sim.ViscousDrag(self.drag),
               sim.Tornado([0.0, 0.0, 0.0], self.min_magnitude, self.pull,
                           tightness=self.tightness, core=self.core),
               sim.Plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], restitution=0.0,
                         friction=self.friction))
        view = L + 0.25
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(0), act_cols=np.zeros(0), act_scale=np.zeros(0),
                    pos_idx=np.zeros(0), vel_idx=np.zeros(0), track=0, pos_bound=L,
                    vel_bound=5.0, w_dist=weights["progress_weight"],
                    w_ctrl=weights["ctrl_cost"], bonus=weights["success_bonus"],
                    radius=self.goal_radius, vmax=math.inf, view=(-view, view, -view, view),
                    render_mode=render_mode)
        vb = 5.0
        high = np.concatenate([[L, L, 1.0], np.full(4, 2.0 * L), [1.0],
                               np.full(2 * n, 2.0 * L), np.full(2 * n, vb)])
        low = -high
        low[O_STRENGTH] = 0.0
        low[O_FRACTION] = 0.0
        self._setup_actuators(n_actions=3, obs_low=low, obs_high=high,
                              action_note=" ((vx, vy, strength))")
        self._hpar = np.zeros(N_HPAR)
        self._hpar[H_RADIUS] = self.goal_radius
        self._hpar[H_NEED] = self.needed
        self._hpar[H_PROGRESS] = weights["progress_weight"]
        self._hpar[H_INSIDE] = weights["inside_weight"]
        self._hpar[H_APPROACH] = weights["approach_weight"]
        self._hpar[H_CTRL] = weights["ctrl_cost"]
        self._hpar[H_BONUS] = weights["success_bonus"]
        self._hpar[H_MAG_LO] = self.min_magnitude
        self._hpar[H_MAG_HI] = self.max_magnitude
        self._copies: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._observe_step = functools.partial(
            observe_herd, self._batch.Y, self._target, self._act, self._task, True,
            self._hpar, self._obs_lo, self._obs_hi, self._obs, self._out)
        self._stable_h = ps.stable_dt(self.integrator)  # the drag's bound, for divergence

    # -- the task's hooks ------------------------------------------------------------------
    def actuate(self, batch: BatchSystem, clipped: np.ndarray, task: np.ndarray) -> None:
        """Move every copy's tornado and set its magnitude (``move_tornado``), then write them
        into the batch in one ``set_vortex`` call."""
        B = clipped.shape[0]
        bufs = self._copies.get(B)
        if bufs is None:
            bufs = self._copies[B] = (np.arange(B), np.zeros((B, 3)), np.zeros(B))
        copies, centres, magnitudes = bufs
        move_tornado(clipped, task, self.max_speed * self.dt, self.half_size,
                     self.min_magnitude, self.max_magnitude, centres, magnitudes)
        batch.set_vortex(copies, 0, center=centres, magnitude=magnitudes)

    def start_actuators(self, batch: BatchSystem, b: int, task: np.ndarray) -> None:
        """The tornado of copy ``b`` at its start: the axis and magnitude of ``task``."""
        batch.set_vortex(b, 0, center=np.array([task[T_CX], task[T_CY], 0.0]),
                         magnitude=task[T_MAG])

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations, rewards and the task state's last values (``observe_herd``)."""
        observe_herd(Y, target, act, task, stepped, self._hpar, self._obs_lo, self._obs_hi,
                     obs, out)

    # -- starts ----------------------------------------------------------------------------
    def check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """``reset``'s options: ``goal``, ``cluster`` and ``tornado``, each ``(x, y)`` (m) in
        the workspace ``[-half_size, half_size]^2``."""
        if options is None:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        unknown = [k for k in options if k not in self.option_keys]
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown, key=repr)}; TornadoHerd "
                             f"takes {', '.join(self.option_keys)}")
        L = self.half_size
        out: dict[str, Any] = {}
        for key, value in options.items():
            name = f"options[{key!r}]"
            arr = ck.as_array(name, value, (2,))
            if not (np.abs(arr) <= L).all():
                raise ValueError(f"{name} must lie in the workspace [-{L:g}, {L:g}]^2 (m), got "
                                 f"{arr.tolist()}")
            out[key] = arr
        return out

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        n, S, L = self.n_particles, self.spawn_half_size, self.half_size
        u = rng.random(4 + 2 * n)  # cluster (2), tornado (2), radii (n), angles (n)
        cluster = opts.get("cluster", S * (2.0 * u[:2] - 1.0))
        tornado = opts.get("tornado", L * (2.0 * u[2:4] - 1.0))
        r = self.scatter_radius * np.sqrt(u[4:4 + n])
        angle = 2.0 * math.pi * u[4 + n:]
        x = np.zeros((n, 3))
        x[:, 0] = cluster[0] + r * np.cos(angle)
        x[:, 1] = cluster[1] + r * np.sin(angle)
        if "goal" in opts:
            goal = opts["goal"]
        else:
            goal, best = cluster, -1.0
            for _ in range(self.candidates):  # usually 1-2 draws
                cand = S * (2.0 * rng.random(2) - 1.0)
                d = math.dist(cand, cluster)
                if d > best:
                    goal, best = cand, d
                if d >= self.min_goal_distance:
                    break
        task = np.zeros(TASK_STATE_SIZE)
        task[T_CX], task[T_CY] = tornado
        task[T_MAG] = self.min_magnitude
        return Start(x=x, v=np.zeros((n, 3)), target=np.array([goal[0], goal[1], 0.0]),
                     task=task)

    def divergence_message(self, batch: BatchSystem, b: int) -> str:
        """Why a copy diverged: the substep against the drag's stable step."""
        rate = self.drag / self.mass
        return (f"the physics diverged and the episode was truncated: the drag rate drag / mass "
                f"= {rate:.3g} 1/s gives h*rate = {self._h * rate:.3g} with integrator "
                f"{self.integrator!r} and substep h={self._h:.3g} s, against its stable step h < "
                f"{self._stable_h:.3g} s (and h*rate < 1 for the floor's friction); use more "
                "substeps, a smaller dt or less drag")

    # -- rendering -------------------------------------------------------------------------
    def _draw_background(self, canvas: Canvas) -> None:
        """The floor and the workspace's outline."""
        canvas.frame[:] = FLOOR
        L = self.half_size
        corners = np.array([[-L, -L], [L, -L], [L, L], [-L, L], [-L, -L]])
        for p, q in itertools.pairwise(corners):
            canvas.line(p, q, 2.0, WORKSPACE)
        canvas.background[:] = canvas.frame

    def tornado_colour(self, strength: float) -> tuple[int, int, int]:
        """The tornado's colour at ``strength`` in [0, 1]: grey (calm) to red (full)."""
        s = min(max(strength, 0.0), 1.0)
        return tuple(round(a + s * (b - a))  # type: ignore[return-value]
                     for a, b in zip(TORNADO_OFF, TORNADO_ON, strict=True))

    def render_copy(self, Y: np.ndarray, target: np.ndarray,
                    task: np.ndarray | None = None) -> np.ndarray:
        """A top view ``(H, W, 3)`` uint8 of one copy: goal disc, particles, tornado."""
        if self._canvas is None:
            self._canvas = self._make_canvas()
        c = self._canvas
        c.clear()
        goal = target[:2]
        r_goal = self.goal_radius * c.scale
        c.disk(goal, r_goal, GOAL_FILL)
        c.disk(goal, r_goal, TARGET, ring=2.0)
        c.disk(goal, 3.0, TARGET)
        if task is not None:  # under the particles, which it moves
            axis = task[T_CX:T_CY + 1]
            span = self.max_magnitude - self.min_magnitude
            strength = (task[T_MAG] - self.min_magnitude) / span if span > 0 else 0.0
            colour = self.tornado_colour(strength)
            c.disk(axis, self.core * c.scale, colour, ring=2.0 + 3.0 * strength)
            c.disk(axis, 3.0 + 7.0 * strength, colour)
        r_px = max(3.0, self.particle_radius * c.scale)
        for p in Y[:, 0, :2]:
            c.disk(p, r_px, PARTICLE)
        return c.frame.copy()


class TornadoHerdVectorEnv(ActuatedVectorEnv):
    """``TornadoHerd-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = TornadoHerdEnv
