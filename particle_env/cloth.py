"""The pieces of ``ClothFold-v0`` (after SoftGym's ClothFold) short of the Gymnasium shell: the
cloth scene, the fold goals and the fold metric.

- ``cloth_system`` builds the cloth: ``n_side x n_side`` point masses in 3-D (z up) in a square
  grid on a floor with Coulomb friction, joined by damped structural springs (each particle to
  its four grid neighbours), shear springs (the two diagonals of every grid cell) and bending
  springs (to the particles two apart along a row or a column), under gravity and a little air
  drag. Particle ``i = row * n_side + col`` starts at ``x = (col - (n_side - 1) / 2) spacing``,
  ``y = (row - (n_side - 1) / 2) spacing``, z = 0.
- ``fold_pairs`` lists, for each of the four goals, the particles of the half that moves and
  their mirror partners in the half that stays: goal ``2 axis + (side > 0)``; ``axis = 0`` folds
  along x (the fold line is the cloth's midline parallel to y: column c pairs with column
  ``n_side - 1 - c``), ``axis = 1`` along y (rows pair); ``side = +1`` moves the half on the
  positive side of the fold line, ``side = -1`` the other.
- ``fold_metrics`` is the metric (SoftGym's): the mean distance (m) between each particle of the
  moving half and its mirror partner, the mean displacement (m) of the fixed half from where it
  started, and the height of the moving half above the fixed half (mean z difference, m).

**Closed-form values** (``tests/test_env_cloth_fold.py``). A perfectly folded cloth, every
moving particle on its partner, has distance 0; a flat cloth has distance ``n_side spacing / 2``
(the mean of ``|x_c - x_{n-1-c}| = (n - 1 - 2c) spacing`` over c < n / 2), the half-width of a
cloth that gives every particle one spacing.

**No self-collision.** The simulator collides particles with planes only, so a folded layer
falls through the fixed layer to the floor: after release both halves lie at z = 0, the moving
one on (not above) the fixed one. "On top" is therefore defined as "not under": the moving
half's mean height is at least the fixed half's minus half a ``THICKNESS``; a cloth folded the
other way (the fixed half lifted over the moving one, or held above it) fails it. Folding the
wrong half (moving the fixed one onto the other) is caught by the fixed half's displacement.
"""

from __future__ import annotations

import math

import numpy as np

import sim
from sim import validate as ck

N_SIDE = 12  # particles per side: 144 in all
SPACING = 0.03  # m between grid neighbours at rest: a 0.33 m square
MASS = 0.002  # kg per particle: 0.29 kg of cloth
STIFFNESS = 200.0  # N/m, structural springs (grid neighbours)
SHEAR_STIFFNESS = 100.0  # N/m, shear springs (cell diagonals)
BEND_STIFFNESS = 2.0  # N/m, bending springs (two apart along a row or column)
DAMPING = 0.05  # kg/s, structural and shear springs
BEND_DAMPING = 0.005  # kg/s, bending springs
DRAG = 2e-3  # kg/s per particle, air drag (time constant m / drag = 1 s)
FRICTION = 0.8  # Coulomb coefficient of the floor
GRAVITY = 9.81  # m/s^2
THICKNESS = 0.01  # m, a particle's thickness (the "on top" tolerance is half of it)

#: the env's step: implicit Euler, 50 ms per env step in ``SUBSTEPS`` steps
INTEGRATOR = "implicit_euler"
DT = 0.05
SUBSTEPS = 4


def grid_springs(n_side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The spring pairs ``(k, 2)`` of an ``n_side`` square grid (particle ``row * n + col``):
    structural (rows then columns), shear (both diagonals of every cell) and bending (two
    apart, rows then columns)."""
    n = n_side
    idx = np.arange(n * n).reshape(n, n)

    def pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.stack([a.ravel(), b.ravel()], axis=1)

    structural = np.concatenate([pairs(idx[:, :-1], idx[:, 1:]), pairs(idx[:-1], idx[1:])])
    shear = np.concatenate([pairs(idx[:-1, :-1], idx[1:, 1:]), pairs(idx[:-1, 1:], idx[1:, :-1])])
    bend = np.concatenate([pairs(idx[:, :-2], idx[:, 2:]), pairs(idx[:-2], idx[2:])])
    return structural, shear, bend


def flat_grid(n_side: int, spacing: float) -> np.ndarray:
    """Positions ``(n_side**2, 3)`` (m) of the flat cloth centred at the origin on z = 0."""
    k = spacing * (np.arange(n_side) - 0.5 * (n_side - 1))
    x = np.zeros((n_side * n_side, 3))
    x[:, 0] = np.tile(k, n_side)
    x[:, 1] = np.repeat(k, n_side)
    return x


def cloth_system(n_side: int = N_SIDE, *, spacing: float = SPACING, mass: float = MASS,
                 stiffness: float = STIFFNESS, shear_stiffness: float = SHEAR_STIFFNESS,
                 bend_stiffness: float = BEND_STIFFNESS, damping: float = DAMPING,
                 bend_damping: float = BEND_DAMPING, drag: float = DRAG,
                 friction: float = FRICTION) -> sim.ParticleSystem:
    """The cloth scene (module docstring): ``n_side`` (an even integer in [4, 1024]) particles
    per side, ``spacing`` (m) apart, of ``mass`` (kg) each, flat and at rest on the floor z = 0.

    Springs take their rest lengths from the flat grid (``spacing``, ``spacing sqrt 2``, ``2
    spacing``); structural and shear springs have ``damping`` (kg/s), bending springs
    ``bend_damping``; gravity -9.81 m/s^2 along z; air drag ``drag`` (kg/s); a floor with
    ``friction`` and no bounce. No control force: pickers move the cloth.
    """
    n = check_n_side(n_side)
    spacing = ck.positive("spacing", spacing, "m")
    mass = ck.mass("mass", mass)
    ks = ck.non_negative("stiffness", stiffness, "N/m")
    kh = ck.non_negative("shear_stiffness", shear_stiffness, "N/m")
    kb = ck.non_negative("bend_stiffness", bend_stiffness, "N/m")
    kd = ck.non_negative("damping", damping, "kg/s")
    kbd = ck.non_negative("bend_damping", bend_damping, "kg/s")
    drag = ck.non_negative("drag", drag, "kg/s")
    friction = ck.non_negative("friction", friction)
    structural, shear, bend = grid_springs(n)
    ps = sim.ParticleSystem(flat_grid(n, spacing), m=mass, max_abs=1e6)
    ps.add(sim.Gravity((0.0, 0.0, -GRAVITY)), sim.ViscousDrag(drag),
           sim.DampedSprings(structural, ks, kd), sim.DampedSprings(shear, kh, kd),
           sim.DampedSprings(bend, kb, kbd),
           sim.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), restitution=0.0, friction=friction))
    return ps


#: the largest ``n_side``: the even integer whose square is ``MAX_ENV_PARTICLES`` (2**20
#: particles of ``sim.validate``)
MAX_N_SIDE = math.isqrt(ck.MAX_ENV_PARTICLES) // 2 * 2


def check_n_side(n_side: object) -> int:
    """``n_side`` taken: an even integer in [4, ``MAX_N_SIDE``] = [4, 1024] (a cloth folds in
    half along a grid midline; ``n_side**2`` particles)."""
    n = ck.integer("n_side", n_side, 4, MAX_N_SIDE)
    if n % 2:
        raise ValueError(f"n_side must be an even integer in [4, {MAX_N_SIDE}] (the fold line "
                         f"runs between two columns), got {n!r}")
    return n


def fold_pairs(n_side: int) -> tuple[np.ndarray, np.ndarray]:
    """``(moving, partner)``, each ``(4, n_side**2 / 2)`` int64: for goal ``g = 2 axis + (side >
    0)`` the particles of the moving half (row-major) and their mirror partners in the fixed
    half (module docstring)."""
    n = check_n_side(n_side)
    idx = np.arange(n * n).reshape(n, n)
    h = n // 2
    moving, partner = [], []
    for axis in (0, 1):
        grid = idx if axis == 0 else idx.T  # columns of ``grid`` run across the fold line
        mirror = grid[:, ::-1]
        for side in (-1, 1):
            cols = slice(0, h) if side < 0 else slice(h, n)
            moving.append(grid[:, cols].ravel())
            partner.append(mirror[:, cols].ravel())
    return np.array(moving), np.array(partner)


def fold_metrics(x: np.ndarray, moving: np.ndarray, partner: np.ndarray,
                 x0_fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fold metric of copies ``x`` ``(B, n, 3)`` (m), vectorised: for the moving half's
    particles ``moving`` ``(B, K)`` and their partners ``partner`` ``(B, K)`` (rows of
    ``fold_pairs``) and the fixed half's start ``x0_fixed`` ``(B, K, 3)`` (m), in the partners'
    order:

    - ``distance`` ``(B,)``: mean |x[moving] - x[partner]| (m);
    - ``fixed_shift`` ``(B,)``: mean |x[partner] - x0_fixed| (m);
    - ``height`` ``(B,)``: mean z of the moving half minus mean z of the fixed half (m).

    Every copy is computed on its own with the same operations, so a copy's values do not depend
    on B (single and vector envs agree bitwise). Inputs are not checked (this runs every step).
    """
    b = np.arange(x.shape[0])[:, None]
    xm = x[b, moving]  # (B, K, 3)
    xp = x[b, partner]
    K = moving.shape[1]
    distance = _norm(xm - xp).sum(axis=1) / K
    fixed_shift = _norm(xp - x0_fixed).sum(axis=1) / K
    height = (xm[..., 2].sum(axis=1) - xp[..., 2].sum(axis=1)) / K
    return distance, fixed_shift, height


def _norm(d: np.ndarray) -> np.ndarray:
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])


def folded(x_flat: np.ndarray, moving: np.ndarray, partner: np.ndarray, lift: float) -> np.ndarray:
    """A perfectly folded cloth ``(n, 3)`` (m) made from the flat ``x_flat``: every moving
    particle placed on its partner, raised by ``lift`` (m; negative: under it)."""
    x = np.array(x_flat, dtype=np.float64)
    x[moving] = x[partner]
    x[moving, 2] += lift
    return x


__all__ = [
    "BEND_STIFFNESS",
    "DT",
    "FRICTION",
    "INTEGRATOR",
    "MASS",
    "MAX_N_SIDE",
    "N_SIDE",
    "SHEAR_STIFFNESS",
    "SPACING",
    "STIFFNESS",
    "SUBSTEPS",
    "THICKNESS",
    "check_n_side",
    "cloth_system",
    "flat_grid",
    "fold_metrics",
    "fold_pairs",
    "folded",
    "grid_springs",
]
