"""``MagnetSteer-v0``: steer a charged particle through three waypoints in order by turning a
magnetic field (a Dubins-car problem: the field turns the particle, it never speeds it up)."""

from __future__ import annotations

import functools
import math
from typing import Any, ClassVar

import numpy as np
from numba import njit

import sim
from sim import validate as ck
from sim.batch import BatchSystem

from . import _kernels as kern
from ._base import MAX_ABS, MAX_EXTENT, Check, Start
from ._render import BACKGROUND, GROUND, HEAD, PARTICLE, TARGET, Canvas
from .actuated import ActuatedEnv, ActuatedVectorEnv

N_WAYPOINTS = 3

#: the largest ``half_size`` (m) and cruising speed ``thrust / drag`` (m/s), so that the box,
#: the speed and the observation's bounds (2.83 half_size, 2 v0) stay finite
MAX_HALF_SIZE = MAX_EXTENT
MAX_SPEED = MAX_EXTENT

# entries of a copy's task state
T_WAYPOINTS = 0  # the waypoints (x0, y0, x1, y1, x2, y2) (m)
T_INDEX = 2 * N_WAYPOINTS  # waypoints passed so far, the current one's index (3: all passed)
T_DIST = T_INDEX + 1  # distance (m) to the current waypoint after the last step (or the reset)
T_FIELD = T_INDEX + 2  # the field of the last step, B / max_field in [-1, 1] (0 at a reset)
TASK_STATE_SIZE = T_INDEX + 3

# entries of the parameter array of ``observe_waypoints``
W_PROGRESS = 0  # weight of the progress (1/m)
W_CTRL = 1  # weight of the squared action
W_WAYPOINT = 2  # bonus per waypoint passed
W_SUCCESS = 3  # bonus on passing the last one
W_RADIUS = 4  # waypoint radius (m)
N_WPAR = 5

# extra columns of ``out`` (after kern.OUT_COLS), in the order of ``info_keys``
OUT_WAYPOINT = kern.OUT_COLS  # reward_waypoint: the bonus of a waypoint passed this step
OUT_PASSED = kern.OUT_COLS + 1  # waypoints_passed: 0 .. 3

OBS_SIZE = 13 + N_WAYPOINTS  # 16

FIELD_OUT = (70, 110, 220)  # tint of B > 0 (out of the page): a positive charge turns clockwise
FIELD_IN = (220, 80, 60)  # tint of B < 0 (into the page): counter-clockwise
DONE = (170, 170, 170)  # waypoints passed
LATER = (235, 150, 40)  # waypoints after the current one
PATH = (205, 205, 200)  # the lines joining the waypoints in order


@njit(cache=True, _nrt=False)
def thrust_and_field(Y, clipped, task, thrust, max_field, ctrl, field):
    """The actuators of every copy before a step, from its state ``Y`` ``(B, 1, 2, 2)`` and
    clipped action ``(B, 1)``: the control force ``ctrl[b, 0] = thrust v / |v|`` (N; at rest,
    towards the current waypoint), the field ``field[b] = max_field clipped[b, 0]`` (T), and
    ``task[b, T_FIELD] = clipped[b, 0]``."""
    for b in range(Y.shape[0]):
        vx = Y[b, 0, 1, 0]
        vy = Y[b, 0, 1, 1]
        s = math.sqrt(vx * vx + vy * vy)
        if s == 0.0:  # at rest (never reached from a start at speed): aim at the waypoint
            k = min(int(task[b, T_INDEX]), N_WAYPOINTS - 1)
            vx = task[b, T_WAYPOINTS + 2 * k] - Y[b, 0, 0, 0]
            vy = task[b, T_WAYPOINTS + 2 * k + 1] - Y[b, 0, 0, 1]
            s = math.sqrt(vx * vx + vy * vy)
            if s == 0.0:
                vx, s = 1.0, 1.0
        ctrl[b, 0, 0] = thrust * vx / s
        ctrl[b, 0, 1] = thrust * vy / s
        field[b] = max_field * clipped[b, 0]
        task[b, T_FIELD] = clipped[b, 0]


@njit(cache=True, _nrt=False)
def choose_waypoints(start, cands, min_separation, out):
    """The waypoints ``out`` ``(2 N_WAYPOINTS,)`` (m) of an episode from ``start`` ``(2,)``:
    waypoint j is the first of its candidates ``cands[j]`` ``(K, 2)`` at least
    ``min_separation`` (m) from the previous point (the start for the first), or the farthest
    of them when none is."""
    px, py = start[0], start[1]
    for j in range(cands.shape[0]):
        best, best_d = 0, -1.0
        for i in range(cands.shape[1]):
            d = math.sqrt((cands[j, i, 0] - px) ** 2 + (cands[j, i, 1] - py) ** 2)
            if d >= min_separation:
                best = i
                break
            if d > best_d:
                best, best_d = i, d
        px, py = cands[j, best, 0], cands[j, best, 1]
        out[2 * j] = px
        out[2 * j + 1] = py


@njit(cache=True, _nrt=False, inline="always")
def _clip32(x, lo, hi):
    return np.float32(min(max(x, lo), hi))


@njit(cache=True, _nrt=False)
def observe_waypoints(Y, target, act, task, stepped, par, lo, hi, obs, out):
    """Observations ``obs`` ``(B, 16)`` (float32, clipped to [lo, hi]) and reward terms
    ``out`` ``(B, OUT_COLS + 2)`` of every copy; ``target[b]`` is set to the current waypoint.

    After a step (``stepped``), while waypoints remain: the progress is the decrease of the
    distance to the current waypoint since the last step (``task[b, T_DIST]``), and the
    waypoint counts as passed when the particle is within ``par[W_RADIUS]`` of it (the index
    ``task[b, T_INDEX]`` moves on, paying ``par[W_WAYPOINT]``, and ``par[W_SUCCESS]`` more
    for the last one). ``task[b, T_DIST]`` then holds the distance to the new current one.
    """
    for b in range(Y.shape[0]):
        x = Y[b, 0, 0, 0]
        y = Y[b, 0, 0, 1]
        vx = Y[b, 0, 1, 0]
        vy = Y[b, 0, 1, 1]
        k = int(task[b, T_INDEX])
        progress = 0.0
        r_wp = 0.0
        r_succ = 0.0
        if stepped and k < N_WAYPOINTS:
            dx = task[b, T_WAYPOINTS + 2 * k] - x
            dy = task[b, T_WAYPOINTS + 2 * k + 1] - y
            d = math.sqrt(dx * dx + dy * dy)
            progress = task[b, T_DIST] - d
            if d <= par[W_RADIUS]:
                k += 1
                task[b, T_INDEX] = k
                r_wp = par[W_WAYPOINT]
                if k == N_WAYPOINTS:
                    r_succ = par[W_SUCCESS]
        kc = min(k, N_WAYPOINTS - 1)
        kn = min(k + 1, N_WAYPOINTS - 1)
        wx = task[b, T_WAYPOINTS + 2 * kc]
        wy = task[b, T_WAYPOINTS + 2 * kc + 1]
        dx = wx - x
        dy = wy - y
        d = math.sqrt(dx * dx + dy * dy)
        if stepped:
            task[b, T_DIST] = d
        target[b, 0] = wx
        target[b, 1] = wy
        nx = task[b, T_WAYPOINTS + 2 * kn] - x
        ny = task[b, T_WAYPOINTS + 2 * kn + 1] - y
        s = math.sqrt(vx * vx + vy * vy)
        ux, uy = (vx / s, vy / s) if s > 0.0 else (1.0, 0.0)  # the heading
        raw = (x, y, vx, vy, dx, dy, dx * ux + dy * uy, dy * ux - dx * uy,
               nx, ny, nx * ux + ny * uy, ny * ux - nx * uy)
        for j in range(12):
            obs[b, j] = _clip32(raw[j], lo[j], hi[j])
        for j in range(N_WAYPOINTS):
            obs[b, 12 + j] = 1.0 if j == k else 0.0
        obs[b, 12 + N_WAYPOINTS] = _clip32(task[b, T_FIELD], -1.0, 1.0)
        a = act[b, 0]
        r_progress = par[W_PROGRESS] * progress
        r_ctrl = -par[W_CTRL] * a * a
        out[b, kern.OUT_REWARD] = r_progress + r_ctrl + r_wp + r_succ
        out[b, kern.OUT_DIST] = r_progress
        out[b, kern.OUT_CTRL] = r_ctrl
        out[b, kern.OUT_SUCCESS] = r_succ
        out[b, kern.OUT_DISTANCE] = d
        out[b, kern.OUT_IS_SUCCESS] = 1.0 if k >= N_WAYPOINTS else 0.0
        out[b, OUT_WAYPOINT] = r_wp
        out[b, OUT_PASSED] = k


class MagnetSteerEnv(ActuatedEnv):
    """
    ## Description
    A charged particle moves in a horizontal plane (2-D, no gravity) inside a square box of four
    walls with restitution, under linear drag and a small constant thrust along its velocity,
    so that it always cruises at the speed ``v0 = thrust / drag``. The agent controls only a
    uniform magnetic field ``B`` out of the plane: the Lorentz force ``q v x B`` turns the
    particle without changing its speed, on a circle of radius ``m v0 / (|q| |B|)`` (for
    ``q > 0``, clockwise when ``B > 0``). It is a Dubins car: it cannot stop or slow down, and
    at the strongest field it turns on a circle of radius ``R_min = m v0 / (|q| max_field)``
    (0.67 m by default, a sixth of the 4 m box), so a waypoint close beside or behind it takes
    a loop away first. The task is to pass through three waypoints in order; a waypoint counts
    as passed when the particle is within ``waypoint_radius`` of it at the end of a step.

    The thrust is written as the control force every env step, ``ctrl = thrust v / |v|`` from
    the velocity at the start of the step, and held over the step's substeps; the field is set
    once a step for all copies (``BatchSystem.set_magnetic_field``). The frames show the box,
    the waypoints in order (joined by grey lines and marked with 1, 2 and 3 dots; grey: passed,
    green ring: current, orange: later), the particle with its heading, and the field: the box
    tinted blue for ``B > 0`` (out of the page, dots) or red for ``B < 0`` (into it, crosses),
    deeper and with larger marks the stronger the field, and a gauge under the box.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the field ``B = max_field * a`` (T). Out-of-range actions
    are clipped; NaN or infinite actions raise ``ValueError`` and change nothing.

    ## Observation Space
    ``Box(float32)`` of shape ``(16,)``, clipped to finite bounds (``L = half_size``, ``v0 =
    thrust / drag``). The particle frame has its first axis along the velocity (ahead) and its
    second to the left of it. The "next" waypoint is the one after the current one (the
    current one itself when it is the last).

    | Num   | Observation                                   | Min     | Max    | Unit |
    |-------|-----------------------------------------------|---------|--------|------|
    | 0-1   | particle position (x, y)                      | -L      | L      | m    |
    | 2-3   | particle velocity                             | -2 v0   | 2 v0   | m/s  |
    | 4-5   | current waypoint - position                   | -2 L    | 2 L    | m    |
    | 6-7   | the same in the particle frame (ahead, left)  | -2.83 L | 2.83 L | m    |
    | 8-9   | next waypoint - position                      | -2 L    | 2 L    | m    |
    | 10-11 | the same in the particle frame (ahead, left)  | -2.83 L | 2.83 L | m    |
    | 12-14 | current waypoint one-hot (all 0 once passed)  | 0       | 1      |      |
    | 15    | the last step's field, B / max_field           | -1      | 1      |      |

    ## Rewards
    Per step ``reward_dist + reward_waypoint + reward_success + reward_ctrl``:
    ``reward_dist = progress_weight * (d_before - d_after)``, the progress (m) towards the
    current waypoint over the step (on the step a waypoint is passed, towards that one);
    ``reward_waypoint = waypoint_bonus`` on each step a waypoint is passed; ``reward_success =
    success_bonus`` when the last is passed; ``reward_ctrl = -ctrl_cost * a^2``. Each term,
    ``distance`` (m, to the current waypoint), ``waypoints_passed`` (0-3) and ``is_success``
    are in ``info``. The waypoints ``(3, 2)``, the current index, the last distance and the last
    field are the env's task state (``env.unwrapped.task_state``: entries ``T_WAYPOINTS``
    .. ``T_FIELD`` of this module); ``env.unwrapped.target`` is the current waypoint.

    ## Starting State
    The particle starts at speed ``v0`` in a direction ~ U(0, 2 pi), at a position uniform in
    the square ``[-(L - margin), L - margin]^2``, with no field. The waypoints are drawn in the
    same square, each at least ``min_separation`` from the previous one (the first from the
    start): the first of 32 uniform candidates that is, else the farthest of them (at the
    defaults a start at the centre finds none with probability 7e-6). ``reset(options=...)``
    accepts ``waypoints`` (a ``(3, 2)`` array inside the box), ``position`` (``(2,)``, inside
    the box) and ``heading`` (rad).

    ## Episode End
    Terminated on success: the third waypoint passed (``info["is_success"]``). Truncated at the
    time limit (``max_episode_steps=250``, 25 s; the scripted pursuit controller takes 102
    steps on average and at most 175 over 200 seeds, while uniformly random fields pass all
    three waypoints in 0.8% of 1000 episodes) or on divergence (``info["diverged"]``, with a
    warning naming the integrator's stable step).

    ## Arguments
    - ``half_size`` (m) 2: the walls stand at ``x, y = +-half_size``. ``restitution`` of the
      walls 0.8 (frictionless).
    - ``margin`` (m) 0.4: starts and waypoints keep this far from the walls.
    - ``min_separation`` (m) 1.5, at most ``half_size - margin``; ``waypoint_radius`` (m) 0.15.
    - ``mass`` (kg) 1, ``charge`` (C) 1 (non-zero), ``thrust`` (N) 0.5, ``drag`` (kg/s) 0.5
      (``v0 = 1`` m/s), ``max_field`` (T) 1.5 (``R_min = 0.67`` m).
    - ``progress_weight`` (1/m) 1, ``waypoint_bonus`` 1, ``success_bonus`` 5, ``ctrl_cost``
      0.01.
    - ``integrator`` ("rk4"), ``dt`` (s) per env step 0.1, ``substeps`` 2 (h = 50 ms). The
      only stiff rate is the gyrofrequency ``omega = |q| max_field / m`` (1.5 rad/s) with the
      drag rate 0.5 1/s: ``sim``'s ``stable_dt("rk4")`` at the full field is 1.97 s, 39 times
      h. The step is set by accuracy: at the full field RK4 loses (omega h)^6 / 144 = 1.2e-9
      of the speed per substep (6e-7 over a 250-step episode, were the drag not restoring it),
      while ``symplectic_euler`` (explicit in the velocity here) gains (omega h)^2 / 2 per
      substep and cruises 5% fast at 4 substeps. At the full field the speed settles about
      0.3% under ``v0`` (near ``v0 cos(omega dt / 2)``): the thrust, fixed over a step, lags
      the turning velocity.
    - ``render_mode``: None, "rgb_array" or "human".

    Allowed: half_size in (0, 1e5] m and ``v0 = thrust / drag`` in (0, 1e5] m/s
    (``MAX_HALF_SIZE``, ``MAX_SPEED``: a tenth of the state's divergence bound 1e6, so that the
    box, the speed and the observation's bounds stay finite and inside it); waypoint_radius,
    thrust, drag, max_field, dt > 0; margin in [0, half_size); min_separation in [0, half_size
    - margin]; mass >= 1e-300 kg; charge any non-zero real with charge * max_field finite;
    restitution in [0, 1]; progress_weight, waypoint_bonus, success_bonus, ctrl_cost >= 0; all
    finite real numbers (no bools or strings); substeps an integer >= 1. Anything else raises
    ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "render_fps": 10}
    default_max_episode_steps: ClassVar[int] = 250
    task_state_size = TASK_STATE_SIZE
    info_keys: ClassVar[tuple[str, ...]] = ("reward_waypoint", "waypoints_passed")
    option_checks: ClassVar[dict[str, Check]] = {
        "heading": lambda name, x: ck.real(name, x, "finite (rad)")}
    frame_size = (256, 272)  # a square view of the box over a gauge of the field
    particle_radius = 0.05
    candidates = 32  # candidate points drawn per waypoint (``choose_waypoints``)
    _inside: np.ndarray  # the frame's pixels inside the box, (H, W) bool

    def __init__(self, *, half_size: float = 2.0, margin: float = 0.4,
                 min_separation: float = 1.5, waypoint_radius: float = 0.15,
                 mass: float = 1.0, charge: float = 1.0, thrust: float = 0.5,
                 drag: float = 0.5, max_field: float = 1.5, restitution: float = 0.8,
                 progress_weight: float = 1.0, waypoint_bonus: float = 1.0,
                 success_bonus: float = 5.0, ctrl_cost: float = 0.01,
                 integrator: str = "rk4", dt: float = 0.1, substeps: int = 2,
                 render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        L = self.half_size = ck.real(
            "half_size", half_size, f"in (0, {MAX_HALF_SIZE:g}] (m: a tenth of the state's "
            f"divergence bound {MAX_ABS:g} m)", lambda v: 0.0 < v <= MAX_HALF_SIZE)
        self.margin = ck.real("margin", margin, f"in [0, half_size) = [0, {L:g}) (m)",
                              lambda v: 0.0 <= v < L)
        inner = L - self.margin
        self.min_separation = ck.in_range("min_separation", min_separation, 0.0, inner, "m")
        self.waypoint_radius = ck.positive("waypoint_radius", waypoint_radius, "m")
        self.mass = ck.mass("mass", mass)
        self.charge = ck.real("charge", charge, "finite and non-zero (C)", lambda v: v != 0.0)
        self.thrust = ck.positive("thrust", thrust, "N")
        self.drag = ck.positive("drag", drag, "kg/s")
        self.max_field = ck.positive("max_field", max_field, "T")
        if not math.isfinite(self.charge * self.max_field):
            raise ValueError(f"charge * max_field must be finite (C T), got {self.charge!r} * "
                             f"{self.max_field!r}")
        restitution = ck.in_unit_interval("restitution", restitution)
        weights = {name: ck.non_negative(name, value) for name, value in (
            ("progress_weight", progress_weight), ("waypoint_bonus", waypoint_bonus),
            ("success_bonus", success_bonus), ("ctrl_cost", ctrl_cost))}
        self.speed = self.thrust / self.drag  # the cruising speed v0 (m/s)
        if not 0.0 < self.speed <= MAX_SPEED:  # also inf, from a drag of 1e-300
            raise ValueError(f"thrust / drag (the cruising speed v0, m/s) must be in (0, "
                             f"{MAX_SPEED:g}] (a tenth of the state's divergence bound "
                             f"{MAX_ABS:g}), got thrust / drag = {self.thrust!r} / {self.drag!r}"
                             f" = {self.speed:g} m/s")
        #: the turning radius at the full field (m)
        self.min_radius = self.mass * self.speed / (abs(self.charge) * self.max_field)
        ps = sim.ParticleSystem(np.zeros((1, 2)), m=self.mass, max_abs=MAX_ABS)
        ps.add(sim.ViscousDrag(self.drag), sim.MagneticField(0.0, self.charge),
               sim.ControlForce(), *sim.box([-L, -L], [L, L], restitution=restitution))
        view = L + 0.15
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(0), act_cols=np.zeros(0), act_scale=np.zeros(0),
                    pos_idx=np.zeros(1), vel_idx=np.zeros(1), track=0, pos_bound=L,
                    vel_bound=2.0 * self.speed, w_dist=weights["progress_weight"],
                    w_ctrl=weights["ctrl_cost"], bonus=weights["success_bonus"],
                    radius=self.waypoint_radius, vmax=math.inf,
                    view=(-view, view, -view - 2 * view * 16 / 256, view),
                    render_mode=render_mode)
        vb, diag = 2.0 * self.speed, 2.0 * math.sqrt(2.0) * L
        high = np.array([L, L, vb, vb, 2 * L, 2 * L, diag, diag, 2 * L, 2 * L, diag, diag,
                         *np.ones(N_WAYPOINTS), 1.0])
        low = -high
        low[12:12 + N_WAYPOINTS] = 0.0
        self._setup_actuators(n_actions=1, obs_low=low, obs_high=high, action_note=" ((B,))")
        self._wpar = np.zeros(N_WPAR)
        self._wpar[W_PROGRESS] = weights["progress_weight"]
        self._wpar[W_CTRL] = weights["ctrl_cost"]
        self._wpar[W_WAYPOINT] = weights["waypoint_bonus"]
        self._wpar[W_SUCCESS] = weights["success_bonus"]
        self._wpar[W_RADIUS] = self.waypoint_radius
        self._copies: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._observe_step = functools.partial(
            observe_waypoints, self._batch.Y, self._target, self._act, self._task, True,
            self._wpar, self._obs_lo, self._obs_hi, self._obs, self._out)
        # the largest stable substep at the full field, for the divergence message
        probe = sim.ParticleSystem(np.zeros((1, 2)), m=self.mass)
        probe.add(sim.ViscousDrag(self.drag), sim.MagneticField(self.max_field, self.charge))
        self._stable_h = probe.stable_dt(self.integrator)

    # -- the task's hooks ------------------------------------------------------------------
    def actuate(self, batch: BatchSystem, clipped: np.ndarray, task: np.ndarray) -> None:
        """The thrust ``thrust v / |v|`` (N) into ``batch.ctrl`` and the field ``max_field *
        clipped[:, 0]`` (T) of every copy, in one ``set_magnetic_field`` call."""
        B = clipped.shape[0]
        bufs = self._copies.get(B)
        if bufs is None:
            bufs = self._copies[B] = (np.arange(B), np.zeros(B))
        copies, field = bufs
        thrust_and_field(batch.Y, clipped, task, self.thrust, self.max_field, batch.ctrl, field)
        batch.set_magnetic_field(copies, field)

    def start_actuators(self, batch: BatchSystem, b: int, task: np.ndarray) -> None:
        """No field at a start (``task[T_FIELD]`` is 0)."""
        batch.set_magnetic_field(b, self.max_field * task[T_FIELD])

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations, rewards and the waypoint index (``observe_waypoints``)."""
        observe_waypoints(Y, target, act, task, stepped, self._wpar, self._obs_lo,
                          self._obs_hi, obs, out)

    # -- starts ----------------------------------------------------------------------------
    def check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """``reset``'s options: ``waypoints`` ``(3, 2)`` and ``position`` ``(2,)`` (m), inside
        the box, and ``heading`` (rad)."""
        if options is None:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        keys = ("waypoints", "position", "heading")
        unknown = [k for k in options if k not in keys]
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown, key=repr)}; MagnetSteer "
                             f"takes {', '.join(keys)}")
        L = self.half_size
        out: dict[str, Any] = {}
        for key, shape in (("waypoints", (N_WAYPOINTS, 2)), ("position", (2,))):
            if key in options:
                name = f"options[{key!r}]"
                arr = ck.as_array(name, options[key], shape)
                if not (np.abs(arr) < L).all():
                    raise ValueError(f"{name} must lie inside the box (-{L:g}, {L:g})^2 (m), "
                                     f"got {arr.tolist()}")
                out[key] = arr
        if "heading" in options:
            out["heading"] = self.option_checks["heading"]("options['heading']",
                                                           options["heading"])
        return out

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        inner = self.half_size - self.margin
        K = self.candidates
        # one draw per reset, of a fixed size: position (2), heading, K candidates a waypoint
        u = rng.random(3 + 2 * K * N_WAYPOINTS)
        pos = opts.get("position", inner * (2.0 * u[:2] - 1.0))
        heading = opts.get("heading", 2.0 * math.pi * u[2])
        task = np.zeros(TASK_STATE_SIZE)
        if "waypoints" in opts:
            task[T_WAYPOINTS:T_INDEX] = opts["waypoints"].ravel()
        else:
            cands = (inner * (2.0 * u[3:] - 1.0)).reshape(N_WAYPOINTS, K, 2)
            choose_waypoints(pos, cands, self.min_separation, task[T_WAYPOINTS:T_INDEX])
        task[T_DIST] = math.dist(task[T_WAYPOINTS:T_WAYPOINTS + 2], pos)
        v = self.speed * np.array([[math.cos(heading), math.sin(heading)]])
        return Start(x=np.array([pos], dtype=np.float64), v=v,
                     target=task[T_WAYPOINTS:T_WAYPOINTS + 2].copy(), task=task)

    def divergence_message(self, batch: BatchSystem, b: int) -> str:
        """Why a copy diverged: the substep against ``stable_dt`` at the full field."""
        omega = abs(self.charge) * self.max_field / self.mass
        return (f"the physics diverged and the episode was truncated: the gyrofrequency at the "
                f"full field |q| max_field / m = {omega:.3g} rad/s gives h*omega = "
                f"{self._h * omega:.3g} with integrator {self.integrator!r} and substep "
                f"h={self._h:.3g} s, beyond its stable step h < {self._stable_h:.3g} s "
                "(sim's stable_dt); use more substeps, a smaller dt or a weaker max_field")

    # -- rendering -------------------------------------------------------------------------
    def _make_canvas(self) -> Canvas:
        canvas = super()._make_canvas()
        L = self.half_size
        inside = ((np.abs(canvas.px)[None, :] < L) & (np.abs(canvas.py)[:, None] < L))
        self._inside = inside
        return canvas

    def _draw_field(self, c: Canvas, field: float) -> None:
        """Tint the box by the field's sign and strength ``field`` (B / max_field), mark it with
        dots (out of the page) or crosses (into it), and draw the gauge under the box."""
        s = min(abs(field), 1.0)
        if s > 0.0:
            color = np.array(FIELD_OUT if field > 0 else FIELD_IN, dtype=np.float64)
            region = c.frame[self._inside].astype(np.float64)
            c.frame[self._inside] = (region * (1.0 - 0.3 * s) + color * 0.3 * s).astype(np.uint8)
        L = self.half_size
        mark = tuple(int(0.6 * v) for v in (FIELD_OUT if field > 0 else FIELD_IN))
        if s > 0.05:
            size = 1.0 + 3.0 * s
            for gx in np.linspace(-L, L, 9)[1:-1:2]:
                for gy in np.linspace(-L, L, 9)[1:-1:2]:
                    p = np.array([gx, gy])
                    if field > 0:
                        c.disk(p, size, mark)
                    else:
                        d = np.array([1.0, 1.0]) * size / c.scale
                        e = np.array([1.0, -1.0]) * size / c.scale
                        c.line(p - d, p + d, 2.0, mark)
                        c.line(p - e, p + e, 2.0, mark)
        y = 0.5 * (c.y0 - L)  # midway between the wall and the frame's bottom edge
        c.line(np.array([-L, y]), np.array([L, y]), 6.0, BACKGROUND)
        c.line(np.array([0.0, y - 0.1]), np.array([0.0, y + 0.1]), 1.0, GROUND)
        if s > 0.0:
            c.line(np.array([0.0, y]), np.array([L * field, y]), 6.0,
                   FIELD_OUT if field > 0 else FIELD_IN)

    def render_copy(self, Y: np.ndarray, target: np.ndarray,
                    task: np.ndarray | None = None) -> np.ndarray:
        """A frame of one copy: the field, the waypoints in order and the particle."""
        if self._canvas is None:
            self._canvas = self._make_canvas()
        c = self._canvas
        c.clear()
        task = np.zeros(TASK_STATE_SIZE) if task is None else task
        self._draw_field(c, float(task[T_FIELD]))
        wps = task[T_WAYPOINTS:T_INDEX].reshape(N_WAYPOINTS, 2)
        k = int(task[T_INDEX])
        for j in range(N_WAYPOINTS - 1):
            c.line(wps[j], wps[j + 1], 2.0, DONE if j < k else PATH)
        r_px = self.waypoint_radius * c.scale
        for j, w in enumerate(wps):
            if j < k:
                c.disk(w, r_px, DONE)
            elif j == k:
                c.disk(w, r_px, TARGET, ring=3.0)
            else:
                c.disk(w, r_px, LATER, ring=2.0)
            color = (255, 255, 255) if j < k else (TARGET if j == k else LATER)
            for i in range(j + 1):  # the waypoint's number as dots in a row
                c.disk(w + np.array([(i - 0.5 * j) * 0.09, 0.0]), 2.0, color)
        x, v = Y[0, 0], Y[0, 1]
        speed = float(np.hypot(v[0], v[1]))
        if speed > 0.0:
            c.line(x, x + 0.3 * v / speed, 2.0, HEAD)
        c.disk(x, max(3.0, self.particle_radius * c.scale), PARTICLE)
        return c.frame.copy()


class MagnetSteerVectorEnv(ActuatedVectorEnv):
    """``MagnetSteer-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = MagnetSteerEnv
