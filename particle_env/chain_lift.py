"""``ChainLift-v0``: lift a chain off the floor by its head and hold its swinging tail at a target
in the air (a crane's anti-sway problem)."""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import numpy as np

import sim
from sim import validate as ck

from . import _kernels as kern
from ._base import Check, ParticleEnv, Start, uniform_param
from .vector import ParticleVectorEnv

GRAVITY = 9.81  # m/s^2
POS_BOUND = 5.0  # m: the observation's bound on positions (and the target)
#: the longest chain (m, rest length ``(n - 1) spacing``): the target is drawn up to 0.7 of
#: the length above the floor and the tail reaches it hanging from the head, which then stands
#: 1.7 lengths high; that must stay inside the observation's ``POS_BOUND``
MAX_LENGTH = POS_BOUND / 1.7


class ChainLiftEnv(ParticleEnv):
    """
    ## Description
    A chain of ``n_particles`` point masses linked by damped springs (Witkin & Baraff's law)
    lies straight on a floor with Coulomb friction, under gravity and a little air drag, in a
    vertical plane (x along the floor, y up). The agent pushes the head particle only, with a
    force a little above the whole chain's weight. The task is underactuated, a crane's
    anti-sway problem: bring the tail to a target in the air, which only a chain hanging from
    the head can reach, and hold it within ``target_radius`` for ``hold_steps`` consecutive
    steps. The hanging chain swings like a pendulum, and the swing can be stopped only by
    moving the head.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the force (x, y) on the head, scaled by ``max_force`` (N).
    Out-of-range actions are clipped; NaN or infinite actions raise ``ValueError``.

    ## Observation Space
    ``Box(float32)`` of shape ``(4 n + 5,)`` (37 for n = 8), clipped to finite bounds:

    | Num            | Observation                                  | Min | Max | Unit |
    |----------------|----------------------------------------------|-----|-----|------|
    | 0 .. 2n-1      | particle positions (x, y), head first        | -5  | 5   | m    |
    | 2n .. 4n-1     | particle velocities                          | -20 | 20  | m/s  |
    | 4n .. 4n+1     | target position                              | -5  | 5   | m    |
    | 4n+2 .. 4n+3   | target - tail position                       | -10 | 10  | m    |
    | 4n+4           | hold fraction: steps held so far / hold_steps | 0   | 1   |      |

    ## Rewards
    Per step ``reward_dist + reward_ctrl + reward_success`` with ``reward_dist = -distance``
    (m, tail to target), ``reward_ctrl = -ctrl_cost * |a|^2`` and ``reward_success =
    success_bonus`` on the step of success. Each term, ``distance`` and ``is_success`` are in
    ``info``. The hold counter (steps in a row with the tail inside ``target_radius``, reset to
    0 by a step outside) is the env's task state, ``env.unwrapped.task_state[0]``.

    ## Starting State
    The chain lies straight and at rest on the floor with its head at x ~ U(-0.5, 0.5) m,
    pointing left or right (equally likely). The target lies at a horizontal offset ~
    U(-0.5, 0.5) m from the head and at a height ~ U(0.3, 0.7) L above the floor, L = (n - 1)
    ``spacing`` the chain's rest length (0.21-0.49 m by default), so that the whole chain must
    hang from the head. ``reset(options=...)`` accepts ``target`` and scene overrides
    ``stiffness``, ``damping``, ``friction``, ``mass``.

    ## Episode End
    Terminated on success: the tail within ``target_radius`` of the target for ``hold_steps``
    consecutive steps (``info["is_success"]``). Truncated at the time limit
    (``max_episode_steps=200``, 10 s) or on divergence (``info["diverged"]``, with a warning
    naming the stability bound).

    ## Arguments
    - ``n_particles`` (>= 2): 8. ``spacing`` (m) rest length 0.1.
    - ``mass`` (kg per particle), ``stiffness`` (N/m), ``damping`` (kg/s), ``friction``: a value
      or a ``(low, high)`` range sampled per episode; defaults 0.1, 400, 1.0, 0.5.
    - ``drag`` (kg/s per particle): 0.01.
    - ``max_force`` (N) on the head, per component: default (None) 1.25 times the chain's
      weight at the largest mass, 1.25 n m g = 9.81 N by default against a weight of 7.85 N.
    - ``hold_steps`` (>= 1): 10. ``target_radius`` (m): 0.05.
    - ``ctrl_cost`` 0.01, ``success_bonus`` 10.
    - ``integrator`` ("symplectic_euler"), ``dt`` (s) per env step 0.05, ``substeps`` 4
      (h = 12.5 ms: h * omega_max = 1.6 at the default stiffness, below the bound 2).
    - ``render_mode``: None, "rgb_array" or "human".

    Allowed: n_particles an integer in [2, 2**20] (``sim.validate.MAX_ENV_PARTICLES``),
    hold_steps an integer >= 1; spacing in (0, 2.94 / (n_particles - 1)] m (``MAX_LENGTH``: the
    chain at most 2.94 m long, so that its head, 1.7 lengths high when the tail hangs at the
    highest target, stays inside the observation's 5 m); mass, max_force, target_radius, dt >
    0; stiffness, damping, friction, drag, ctrl_cost, success_bonus >= 0; all finite real
    numbers (no bools or strings), ranges with low <= high; substeps an integer >= 1.
    Anything else raises ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    frame_size = (384, 256)
    particle_radius = 0.03
    task_state_size = 1  # [kern.T_HOLD]: steps in a row with the tail inside target_radius
    option_checks: ClassVar[dict[str, Check]] = {
        "mass": ck.mass,
        "stiffness": lambda name, x: ck.non_negative(name, x, "N/m"),
        "damping": lambda name, x: ck.non_negative(name, x, "kg/s"),
        "friction": ck.non_negative}

    def __init__(self, *, n_particles: int = 8, spacing: float = 0.1,
                 mass: float | tuple[float, float] = 0.1,
                 stiffness: float | tuple[float, float] = 400.0,
                 damping: float | tuple[float, float] = 1.0,
                 friction: float | tuple[float, float] = 0.5, drag: float = 0.01,
                 max_force: float | None = None, hold_steps: int = 10,
                 target_radius: float = 0.05, ctrl_cost: float = 0.01,
                 success_bonus: float = 10.0, integrator: str = "symplectic_euler",
                 dt: float = 0.05, substeps: int = 4, render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        n = self.n_particles = ck.integer("n_particles", n_particles, 2, ck.MAX_ENV_PARTICLES)
        most = MAX_LENGTH / (n - 1)
        self.spacing = ck.real(
            "spacing", spacing, f"in (0, {MAX_LENGTH:.3g} / (n_particles - 1)] = (0, {most:.4g}]"
            f" (m: a chain at most {MAX_LENGTH:.3g} m long, whose head, {1.7:g} lengths high "
            f"when the tail hangs at the highest target, stays inside the observation's "
            f"{POS_BOUND:g} m)", lambda v: 0.0 < v <= most)
        checks = self.option_checks
        self.ranges = {"mass": uniform_param("mass", mass, checks["mass"]),
                       "stiffness": uniform_param("stiffness", stiffness, checks["stiffness"]),
                       "damping": uniform_param("damping", damping, checks["damping"]),
                       "friction": uniform_param("friction", friction, checks["friction"])}
        self._randomise = any(lo != hi for lo, hi in self.ranges.values())
        drag = ck.non_negative("drag", drag, "kg/s")
        self.max_force = (1.25 * n * self.ranges["mass"][1] * GRAVITY if max_force is None
                          else ck.positive("max_force", max_force, "N"))
        self.hold_steps = ck.integer("hold_steps", hold_steps, 1, ck.MAX_STEPS)
        target_radius = ck.positive("target_radius", target_radius, "m")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        self.length = (n - 1) * self.spacing  # rest length (m)
        self._offsets = np.arange(n) * self.spacing
        x = np.zeros((n, 2))
        x[:, 0] = self._offsets
        pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
        ps = sim.ParticleSystem(x, m=self.ranges["mass"][0], max_abs=1e6)
        ps.add(sim.Gravity([0.0, -GRAVITY]), sim.ViscousDrag(drag),
               sim.DampedSprings(pairs, self.ranges["stiffness"][0], self.ranges["damping"][0],
                                 rest=self.spacing),
               sim.ControlForce(),
               sim.Plane([0.0, 0.0], [0.0, 1.0], restitution=0.0,
                         friction=self.ranges["friction"][0]))
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(2, dtype=np.int64), act_cols=np.arange(2),
                    act_scale=np.full(2, self.max_force), pos_idx=np.arange(n),
                    vel_idx=np.arange(n), track=n - 1, pos_bound=POS_BOUND, vel_bound=20.0,
                    w_dist=1.0, w_ctrl=ctrl_cost, bonus=success_bonus, radius=target_radius,
                    vmax=np.inf, view=(-1.5, 1.5, -0.2, 1.8), render_mode=render_mode,
                    extra_bounds=((0.0,), (1.0,)))
        self._par[kern.P_HOLD] = self.hold_steps
        self._observe_step = functools.partial(
            kern.observe_hold, self._batch.Y, self._target, self._act, self._task, True,
            self._track, self._obs_lo, self._obs_hi, self._par, self._obs, self._out)

    def observe(self, Y: np.ndarray, target: np.ndarray, act: np.ndarray, task: np.ndarray,
                obs: np.ndarray, out: np.ndarray, stepped: bool) -> None:
        """Observations and rewards (``kern.observe_hold``); after a step the hold counter
        ``task[:, T_HOLD]`` counts the tail's steps in a row within ``target_radius``."""
        kern.observe_hold(Y, target, act, task, stepped, self._track, self._obs_lo,
                          self._obs_hi, self._par, obs, out)

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        n = self.n_particles
        r = rng.random(4)  # one draw per reset: cheap autoresets in the vector env
        head = r[0] - 0.5
        x = np.zeros((n, 2))
        x[:, 0] = head + self._offsets * (1.0 if r[1] < 0.5 else -1.0)
        target = np.array([head + r[2] - 0.5, (0.3 + 0.4 * r[3]) * self.length])
        start = Start(x=x, v=np.zeros((n, 2)), target=opts.get("target", target))
        if not (opts or self._randomise):
            return start
        return self.chain_overrides(start, rng, opts)


class ChainLiftVectorEnv(ParticleVectorEnv):
    """``ChainLift-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = ChainLiftEnv
