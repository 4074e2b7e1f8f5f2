"""``VortexNav-v0``: ride a vortex and a magnetic field to a target with a weak thruster."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

import sim
from sim import validate as ck

from ._base import Check, ParticleEnv, Start, draw, uniform_param
from .vector import ParticleVectorEnv


class VortexNavEnv(ParticleEnv):
    """
    ## Description
    A charged particle moves in a horizontal 2-D plane (no gravity) through a vortex centred on
    the origin, under linear drag and a uniform magnetic field out of the plane. The vortex swirl
    (``vortex_strength / R`` N at radius R) is several times stronger than the thrust, so the
    particle is swept around; the Lorentz force q v x B bends its path inwards and, with the
    defaults, holds it on a stable orbit near R = 1 m. The agent must use the swirl and the
    field to travel round to a target, steering between orbits with its weak thruster.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: thrust (x, y) scaled by ``max_thrust`` (N).

    ## Observation Space
    ``Box(float32)`` of shape ``(8,)``, clipped to finite bounds:

    | Num | Observation                 | Min  | Max | Unit |
    |-----|-----------------------------|------|-----|------|
    | 0-1 | particle position           | -5   | 5   | m    |
    | 2-3 | particle velocity           | -20  | 20  | m/s  |
    | 4-5 | target position             | -5   | 5   | m    |
    | 6-7 | target - particle position  | -10  | 10  | m    |

    ## Rewards
    ``reward_dist = -distance`` (m), ``reward_ctrl = -ctrl_cost * |a|^2``, ``reward_success =
    success_bonus`` on success; terms, ``distance`` and ``is_success`` in ``info``.

    ## Starting State
    Particle at rest at radius ~ U(0.6, 1.4) m and a random angle; the target at radius
    ~ U(0.85, 1.15) m, 90-270 degrees further round. (With the defaults the net radial force
    holds the particle within a few cm of the R = 1 m orbit against full thrust: targets lie
    where the orbit can take it, and the agent's job is to ride it and time its thrust.)
    ``reset(options=...)`` accepts ``target``, ``field`` and ``vortex_strength``.

    ## Episode End
    Terminated within ``target_radius`` of the target; truncated at the time limit
    (``max_episode_steps=200``, 10 s) or on divergence (``info["diverged"]``).

    ## Arguments
    - ``field`` (T): B out of the plane, a value or ``(low, high)`` range: -2.
    - ``vortex_strength`` (N m): swirl magnitude (counter-clockwise > 0), value or range: 1.
    - ``charge`` (C) 1, ``mass`` (kg) 1, ``drag`` (kg/s) 0.5, ``core`` (m) 0.1.
    - ``max_thrust`` (N) 0.3, ``ctrl_cost`` 0.05, ``success_bonus`` 10, ``target_radius`` 0.15.
    - ``integrator`` ("rk4"), ``dt`` (s) 0.05, ``substeps`` 4.
    - ``render_mode``: None, "rgb_array" or "human"; frames shade the swirl strength and mark
      the field (dots: out of the page, crosses: into it).

    Allowed: field, vortex_strength, charge any finite real (charge * field finite); mass,
    core, max_thrust, target_radius, dt > 0; drag, ctrl_cost, success_bonus >= 0; all finite
    real numbers (no bools or strings), ranges with low <= high; substeps an integer >= 1.
    Anything else raises ``ValueError`` naming the argument; ``reset`` options likewise.

    ## Version History
    - v0: initial version.
    """

    particle_radius = 0.07
    option_checks: ClassVar[dict[str, Check]] = {
        "field": lambda name, x: ck.real(name, x, "finite (T)"),
        "vortex_strength": lambda name, x: ck.real(name, x, "finite (N m)")}

    def __init__(self, *, field: float | tuple[float, float] = -2.0,
                 vortex_strength: float | tuple[float, float] = 1.0, charge: float = 1.0,
                 mass: float = 1.0, drag: float = 0.5, core: float = 0.1,
                 max_thrust: float = 0.3, ctrl_cost: float = 0.05, success_bonus: float = 10.0,
                 target_radius: float = 0.15, integrator: str = "rk4", dt: float = 0.05,
                 substeps: int = 4, render_mode: str | None = None) -> None:
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        self.field_range = uniform_param("field", field, self.option_checks["field"])
        self.vortex_range = uniform_param("vortex_strength", vortex_strength,
                                          self.option_checks["vortex_strength"])
        self.charge = ck.real("charge", charge, "finite (C)")
        for B in self.field_range:
            self._check_force("field", B)
        mass = ck.mass("mass", mass)
        drag = ck.non_negative("drag", drag, "kg/s")
        core = ck.positive("core", core, "m")
        max_thrust = ck.positive("max_thrust", max_thrust, "N")
        ctrl_cost = ck.non_negative("ctrl_cost", ctrl_cost)
        success_bonus = ck.non_negative("success_bonus", success_bonus)
        target_radius = ck.positive("target_radius", target_radius, "m")
        ps = sim.ParticleSystem(np.array([[1.0, 0.0]]), m=mass, max_abs=1e6)
        ps.add(sim.ViscousDrag(drag), sim.MagneticField(self.field_range[0], self.charge),
               sim.Vortex((0.0, 0.0), self.vortex_range[0], 1.0, core=core), sim.ControlForce())
        self._setup(ps, integrator=integrator, dt=dt, substeps=substeps,
                    act_rows=np.zeros(2), act_cols=np.arange(2),
                    act_scale=np.full(2, max_thrust), pos_idx=np.zeros(1), vel_idx=np.zeros(1),
                    track=0, pos_bound=5.0, vel_bound=20.0, w_dist=1.0, w_ctrl=ctrl_cost,
                    bonus=success_bonus, radius=target_radius, vmax=1e6,
                    view=(-2.0, 2.0, -2.0, 2.0), render_mode=render_mode)

    def _check_force(self, name: str, B: float) -> None:
        """The Lorentz factor charge * B must be finite (else a particle at rest gets 0 * inf)."""
        if not math.isfinite(self.charge * B):
            raise ValueError(f"{name} times charge must be finite (T C), got {B!r} * "
                             f"{self.charge!r}")

    def check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        opts = super().check_options(options)
        if "field" in opts:
            self._check_force("options['field']", opts["field"])
        return opts

    def sample_start(self, rng: np.random.Generator, opts: dict[str, Any]) -> Start:
        u = rng.random(4)  # one draw per reset: cheap autoresets in the vector env
        r0, a0 = 0.6 + 0.8 * u[0], 2.0 * math.pi * u[1]
        r1, a1 = 0.85 + 0.3 * u[2], a0 + math.pi * (0.5 + u[3])
        x = np.array([[r0 * math.cos(a0), r0 * math.sin(a0)]])
        target = np.array([r1 * math.cos(a1), r1 * math.sin(a1)])
        B = draw(rng, self.field_range)  # drawn even when given: the stream stays the same
        mag = draw(rng, self.vortex_range)
        B, mag = opts.get("field", B), opts.get("vortex_strength", mag)
        start = Start(x=x, v=np.zeros((1, 2)), target=opts.get("target", target))
        if (B, mag) != (self.field_range[0], self.vortex_range[0]):
            start.scene = {"field": B, "vortex_strength": mag}
        return start

    def scene_defaults(self) -> dict[str, float]:
        return {"field": self.field_range[0], "vortex_strength": self.vortex_range[0]}

    def _draw_background(self, canvas: Any) -> None:
        """Shade the swirl strength |f| = m / R_c and mark the magnetic field's direction."""
        bg = canvas.background
        R = np.sqrt(canvas.px[None, :] ** 2 + canvas.py[:, None] ** 2 + 0.01)
        strength = np.clip(self.vortex_range[0] / R / 3.0, 0.0, 1.0)[..., None]
        bg[:] = (bg * (1.0 - 0.35 * strength) + np.array([120.0, 120.0, 220.0])
                 * 0.35 * strength).astype(np.uint8)
        step = canvas.w // 8
        for row in range(step // 2, canvas.h, step):
            for col in range(step // 2, canvas.w, step):
                if self.field_range[0] > 0:  # out of the page: a dot
                    bg[row - 1:row + 2, col - 1:col + 2] = (150, 60, 60)
                else:  # into the page: a cross
                    for k in range(-3, 4):
                        bg[row + k, col + k] = bg[row + k, col - k] = (150, 60, 60)
        canvas.clear()


class VortexNavVectorEnv(ParticleVectorEnv):
    """``VortexNav-v0`` as a native vector env on ``sim.batch.BatchSystem``."""

    env_class = VortexNavEnv
