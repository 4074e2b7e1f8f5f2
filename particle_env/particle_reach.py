"""``ParticleReach-v0``: steer one particle under gravity and drag to a target and stop there."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

import sim
from sim import validate as ck

from ._base import Check, ParticleEnv, Start, draw, uniform_param
from .vector import ParticleVectorEnv


class ParticleReachEnv(ParticleEnv):
    """
    ## Description
    One point mass in a vertical 2-D plane, under gravity and linear air drag, above a floor
    with restitution and friction. The agent applies a bounded thrust force and must bring the
    particle to a randomly placed target and come to rest there (a hover, since the target is
    in the air). Thrust is about twice the weight, so hovering takes about half of it.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the thrust (x, y), scaled by ``max_thrust`` (N) inside the
    env. Out-of-range actions are clipped; NaN or infinite actions raise ``ValueError``.

    ## Observation Space
    ``Box(float32)`` of shape ``(8,)``, clipped to finite bounds:

    | Num | Observation                 | Min  | Max | Unit |
    |-----|-----------------------------|------|-----|------|
    | 0-1 | particle position x, y      | -10  | 10  | m    |
    | 2-3 | particle velocity           | -20  | 20  | m/s  |
    | 4-5 | target position             | -10  | 10  | m    |
    | 6-7 | target - particle position  | -20  | 20  | m    |

    ## Rewards
    Per step ``reward_dist + reward_ctrl + reward_success`` with ``reward_dist = -distance`` (m),
    ``reward_ctrl = -ctrl_cost * |a|^2`` and ``reward_success = success_bonus`` on success. Each
    term, ``distance`` and ``is_success`` are in ``info``.

    ## Starting State
    Particle at rest, x ~ U(-1, 1) m, height ~ U(0, 1) m; target x ~ U(-1, 1) m, height
    ~ U(0.2, 1.5) m, all drawn from ``self.np_random``. ``reset(options={"target": (x, y)})``
    fixes the target; ``options`` keys ``mass`` and ``drag`` override the scene parameters for the
    episode (domain randomisation also through constructor ranges).

    ## Episode End
    Terminated on success: within ``target_radius`` of the target and slower than
    ``success_speed``. Truncated at the time limit (``max_episode_steps=200``, 10 s) or when the
    physics diverges (``info["diverged"]``).

    ## Arguments
    - ``mass`` (kg): a value or a ``(low, high)`` range sampled per episode. Default 1.
    - ``drag`` (kg/s): linear drag coefficient, value or range. Default 0.5.
    - ``gravity`` (m/s^2): 9.81. ``restitution`` 0.5, ``friction`` 0.3 of the floor.
    - ``max_thrust`` (N): 20. ``ctrl_cost`` 0.05, ``success_bonus`` 10.
    - ``target_radius`` (m) 0.1, ``success_speed`` (m/s) 0.5.
    - ``integrator`` one of ``sim.METHODS`` ("rk4"), ``dt`` (s) per env step 0.05,
      ``substeps`` 4 integrator steps per env step.
    - ``render_mode``: None, "rgb_array" or "human".

    Allowed: mass > 0 (both ends of a range); drag, gravity (pointing down), friction,
    ctrl_cost, success_bonus >= 0; restitution in [0, 1]; max_thrust, target_radius,
    success_speed, dt > 0; all finite real numbers (no bools or strings); substeps an integer
    >= 1. Anything else raises ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    particle_radius = 0.07
    option_checks: ClassVar[dict[str, Check]] = {
        "mass": ck.mass,
        "drag": lambda name, x: ck.non_negative(name, x, "kg/s")}

    def __init__(self, *, mass: float | tuple[float, float] = 1.0,
                 drag: float | tuple[float, float] = 0.5, gravity: float = 9.81,
                 restitution: float = 0.5, friction: float = 0.3, max_thrust: float = 20.0,
                 ctrl_cost: float = 0.05, success_bonus: float = 10.0,
                 target_radius: float = 0.1, success_speed: float = 0.5,
                 integrator: str = "rk4", dt: float = 0.05, substeps: int = 4,
                 render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        self.mass_range = uniform_param("mass", mass, self.option_checks["mass"])
        self.drag_range = uniform_param("drag", drag, self.option_checks["drag"])
        gravity = ck.non_negative("gravity", gravity, "m/s^2, pointing down")
        restitution = ck.in_unit_interval("restitution", restitution)
        friction = ck.non_negative("friction", friction)
        max_thrust = ck.positive("max_thrust", max_thrust, "N")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        target_radius = ck.positive("target_radius", target_radius, "m")
        success_speed = ck.positive("success_speed", success_speed, "m/s")
        ps = sim.ParticleSystem(np.zeros((1, 2)), m=self.mass_range[0], max_abs=1e6)
        ps.add(sim.Gravity((0.0, -gravity)), sim.ViscousDrag(self.drag_range[0]),
               sim.ControlForce(), sim.Plane((0.0, 0.0), (0.0, 1.0), restitution, friction))
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(2), act_cols=np.arange(2), act_scale=np.full(2, max_thrust),
                    pos_idx=np.zeros(1), vel_idx=np.zeros(1), track=0, pos_bound=10.0,
                    vel_bound=20.0, w_dist=1.0, w_ctrl=ctrl_cost, bonus=success_bonus,
                    radius=target_radius, vmax=success_speed, view=(-1.6, 1.6, -0.2, 3.0),
                    render_mode=render_mode)

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        r = rng.random(4)  # one draw per reset: cheap autoresets in the vector env
        x = np.array([[2.0 * r[0] - 1.0, r[1]]])
        target = np.array([2.0 * r[2] - 1.0, 0.2 + 1.3 * r[3]])
        m = draw(rng, self.mass_range)  # drawn even when given: the stream stays the same
        k = draw(rng, self.drag_range)
        m, k = opts.get("mass", m), opts.get("drag", k)
        start = Start(x=x, v=np.zeros((1, 2)), target=opts.get("target", target))
        if (m, k) != (self.mass_range[0], self.drag_range[0]):
            start.scene = {"mass": m, "drag": k}
        return start

    def scene_defaults(self) -> dict[str, float]:
        return {"mass": self.mass_range[0], "drag": self.drag_range[0]}


class ParticleReachVectorEnv(ParticleVectorEnv):
    """``ParticleReach-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = ParticleReachEnv
