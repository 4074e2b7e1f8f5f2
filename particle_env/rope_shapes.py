"""The pieces of ``RopeShape-v0`` (after SoftGym's RopeConfiguration) short of the Gymnasium
shell: the rope scene, the family of goal shapes and the shape metric.

- ``rope_system`` builds the rope: ``n_particles`` point masses in 3-D (z up) on a floor with
  Coulomb friction, joined by damped stretch springs between neighbours (i, i + 1) and bending
  springs between i and i + 2, under gravity and a little air drag. ``INTEGRATOR``, ``DT`` and
  ``SUBSTEPS`` are the step that keeps the explicit integrator stable on it (the module's test
  checks ``stable_dt``).
- ``goal_shape`` draws a goal: a polyline of ``n`` points on the floor with every segment one
  rope spacing long, so its arc length is exactly the rope's (to round-off) and the rope laid on
  it has every stretch spring at rest; centred near the origin, turned by a random angle,
  mirrored at random and shifted by a random offset. ``SHAPES`` names the family.
- ``shape_distance`` is the metric, a compiled loop over copies (``mean_distance`` per copy):
  the mean distance (m) between rope particles and the goal's corresponding points, taking the
  better of the two orderings of the rope (a rope has no head). The reward is minus it; a copy
  succeeds when it is below ``SUCCESS_THRESHOLD``. ``observe_shape`` is the env's whole
  observation and reward in one compiled loop, with the same per-copy metric.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numba import njit

import sim
from sim import validate as ck

#: the goal family: a straight rope, a U (straight, half turn, straight), an S (two opposite
#: half turns) and a circle arc of a half to 7/8 of a full circle (see ``turning``)
SHAPES: tuple[str, ...] = ("straight", "U", "S", "arc")

N_PARTICLES = 24
SPACING = 0.02  # m between neighbours at rest: a rope of 23 * 0.02 = 0.46 m
MASS = 0.01  # kg per particle (0.24 kg of rope)
STIFFNESS = 200.0  # N/m, stretch springs (i, i + 1)
BEND_STIFFNESS = 20.0  # N/m, bending springs (i, i + 2)
DAMPING = 0.2  # kg/s, stretch springs
BEND_DAMPING = 0.02  # kg/s, bending springs
DRAG = 1e-3  # kg/s per particle, air drag
FRICTION = 0.5  # Coulomb coefficient of the floor
GRAVITY = 9.81  # m/s^2

#: the env's step: symplectic Euler, 50 ms per env step in 10 substeps of 5 ms. At the defaults
#: ``rope_system().stable_dt("symplectic_euler")`` is 5.81 ms (the bound h omega < 2, omega
#: from the Gershgorin bound of the stiffest particle: its two stretch and two bending springs
#: over its mass, with their damping), so h = 5 ms is 0.86 of it, inside the 0.9 that
#: ``substeps="auto"`` keeps; ``stable_dt`` reads 9.98 ms for RK4, 5.81 ms for Verlet, 4.16 ms
#: for midpoint and 1.0 ms for explicit Euler (which the damping makes stable at all).
INTEGRATOR = "symplectic_euler"
DT = 0.05
SUBSTEPS = 10

#: success when the mean distance to the goal (better ordering) is below this (m): one rope
#: spacing, 4.3% of the rope's 0.46 m, about a drawn particle's diameter. Measured on the
#: family: the goal shifted by 1.5 cm reads 0.015 (succeeds), turned by 5 degrees about its
#: centroid 0.007-0.011 (succeeds), by 10 degrees 0.014-0.021 (at the edge), by 15 degrees
#: 0.020-0.031 (fails); two different shapes of the family, each centred, at their best
#: relative rotation and mirror image, are at least 0.048 m apart (S against arc; straight
#: against U 0.106), so a rope in the wrong shape never succeeds. A rope that looks like the
#: goal to the eye succeeds; one a visible rotation or shift away does not.
SUCCESS_THRESHOLD = 0.02


def rope_system(n_particles: int = N_PARTICLES, *, spacing: float = SPACING,
                mass: float = MASS, stiffness: float = STIFFNESS,
                bend_stiffness: float = BEND_STIFFNESS, damping: float = DAMPING,
                bend_damping: float = BEND_DAMPING, drag: float = DRAG,
                friction: float = FRICTION, floor: float = 0.0) -> sim.ParticleSystem:
    """The rope scene: ``n_particles`` (an integer in [3, 2**20], ``MAX_ENV_PARTICLES`` of
    ``sim.validate``) particles of ``mass`` (kg) lying straight along x on the floor z =
    ``floor`` (m), centred at the origin, at rest.

    Stretch springs (i, i + 1) of rest length ``spacing`` (m), ``stiffness`` (N/m) and
    ``damping`` (kg/s); bending springs (i, i + 2) of rest length ``2 spacing`` (the rope is
    straight at rest), ``bend_stiffness`` and ``bend_damping``; gravity -9.81 m/s^2 along z; air
    drag ``drag`` (kg/s); a floor plane with ``friction`` (Coulomb) and no bounce. The spring
    parameters may be 0 (no bending resistance, say), the mass and spacing must be > 0.
    """
    n = ck.integer("n_particles", n_particles, 3, ck.MAX_ENV_PARTICLES)
    spacing = ck.positive("spacing", spacing, "m")
    mass = ck.mass("mass", mass)
    ks = ck.non_negative("stiffness", stiffness, "N/m")
    kb = ck.non_negative("bend_stiffness", bend_stiffness, "N/m")
    kd = ck.non_negative("damping", damping, "kg/s")
    kbd = ck.non_negative("bend_damping", bend_damping, "kg/s")
    drag = ck.non_negative("drag", drag, "kg/s")
    friction = ck.non_negative("friction", friction)
    floor = ck.real("floor", floor, "finite (m)")
    x = np.zeros((n, 3))
    x[:, 0] = spacing * (np.arange(n) - 0.5 * (n - 1))
    x[:, 2] = floor
    i = np.arange(n)
    ps = sim.ParticleSystem(x, m=mass, max_abs=1e6)
    ps.add(sim.Gravity((0.0, 0.0, -GRAVITY)), sim.ViscousDrag(drag),
           sim.DampedSprings(np.stack([i[:-1], i[1:]], axis=1), ks, kd, rest=spacing),
           sim.DampedSprings(np.stack([i[:-2], i[2:]], axis=1), kb, kbd, rest=2.0 * spacing),
           sim.Plane((0.0, 0.0, floor), (0.0, 0.0, 1.0), restitution=0.0, friction=friction))
    return ps


def turning(shape: str, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """The turning angles (rad) at the ``n - 2`` interior points of a goal polyline of ``n``
    points: positive turns counter-clockwise.

    - ``"straight"``: none;
    - ``"U"``: a half turn spread evenly over the middle third of the points;
    - ``"S"``: a half turn over the first half, a half turn back over the second;
    - ``"arc"``: one circle arc covering a fraction of the full circle of the rope's length
      drawn uniformly in [1/2, 7/8] (without ``rng``: 3/4), so its ends never meet.
    """
    shape = ck.one_of("shape", shape, SHAPES)
    n = ck.integer("n", n, 3, ck.MAX_ENV_PARTICLES)
    k = n - 2
    tau = np.zeros(k)
    if shape == "U":
        lo = k // 3
        hi = k - k // 3
        tau[lo:hi] = math.pi / (hi - lo)
    elif shape == "S":
        half = k // 2
        tau[:half] = math.pi / half
        tau[k - half:] = -math.pi / half
    elif shape == "arc":
        fraction = 0.75 if rng is None else float(rng.uniform(0.5, 0.875))
        tau[:] = fraction * 2.0 * math.pi / (n - 1)  # n - 1 such chords would close the circle
    return tau


def polyline(tau: np.ndarray, spacing: float) -> np.ndarray:
    """Points ``(len(tau) + 2, 2)`` (m) of a planar polyline with segments of length ``spacing``
    (m) that turns by ``tau`` (rad) at its interior points, starting at the origin along +x."""
    heading = np.concatenate([[0.0], np.cumsum(tau)])
    seg = spacing * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(seg, axis=0)])


def goal_shape(shape: str, rng: np.random.Generator, n: int = N_PARTICLES, *,
               spacing: float = SPACING, offset: float = 0.1, floor: float = 0.0) -> np.ndarray:
    """A goal of the named ``shape`` (one of ``SHAPES``): ``(n, 3)`` points (m) on the floor
    z = ``floor``, consecutive points ``spacing`` apart (arc length ``(n - 1) spacing``, the
    rope's), its centroid at a uniform offset in [-offset, offset]^2 (m) from the origin, turned
    by a uniform angle about z and, for the curved shapes, mirrored with probability 1/2.

    Draws from ``rng`` in a fixed order (arc angle, rotation, mirror, offset), so a seed gives
    one goal.
    """
    spacing = ck.positive("spacing", spacing, "m")
    offset = ck.non_negative("offset", offset, "m")
    floor = ck.real("floor", floor, "finite (m)")
    tau = turning(shape, n, rng)
    r = rng.random(4)
    if r[1] < 0.5:
        tau = -tau  # the mirror image
    xy = polyline(tau, spacing)
    xy -= xy.mean(axis=0)
    angle = 2.0 * math.pi * r[0]
    c, s = math.cos(angle), math.sin(angle)
    xy = xy @ np.array([[c, s], [-s, c]])  # rows turned by +angle
    xy += offset * (2.0 * r[2:] - 1.0)
    out = np.empty((xy.shape[0], 3))
    out[:, :2] = xy
    out[:, 2] = floor
    return out


def sample_goal(rng: np.random.Generator, n: int = N_PARTICLES, *,
                shapes: Iterable[str] = SHAPES, spacing: float = SPACING, offset: float = 0.1,
                floor: float = 0.0) -> tuple[str, np.ndarray]:
    """A shape drawn uniformly from ``shapes`` (names of ``SHAPES``), then its goal
    (``goal_shape``): returns the name and the ``(n, 3)`` points (m)."""
    names = check_shapes(shapes)
    name = names[int(rng.integers(len(names)))] if len(names) > 1 else names[0]
    return name, goal_shape(name, rng, n, spacing=spacing, offset=offset, floor=floor)


def check_shapes(shapes: Iterable[str]) -> tuple[str, ...]:
    """``shapes=`` taken: a non-empty sequence of distinct names from ``SHAPES`` (a single
    name is taken as one)."""
    if isinstance(shapes, str):
        shapes = (shapes,)
    try:
        names = tuple(ck.one_of("shapes", s, SHAPES) for s in shapes)
    except TypeError:
        raise ValueError(f"shapes must be a sequence of names from {SHAPES}, got {shapes!r}") \
            from None
    if not names or len(set(names)) != len(names):
        raise ValueError(f"shapes must name at least one shape of {SHAPES}, each once, got "
                         f"{shapes!r}")
    return names


def shape_distance(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The mean distance (m) between rope particles ``x`` ``(B, n, 3)`` and the goal's points
    ``goal`` ``(B, n, 3)``, particle i against point i or against point n - 1 - i, whichever
    ordering is closer: ``(B,)``, 0 for the goal itself and for it reversed.

    Every copy is computed on its own by the same compiled loop (``mean_distance``, which the
    env's observation kernel ``observe_shape`` runs too), so a copy's value does not depend on
    B (a single env and a vector env agree bitwise). Inputs are not checked (this runs every
    step); they must be finite float arrays of those shapes.
    """
    out = np.empty(x.shape[0])
    _shape_distances(np.asarray(x, dtype=np.float64), np.asarray(goal, dtype=np.float64), out)
    return out


@njit(cache=True, _nrt=False)
def _dist(x, g, i, j):
    """|x[i] - g[j]| (m)."""
    d0 = x[i, 0] - g[j, 0]
    d1 = x[i, 1] - g[j, 1]
    d2 = x[i, 2] - g[j, 2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, _nrt=False)
def mean_distance(x, g):
    """``shape_distance`` of one copy: rope particles ``x`` ``(n, 3)`` against goal points
    ``g`` ``(n, 3)`` (m), the better of the two orderings.

    The terms are added in pairs (i, n - 1 - i), from the ends inwards, so the result is the
    same to the bit with ``x`` or ``g`` reversed or the two swapped (IEEE addition commutes).
    """
    n = x.shape[0]
    fwd = 0.0
    rev = 0.0
    for i in range(n // 2):
        j = n - 1 - i
        fwd += _dist(x, g, i, i) + _dist(x, g, j, j)
        rev += _dist(x, g, i, j) + _dist(x, g, j, i)
    if n % 2:
        h = n // 2
        fwd += _dist(x, g, h, h)
        rev += _dist(x, g, h, h)
    return min(fwd / n, rev / n)


@njit(cache=True, _nrt=False)
def _shape_distances(x, goal, out):
    for b in range(x.shape[0]):
        out[b] = mean_distance(x[b], goal[b])


@njit(cache=True, _nrt=False)
def observe_shape(Y, task, goal, act, w, lo, hi, cols, obs, out):
    """Observations and reward terms of ``RopeShape-v0``, per copy b, in one compiled loop.

    ``Y`` ``(B, n, 2, 3)`` states; ``task`` ``(B, T)`` task states (pickers, then the goal
    points); ``goal`` ``(B, n, 3)``, the goal points (a view into ``task``); ``act`` ``(B, A)``
    clipped actions; ``w`` = (distance weight, control weight, success bonus, success
    threshold (m)); ``lo``, ``hi`` ``(O,)`` observation bounds; ``cols`` the columns of
    ``out`` (reward, reward_dist, reward_ctrl, reward_success, distance, is_success). Writes
    ``obs`` ``(B, O)`` float32 = clip([positions, velocities, task state]) and ``out``.
    """
    B, n = Y.shape[0], Y.shape[1]
    T = task.shape[1]
    for b in range(B):
        dist = mean_distance(Y[b, :, 0], goal[b])
        a2 = 0.0
        for k in range(act.shape[1]):
            a2 += act[b, k] * act[b, k]
        r_dist = -w[0] * dist
        r_ctrl = -w[1] * a2
        success = dist < w[3]
        r_succ = w[2] if success else 0.0
        out[b, cols[0]] = r_dist + r_ctrl + r_succ
        out[b, cols[1]] = r_dist
        out[b, cols[2]] = r_ctrl
        out[b, cols[3]] = r_succ
        out[b, cols[4]] = dist
        out[b, cols[5]] = 1.0 if success else 0.0
        j = 0
        for s in range(2):
            for i in range(n):
                for a in range(3):
                    obs[b, j] = min(max(Y[b, i, s, a], lo[j]), hi[j])
                    j += 1
        for k in range(T):
            obs[b, j] = min(max(task[b, k], lo[j]), hi[j])
            j += 1


__all__ = [
    "BEND_STIFFNESS",
    "DT",
    "INTEGRATOR",
    "N_PARTICLES",
    "SHAPES",
    "SPACING",
    "STIFFNESS",
    "SUBSTEPS",
    "SUCCESS_THRESHOLD",
    "check_shapes",
    "goal_shape",
    "mean_distance",
    "observe_shape",
    "polyline",
    "rope_system",
    "sample_goal",
    "shape_distance",
    "turning",
]
