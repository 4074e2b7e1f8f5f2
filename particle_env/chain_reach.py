"""``ChainReach-v0``: drag a chain of damped springs over a floor till its tail reaches a target."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

import sim
from sim import validate as ck

from ._base import MAX_ABS, MAX_EXTENT, Check, ParticleEnv, Start, uniform_param
from .vector import ParticleVectorEnv

MAX_LENGTH = MAX_EXTENT  # the longest chain (m, rest length ``(n - 1) spacing``)


class ChainReachEnv(ParticleEnv):
    """
    ## Description
    A chain of ``n_particles`` point masses linked by damped springs (Witkin & Baraff's law)
    lies on a floor with Coulomb friction under gravity, in 2-D (a vertical plane, y up) or 3-D
    (z up). The agent pushes the head particle (``control="head"``) or every particle
    (``control="all"``); the task is to bring the tail, the far end, to a target on the floor.
    Stiff springs need small substeps with explicit integrators; ``integrator="implicit_euler"``
    stays stable where they diverge.

    ## Action Space
    ``Box(-1, 1, (d,), float32)`` for ``control="head"``: the force on the head; ``(n * d,)``
    for ``control="all"``: one force per particle, particle-major. Scaled by ``max_force`` (N).

    ## Observation Space
    ``Box(float32)`` of shape ``(2 n d + 2 d,)``, clipped to finite bounds:

    | Num              | Observation                   | Min | Max | Unit |
    |------------------|-------------------------------|-----|-----|------|
    | 0 .. nd-1        | particle positions            | -10 | 10  | m    |
    | nd .. 2nd-1      | particle velocities           | -20 | 20  | m/s  |
    | 2nd .. 2nd+d-1   | target position               | -10 | 10  | m    |
    | 2nd+d .. 2nd+2d-1| target - tail position        | -20 | 20  | m    |

    ## Rewards
    ``reward_dist = -distance`` (m, tail to target), ``reward_ctrl = -ctrl_cost * |a|^2`` and
    ``reward_success = success_bonus`` on success; terms, ``distance`` and ``is_success`` are in
    ``info``.

    ## Starting State
    The chain lies straight and at rest on the floor with its head at x ~ U(-0.5, 0.5) m (and
    y ~ U(-0.5, 0.5) m in 3-D), pointing in a random direction along the floor; the target lies
    on the floor 0.3-1.0 m from the tail in a random direction. ``reset(options=...)`` accepts
    ``target`` and scene overrides ``stiffness``, ``damping``, ``friction``, ``mass``.

    ## Episode End
    Terminated when the tail is within ``target_radius`` of the target. Truncated at the time
    limit (``max_episode_steps=200``, 10 s) or on divergence (``info["diverged"]``, with a
    warning naming the stability bound).

    ## Arguments
    - ``n_particles`` (>= 2): 8. ``spacing`` (m) rest length 0.1. ``dim``: 2 or 3.
    - ``mass`` (kg per particle), ``stiffness`` (N/m), ``damping`` (kg/s), ``friction``: a value
      or a ``(low, high)`` range sampled per episode; defaults 0.1, 200, 1.0, 0.5.
    - ``control``: "head" or "all". ``max_force`` (N) per actuated particle: 5.
    - ``ctrl_cost`` 0.05, ``success_bonus`` 10, ``target_radius`` (m) 0.1.
    - ``integrator`` ("symplectic_euler"), ``dt`` (s) per env step 0.05, ``substeps`` 4
      (h = 12.5 ms: h * omega_max = 1.1 at the default stiffness, below the bound 2).
    - ``render_mode``: None, "rgb_array" or "human" (3-D is drawn from the side, x-z).

    Allowed: n_particles an integer in [2, 2**20] (``sim.validate.MAX_ENV_PARTICLES``), dim
    the integer 2 or 3; spacing in (0, 1e5 / (n_particles - 1)] m (``MAX_LENGTH``: the chain at
    most 1e5 m long, a tenth of the state's divergence bound, so that its start, target and
    distances stay finite; positions beyond the observation's 10 m are clipped); mass,
    max_force, target_radius, dt > 0; stiffness, damping, friction, ctrl_cost, success_bonus
    >= 0; all finite real numbers (no bools or strings), ranges with low <= high; substeps an
    integer >= 1. Anything else raises ``ValueError`` naming the argument; ``reset`` options
    likewise.

    ## Version History
    - v0: initial version.
    """

    frame_size = (512, 160)
    option_checks: ClassVar[dict[str, Check]] = {
        "mass": ck.mass,
        "stiffness": lambda name, x: ck.non_negative(name, x, "N/m"),
        "damping": lambda name, x: ck.non_negative(name, x, "kg/s"),
        "friction": ck.non_negative}

    def __init__(self, *, n_particles: int = 8, spacing: float = 0.1, dim: int = 2,
                 mass: float | tuple[float, float] = 0.1,
                 stiffness: float | tuple[float, float] = 200.0,
                 damping: float | tuple[float, float] = 1.0,
                 friction: float | tuple[float, float] = 0.5, control: str = "head",
                 max_force: float = 5.0, ctrl_cost: float = 0.05, success_bonus: float = 10.0,
                 target_radius: float = 0.1, integrator: str = "symplectic_euler",
                 dt: float = 0.05, substeps: int = 4, render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        n_particles = ck.integer("n_particles", n_particles, 2, ck.MAX_ENV_PARTICLES)
        most = MAX_LENGTH / (n_particles - 1)
        spacing = ck.real(
            "spacing", spacing, f"in (0, {MAX_LENGTH:g} / (n_particles - 1)] = (0, {most:.4g}] "
            f"(m: a chain at most {MAX_LENGTH:g} m long, a tenth of the state's divergence bound "
            f"{MAX_ABS:g} m)", lambda v: 0.0 < v <= most)
        dim = ck.one_of("dim", dim, (2, 3))
        self.n_particles, self.dim, self.spacing = n_particles, dim, spacing
        checks = self.option_checks
        self.ranges = {"mass": uniform_param("mass", mass, checks["mass"]),
                       "stiffness": uniform_param("stiffness", stiffness, checks["stiffness"]),
                       "damping": uniform_param("damping", damping, checks["damping"]),
                       "friction": uniform_param("friction", friction, checks["friction"])}
        self._randomise = any(lo != hi for lo, hi in self.ranges.values())
        self.control = control = ck.one_of("control", control, ("head", "all"))
        max_force = ck.positive("max_force", max_force, "N")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        target_radius = ck.positive("target_radius", target_radius, "m")
        n, d = self.n_particles, dim
        self._offsets = (np.arange(n) * spacing)[:, None]
        x = np.zeros((n, d))
        x[:, 0] = np.arange(n) * spacing
        up = np.zeros(d)
        up[-1] = 1.0
        g = -9.81 * up
        pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
        ps = sim.ParticleSystem(x, m=self.ranges["mass"][0], max_abs=MAX_ABS)
        ps.add(sim.Gravity(g), sim.ViscousDrag(0.01),
               sim.DampedSprings(pairs, self.ranges["stiffness"][0], self.ranges["damping"][0],
                                 rest=spacing),
               sim.ControlForce(),
               sim.Plane(np.zeros(d), up, restitution=0.0, friction=self.ranges["friction"][0]))
        actuated = np.zeros(1, dtype=np.int64) if control == "head" else np.arange(n)
        rows = np.repeat(actuated, d)
        cols = np.tile(np.arange(d), actuated.shape[0])
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps, act_rows=rows,
                    act_cols=cols, act_scale=np.full(rows.shape[0], max_force),
                    pos_idx=np.arange(n), vel_idx=np.arange(n), track=n - 1, pos_bound=10.0,
                    vel_bound=20.0, w_dist=1.0, w_ctrl=ctrl_cost, bonus=success_bonus,
                    radius=target_radius, vmax=1e6, view=(-2.0, 2.0, -0.25, 1.0),
                    render_mode=render_mode)

    def _direction(self, u: float) -> np.ndarray:
        """A unit vector along the floor from a uniform number ``u`` in [0, 1)."""
        e = np.zeros(self.dim)
        if self.dim == 2:
            e[0] = 1.0 if u < 0.5 else -1.0
        else:
            e[0], e[1] = math.cos(2.0 * math.pi * u), math.sin(2.0 * math.pi * u)
        return e

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        n, d = self.n_particles, self.dim
        r = rng.random(2 * d)  # one draw per reset: cheap autoresets in the vector env
        head = np.zeros(d)
        head[: d - 1] = r[: d - 1] - 0.5
        x = head + self._offsets * self._direction(r[d - 1])
        target = x[-1] + (0.3 + 0.7 * r[d]) * self._direction(r[d + 1])
        target[-1] = 0.0
        start = Start(x=x, v=np.zeros((n, d)), target=opts.get("target", target))
        if not (opts or self._randomise):
            return start
        return self.chain_overrides(start, rng, opts)


class ChainReachVectorEnv(ParticleVectorEnv):
    """``ChainReach-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = ChainReachEnv
